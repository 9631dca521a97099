"""Thin Ray actor shells around the pure components. Each builds its component inside the actor.

Every actor may be restarted by Ray (``max_restarts``); a restart re-runs the constructor, so each
reloads its own state there: the replay from its Arrow log, the learner from its newest checkpoint,
a rollout worker from nothing (it waits for the newest weights from the driver).
"""
from __future__ import annotations

import logging
import os
import time
from collections import deque
from pathlib import Path

import numpy as np
import ray
import torch

from sami_ray.algo.learner import Learner, LearnerSpec
from sami_ray.algo.policy import Policy
from sami_ray.algo.rollout import EnvLoop
from sami_ray.algo.specs import env_factory
from sami_ray.checkpoint import list_checkpoints, load_checkpoint
from sami_ray.config import Config
from sami_ray.replay.buffer import ReplaySpec, TrajectoryReplay
from sami_ray.replay.durable import TrajectoryLog
from sami_ray.types import Trajectory

log = logging.getLogger("sami_ray")
# Batches per replay round trip: the fetch (submit, get) costs ~0.3 ms, ~3% of a small SAC update.
PREFETCH_BATCHES = 4


ReplayRef = str | ray.actor.ActorHandle  # the replay actor's name, or a handle to it


def _replay_handle(replay: ReplayRef) -> ray.actor.ActorHandle:
    """The replay actor from its name (what the driver passes) or a handle. By name, a restarted actor
    finds the (possibly restarted) replay itself, and its constructor arguments hold no object reference
    that Ray would have to keep alive for the restart (Ray warns about those for restartable actors)."""
    return ray.get_actor(replay) if isinstance(replay, str) else replay


def _limit_threads(n: int) -> None:
    torch.set_num_threads(n)
    os.environ["OMP_NUM_THREADS"] = str(n)


@ray.remote
class ReplayActor:
    """Holds the per-task trajectory rings; serves RL and contrastive batches.

    With a ``log_dir`` every acknowledged trajectory is in the Arrow log before ``add`` returns, and a
    restarted actor reloads snapshot + log: no acknowledged trajectory is lost.
    """

    def __init__(self, spec: ReplaySpec, log_dir: str | None = None, fsync: bool = False,
                 snapshot_every: int = 0):
        self.replay = TrajectoryReplay(spec)
        self.rejected = 0
        self.log = TrajectoryLog(log_dir, fsync) if log_dir else None
        storage = self.replay.storage
        self.snapshot_every = snapshot_every or storage.num_tasks * storage.capacity
        self.inserted_total = 0   # acknowledged inserts over the whole run, restarts included
        self.recovered = 0
        if self.log is not None:
            for traj in self.log.recover():
                self.replay.storage.add(traj)
                self.recovered += 1
            self.inserted_total = self.log.inserted_before + self.log.recovered_from_log

    def add(self, traj: Trajectory) -> bool:
        """Acknowledges (True) once the trajectory is stored and logged; False if it was rejected."""
        if self.replay.is_duplicate(traj):
            return True  # a re-sent insert whose first try was logged before a restart
        try:
            self.replay.validate(traj)
        except ValueError as err:
            self.rejected += 1
            log.warning("%s", err)
            return False
        if self.log is not None:
            self.log.append(traj)
        self.replay.storage.add(traj)  # copies into the actor's own arrays: no object-store memory pinned
        self.inserted_total += 1
        if self.log is not None and self.log.appended >= self.snapshot_every:
            self.log.compact(self.replay.storage.trajectories(), self.inserted_total)
        return True

    def sample_many(self, n: int) -> list:
        """``n`` batches in one reply: one round trip per ``n`` learner updates."""
        return [self.replay.sample() for _ in range(n)]

    def stats(self) -> dict:
        st = self.replay.stats()
        st.update(inserted_total=self.inserted_total, recovered=self.recovered, rejected=self.rejected)
        return st

    def uids(self) -> list[int]:
        s = self.replay.storage
        return s.uid[s.filled_slots()].tolist()


