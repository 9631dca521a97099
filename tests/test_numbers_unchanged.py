"""The learner's numbers are fixed across code changes: the first 200 updates of every method, from one
seed and one batch stream, give the losses and parameters recorded in ``tests/data/learner_trace.npz``.

The recording was made by this file (``python tests/test_numbers_unchanged.py --record``) from the code
before the context kinds became classes, so a run that spans sittings across that change trains alike.
Each method's trace runs in float64 (the networks, the batch and every loss): the same operations in
another summation order, as another CPU's kernels may take, then move a value by about 1e-15 rather than
1e-7, so the comparison holds to 1e-6 on any host after 200 updates. Re-record only for a change that is
meant to move the numbers, and say so where the change is described.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from helpers import tiny_env  # noqa: E402

from sami_ray.algo.learner import Learner  # noqa: E402
from sami_ray.config import METHODS, encoder_hidden, load_config  # noqa: E402
from sami_ray.replay.buffer import TrajectoryReplay  # noqa: E402
from sami_ray.types import LearnerBatch, SequenceBatch, Trajectory  # noqa: E402

DATA = Path(__file__).parent / "data" / "learner_trace.npz"
UPDATES = 200
TOLERANCE = 1e-6
OVERRIDES = [
    "sac.hidden=[16,16]",
    "sac.init_alpha=0.5",
    "encoder.hidden=4",
    "encoder.context_dim=3",
    "pearl.hidden=[8]",
    "pearl.latent_dim=3",
    "contrast.k=4",
    "contrast.window=0",
    "contrast.weight_coef=0.5",
    "replay.capacity_per_task=10",
    "replay.batch_trajectories=6",
    "replay.window=4",
    "replay.burn_in=4",
    "replay.state_stride=4",
    "algo.seed=3",
]


def _trajectories(method_state_width: int, rng: np.random.Generator) -> list[Trajectory]:
    """Twelve short episodes over two tasks, with rewards that give each task a spread of returns."""
    out = []
    for i in range(12):
        length = int(rng.integers(9, 21))
        states = rng.uniform(0.0, 1.0, size=(-(-length // 4), 2, method_state_width)).astype(np.float32)
        if method_state_width:
            states[0] = 0.0
        out.append(
            Trajectory(
                obs=rng.normal(size=(length + 1, 3)).astype(np.float32),
                actions=rng.uniform(-1, 1, size=(length, 2)).astype(np.float32),
                rewards=(rng.normal(size=length) + i % 3).astype(np.float32),
                terminated=bool(i % 4 == 0),
                task_id=i % 2,
                policy_version=0,
                lstm_states=states,
                uid=i + 1,
            )
        )
    return out


def _float64(batch: LearnerBatch) -> LearnerBatch:
    def cast(seq: SequenceBatch) -> SequenceBatch:
        return SequenceBatch(*(x.astype(np.float64) if x.dtype == np.float32 else x for x in seq))

    contrast = None if batch.contrast is None else type(batch.contrast)(*(cast(s) for s in batch.contrast))
    return LearnerBatch(cast(batch.rl), contrast)


def trace(method: str) -> dict[str, np.ndarray]:
    """Every metric of each of the first ``UPDATES`` updates, and every module's parameters after them."""
    cfg = load_config(None, [f"algo.method={method}", *OVERRIDES])
    env = tiny_env(num_tasks=2, max_len=20)
    replay = TrajectoryReplay(cfg, env, seed=5)
    for traj in _trajectories(encoder_hidden(cfg), np.random.default_rng(0)):
        replay.add(traj)
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        learner = Learner(cfg, env)
        rows = [learner.update(_float64(replay.sample())) for _ in range(UPDATES)]
    finally:
        torch.set_default_dtype(previous)
    names = sorted(rows[0])
    out = {
        f"{method}/metrics": np.array([[row.get(n, np.nan) for n in names] for row in rows]),
        f"{method}/metric_names": np.array(names),
    }
    for module, state in learner.state_dict().items():
        if isinstance(state, dict) and all(isinstance(v, torch.Tensor) for v in state.values()) and state:
            out.update({f"{method}/{module}.{k}": v.numpy() for k, v in state.items()})
    out[f"{method}/log_alpha"] = learner.log_alpha.detach().numpy()
    return out


@pytest.mark.parametrize("method", METHODS)
def test_the_first_200_updates_give_the_recorded_losses_and_parameters(method):
    recorded = np.load(DATA)
    expected = {k: recorded[k] for k in recorded.files if k.startswith(method + "/")}
    assert expected, f"no recorded trace for {method}"
    got = trace(method)
    assert sorted(got) == sorted(expected)
    assert list(got[f"{method}/metric_names"]) == list(expected[f"{method}/metric_names"])
    assert got[f"{method}/metrics"].shape == (UPDATES, len(expected[f"{method}/metric_names"]))
    for key, value in expected.items():
        if value.dtype.kind == "f":
            np.testing.assert_allclose(got[key], value, rtol=0, atol=TOLERANCE, err_msg=key)


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **{k: v for m in METHODS for k, v in trace(m).items()})
    print(f"recorded {DATA}")
