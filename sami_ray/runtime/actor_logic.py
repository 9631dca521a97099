"""The learner and rollout-worker parts the actor shells forward to (and the in-process runner uses
directly). No Ray: how batches and trajectories travel is the caller's business."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from sami_ray.algo.learner import Learner
from sami_ray.algo.policy import Policy
from sami_ray.algo.rollout import EnvLoop
from sami_ray.algo.task_envs import EnvSpec, env_factory
from sami_ray.checkpoint import list_checkpoints, load_checkpoint
from sami_ray.config import Config
from sami_ray.types import LearnerBatch, Trajectory


def weights_digest(state: dict[str, torch.Tensor]) -> float:
    """A fingerprint of a module's weights (float64 sum of every entry, weighted by position)."""
    return float(
        sum((t.double().flatten() * torch.arange(1, t.numel() + 1, dtype=torch.float64)).sum() for t in state.values())
    )


class LearnerPart:
    """The learner, restored from the newest checkpoint of ``run_dir`` if there is one, counting
    consecutive skipped (non-finite) updates."""

    def __init__(
        self, cfg: Config, env: EnvSpec, device: str, run_dir: str | None = None, max_consecutive_skips: int = 100
    ):
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.learner = Learner(cfg, env, device)
        self.max_skips, self.consecutive_skips = max_consecutive_skips, 0
        self.restored_from = None
        self.restored_digest: float | None = None  # of the actor weights as loaded
        if run_dir and list_checkpoints(Path(run_dir)):
            state, _, _ = load_checkpoint(Path(run_dir))
            self.learner.load_state_dict(state)
            self.restored_from = str(list_checkpoints(Path(run_dir))[-1])
            self.restored_digest = weights_digest(self.learner.actor.state_dict())
        self.restored_updates = self.learner.updates
        self.incarnation = uuid.uuid4().hex  # tells the driver of a restart, as RolloutPart's does

    def train(self, num_updates: int, next_batch: Callable[[], LearnerBatch]) -> dict:
        """``num_updates`` updates on batches from ``next_batch``; mean metrics and the counters."""
        sums: dict[str, float] = {}
        for _ in range(num_updates):
            metrics = self.learner.update(next_batch())
            self.consecutive_skips = self.consecutive_skips + 1 if "skipped" in metrics else 0
            if self.consecutive_skips >= self.max_skips:
                break
            for k, v in metrics.items():
                sums[k] = sums.get(k, 0.0) + v
        n = max(num_updates, 1)
        out = {k: v / n for k, v in sums.items() if k != "skipped"}
        out.update(self.counters(), consecutive_skips=self.consecutive_skips)
        return out

    def counters(self) -> dict:
        return {
            "version": self.learner.version,
            "updates": self.learner.updates,
            "skipped_updates": self.learner.skipped_updates,
            "restored_from": self.restored_from,
            "restored_digest": self.restored_digest,
            "restored_updates": self.restored_updates,
            "incarnation": self.incarnation,
        }

    def weights(self) -> tuple[int, dict[str, dict[str, np.ndarray]]]:
        return self.learner.version, self.learner.acting_weights()

    def state_dict(self) -> dict:
        return self.learner.state_dict()


class RolloutPart:
    """M task environments stepped with one batched policy; reports what one call collected."""

    def __init__(self, cfg: Config, env: EnvSpec, worker_id: int, tasks: dict | None = None):
        """``tasks``: the run's task-set document (none: read the task files here)."""
        acting_seed = cfg.algo.seed + 7919 * (worker_id + 1)
        torch.manual_seed(acting_seed)  # PEARL's posterior draws are torch's
        self.loop = EnvLoop(
            env_factory(cfg, worker_id=worker_id, tasks=tasks),
            cfg.runtime.envs_per_worker,
            Policy(cfg, env, seed=acting_seed),
            cfg.replay.state_stride,
            seed=cfg.algo.seed + worker_id,
            worker_id=worker_id,
        )
        # a restart re-runs this constructor: the driver tells a restarted worker by a changed id, even
        # when it died between two calls and so no call of it failed
        self.incarnation = uuid.uuid4().hex
        self.given_weights = False
        self.switch_at_once = cfg.runtime.max_policy_lag > 0

    def collect(
        self, num_steps: int, random_actions: bool, weights: tuple[int, dict] | None
    ) -> tuple[list[Trajectory], dict]:
        """The finished trajectories and the report of the steps made *in this call* (no acks yet).
        A part that was never given weights samples nothing and asks for them (``needs_weights``): the
        driver sends them with a worker's first call, so this is a worker restarted between calls, whose
        own initial weights are a policy the learner never had."""
        if weights is not None:
            self.loop.set_weights(*weights, at_once=self.switch_at_once)
            self.given_weights = True
        if not self.given_weights:
            return [], {"needs_weights": True, "incarnation": self.incarnation}
        steps0, crashes0 = self.loop.env_steps, self.loop.env_crashes
        trajs, stats = self.loop.collect(num_steps, random_actions)
        return trajs, {
            "needs_weights": False,
            "incarnation": self.incarnation,
            "env_steps": self.loop.env_steps - steps0,
            "version": self.loop.policy.version,
            "acting_steps": sorted(self.loop.acting_steps.items()),
            "env_crashes": self.loop.env_crashes - crashes0,
            "episodes": [(s.task_id, s.episode_return, s.length, t.policy_version) for s, t in zip(stats, trajs)],
        }
