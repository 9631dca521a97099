"""The dispatcher: submits sample and train calls on the schedule, books their results, survives faults.

It talks to a *backend* (Ray actors, or the same parts in this process: ``runtime.local``) through a
few calls: ``sample``, ``train``, ``weights`` submit work and return a call handle; ``wait`` returns
one finished handle; ``get`` its result (or raises the call's error). No Ray here.

Faults (on Ray): a failed worker call costs only that chunk (the worker is restarted and gets the newest
weights with its next call; one that died between calls is told by its new incarnation id; a worker
that stays dead is dropped and the run goes on with fewer); a failed learner call, or a train result
of a new learner incarnation, is followed by taking the restarted learner's counters (it reloaded its
newest checkpoint); replay calls are retried by Ray on the restarted replay, which reloaded its log.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

from sami_ray.runtime.reporter import Reporter
from sami_ray.runtime.schedule import Schedule

log = logging.getLogger("sami_ray")
MAX_WORKER_FAILURES = 5  # consecutive failed calls after which a worker is given up ...
WORKER_GIVE_UP_S = 60.0  # ... once it has been failing this long (a restart on another node takes s)


class TrainingStopped(RuntimeError):
    """The run cannot go on (all workers lost, or updates keep failing). One line."""


@dataclass
class Counters:
    env_steps: int = 0
    episodes: int = 0
    updates: int = 0
    version: int = 0
    skipped_updates: int = 0
    acknowledged: int = 0  # trajectories the replay acknowledged (stored and logged)
    replay_position: int = 0  # the replay's inserts (its log position) at the last checkpoint
    env_crashes: int = 0
    worker_failures: int = 0
    learner_restarts: int = 0
    workers_lost: int = 0  # workers given up after failing too long
    learner_restored: dict = field(default_factory=dict)  # checkpoint (and weights digest) of its last restart
    worker_versions: list = field(default_factory=list)  # newest weight version each worker acts with
    last_return: float = float("nan")
    returns_by_task: dict = field(default_factory=dict)


class Dispatcher:
    def __init__(
        self,
        schedule: Schedule,
        backend,
        counters: Counters,
        reporter: Reporter,
        max_consecutive_skips: int,
        uid_limit: int,
    ):
        self.s, self.b, self.c, self.report = schedule, backend, counters, reporter
        self.max_skips = max_consecutive_skips
        self.submitted_steps = counters.env_steps
        self.worker_calls: dict = {}  # handle -> (worker index, chunk, the weight version it acts with)
        self.train_call = None
        self.weights_ref, self.weights_version = backend.weights(), counters.version
        n = backend.num_workers
        self.sent_version, self.failures, self.alive = [-1] * n, [0] * n, [True] * n
        self.failing_since: list[float | None] = [None] * n
        self.incarnation: list[str | None] = [None] * n  # each worker's, as its last result gave it
        self.learner_incarnation: str | None = None
        counters.worker_versions = [0] * n
        # this session's acknowledged uids, for the delivery check; dropped (None) once more than the
        # replay can hold were acknowledged: eviction has then made the check impossible anyway
        self.acked_uids: set[int] | None = set()
        self.uid_limit = uid_limit
        self.replay_stats = None
        self.last_learner_metrics: dict = {}

    # ---- submitting ------------------------------------------------------------------------------
    def _submit_samples(self) -> None:
        busy = {i for i, _, _ in self.worker_calls.values()}
        for i in range(self.b.num_workers):
            if i in busy or not self.alive[i]:
                continue
            chunk = self.s.next_chunk(self.submitted_steps, self.c.updates, self.c.acknowledged > 0)
            if chunk == 0:
                return
            weights = None
            if self.sent_version[i] < self.weights_version:
                weights, self.sent_version[i] = self.weights_ref, self.weights_version
            call = self.b.sample(i, chunk, self.s.random_actions(self.submitted_steps), weights)
            self.worker_calls[call] = (i, chunk, self.sent_version[i])
            self.submitted_steps += chunk

    def _submit_training(self) -> None:
        if self.train_call is not None:
            return
        oldest = min((version for _, _, version in self.worker_calls.values()), default=None)
        n = self.s.updates_to_request(self.c.env_steps, self.c.updates, self.c.version, oldest)
        if n > 0 and self.c.acknowledged == 0 and not self.worker_calls:
            self._collect_acks()  # sampling is paused or done: wait for the first inserts' acks
        if n > 0 and self.c.acknowledged > 0:  # nothing to learn from before the first episode ends
            self.train_call = self.b.train(n)

    # ---- booking results -------------------------------------------------------------------------
    def _on_sample(self, i: int, chunk: int, result: dict) -> None:
        self.failures[i], self.failing_since[i] = 0, None
        if self.incarnation[i] not in (None, result["incarnation"]):
            self._on_restart_between_calls(i)
        self.incarnation[i] = result["incarnation"]
        if result["needs_weights"]:  # it sampled nothing: the chunk is submitted again, with weights
            self.submitted_steps -= chunk
            self.sent_version[i] = -1
            return
        self.c.env_steps += result["env_steps"]
        self.c.env_crashes += result["env_crashes"]
        self.c.worker_versions[i] = result["version"]
        if result["acting_steps"]:  # none in the random warm-up
            self.report.acting(result["acting_steps"], self.weights_version, self.c.env_steps)
        self._on_acked(result["acked"])
        for task_id, ret, length, version in result["episodes"]:
            self.c.episodes += 1
            self.c.last_return = ret
            self.c.returns_by_task[str(task_id)] = ret
            self.report.episode(task_id, ret, length, self.weights_version - version, self.c.env_steps)

    def _on_acked(self, uids: list[int]) -> None:
        self.c.acknowledged += len(uids)
        if self.acked_uids is not None:
            self.acked_uids.update(uids)
            if len(self.acked_uids) > self.uid_limit:
                self.acked_uids = None

    def _on_restart_between_calls(self, i: int) -> None:
        """The worker died while it had no call (sampling was waiting for the learner) and Ray restarted
        it: no call failed, but its in-flight episodes are gone (it asks for weights: see RolloutPart)."""
        self.c.worker_failures += 1
        log.warning("rollout worker %d was restarted between calls; its in-flight episodes are lost", i)

    def _on_worker_failure(self, i: int, chunk: int, err: Exception) -> None:
        self.submitted_steps -= chunk  # the chunk's steps were never booked: they will be re-sampled
        self.failures[i] += 1
        self.c.worker_failures += 1
        self.incarnation[i] = None  # the restarted worker's first result is not a second failure
        now = time.monotonic()
        self.failing_since[i] = self.failing_since[i] or now
        self.sent_version[i] = -1  # a restarted worker needs the newest weights again
        log.warning("rollout worker %d failed (%s); its in-flight episodes are lost", i, type(err).__name__)
        # A worker whose node died fails fast while Ray restarts it elsewhere: give it the time a
        # restart takes before going on without it.
        if self.failures[i] >= MAX_WORKER_FAILURES and now - self.failing_since[i] >= WORKER_GIVE_UP_S:
            self.alive[i] = False
            self.c.workers_lost += 1
            log.error("rollout worker %d failed %d times in a row: going on without it", i, self.failures[i])
            if not any(self.alive):
                raise TrainingStopped("every rollout worker is lost: the run cannot collect data")

    def _on_train(self, result: dict) -> None:
        if self.learner_incarnation not in (None, result["incarnation"]):
            log.warning("learner was restarted between calls, from the newest checkpoint")
            self._on_learner_restart(result)
        self._take_learner_counters(result)
        self.c.skipped_updates = result["skipped_updates"]
        self.report.learner(result, self.c.env_steps)
        self.last_learner_metrics = result
        if result["consecutive_skips"] >= self.max_skips:
            raise TrainingStopped(
                f"{result['consecutive_skips']} updates in a row had NaN/Inf losses or "
                f"batches (runtime.max_consecutive_skips); the weights are the last good ones"
            )

    def _on_learner_failure(self, err: Exception) -> None:
        log.warning("learner failed (%s): waiting for its restart from the newest checkpoint", type(err).__name__)
        counters = self.b.learner_counters()
        self._on_learner_restart(counters)
        self._take_learner_counters(counters)

    def _on_learner_restart(self, counters: dict) -> None:
        """The restarted learner reloaded its newest checkpoint: every worker gets its weights next."""
        self.c.learner_restarts += 1
        self.c.learner_restored = {
            "from": counters["restored_from"],
            "digest": counters["restored_digest"],
            "updates": counters["restored_updates"],
        }
        self.sent_version = [-1] * len(self.sent_version)

    def _take_learner_counters(self, counters: dict) -> None:
        """The learner's counters are the session's; its newest weights are queued before the next train."""
        self.learner_incarnation = counters["incarnation"]
        self.c.updates, self.c.version = counters["updates"], counters["version"]
        self.weights_ref, self.weights_version = self.b.weights(), self.c.version

    def _pending(self) -> list:
        return list(self.worker_calls) + ([self.train_call] if self.train_call is not None else [])

    def _book(self, call) -> None:
        """Books one finished call, learner or worker, turning actor failures into recovery."""
        if self.train_call is not None and call == self.train_call:
            self.train_call = None
            try:
                self._on_train(self.b.get(call))
            except self.b.learner_errors as err:
                self._on_learner_failure(err)
        else:
            i, chunk, _ = self.worker_calls.pop(call)
            try:
                self._on_sample(i, chunk, self.b.get(call))
            except self.b.worker_errors as err:
                self._on_worker_failure(i, chunk, err)
        self.report.booked(self.c.env_steps, self.c.updates, self.s.caught_up(self.c.env_steps, self.c.updates))

    # ---- the loop's steps ------------------------------------------------------------------------
    def step(self) -> None:
        """Submits what may run, waits for one result, and books it."""
        self._submit_training()
        self._submit_samples()
        pending = self._pending()
        if pending:
            self._book(self.b.wait(pending))
        if self.report.flush_due():
            self._poll_replay()

    def finished(self) -> bool:
        if not self.s.sampling_done(self.c.env_steps) or self._pending():
            return False
        if self.c.acknowledged == 0:
            log.warning("no episode finished within algo.total_env_steps: nothing to train on")
            return True
        return self.s.learning_done(self.c.env_steps, self.c.updates)

    def drain(self) -> None:
        """Waits for in-flight calls so that counters and replay agree before a checkpoint."""
        while self._pending():
            self._book(self.b.wait(self._pending()))
        self._collect_acks()

    def _collect_acks(self) -> None:
        """Waits for every worker's in-flight inserts and books their acknowledgements."""
        for i in range(self.b.num_workers):
            if self.alive[i]:
                try:
                    self._on_acked(self.b.flush(i))
                except self.b.worker_errors:
                    pass  # its unacknowledged inserts are its in-flight episodes: lost by design

    def _poll_replay(self) -> None:
        """Replay size, fetched without blocking: asked once, booked when it has arrived."""
        if self.replay_stats is None:
            self.replay_stats = self.b.replay_stats_call()
        elif self.b.ready(self.replay_stats):
            self.report.replay(self.b.get(self.replay_stats), self.c.env_steps)
            self.replay_stats = None

    def delivery_report(self) -> dict:
        """Produced, acknowledged and recovered trajectories; lost = acknowledged but not in the replay."""
        stats = self.b.replay_stats()
        evicted = stats["inserted_total"] - stats["trajectories"]
        lost = None
        if evicted == 0 and self.acked_uids is not None:
            lost = len(self.acked_uids - set(self.b.replay_uids()))
        return {
            "produced": self.c.episodes,
            "acknowledged": self.c.acknowledged,
            "stored": stats["trajectories"],
            "recovered_on_restart": stats["recovered"],
            "evicted": evicted,
            "lost_acknowledged": lost,
        }
