"""TrajectoryReplay: storage + RL window sampling + contrastive draws, returning typed batches."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sami_ray.replay.samplers import ContrastSampler, sample_contrast, window_starts
from sami_ray.replay.storage import TrajectoryStorage, trajectory_bytes
from sami_ray.types import ContrastBatch, LearnerBatch, SequenceBatch, Trajectory


@dataclass(frozen=True)
class ReplaySpec:
    """Everything the replay needs to know, derived once from the run config and the env spaces."""

    num_tasks: int
    max_len: int
    obs_dim: int
    act_dim: int
    hidden: int              # encoder LSTM size; 0 = no encoder
    capacity_per_task: int
    capacity_bytes: int
    batch_mode: str          # "window" | "full"
    batch_trajectories: int
    window: int
    burn_in: int
    state_stride: int
    contrast_sampler: str
    contrast_k: int
    contrast_negatives: int
    contrast_window: int
    seed: int


def effective_capacity(spec: ReplaySpec) -> int:
    """Trajectories per task, lowered so that all rings fit in ``capacity_bytes``."""
    n_states = spec.max_len // spec.state_stride + 1
    per_traj = trajectory_bytes(spec.max_len, spec.obs_dim, spec.act_dim, n_states, spec.hidden)
    fit = spec.capacity_bytes // (per_traj * spec.num_tasks)
    if fit < 2:
        raise ValueError(f"replay.capacity_bytes={spec.capacity_bytes} holds fewer than 2 trajectories per "
                         f"task ({per_traj} bytes each, {spec.num_tasks} tasks): raise it")
    return int(min(spec.capacity_per_task, fit))


class TrajectoryReplay:
    def __init__(self, spec: ReplaySpec):
        self.spec = spec
        stride = spec.state_stride if spec.hidden else 1
        self.storage = TrajectoryStorage(spec.num_tasks, effective_capacity(spec), spec.max_len,
                                         spec.obs_dim, spec.act_dim, spec.hidden, stride)
        self.stride = stride
        self.rng = np.random.default_rng(spec.seed)
        self.contrast_strategy = ContrastSampler(spec.contrast_sampler)

    # ---- writing ------------------------------------------------------------------------------
    def validate(self, traj: Trajectory) -> None:
        """A trajectory with a non-finite value never enters the replay: ValueError naming the field."""
        for name in ("obs", "actions", "rewards"):
            if not np.isfinite(getattr(traj, name)).all():
                raise ValueError(f"trajectory from worker {traj.worker_id} (task {traj.task_id}): {name} "
                                 f"holds NaN or Inf; rejected")

    def add(self, traj: Trajectory) -> int:
        self.validate(traj)
        return self.storage.add(traj)

    def is_duplicate(self, traj: Trajectory) -> bool:
        return self.storage.contains(traj.task_id, traj.uid)

    def __len__(self) -> int:
        return len(self.storage)

    # ---- reading ------------------------------------------------------------------------------
    def sample_rl(self) -> SequenceBatch:
        s, spec = self.storage, self.spec
        slots = self.rng.choice(s.filled_slots(), size=spec.batch_trajectories)
        if spec.batch_mode == "full":
            starts = np.zeros(len(slots), np.int64)
            return self.sequences(slots, starts, int(s.length[slots].max()), burn_in=0)
        starts = window_starts(self.rng, s.length[slots], self.stride)
        return self.sequences(slots, starts, spec.window, spec.burn_in if spec.hidden else 0)

    def sample_contrast(self) -> ContrastBatch | None:
        spec = self.spec
        draw = sample_contrast(self.contrast_strategy, self.storage, self.rng, spec.contrast_k,
                               spec.contrast_negatives)
        if draw is None:
            return None
        return ContrastBatch(*(self._contrast_sequences(slots) for slots in draw))

    def sample(self) -> LearnerBatch | None:
        """An RL batch and (if the strategy can serve one yet) a contrastive batch; None while empty."""
        if len(self.storage) == 0:
            return None
        return LearnerBatch(self.sample_rl(), self.sample_contrast())

    def _contrast_sequences(self, slots: np.ndarray) -> SequenceBatch:
        lengths = self.storage.length[slots]
        window = self.spec.contrast_window or int(lengths.max())
        if window >= lengths.max():
            return self.sequences(slots, np.zeros(len(slots), np.int64), int(lengths.max()), burn_in=0)
        return self.sequences(slots, window_starts(self.rng, lengths, self.stride), window, 0)

    def sequences(self, slots: np.ndarray, starts: np.ndarray, window: int, burn_in: int) -> SequenceBatch:
        """Gathers B encoder sequences (burn-in + window + 1 steps) and their windows, vectorised."""
        s = self.storage
        length = s.length[slots][:, None]                               # [B, 1]
        seq_start = np.maximum(starts - burn_in, 0)
        offset = starts - seq_start
        rows = slots[:, None]
        seq_len = burn_in + window + 1
        p = seq_start[:, None] + np.arange(seq_len)                      # [B, S] trajectory steps
        if s.hidden:
            obs_seq = s.obs[rows, np.minimum(p, s.max_len)] * (p <= length)[..., None]
            prev = p - 1
            prev_valid = (prev >= 0) & (prev < length)
            prev_act = s.actions[rows, np.clip(prev, 0, s.max_len - 1)] * prev_valid[..., None]
            inputs = np.concatenate([prev_act, obs_seq], axis=-1)
            state = s.states[slots, seq_start // s.state_stride]         # [B, 2, H]
            init_h, init_c = state[None, :, 0], state[None, :, 1]
        else:
            inputs = np.zeros((len(slots), 0, 0), np.float32)
            init_h = init_c = np.zeros((1, len(slots), 0), np.float32)
        t = starts[:, None] + np.arange(window)                          # [B, W]
        mask = t < length
        tc = np.minimum(t, s.max_len - 1)
        obs_t = np.minimum(starts[:, None] + np.arange(window + 1), s.max_len)
        terminated = (t == length - 1) & s.terminated[slots][:, None]
        return SequenceBatch(
            inputs=inputs, init_h=init_h, init_c=init_c, offset=offset, obs=s.obs[rows, obs_t],
            actions=s.actions[rows, tc], rewards=s.rewards[rows, tc] * mask,
            terminated=terminated.astype(np.float32), mask=mask,
            returns=s.mean_step_reward[slots].astype(np.float32), task_ids=s.task[slots])

    def stats(self) -> dict:
        s = self.storage
        return {"trajectories": len(s), "transitions": s.transitions(), "inserted": s.inserted,
                "per_task": s.count.tolist(), "capacity_per_task": s.capacity}
