"""The acting step in numpy: one LSTM cell step and the actor's action, for n environments at once.

Acting runs once per env step on a few rows, where each torch operator's dispatch (5-10 us) costs more
than its arithmetic; a numpy ufunc or BLAS call costs 1-2 us. The same maths in numpy takes about half
the time of the fused torch ops at 4 rows (docs/performance.md). The operands are numpy copies of the
modules' weights, taken once per weight change; tests/test_policy.py checks the results against the torch
modules' forward passes.

BLAS is held to one thread in every process that acts (``single_threaded_blas``): OpenBLAS splits a
[16, 256] x [256, 256] product over threads whose spin-waits, beside the other processes of a small
machine, made it 100 times slower (measured: 9 ms instead of 80 us). The split never changes a result.
"""

from __future__ import annotations

import numpy as np

from sami_ray.models.actor import LOG_STD_MAX, LOG_STD_MIN

Layers = tuple[tuple[np.ndarray, np.ndarray], ...]  # (bias [out], weight^T [in, out]) per layer

_blas_limited = False


def single_threaded_blas() -> None:
    """Holds this process's BLAS to one thread (once; later calls do nothing)."""
    global _blas_limited
    if not _blas_limited:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")
        _blas_limited = True


def cell_operands(weight_ih: np.ndarray, weight_hh: np.ndarray) -> np.ndarray:
    """W^T [in + H, 4H] for ``lstm_cell`` from a bias-free LSTM's [4H, in] and [4H, H] weights (gates i, f,
    g, o), reordered to (i, f, o, g) with the rows of i, f and o halved: sigma(x) = (1 + tanh(x / 2)) / 2,
    so one tanh over the product serves all four gates."""
    hidden = weight_hh.shape[1]
    w = np.concatenate([weight_ih, weight_hh], 1).astype(np.float32)  # [4H, in + H]
    i, f, g, o = (w[k * hidden : (k + 1) * hidden] for k in range(4))
    return np.ascontiguousarray(np.concatenate([0.5 * i, 0.5 * f, 0.5 * o, g]).T)


def lstm_cell(x_and_h: np.ndarray, c: np.ndarray, w_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One step of the LSTM: x_and_h [n, in + H] = (input, h) side by side, c [n, H] -> the new (h, c)."""
    hidden = c.shape[1]
    gates = np.tanh(x_and_h @ w_t)  # tanh(x / 2) for i, f, o; tanh(g)
    sig = gates[:, : 3 * hidden]
    sig *= 0.5
    sig += 0.5  # sigma(i), sigma(f), sigma(o)
    i, f, o, g = (gates[:, k * hidden : (k + 1) * hidden] for k in range(4))
    c = f * c + i * g
    return o * np.tanh(c), c


def actor_action(
    x: np.ndarray, layers: Layers, scale: np.ndarray, bias: np.ndarray, noise: np.ndarray | None = None
) -> np.ndarray:
    """The tanh-Gaussian actor's action in the env's bounds: the mean's where ``noise`` is None, else
    mean + std * noise (noise [n, A], standard normal)."""
    for b, w_t in layers[:-1]:
        x = x @ w_t
        x += b
        np.maximum(x, 0.0, out=x)
    b, w_t = layers[-1]
    out = x @ w_t
    out += b
    act_dim = out.shape[1] // 2
    u = out[:, :act_dim]
    if noise is not None:
        u = u + np.exp(np.clip(out[:, act_dim:], LOG_STD_MIN, LOG_STD_MAX)) * noise
    return np.tanh(u) * scale + bias
