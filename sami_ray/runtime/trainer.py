"""The driver loop: keeps workers and the learner busy on the schedule, books results, survives faults.

The schedule: after ``learning_starts`` env steps, ``gradient_steps`` updates are due per completed
``train_every`` env steps. Sampling may run at most one round of chunks ahead of learning, so
sampling overlaps learning without changing the update-to-data ratio.

Faults: a failed worker call costs only that chunk (the worker is restarted by Ray and gets the newest
weights with its next call; a worker that stays dead is dropped and the run goes on with fewer); a
failed learner call is followed by re-reading the restarted learner's counters (it reloaded its
newest checkpoint); replay calls are retried by Ray on the restarted replay, which reloaded its log.
"""
from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import ray
from ray.exceptions import (ActorUnavailableError, NodeDiedError, ObjectLostError, RayActorError,
                            WorkerCrashedError)

from sami_ray import metrics as M
from sami_ray.checkpoint import save_checkpoint
from sami_ray.config import Config, to_yaml
from sami_ray.rundir import RunDir

log = logging.getLogger("sami_ray")
MAX_UPDATES_PER_CALL = 64   # the learner reports back (metrics, new weights) at least this often
MAX_WORKER_FAILURES = 5     # consecutive failed calls after which a worker is given up ...
WORKER_GIVE_UP_S = 60.0     # ... once it has been failing this long (a restart on another node takes s)
# a worker call also fails this way when the worker's node dies (e.g. its result was on that node)
WORKER_ERRORS = (RayActorError, ObjectLostError, NodeDiedError, WorkerCrashedError)
RESTART_TIMEOUT_S = 180.0   # how long to wait for a restarting actor


class TrainingStopped(RuntimeError):
    """The run cannot go on (all workers lost, or updates keep failing). One line."""


@dataclass
class Counters:
    env_steps: int = 0
    episodes: int = 0
    updates: int = 0
    version: int = 0
    skipped_updates: int = 0
    acknowledged: int = 0        # trajectories the replay acknowledged (stored and logged)
    env_crashes: int = 0
    worker_failures: int = 0
    learner_restarts: int = 0
    workers_lost: int = 0        # workers given up after failing too long
    worker_versions: list = field(default_factory=list)  # newest weight version each worker acts with
    last_return: float = float("nan")
    returns_by_task: dict = field(default_factory=dict)


@dataclass
class Actors:
    replay: "ray.actor.ActorHandle"
    learner: "ray.actor.ActorHandle"
    workers: list


