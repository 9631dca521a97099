"""Mutual-information estimators for studying the contrastive losses (pure numpy; no torch, no Ray).

``infonce_bound`` is the K-sample InfoNCE lower bound (Oord et al. 2018; Poole et al. 2019):

    I(X; Y) >= E[ log( exp f(x, y_1) / ((1/K) sum_k exp f(x, y_k)) ) ] = log K - L_InfoNCE,

for any critic f, when y_1 ~ p(y | x) and y_2..y_K ~ p(y) independently. Every row's term is at most
log K (the positive's softmax probability is at most 1), so the estimate can never exceed log K however
large the true MI is: the log-K curse.

The Gaussian helpers give a case where the true MI and the optimal critic are known in closed form.
"""

from __future__ import annotations

import numpy as np


def _logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    m = np.max(x, axis=axis, keepdims=True)
    return np.squeeze(m, axis) + np.log(np.sum(np.exp(x - m), axis=axis))


def infonce_terms(scores: np.ndarray) -> np.ndarray:
    """scores [N, K], the positive in column 0 -> per-row bound terms log K - CE_i (each <= log K)."""
    scores = np.asarray(scores, np.float64)
    if scores.ndim != 2 or scores.shape[1] < 1:
        raise ValueError(f"scores must be [N, K] with K >= 1, got shape {scores.shape}")
    return np.log(scores.shape[1]) - (_logsumexp(scores, axis=1) - scores[:, 0])


def infonce_bound(scores: np.ndarray) -> float:
    """The K-sample InfoNCE estimate in nats, log K - mean_i CE_i, from an [N, K] score matrix whose
    column 0 holds each row's positive."""
    return float(infonce_terms(scores).mean())


def gaussian_mi(rho: float, dim: int) -> float:
    """I(X; Y) in nats for X, Y in R^dim, standard normal, with per-coordinate correlation rho."""
    return -0.5 * dim * float(np.log1p(-rho * rho))


def gaussian_pairs(rng: np.random.Generator, n: int, rho: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """n draws of (x, y) with y = rho x + sqrt(1 - rho^2) eps, all coordinates independent."""
    x = rng.standard_normal((n, dim))
    y = rho * x + np.sqrt(1.0 - rho * rho) * rng.standard_normal((n, dim))
    return x, y


def gaussian_log_density_ratio(x: np.ndarray, y: np.ndarray, rho: float) -> np.ndarray:
    """The optimal critic log p(y | x) - log p(y) = log p(y|x) up to a term that does not depend on x;
    x [..., d], y [..., d] broadcast -> [...]."""
    s2 = 1.0 - rho * rho
    d = x.shape[-1]
    return -0.5 * d * np.log(s2) - np.sum((y - rho * x) ** 2, -1) / (2.0 * s2) + 0.5 * np.sum(y**2, -1)


def gaussian_optimal_scores(rng: np.random.Generator, n: int, k: int, rho: float, dim: int) -> np.ndarray:
    """[n, k] optimal-critic scores: column 0 the paired y, columns 1.. fresh y's from the marginal."""
    x, y_pos = gaussian_pairs(rng, n, rho, dim)
    y_neg = rng.standard_normal((n, k - 1, dim))
    y = np.concatenate([y_pos[:, None], y_neg], axis=1)  # [n, k, d]
    return gaussian_log_density_ratio(x[:, None], y, rho)
