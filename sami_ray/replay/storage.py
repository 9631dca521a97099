"""Per-task rings of whole trajectories in preallocated arrays.

Slot ``task * capacity + i`` holds ring entry ``i`` of ``task``. Arrays are allocated with ``np.zeros``
(pages are committed only when written) and each trajectory is *copied* in, so no caller-owned or
object-store memory is referenced after ``add`` returns.
"""

from __future__ import annotations

import numpy as np

from sami_ray.types import Trajectory


def trajectory_bytes(max_len: int, obs_dim: int, act_dim: int, n_states: int, hidden: int) -> int:
    return 4 * ((max_len + 1) * obs_dim + max_len * (act_dim + 1) + n_states * 2 * hidden)


class TrajectoryStorage:
    def __init__(
        self, num_tasks: int, capacity: int, max_len: int, obs_dim: int, act_dim: int, hidden: int, state_stride: int
    ):
        self.num_tasks, self.capacity, self.max_len = num_tasks, capacity, max_len
        self.state_stride, self.hidden = state_stride, hidden
        n = num_tasks * capacity
        self.n_states = max_len // state_stride + 1
        self.obs = np.zeros((n, max_len + 1, obs_dim), np.float32)
        self.actions = np.zeros((n, max_len, act_dim), np.float32)
        self.rewards = np.zeros((n, max_len), np.float32)
        self.states = np.zeros((n, self.n_states, 2, hidden), np.float32)
        self.length = np.zeros(n, np.int64)
        self.terminated = np.zeros(n, bool)
        self.mean_step_reward = np.zeros(n, np.float64)
        self.policy_version = np.zeros(n, np.int64)
        self.worker_id = np.zeros(n, np.int64)
        self.uid = np.zeros(n, np.int64)
        self.seq = np.zeros(n, np.int64)  # insertion number over the run (the replay log's)
        self.context: list[tuple] = [()] * n  # each episode's feature values (a few numbers: not in the rings' bytes)
        self.task = np.repeat(np.arange(num_tasks), capacity)
        self.cursor = np.zeros(num_tasks, np.int64)  # next ring entry per task
        self.count = np.zeros(num_tasks, np.int64)  # filled entries per task
        self.inserted = 0

    def check(self, traj: Trajectory) -> None:
        """ValueError (one line) unless ``traj`` fits these rings: task id, length and every shape."""
        if not 0 <= traj.task_id < self.num_tasks:
            raise ValueError(f"trajectory task_id={traj.task_id}: expected 0..{self.num_tasks - 1}")
        T = traj.length
        if not 1 <= T <= self.max_len:
            raise ValueError(f"trajectory length {T}: expected 1..{self.max_len}")
        obs_dim, act_dim = self.obs.shape[-1], self.actions.shape[-1]
        states = (-(-T // self.state_stride), 2, self.hidden) if self.hidden else None
        expected = (
            ("obs", traj.obs.shape, (T + 1, obs_dim)),
            ("actions", traj.actions.shape, (T, act_dim)),
            ("lstm_states", traj.lstm_states.shape, states),
        )
        for name, got, want in expected:
            if want is not None and tuple(got) != want:
                raise ValueError(f"trajectory {name} shape {tuple(got)}: expected {want}")

    def add(self, traj: Trajectory, seq: int = 0) -> int:
        self.check(traj)
        T, t = traj.length, traj.task_id
        slot = t * self.capacity + int(self.cursor[t])
        self.obs[slot, : T + 1] = traj.obs
        self.obs[slot, T + 1 :] = 0.0
        self.actions[slot, :T] = traj.actions
        self.rewards[slot, :T] = traj.rewards
        if self.hidden:
            self.states[slot, : len(traj.lstm_states)] = traj.lstm_states
        self.length[slot] = T
        self.terminated[slot] = traj.terminated
        self.mean_step_reward[slot] = traj.mean_step_reward
        self.policy_version[slot] = traj.policy_version
        self.worker_id[slot] = traj.worker_id
        self.uid[slot] = traj.uid
        self.seq[slot] = seq
        self.context[slot] = tuple(traj.context)
        self.cursor[t] = (self.cursor[t] + 1) % self.capacity
        self.count[t] = min(self.count[t] + 1, self.capacity)
        self.inserted += 1
        return slot

    def contains(self, task_id: int, uid: int) -> bool:
        """Whether a trajectory with this id is stored (a re-sent insert after a replay restart)."""
        if uid == 0 or not 0 <= task_id < self.num_tasks:
            return False
        lo = task_id * self.capacity
        return bool((self.uid[lo : lo + self.count[task_id]] == uid).any())

    def get(self, slot: int) -> Trajectory:
        T = int(self.length[slot])
        states = (
            self.states[slot, : -(-T // self.state_stride)].copy() if self.hidden else np.zeros((0, 2, 0), np.float32)
        )
        return Trajectory(
            self.obs[slot, : T + 1].copy(),
            self.actions[slot, :T].copy(),
            self.rewards[slot, :T].copy(),
            bool(self.terminated[slot]),
            int(self.task[slot]),
            int(self.policy_version[slot]),
            states,
            int(self.worker_id[slot]),
            int(self.uid[slot]),
            self.context[slot],
        )

    def ordered_slots(self) -> list[int]:
        """Every filled slot, oldest first within each task's ring."""
        out = []
        for t in range(self.num_tasks):
            n, cap, cur = int(self.count[t]), self.capacity, int(self.cursor[t])
            out.extend(t * cap + (i if n < cap else (cur + i) % cap) for i in range(n))
        return out

    def trajectories(self):
        """Every stored trajectory, oldest first within each task's ring."""
        for slot in self.ordered_slots():
            yield self.get(slot)

    def filled_slots(self, task: int | None = None) -> np.ndarray:
        tasks = range(self.num_tasks) if task is None else [task]
        return np.concatenate([t * self.capacity + np.arange(self.count[t]) for t in tasks]).astype(np.int64)

    def __len__(self) -> int:
        return int(self.count.sum())

    def transitions(self) -> int:
        return int(self.length[self.filled_slots()].sum()) if len(self) else 0

    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.obs, self.actions, self.rewards, self.states))