def _when_available(call, timeout: float = RESTART_TIMEOUT_S):
    """Retries ``call`` while its actor is restarting (calls to it fail fast meanwhile)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return call()
        except ActorUnavailableError:
            if time.monotonic() > deadline:
                raise TrainingStopped(f"an actor did not come back within {timeout:.0f} s") from None
            time.sleep(0.5)


def required_updates(cfg: Config, env_steps: int) -> int:
    """Gradient steps due after ``env_steps``: gradient_steps per completed train_every round."""
    a = cfg.algo
    if env_steps < a.learning_starts:
        return 0
    return ((env_steps - a.learning_starts) // a.train_every + 1) * a.gradient_steps


class Trainer:
    def __init__(self, cfg: Config, run: RunDir, actors: Actors, counters: Counters):
        self.cfg, self.run, self.actors, self.c = cfg, run, actors, counters
        m = cfg.runtime.envs_per_worker  # a worker steps all its envs together: chunks are multiples of M
        self.chunk = -(-cfg.runtime.chunk_steps // m) * m
        self.submitted_steps = counters.env_steps
        self.worker_calls: dict = {}          # ref -> (worker index, chunk)
        self.train_call = None                # ref
        self.weights_ref = actors.learner.weights.remote()
        self.weights_version = counters.version
        n = len(actors.workers)
        self.sent_version, self.failures, self.alive = [-1] * n, [0] * n, [True] * n
        self.failing_since: list[float | None] = [None] * n
        counters.worker_versions = [0] * n
        self.acked_uids: set[int] = set()          # this session's; earlier sessions' are in the count
        self.acked_before = counters.acknowledged
        self.tb = M.ScalarLog(run.path)
        self.t0, self.steps0, self.updates0 = time.monotonic(), counters.env_steps, counters.updates
        self.learning_t0: tuple[float, int, int] | None = None  # (time, env steps, updates) at the first round
        self.replay_stats: ray.ObjectRef | None = None
        self.last_learner_metrics: dict = {}
        self.recent_returns: deque = deque(maxlen=20)  # for the progress bar: tasks differ a lot

    # ---- scheduling ------------------------------------------------------------------------------
    def _lag_limit(self) -> int:
        ahead = self.chunk * len(self.actors.workers)
        # one round of chunks ahead, plus the round that learning_starts itself makes due
        return (math.ceil(ahead / self.cfg.algo.train_every) + 1) * self.cfg.algo.gradient_steps

    def _submit_samples(self) -> None:
        cfg, busy = self.cfg, {i for i, _ in self.worker_calls.values()}
        for i, worker in enumerate(self.actors.workers):
            if i in busy or not self.alive[i] or self.submitted_steps >= cfg.algo.total_env_steps:
                continue
            chunk = min(self.chunk, cfg.algo.total_env_steps - self.submitted_steps)
            behind = required_updates(cfg, self.submitted_steps + chunk) - self.c.updates > self._lag_limit()
            if behind and self.c.acknowledged > 0:
                continue  # learning is behind: wait instead of sampling further ahead (once it can learn)
            weights = None
            if self.sent_version[i] < self.weights_version:
                weights, self.sent_version[i] = self.weights_ref, self.weights_version
            random_actions = self.submitted_steps < cfg.algo.learning_starts
            self.worker_calls[worker.sample.remote(chunk, random_actions, weights)] = (i, chunk)
            self.submitted_steps += chunk

    def _submit_training(self) -> None:
        if self.train_call is not None:
            return
        due = required_updates(self.cfg, self.c.env_steps) - self.c.updates
        if due > 0 and self.c.acknowledged == 0 and not self.worker_calls:
            self._collect_acks()  # sampling is paused or done: wait for the first inserts' acks
        if due > 0 and self.c.acknowledged > 0:  # nothing to learn from before the first episode ends
            if self.learning_t0 is None:
                self.learning_t0 = (time.monotonic(), self.c.env_steps, self.c.updates)
            self.train_call = self.actors.learner.train.remote(min(due, MAX_UPDATES_PER_CALL))

    # ---- results ---------------------------------------------------------------------------------
    def _on_sample(self, i: int, result: dict) -> None:
        self.failures[i], self.failing_since[i] = 0, None
        self.c.env_steps += result["env_steps"]
        self.c.env_crashes += result["env_crashes"]
        self.c.worker_versions[i] = result["version"]
        self._on_acked(result["acked"])
        for task_id, ret, length, version in result["episodes"]:
            self.c.episodes += 1
            self.c.last_return = ret
            self.recent_returns.append(ret)
            self.c.returns_by_task[str(task_id)] = ret
            self.tb.scalars({M.RETURN_TASK.format(task=task_id): ret, M.RETURN_MEAN: ret,
                             M.EPISODE_LENGTH: length,
                             M.POLICY_LAG: self.weights_version - version}, self.c.env_steps)

    def _on_acked(self, uids: list[int]) -> None:
        self.acked_uids.update(uids)
        self.c.acknowledged = self.acked_before + len(self.acked_uids)

    def _on_worker_failure(self, i: int, chunk: int, err: Exception) -> None:
        self.submitted_steps -= chunk   # the chunk's steps were never booked: they will be re-sampled
        self.failures[i] += 1
        self.c.worker_failures += 1
        now = time.monotonic()
        self.failing_since[i] = self.failing_since[i] or now
        self.sent_version[i] = -1       # a restarted worker needs the newest weights again
        log.warning("rollout worker %d failed (%s); its in-flight episodes are lost", i, type(err).__name__)
        # A worker whose node died fails fast (ActorUnavailableError) while Ray restarts it elsewhere:
        # give it the time a restart takes before going on without it.
        if self.failures[i] >= MAX_WORKER_FAILURES and now - self.failing_since[i] >= WORKER_GIVE_UP_S:
            self.alive[i] = False
            self.c.workers_lost += 1
            log.error("rollout worker %d failed %d times in a row: going on without it", i, self.failures[i])
            if not any(self.alive):
                raise TrainingStopped("every rollout worker is lost: the run cannot collect data")

    def _on_train(self, result: dict) -> None:
        self.c.updates, self.c.version = result["updates"], result["version"]
        self.c.skipped_updates = result["skipped_updates"]
        self.weights_ref = self.actors.learner.weights.remote()  # queued before the next train call
        self.weights_version = self.c.version
        self.tb.learner_metrics(result, self.c.env_steps)
        self.last_learner_metrics = result
        if result["consecutive_skips"] >= self.cfg.runtime.max_consecutive_skips:
            raise TrainingStopped(f"{result['consecutive_skips']} updates in a row had NaN/Inf losses or "
                                  f"batches (runtime.max_consecutive_skips); the weights are the last good ones")

    def _on_learner_failure(self, err: Exception) -> None:
        log.warning("learner failed (%s): waiting for its restart from the newest checkpoint",
                    type(err).__name__)
        self.c.learner_restarts += 1
        counters = _when_available(lambda: ray.get(self.actors.learner.counters.remote()))
        self.c.updates, self.c.version = counters["updates"], counters["version"]
        self.weights_ref = self.actors.learner.weights.remote()
        self.weights_version = self.c.version
        self.sent_version = [-1] * len(self.sent_version)

    def _pending(self) -> list:
        return list(self.worker_calls) + ([self.train_call] if self.train_call else [])

    def _book(self, ref: ray.ObjectRef) -> None:
        """Books one finished call, learner or worker, turning actor failures into recovery."""
        if ref == self.train_call:
            self.train_call = None
            try:
                self._on_train(ray.get(ref))
            except RayActorError as err:
                self._on_learner_failure(err)
            return
        i, chunk = self.worker_calls.pop(ref)
        try:
            self._on_sample(i, ray.get(ref))
        except WORKER_ERRORS as err:
            self._on_worker_failure(i, chunk, err)

    def step(self) -> None:
        """Submits what may run, waits for one result, and books it."""
        self._submit_training()
        self._submit_samples()
        pending = self._pending()
        if pending:
            self._book(ray.wait(pending, num_returns=1)[0][0])
        if self.tb.flush_every(self.cfg.log.log_every_s):
            self._poll_replay()

    def finished(self) -> bool:
        if self.c.env_steps < self.cfg.algo.total_env_steps or self._pending():
            return False
        if self.c.acknowledged == 0:
            log.warning("no episode finished within algo.total_env_steps: nothing to train on")
            return True
        return self.c.updates >= required_updates(self.cfg, self.c.env_steps)

    def drain(self) -> None:
        """Waits for in-flight calls so that counters and replay agree before a checkpoint."""
        while self._pending():
            self._book(ray.wait(self._pending(), num_returns=1)[0][0])
        self._collect_acks()

    def _collect_acks(self) -> None:
        """Waits for every worker's in-flight inserts and books their acknowledgements."""
        for i, w in enumerate(self.actors.workers):
            if self.alive[i]:
                try:
                    self._on_acked(ray.get(w.flush.remote()))
                except WORKER_ERRORS:
                    pass  # its unacknowledged inserts are its in-flight episodes: lost by design

    # ---- reporting -------------------------------------------------------------------------------
    def recent_return(self) -> float:
        return sum(self.recent_returns) / len(self.recent_returns) if self.recent_returns else float("nan")

    def log_rates(self) -> dict:
        dt = max(time.monotonic() - self.t0, 1e-9)
        rates = {M.ENV_STEPS_PER_S: (self.c.env_steps - self.steps0) / dt,
                 M.UPDATES_PER_S: (self.c.updates - self.updates0) / dt,
                 M.UPDATES: self.c.updates, M.SKIPPED_UPDATES: self.c.skipped_updates}
        self.tb.scalars(rates, self.c.env_steps)
        return rates

    def steady_rates(self) -> dict:
        """Env steps/s and updates/s from the first training round on (the random warm-up excluded)."""
        if self.learning_t0 is None:
            return {}
        t0, steps0, updates0 = self.learning_t0
        dt = max(time.monotonic() - t0, 1e-9)
        return {"env_steps_per_s": (self.c.env_steps - steps0) / dt,
                "updates_per_s": (self.c.updates - updates0) / dt, "seconds": dt,
                "env_steps": self.c.env_steps - steps0, "updates": self.c.updates - updates0}

    def _poll_replay(self) -> None:
        """Replay size, fetched without blocking: asked once, booked when it has arrived."""
        if self.replay_stats is None:
            self.replay_stats = self.actors.replay.stats.remote()
            return
        ready, _ = ray.wait([self.replay_stats], timeout=0)
        if ready:
            st = ray.get(ready[0])
            self.tb.scalars({M.REPLAY_SIZE: st["trajectories"], M.REPLAY_TRANSITIONS: st["transitions"]},
                            self.c.env_steps)
            self.replay_stats = None

    def checkpoint(self) -> Path:
        state = ray.get(self.actors.learner.state_dict.remote())
        path = save_checkpoint(self.run.path, self.c.env_steps, state, asdict(self.c), to_yaml(self.cfg),
                               self.cfg.log.keep_checkpoints)
        log.info("checkpoint %s", path)
        return path

    def delivery_report(self) -> dict:
        """Produced, acknowledged and recovered trajectories; lost = acknowledged but not in the replay."""
        stats = ray.get(self.actors.replay.stats.remote())
        stored = set(ray.get(self.actors.replay.uids.remote()))
        evicted = stats["inserted_total"] - stats["trajectories"]
        return {"produced": self.c.episodes, "acknowledged": self.c.acknowledged,
                "stored": stats["trajectories"], "recovered_on_restart": stats["recovered"],
                "evicted": evicted,
                "lost_acknowledged": len(self.acked_uids - stored) if evicted == 0 else None}
