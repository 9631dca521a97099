"""Typed data that crosses component boundaries: trajectories and learner batches."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch


@dataclass(frozen=True)
class EnvSpec:
    """The shapes of a run's task environments: what the parts need beside the config sections."""

    obs_dim: int
    act_dim: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    num_tasks: int
    max_episode_steps: int


class Trajectory(NamedTuple):
    """One whole episode, sent by a rollout worker as one payload.

    ``obs`` holds s_0..s_T (T + 1 rows: the last is the observation after the final step).
    ``lstm_states[j]`` is the acting-time encoder state (h, c) *before* reading step j * state_stride;
    empty for methods without an encoder. ``terminated`` is true termination (no bootstrap), as opposed
    to a time-limit truncation.
    """

    obs: np.ndarray  # [T + 1, O] float32
    actions: np.ndarray  # [T, A] float32
    rewards: np.ndarray  # [T] float32
    terminated: bool
    task_id: int
    policy_version: int
    lstm_states: np.ndarray  # [ceil(T / stride), 2, H] float32, or [0, 2, 0]
    worker_id: int = 0
    uid: int = 0  # random 63-bit id: the replay drops a re-sent duplicate
    context: tuple = ()  # the episode's feature values as numbers (its task's or its drawn ones), in the family's order

    @property
    def length(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def mean_step_reward(self) -> float:
        """Mean per-step reward over exactly this episode's rewards."""
        return float(self.rewards.mean()) if self.length else 0.0


class SequenceBatch(NamedTuple):
    """B encoder sequences with their windows of transitions.

    Sequence b covers trajectory steps [seq_start_b, seq_start_b + S) with S = burn_in + W + 1;
    its window of W transitions starts ``offset[b]`` steps into the sequence. ``inputs`` are the encoder
    inputs (``sami_ray.inputs``; (a_{t-1}, s_t) for the reference); ``init_h``/``init_c`` the stored encoder
    state at ``seq_start`` (the LSTM's (h, c), PEARL's running sums).
    """

    inputs: torch.Tensor  # [B, S, input_dim]
    init_h: torch.Tensor  # [1, B, H] (H = 0 without encoder)
    init_c: torch.Tensor  # [1, B, H]
    offset: torch.Tensor  # [B] long
    obs: torch.Tensor  # [B, W + 1, O]  s_t .. s_{t+W}
    actions: torch.Tensor  # [B, W, A]
    rewards: torch.Tensor  # [B, W]
    terminated: torch.Tensor  # [B, W] 1.0 only on the last step of a terminated episode
    mask: torch.Tensor  # [B, W] bool, valid transitions
    returns: torch.Tensor  # [B] mean per-step reward of each sequence's trajectory
    task_ids: torch.Tensor  # [B] long


class ContrastBatch(NamedTuple):
    positives: SequenceBatch
    negatives: SequenceBatch


class LearnerBatch(NamedTuple):
    rl: SequenceBatch
    contrast: ContrastBatch | None
