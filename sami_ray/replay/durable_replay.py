"""DurableReplay: the replay with its log. Validates, logs, stores, snapshots and recovers; no Ray.

The rules, in the order ``add`` applies them:

1. a re-sent insert (its uid is stored) is acknowledged again and stored once;
2. a trajectory that does not fit the rings (task id, length, shapes) or holds NaN/Inf is rejected
   *before* it reaches the log, so no bad record is ever logged;
3. it is appended to the log, then copied into the rings, then acknowledged;
4. every ``snapshot_every`` appends a snapshot starts; it is written ``snapshot_chunk`` trajectories per
   later ``add`` (no insert waits for a whole ring to be written) and committed when complete.

Recovery re-adds the snapshot and log records in order; a record that does not fit (e.g. a resume with
a shorter ``env.max_episode_steps``) is skipped and counted, never raised. Each checkpoint ``pin``s
its position, and ``truncate(n)`` rebuilds from the files that position kept and keeps only the records
with ``seq < n``: on resume, the replay then holds exactly what the checkpoint covers, in the same rings.
"""

from __future__ import annotations

import logging
import time
from collections import deque

import numpy as np

from sami_ray.replay.buffer import TrajectoryReplay
from sami_ray.replay.replay_files import Record, SnapshotWriter, TrajectoryLog
from sami_ray.types import Trajectory

log = logging.getLogger("sami_ray")


