"""Thin Ray actor shells around the pure components. Each builds its component inside the actor."""
from __future__ import annotations

import os

import numpy as np
import ray
import torch

from sami_ray.algo.learner import Learner, LearnerSpec
from sami_ray.algo.policy import Policy
from sami_ray.algo.rollout import EnvLoop
from sami_ray.algo.specs import env_factory
from sami_ray.config import Config
from sami_ray.replay.buffer import ReplaySpec, TrajectoryReplay
from sami_ray.types import Trajectory


def _limit_threads(n: int) -> None:
    torch.set_num_threads(n)
    os.environ["OMP_NUM_THREADS"] = str(n)


@ray.remote
class ReplayActor:
    """Holds the per-task trajectory rings; serves RL and contrastive batches."""

    def __init__(self, spec: ReplaySpec):
        self.replay = TrajectoryReplay(spec)

    def add(self, traj: Trajectory) -> int:
        self.replay.add(traj)  # copies into the actor's own arrays: no object-store memory stays pinned
        return self.replay.storage.inserted

    def sample(self):
        return self.replay.sample()

    def stats(self) -> dict:
        return self.replay.stats()


@ray.remote
class RolloutWorker:
    """Steps M task environments with one batched policy and streams finished episodes to the replay."""

    def __init__(self, cfg: Config, spec: LearnerSpec, worker_id: int, replay: "ray.actor.ActorHandle"):
        _limit_threads(1)
        torch.manual_seed(cfg.algo.seed + 7919 * (worker_id + 1))
        self.replay, self.max_inflight = replay, cfg.runtime.max_inflight_inserts
        self.loop = EnvLoop(env_factory(cfg), cfg.runtime.envs_per_worker, Policy(spec),
                            cfg.replay.state_stride, seed=cfg.algo.seed + worker_id, worker_id=worker_id)
        self.inflight: list[ray.ObjectRef] = []

    def _send(self, traj: Trajectory) -> None:
        # Backpressure: never more than max_inflight unacknowledged inserts per worker.
        while len(self.inflight) >= self.max_inflight:
            _, self.inflight = ray.wait(self.inflight, num_returns=1)
        self.inflight.append(self.replay.add.remote(traj))

    def sample(self, num_steps: int, random_actions: bool, weights: tuple[int, dict] | None) -> dict:
        if weights is not None:
            self.loop.set_weights(*weights)
        trajs, stats = self.loop.collect(num_steps, random_actions)
        for traj in trajs:
            self._send(traj)
        return {"env_steps": self.loop.env_steps, "version": self.loop.policy.version,
                "episodes": [(s.task_id, s.episode_return, s.length, t.policy_version)
                             for s, t in zip(stats, trajs)]}

    def flush(self) -> int:
        ray.get(self.inflight)
        self.inflight = []
        return self.loop.env_steps


@ray.remote
class LearnerActor:
    """Pulls batches from the replay (the next one prefetched while it trains) and updates the networks."""

    def __init__(self, spec: LearnerSpec, replay: "ray.actor.ActorHandle", threads: int, device: str):
        _limit_threads(threads)
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.learner = Learner(spec, device)
        self.replay = replay
        self.next_batch: ray.ObjectRef | None = None

    def train(self, num_updates: int) -> dict:
        sums: dict[str, float] = {}
        for _ in range(num_updates):
            ref = self.next_batch if self.next_batch is not None else self.replay.sample.remote()
            self.next_batch = self.replay.sample.remote()
            for k, v in self.learner.update(ray.get(ref)).items():
                sums[k] = sums.get(k, 0.0) + v
        metrics = {k: v / max(num_updates, 1) for k, v in sums.items()}
        metrics.update(version=self.learner.version, updates=self.learner.updates,
                       skipped_updates=self.learner.skipped_updates)
        return metrics

    def weights(self) -> tuple[int, dict[str, dict[str, np.ndarray]]]:
        return self.learner.version, self.learner.acting_weights()

    def state_dict(self) -> dict:
        return self.learner.state_dict()

    def load_state_dict(self, state: dict) -> int:
        self.learner.load_state_dict(state)
        return self.learner.version
