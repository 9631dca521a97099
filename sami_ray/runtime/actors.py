"""Thin Ray actor shells: each builds its part inside the actor and forwards calls to it.

Every actor may be restarted by Ray (``max_restarts``); a restart re-runs the constructor, so each
reloads its own state there: the replay from its Arrow log, the learner from its newest checkpoint,
a rollout worker from nothing (it waits for the newest weights from the driver).
"""

from __future__ import annotations

import os
import time
from collections import deque

import ray
import torch

from sami_ray.config import Config
from sami_ray.replay.buffer import TrajectoryReplay
from sami_ray.replay.durable_replay import DurableReplay
from sami_ray.replay.replay_files import TrajectoryLog
from sami_ray.runtime.actor_logic import LearnerPart, RolloutPart
from sami_ray.stopping import guard_swallowed_stops
from sami_ray.types import EnvSpec

# Batches per replay round trip: the fetch (submit, get) costs ~0.3 ms, ~3% of a small SAC update.
PREFETCH_BATCHES = 4
ReplayRef = str | ray.actor.ActorHandle  # the replay actor's name, or a handle to it


def _replay_handle(replay: ReplayRef) -> ray.actor.ActorHandle:
    """The replay actor from its name (what the driver passes) or a handle. By name, a restarted actor
    finds the (possibly restarted) replay itself, and its constructor arguments hold no object reference
    that Ray would have to keep alive for the restart (Ray warns about those for restartable actors)."""
    return ray.get_actor(replay) if isinstance(replay, str) else replay


def setup_actor_process(threads: int | None) -> None:
    """What every actor's process needs first: its thread budget (None: torch's default) and an exit
    that Ray's SIGTERM cannot turn into a printed traceback (see ``stopping``)."""
    guard_swallowed_stops()
    if threads is not None:
        torch.set_num_threads(threads)
        os.environ["OMP_NUM_THREADS"] = str(threads)


@ray.remote
class ReplayActor:
    """A :class:`DurableReplay`: no acknowledged trajectory is lost across the actor's restarts."""

    def __init__(
        self, cfg: Config, env: EnvSpec, log_dir: str | None = None, fsync: bool = False, snapshot_every: int = 0
    ):
        setup_actor_process(None)
        self.part = DurableReplay(
            TrajectoryReplay(cfg, env), TrajectoryLog(log_dir, fsync) if log_dir else None, snapshot_every
        )

    def add(self, traj) -> bool:
        return self.part.add(traj)

    def sample_many(self, n: int) -> list:
        return self.part.sample_many(n)

    def stats(self) -> dict:
        return self.part.stats()

    def uids(self) -> list[int]:
        return self.part.uids()

    def truncate(self, keep_below: int) -> int:
        return self.part.truncate(keep_below)

    def pin(self, position: int) -> None:
        self.part.pin(position)

    def close(self) -> None:
        self.part.close()


@ray.remote
class RolloutWorker:
    """A :class:`RolloutPart` that streams finished episodes to the replay, at most
    ``max_inflight_inserts`` unacknowledged."""

    def __init__(self, cfg: Config, env: EnvSpec, worker_id: int, replay: ReplayRef, tasks: dict | None = None):
        setup_actor_process(1)
        self.part = RolloutPart(cfg, env, worker_id, tasks)
        self.replay, self.max_inflight = _replay_handle(replay), cfg.runtime.max_inflight_inserts
        self.inflight: dict[ray.ObjectRef, int] = {}  # insert -> trajectory uid
        self.acked: list[int] = []

    def _reap(self, refs: list) -> None:
        for ref in refs:
            uid = self.inflight.pop(ref)
            if ray.get(ref):
                self.acked.append(uid)

    def sample(self, num_steps: int, random_actions: bool, weights: tuple[int, dict] | None) -> dict:
        trajs, report = self.part.collect(num_steps, random_actions, weights)
        for traj in trajs:
            while len(self.inflight) >= self.max_inflight:  # backpressure
                self._reap(ray.wait(list(self.inflight), num_returns=1)[0])
            self.inflight[self.replay.add.remote(traj)] = traj.uid
        self._reap(ray.wait(list(self.inflight), num_returns=len(self.inflight), timeout=0)[0])
        report["acked"], self.acked = self.acked, []
        return report

    def flush(self) -> list[int]:
        """Waits for every in-flight insert; returns the uids acknowledged since the last report."""
        self._reap(list(self.inflight))
        acked, self.acked = self.acked, []
        return acked


@ray.remote
class LearnerActor:
    """A :class:`LearnerPart` that pulls batches from the replay, the next ones prefetched while it trains.
    Built with the run directory, a (re)started learner loads the newest checkpoint found there."""

    def __init__(
        self,
        cfg: Config,
        env: EnvSpec,
        replay: ReplayRef,
        threads: int,
        device: str,
        run_dir: str | None = None,
        max_consecutive_skips: int = 100,
    ):
        setup_actor_process(threads)
        self.part = LearnerPart(cfg, env, device, run_dir, max_consecutive_skips)
        self.replay = _replay_handle(replay)
        self.batches: deque = deque()  # fetched, not yet trained on
        self.next_batches: ray.ObjectRef | None = None  # the next PREFETCH_BATCHES, being sampled

    def _next_batch(self):
        while not self.batches:
            ref = self.next_batches or self.replay.sample_many.remote(PREFETCH_BATCHES)
            self.next_batches = self.replay.sample_many.remote(PREFETCH_BATCHES)
            self.batches.extend(b for b in ray.get(ref) if b is not None)  # None: no episode yet
            if not self.batches:  # updates fell due before the first episode reached the replay
                time.sleep(0.05)
        return self.batches.popleft()

    def train(self, num_updates: int) -> dict:
        return self.part.train(num_updates, self._next_batch)

    def counters(self) -> dict:
        return self.part.counters()

    def weights(self):
        return self.part.weights()

    def state_dict(self) -> dict:
        return self.part.state_dict()