class DurableReplay:
    def __init__(
        self,
        replay: TrajectoryReplay,
        trajectory_log: TrajectoryLog | None,
        snapshot_every: int = 0,
        snapshot_chunk: int = 16,
    ):
        self.replay, self.log = replay, trajectory_log
        storage = replay.storage
        self.snapshot_every = snapshot_every or storage.num_tasks * storage.capacity
        self.snapshot_chunk = snapshot_chunk
        self.inserted_total = 0  # acknowledged inserts over the whole run, restarts included
        self.recovered = self.rejected = self.skipped_on_recovery = 0
        self.snapshots = 0
        self.first_add_s: float | None = None  # the first add also pays one-off import/open costs
        self.max_add_s = 0.0  # the longest add after the first
        self.recent_add_s: deque = deque(maxlen=4096)  # for percentiles: bounded
        self._snapshot: SnapshotWriter | None = None
        self._pending: list[int] = []  # slots still to be written into the open snapshot
        if self.log is not None:
            self._recover(self.log.recover())

    def _recover(self, records, keep_below: int | None = None) -> int:
        """Re-adds ``records``; returns how many were dropped by ``keep_below``."""
        dropped, last = 0, -1
        for seq, traj in records:
            if keep_below is not None and seq >= keep_below:
                dropped += 1
                continue
            try:
                self._check(traj)
            except ValueError as err:
                self.skipped_on_recovery += 1
                log.warning("replay: skipping a logged record on recovery: %s", err)
                continue
            if not self.replay.is_duplicate(traj):
                self.replay.storage.add(traj, seq)
                self.recovered += 1
            last = max(last, seq)
        self.skipped_on_recovery += self.log.undecodable
        self.inserted_total = max(self.log.inserted_before, last + 1)
        if keep_below is not None:
            self.inserted_total = min(self.inserted_total, keep_below)
        return dropped

    def _check(self, traj: Trajectory) -> None:
        self.replay.storage.check(traj)
        self.replay.validate(traj)

    def add(self, traj: Trajectory) -> bool:
        """Acknowledges (True) once the trajectory is logged and stored; False if it was rejected."""
        t0 = time.perf_counter()
        if self.replay.is_duplicate(traj):
            return True  # a re-sent insert whose first try was logged before a restart
        try:
            self._check(traj)
        except ValueError as err:
            self.rejected += 1
            log.warning("replay: rejected a trajectory from worker %d: %s", traj.worker_id, err)
            return False
        if self.log is not None:
            self.log.append(traj, self.inserted_total)
        self.replay.storage.add(traj, self.inserted_total)  # a copy: no caller or object-store memory kept
        self.inserted_total += 1
        if self.log is not None:
            self._snapshot_step()
        seconds = time.perf_counter() - t0
        if self.first_add_s is None:
            self.first_add_s = seconds
        else:
            self.max_add_s = max(self.max_add_s, seconds)
            self.recent_add_s.append(seconds)
        return True

    def _snapshot_step(self) -> None:
        if self._snapshot is None and self.log.appended >= self.snapshot_every:
            self._snapshot = self.log.start_snapshot(self.inserted_total)
            self._pending = self.replay.storage.ordered_slots()[::-1]
        if self._snapshot is None:
            return
        self._snapshot.write(self._take(self.snapshot_chunk))
        if not self._pending:
            self._snapshot.commit()
            self._snapshot = None
            self.snapshots += 1

    def _take(self, n: int) -> list[Record]:
        """Up to ``n`` pending slots that still hold what they held when the snapshot started (a slot
        overwritten since holds a newer trajectory, which is in the log after the snapshot)."""
        s, out, cutoff = self.replay.storage, [], self._snapshot.inserted
        while self._pending and len(out) < n:
            slot = self._pending.pop()
            if s.seq[slot] < cutoff:
                out.append((int(s.seq[slot]), s.get(slot)))
        return out

    def snapshot_now(self) -> None:
        """Writes the whole snapshot at once (used where nothing waits: at resume, and in tests)."""
        if self._snapshot is None:
            self._snapshot = self.log.start_snapshot(self.inserted_total)
            self._pending = self.replay.storage.ordered_slots()[::-1]
        self._snapshot.write(self._take(len(self._pending)))
        self._snapshot.commit()
        self._snapshot = None
        self.snapshots += 1

    def close(self) -> None:
        """The run's end: the log's segment is closed and a snapshot still being written is deleted, so
        that a finished run's replay directory holds committed files only."""
        if self._snapshot is not None:
            self._snapshot.abandon()
            self._snapshot, self._pending = None, []
        if self.log is not None:
            self.log.close()

    def pin(self, position: int) -> None:
        """A checkpoint covers the first ``position`` inserts: keep the files that rebuild them."""
        if self.log is not None:
            self.log.pin(position)

    def truncate(self, keep_below: int) -> int:
        """Keeps only records with ``seq < keep_below`` and makes that durable; returns how many were
        dropped. The rings are rebuilt from the newest snapshot taken at or before ``keep_below`` (a pin
        kept it), so trajectories they evicted after that position come back. The files before the new
        snapshot are then deleted, so a later recovery never sees them."""
        if self.log is None or self.inserted_total <= keep_below:
            return 0
        self.close()
        self.replay = TrajectoryReplay(self.replay.cfg, self.replay.env, self.replay.seed)
        self.recovered = self.skipped_on_recovery = 0
        self.log = TrajectoryLog(self.log.root, self.log.fsync)
        dropped = self._recover(self.log.recover(upto=keep_below), keep_below)
        self.snapshot_now()
        self.log.pin(keep_below)  # the new snapshot is the checkpoint's state: the older files may go
        self.log.drop_older_than(self.log.segment)
        log.warning("replay: dropped %d trajectories acknowledged after the checkpoint resumed from", dropped)
        return dropped

    # ---- reading ------------------------------------------------------------------------------
    def sample_many(self, n: int) -> list:
        return [self.replay.sample() for _ in range(n)]

    def stats(self) -> dict:
        st = self.replay.stats()
        st.update(
            inserted_total=self.inserted_total,
            recovered=self.recovered,
            rejected=self.rejected,
            skipped_on_recovery=self.skipped_on_recovery,
            snapshots=self.snapshots,
            recovery_warnings=list(self.log.warnings) if self.log else [],
            max_add_s=self.max_add_s,
            first_add_s=self.first_add_s,
            recent_add_s_p50_p99=self._percentiles(),
        )
        return st

    def _percentiles(self) -> list[float] | None:
        if not self.recent_add_s:
            return None
        return [float(x) for x in np.percentile(np.fromiter(self.recent_add_s, float), [50, 99])]

    def uids(self) -> list[int]:
        s = self.replay.storage
        return s.uid[s.filled_slots()].tolist()
