"""Which trajectories a batch is made of.

RL windows: uniform over stored trajectories, then a uniform window start inside the episode.
Contrastive draws (one per method, named for the paper's estimators; the config's values in
brackets), each returning (positive slots, negative slots), or ``None`` when the replay cannot serve that
draw yet -- the learner then skips the contrastive term for that step rather than failing:

- no draw (``none``): no contrastive loss (SAC, TESAC);
- ``sample_cross_task`` (``env_diff``, CCM's InfoNCE): positives from task i, negatives from a task
  j != i; needs two tasks with data;
- ``sample_sance`` (``one``, SaTESAC's SaNCE): K from one task sorted by return, top part positive,
  bottom part negative; needs two trajectories in some task, and draws with replacement while a task
  has fewer than K;
- ``sample_sa_infonce`` (``half``, SaCCM's Sa+InfoNCE): negatives are the lowest-return part of a draw
  over all tasks; positives are trajectories of one task, chosen uniformly among the tasks that have
  any, whose return exceeds every negative (drawn without replacement when there are enough).

The names a config may give live in ``sami_ray.config_choices.ContrastSampler``, below the config;
``CONTRAST_SAMPLERS`` maps each to its draw here.
"""

from __future__ import annotations

import numpy as np

from sami_ray.config_choices import ContrastSampler
from sami_ray.replay.storage import TrajectoryStorage

Draw = tuple[np.ndarray, np.ndarray] | None


def _choose(rng: np.random.Generator, slots: np.ndarray, n: int) -> np.ndarray:
    return rng.choice(slots, size=n, replace=len(slots) < n)


def sample_sance(storage: TrajectoryStorage, rng: np.random.Generator, k: int, n_neg: int) -> Draw:
    tasks = np.flatnonzero(storage.count >= 2)
    if len(tasks) == 0:
        return None
    slots = _choose(rng, storage.filled_slots(int(rng.choice(tasks))), k)
    order = slots[np.argsort(storage.mean_step_reward[slots], kind="stable")]
    return order[n_neg:], order[:n_neg]


def sample_cross_task(storage: TrajectoryStorage, rng: np.random.Generator, k: int, n_neg: int) -> Draw:
    tasks = np.flatnonzero(storage.count >= 1)
    if len(tasks) < 2:
        return None
    pos_task, neg_task = rng.choice(tasks, size=2, replace=False)
    return (
        _choose(rng, storage.filled_slots(int(pos_task)), k - n_neg),
        _choose(rng, storage.filled_slots(int(neg_task)), n_neg),
    )


def sample_sa_infonce(storage: TrajectoryStorage, rng: np.random.Generator, k: int, n_neg: int) -> Draw:
    filled = storage.filled_slots()
    if len(filled) < 2:
        return None
    draw = _choose(rng, filled, k)
    negatives = draw[np.argsort(storage.mean_step_reward[draw], kind="stable")[:n_neg]]
    best_negative = storage.mean_step_reward[negatives].max()
    above = filled[storage.mean_step_reward[filled] > best_negative]
    if len(above) == 0:
        return None
    # the reference shuffles the tasks and takes the first with any trajectory above the best negative:
    # a uniform choice among the eligible tasks
    pos_task = rng.choice(np.unique(storage.task[above]))
    return _choose(rng, above[storage.task[above] == pos_task], k - n_neg), negatives


CONTRAST_SAMPLERS = {
    ContrastSampler.SANCE: sample_sance,
    ContrastSampler.CROSS_TASK: sample_cross_task,
    ContrastSampler.SA_INFONCE: sample_sa_infonce,
}
# the config values' names
sample_one, sample_env_diff, sample_half = sample_sance, sample_cross_task, sample_sa_infonce


def sample_contrast(
    strategy: ContrastSampler, storage: TrajectoryStorage, rng: np.random.Generator, k: int, n_neg: int
) -> Draw:
    if strategy == ContrastSampler.NONE:
        return None
    return CONTRAST_SAMPLERS[strategy](storage, rng, k, n_neg)


def window_starts(rng: np.random.Generator, lengths: np.ndarray, stride: int) -> np.ndarray:
    """A uniform start per trajectory, on a multiple of ``stride`` (where an LSTM state is stored)."""
    n_starts = (lengths - 1) // stride + 1  # aligned starts that still hold >= 1 transition
    return (rng.integers(0, np.iinfo(np.int64).max, size=len(lengths)) % n_starts) * stride
