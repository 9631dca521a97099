"""TrajectoryReplay: storage + RL window sampling + contrastive draws, returning typed batches."""

from __future__ import annotations

import numpy as np

from sami_ray.config import Config, contrast_negatives, contrast_sampler, encoder_hidden, method_parts
from sami_ray.inputs import encoder_inputs, uses_previous_obs, uses_previous_reward
from sami_ray.replay.samplers import ContrastSampler, sample_contrast, window_starts
from sami_ray.replay.storage import TrajectoryStorage, trajectory_bytes
from sami_ray.types import ContrastBatch, EnvSpec, LearnerBatch, SequenceBatch, Trajectory


def effective_capacity(cfg: Config, env: EnvSpec) -> int:
    """Trajectories per task: ``replay.capacity_per_task``, lowered so that all rings fit in
    ``replay.capacity_bytes``."""
    hidden, stride = encoder_hidden(cfg), cfg.replay.state_stride
    per_traj = trajectory_bytes(
        env.max_episode_steps, env.obs_dim, env.act_dim, env.max_episode_steps // stride + 1, hidden
    )
    fit = cfg.replay.capacity_bytes // (per_traj * env.num_tasks)
    if fit < 2:
        raise ValueError(
            f"replay.capacity_bytes={cfg.replay.capacity_bytes} holds fewer than 2 trajectories "
            f"per task ({per_traj} bytes each, {env.num_tasks} tasks): raise it"
        )
    return int(min(cfg.replay.capacity_per_task, fit))


class TrajectoryReplay:
    def __init__(self, cfg: Config, env: EnvSpec, seed: int | None = None):
        """Reads ``cfg.replay``, ``cfg.contrast`` (with the method's sampler) and the encoder size; ``env``
        gives the shapes, the task count and the episode length. ``seed`` of the sampling: default
        ``algo.seed + 1``."""
        self.cfg, self.env, self.r, self.seed = cfg, env, cfg.replay, seed
        hidden = encoder_hidden(cfg)
        stride = self.r.state_stride if hidden else 1
        self.storage = TrajectoryStorage(
            env.num_tasks, effective_capacity(cfg, env), env.max_episode_steps, env.obs_dim, env.act_dim, hidden, stride
        )
        self.stride = stride
        self.inputs = method_parts(cfg).inputs
        self.rng = np.random.default_rng(cfg.algo.seed + 1 if seed is None else seed)
        self.contrast_strategy = ContrastSampler(contrast_sampler(cfg))
        self.contrast_k, self.contrast_negatives = cfg.contrast.k, contrast_negatives(cfg)

    # ---- writing ------------------------------------------------------------------------------
    def validate(self, traj: Trajectory) -> None:
        """A trajectory with a non-finite value never enters the replay: ValueError naming the field."""
        for name in ("obs", "actions", "rewards"):
            if not np.isfinite(getattr(traj, name)).all():
                raise ValueError(
                    f"trajectory from worker {traj.worker_id} (task {traj.task_id}): {name} holds NaN or Inf; rejected"
                )

    def add(self, traj: Trajectory) -> int:
        self.validate(traj)
        return self.storage.add(traj)

    def is_duplicate(self, traj: Trajectory) -> bool:
        return self.storage.contains(traj.task_id, traj.uid)

    def __len__(self) -> int:
        return len(self.storage)

    # ---- reading ------------------------------------------------------------------------------
    def sample_rl(self) -> SequenceBatch:
        s, r = self.storage, self.r
        slots = self.rng.choice(s.filled_slots(), size=r.batch_trajectories)
        if r.batch_mode == "full":
            starts = np.zeros(len(slots), np.int64)
            return self.sequences(slots, starts, int(s.length[slots].max()), burn_in=0)
        starts = window_starts(self.rng, s.length[slots], self.stride)
        return self.sequences(slots, starts, r.window, r.burn_in if s.hidden else 0)

    def sample_contrast(self) -> ContrastBatch | None:
        draw = sample_contrast(self.contrast_strategy, self.storage, self.rng, self.contrast_k, self.contrast_negatives)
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
        window = self.cfg.contrast.window or int(lengths.max())
        if window >= lengths.max():
            return self.sequences(slots, np.zeros(len(slots), np.int64), int(lengths.max()), burn_in=0)
        return self.sequences(slots, window_starts(self.rng, lengths, self.stride), window, 0)

    def sequences(self, slots: np.ndarray, starts: np.ndarray, window: int, burn_in: int) -> SequenceBatch:
        """Gathers B encoder sequences (burn-in + window + 1 steps) and their windows, vectorised."""
        s = self.storage
        length = s.length[slots][:, None]  # [B, 1]
        seq_start = np.maximum(starts - burn_in, 0)
        offset = starts - seq_start
        rows = slots[:, None]
        seq_len = burn_in + window + 1
        p = seq_start[:, None] + np.arange(seq_len)  # [B, S] trajectory steps
        inputs, init_h, init_c = self._encoder_rows(slots, p, seq_start)
        t = starts[:, None] + np.arange(window)  # [B, W]
        mask = t < length
        tc = np.minimum(t, s.max_len - 1)
        obs_t = np.minimum(starts[:, None] + np.arange(window + 1), s.max_len)
        terminated = (t == length - 1) & s.terminated[slots][:, None]
        return SequenceBatch(
            inputs=inputs,
            init_h=init_h,
            init_c=init_c,
            offset=offset,
            obs=s.obs[rows, obs_t],
            actions=s.actions[rows, tc],
            rewards=s.rewards[rows, tc] * mask,
            terminated=terminated.astype(np.float32),
            mask=mask,
            returns=s.mean_step_reward[slots].astype(np.float32),
            task_ids=s.task[slots],
        )

    def _encoder_rows(self, slots: np.ndarray, p: np.ndarray, seq_start: np.ndarray) -> tuple:
        """(the encoder's input rows [B, S, in] at trajectory steps ``p`` [B, S], and the stored state
        (h [1, B, H], c [1, B, H]) at each sequence's start); empty without an encoder."""
        s = self.storage
        if not s.hidden:
            empty = np.zeros((1, len(slots), 0), np.float32)
            return np.zeros((len(slots), 0, 0), np.float32), empty, empty
        rows, length = slots[:, None], s.length[slots][:, None]
        obs_seq = s.obs[rows, np.minimum(p, s.max_len)] * (p <= length)[..., None]
        prev = p - 1
        prev_valid = (prev >= 0) & (prev < length)
        prev_step = np.clip(prev, 0, s.max_len - 1)
        prev_act = s.actions[rows, prev_step] * prev_valid[..., None]
        prev_rew = s.rewards[rows, prev_step] * prev_valid if uses_previous_reward(self.inputs) else None
        prev_obs = s.obs[rows, prev_step] * prev_valid[..., None] if uses_previous_obs(self.inputs) else None
        inputs = encoder_inputs(self.inputs, obs_seq, prev_act, prev_rew, prev_obs, prev_valid)
        state = s.states[slots, seq_start // s.state_stride]  # [B, 2, H]
        return inputs, state[None, :, 0], state[None, :, 1]

    def stats(self) -> dict:
        s = self.storage
        return {
            "trajectories": len(s),
            "transitions": s.transitions(),
            "inserted": s.inserted,
            "per_task": s.count.tolist(),
            "capacity_per_task": s.capacity,
        }