@ray.remote
class RolloutWorker:
    """Steps M task environments with one batched policy and streams finished episodes to the replay."""

    def __init__(self, cfg: Config, spec: LearnerSpec, worker_id: int, replay: ReplayRef,
                 tasks: dict | None = None):
        _limit_threads(1)
        torch.manual_seed(cfg.algo.seed + 7919 * (worker_id + 1))
        self.replay, self.max_inflight = _replay_handle(replay), cfg.runtime.max_inflight_inserts
        self.loop = EnvLoop(env_factory(cfg, worker_id=worker_id, tasks=tasks), cfg.runtime.envs_per_worker,
                            Policy(spec), cfg.replay.state_stride, seed=cfg.algo.seed + worker_id,
                            worker_id=worker_id)
        self.inflight: dict[ray.ObjectRef, int] = {}  # insert -> trajectory uid
        self.acked: list[int] = []

    def _reap(self, refs: list) -> None:
        for ref in refs:
            uid = self.inflight.pop(ref)
            if ray.get(ref):
                self.acked.append(uid)

    def _send(self, traj: Trajectory) -> None:
        # Backpressure: never more than max_inflight unacknowledged inserts per worker.
        while len(self.inflight) >= self.max_inflight:
            done, _ = ray.wait(list(self.inflight), num_returns=1)
            self._reap(done)
        self.inflight[self.replay.add.remote(traj)] = traj.uid

    def sample(self, num_steps: int, random_actions: bool, weights: tuple[int, dict] | None) -> dict:
        """Collects ``num_steps`` env steps; returns the steps made *in this call* and episode stats."""
        if weights is not None:
            self.loop.set_weights(*weights)
        steps0, crashes0 = self.loop.env_steps, self.loop.env_crashes
        trajs, stats = self.loop.collect(num_steps, random_actions)
        for traj in trajs:
            self._send(traj)
        done, _ = ray.wait(list(self.inflight), num_returns=len(self.inflight), timeout=0)
        self._reap(done)
        acked, self.acked = self.acked, []
        return {"env_steps": self.loop.env_steps - steps0, "version": self.loop.policy.version,
                "env_crashes": self.loop.env_crashes - crashes0, "acked": acked,
                "episodes": [(s.task_id, s.episode_return, s.length, t.policy_version)
                             for s, t in zip(stats, trajs)]}

    def flush(self) -> list[int]:
        """Waits for every in-flight insert; returns the uids acknowledged since the last report."""
        self._reap(list(self.inflight))
        acked, self.acked = self.acked, []
        return acked


@ray.remote
class LearnerActor:
    """Pulls batches from the replay (the next one prefetched while it trains) and updates the networks.

    Built with the run directory, a (re)started learner loads the newest checkpoint found there.
    """

    def __init__(self, spec: LearnerSpec, replay: ReplayRef, threads: int, device: str,
                 run_dir: str | None = None, max_consecutive_skips: int = 100):
        _limit_threads(threads)
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.learner = Learner(spec, device)
        self.replay = _replay_handle(replay)
        self.batches: deque = deque()                   # fetched, not yet trained on
        self.next_batches: ray.ObjectRef | None = None  # the next PREFETCH_BATCHES, being sampled
        self.max_skips, self.consecutive_skips = max_consecutive_skips, 0
        self.restored_from = None
        if run_dir and list_checkpoints(Path(run_dir)):
            state, _, _ = load_checkpoint(Path(run_dir))
            self.learner.load_state_dict(state)
            self.restored_from = str(list_checkpoints(Path(run_dir))[-1])

    def _fetch(self) -> list:
        """The batches sampled while the last ones were trained on; the next ones requested at once."""
        ref = self.next_batches or self.replay.sample_many.remote(PREFETCH_BATCHES)
        self.next_batches = self.replay.sample_many.remote(PREFETCH_BATCHES)
        return [b for b in ray.get(ref) if b is not None]  # None: the replay had no episode yet

    def _next_batch(self):
        while not self.batches:
            self.batches.extend(self._fetch())
            if not self.batches:  # updates fell due before the first episode reached the replay
                time.sleep(0.05)
        return self.batches.popleft()

    def train(self, num_updates: int) -> dict:
        sums: dict[str, float] = {}
        for _ in range(num_updates):
            metrics = self.learner.update(self._next_batch())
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
        return {"version": self.learner.version, "updates": self.learner.updates,
                "skipped_updates": self.learner.skipped_updates, "restored_from": self.restored_from}

    def weights(self) -> tuple[int, dict[str, dict[str, np.ndarray]]]:
        return self.learner.version, self.learner.acting_weights()

    def state_dict(self) -> dict:
        return self.learner.state_dict()
