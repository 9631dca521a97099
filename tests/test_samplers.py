"""The contrastive samplers of CCM (`env_diff`) and SaCCM (`half`) on hand-built storages."""

import numpy as np
from helpers import make_traj

from sami_ray.replay.samplers import sample_env_diff, sample_half
from sami_ray.replay.storage import TrajectoryStorage

CHI2_CRITICAL_3DF_P001 = 16.27  # chi-square quantile 0.999 at 3 degrees of freedom


def storage_with(returns_per_task: list[list[float]]) -> TrajectoryStorage:
    st = TrajectoryStorage(
        num_tasks=len(returns_per_task),
        capacity=max(map(len, returns_per_task)),
        max_len=5,
        obs_dim=3,
        act_dim=2,
        hidden=0,
        state_stride=4,
    )
    for task, returns in enumerate(returns_per_task):
        for i, r in enumerate(returns):
            st.add(make_traj(task, [r] * 5, hidden=0, seed=i))
    return st


def skewed_storage() -> TrajectoryStorage:
    """Task 0 holds ten high-return trajectories, tasks 1-3 two high and eight low ones each."""
    rng = np.random.default_rng(0)
    high = lambda n: list(5 + rng.random(n))  # noqa: E731
    low = lambda n: list(rng.random(n))  # noqa: E731
    return storage_with([high(10)] + [high(2) + low(8) for _ in range(3)])


def test_half_positives_are_one_task_above_every_negative():
    st, rng = skewed_storage(), np.random.default_rng(1)
    for _ in range(300):
        pos, neg = sample_half(st, rng, k=8, n_neg=4)
        assert len(pos) == 4 and len(neg) == 4
        assert len(set(st.task[pos].tolist())) == 1
        assert st.mean_step_reward[pos].min() > st.mean_step_reward[neg].max()
        above = st.mean_step_reward[st.filled_slots(int(st.task[pos[0]]))] > st.mean_step_reward[neg].max()
        if above.sum() >= 4:
            assert len(set(pos.tolist())) == 4  # enough above the negatives: drawn without replacement


def test_half_positive_task_is_uniform_over_the_eligible_tasks():
    """Chi-square over the draws in which every task has a trajectory above the best negative. Choosing
    the task with the most such trajectories would pick task 0 every time."""
    st, rng = skewed_storage(), np.random.default_rng(2)
    counts = np.zeros(st.num_tasks)
    for _ in range(4000):
        pos, neg = sample_half(st, rng, k=4, n_neg=2)
        filled = st.filled_slots()
        eligible = np.unique(st.task[filled[st.mean_step_reward[filled] > st.mean_step_reward[neg].max()]])
        if len(eligible) == st.num_tasks:
            counts[st.task[pos[0]]] += 1
    assert counts.sum() > 2000
    expected = counts.sum() / st.num_tasks
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < CHI2_CRITICAL_3DF_P001, counts


def test_half_waits_while_nothing_is_above_the_negatives():
    st = storage_with([[1.0, 1.0], [1.0, 1.0]])
    assert sample_half(st, np.random.default_rng(0), k=4, n_neg=2) is None


def test_env_diff_never_pairs_a_task_with_itself():
    st, rng = storage_with([[0.0] * 3, [1.0] * 3, [2.0] * 3, [3.0] * 3]), np.random.default_rng(3)
    pairs = set()
    for _ in range(500):
        pos, neg = sample_env_diff(st, rng, k=6, n_neg=3)
        pos_tasks, neg_tasks = set(st.task[pos].tolist()), set(st.task[neg].tolist())
        assert len(pos_tasks) == len(neg_tasks) == 1 and pos_tasks != neg_tasks
        pairs.add((pos_tasks.pop(), neg_tasks.pop()))
    assert len(pairs) == 12  # every ordered pair of distinct tasks occurs


def test_env_diff_needs_two_tasks_with_data():
    st = storage_with([[0.0] * 3, []])
    assert sample_env_diff(st, np.random.default_rng(0), k=4, n_neg=2) is None
