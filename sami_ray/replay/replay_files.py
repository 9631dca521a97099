"""The replay's files: an append-only Arrow IPC log of trajectories plus periodic Arrow snapshots.

    <run>/replay/
        snapshot-000003.arrow   # every stored trajectory when segment 3 was started (IPC file)
        log-000003.arrow        # trajectories acknowledged since (IPC stream, one record batch each)

Every record carries ``seq``, its insertion number over the whole run. A trajectory is appended (and
flushed to the OS; with ``fsync`` also fsync'd, and the directory after a new file) *before* the replay
acknowledges it. A snapshot is written to ``snapshot-N.arrow.tmp`` a few trajectories at a time and
renamed into place when complete (:class:`SnapshotWriter`); then the files older than the *previous*
snapshot are deleted, so two generations stay on disk and a damaged newest snapshot falls back to the
one before it plus the log after that. ``recover`` reads the newest readable snapshot and the log
segments from it on; a record torn by a crash mid-write was never acknowledged and is dropped.
A run that ends cleanly deletes a snapshot still being written (:meth:`SnapshotWriter.abandon`); the
``*.tmp`` files a crash left are removed at start, and so is a third generation that a crash between a
snapshot's rename and the deletions left. Data is Arrow, never pickle.

A checkpoint *pins* its replay position (``pin.json``): the newest snapshot taken at or before it and
every log segment after that snapshot stay on disk until the next pin, whatever the rings evicted
since, so ``recover(upto=position)`` rebuilds the rings exactly as they were at the checkpoint even
after more than a ring's worth of trajectories was acknowledged past it.
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

from sami_ray.types import Trajectory

log = logging.getLogger("sami_ray")
SCHEMA = pa.schema(
    [
        ("seq", pa.int64()),
        ("task_id", pa.int32()),
        ("policy_version", pa.int64()),
        ("terminated", pa.bool_()),
        ("worker_id", pa.int32()),
        ("uid", pa.int64()),
        ("length", pa.int32()),
        ("obs_dim", pa.int32()),
        ("act_dim", pa.int32()),
        ("hidden", pa.int32()),
        ("obs", pa.binary()),
        ("actions", pa.binary()),
        ("rewards", pa.binary()),
        ("lstm_states", pa.binary()),
        ("context", pa.binary()),
    ]
)
_SEGMENT = re.compile(r"^(log|snapshot)-(\d{6})\.arrow$")
PIN_FILE = "pin.json"  # {"inserted": a checkpoint's position, "snapshot": the file number kept from}
Record = tuple[int, Trajectory]  # (seq, trajectory)


def to_record_batch(records: list[Record]) -> pa.RecordBatch:
    cols = {name: [] for name in SCHEMA.names}
    for seq, t in records:
        hidden = t.lstm_states.shape[-1] if t.lstm_states.size else 0
        for name, value in (
            ("seq", seq),
            ("task_id", t.task_id),
            ("policy_version", t.policy_version),
            ("terminated", bool(t.terminated)),
            ("worker_id", t.worker_id),
            ("uid", t.uid),
            ("length", t.length),
            ("obs_dim", t.obs.shape[1]),
            ("act_dim", t.actions.shape[1]),
            ("hidden", hidden),
        ):
            cols[name].append(value)
        for name in ("obs", "actions", "rewards", "lstm_states", "context"):
            cols[name].append(np.ascontiguousarray(getattr(t, name), np.float32).tobytes())
    return pa.RecordBatch.from_pydict(cols, schema=SCHEMA)


def _record(d: dict, i: int) -> Record:
    T, O, A, H = d["length"][i], d["obs_dim"][i], d["act_dim"][i], d["hidden"][i]
    arr = lambda name, shape: np.frombuffer(d[name][i], np.float32).reshape(shape).copy()  # noqa: E731
    states = arr("lstm_states", (-1, 2, H)) if H else np.zeros((0, 2, 0), np.float32)
    return int(d["seq"][i]), Trajectory(
        arr("obs", (T + 1, O)),
        arr("actions", (T, A)),
        arr("rewards", (T,)),
        bool(d["terminated"][i]),
        int(d["task_id"][i]),
        int(d["policy_version"][i]),
        states,
        int(d["worker_id"][i]),
        int(d["uid"][i]),
        # a log written before contexts were kept has no such column
        tuple(float(x) for x in np.frombuffer(d["context"][i], np.float32)) if "context" in d else (),
    )


def from_record_batch(batch: pa.RecordBatch, on_bad=None) -> Iterator[Record]:
    """Records of a batch. A record whose bytes do not match its own header raises ValueError, or, with
    ``on_bad``, is passed to it (as the error) and skipped."""
    d = batch.to_pydict()
    for i in range(batch.num_rows):
        try:
            yield _record(d, i)
        except (ValueError, TypeError, KeyError) as err:  # KeyError: a column an older format lacks
            if on_bad is None:
                raise
            on_bad(err)


def fsync_dir(path: Path) -> None:
    """Makes a file's creation, rename or deletion in ``path`` durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class SnapshotWriter:
    """One snapshot, written a chunk at a time (off the insert path's critical cost) and then committed."""

    def __init__(self, owner: TrajectoryLog, number: int, inserted: int):
        self.owner, self.number, self.inserted = owner, number, inserted
        self.final = owner.path("snapshot", number)
        self.tmp = self.final.with_suffix(".arrow.tmp")
        self.schema = SCHEMA.with_metadata({"inserted": str(inserted)})
        self._sink = pa.OSFile(str(self.tmp), "wb")
        self._writer = ipc.new_file(self._sink, self.schema)

    def write(self, records: list[Record]) -> None:
        if records:
            self._writer.write_batch(to_record_batch(records).replace_schema_metadata(self.schema.metadata))

    def commit(self) -> None:
        """Renames the complete snapshot into place and deletes the generation before the previous one."""
        self._writer.close()
        self._sink.close()
        with open(self.tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(self.tmp, self.final)
        self.owner.sync_dir()
        self.owner.drop_older_than(self.owner.previous_snapshot())

    def abandon(self) -> None:
        """Closes and deletes the unfinished snapshot: the snapshot before it and the log cover its records."""
        self._writer.close()
        self._sink.close()
        self.tmp.unlink(missing_ok=True)


class TrajectoryLog:
    def __init__(self, root: str | Path, fsync: bool = False):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.fsync = fsync
        self.warnings: list[str] = []
        for stale in self.root.glob("*.tmp"):  # a snapshot a crash left unfinished
            log.warning("replay: removing %s, left unfinished by a crash", stale.name)
            stale.unlink()
        self.pinned = self._read_pin()
        # a crash between a snapshot's rename and the deletions after it left a third generation
        stale_below = self._kept_from(self.previous_snapshot())
        if any(n < stale_below for _, n in self.files()):
            self.drop_older_than(stale_below)
        # appends always go to a fresh segment: never after a possibly torn tail
        self.segment = max([n for _, n in self.files()], default=-1) + 1
        self.inserted_before = 0  # acknowledged inserts that the snapshot read back accounts for
        self.recovered_from_log = 0  # records read back from log segments (after the snapshot)
        self.undecodable = 0  # records skipped on recovery because their bytes are damaged
        self._file = None
        self.appended = 0  # records in the current segment

    def files(self) -> list[tuple[str, int]]:
        out = []
        for p in self.root.iterdir():
            m = _SEGMENT.match(p.name)
            if m:
                out.append((m.group(1), int(m.group(2))))
        return sorted(out, key=lambda x: (x[1], x[0]))

    def path(self, kind: str, n: int) -> Path:
        return self.root / f"{kind}-{n:06d}.arrow"

    def sync_dir(self) -> None:
        if self.fsync:
            fsync_dir(self.root)

    def _undecodable(self, err: Exception) -> None:
        self.undecodable += 1
        self._warn(f"skipping a record whose bytes do not match its header ({err})")

    def _warn(self, message: str) -> None:
        self.warnings.append(message)
        log.warning("replay: %s", message)

    # ---- the checkpoint's pin ---------------------------------------------------------------------
    def _read_pin(self) -> dict | None:
        path = self.root / PIN_FILE
        if not path.exists():
            return None
        try:
            pin = json.loads(path.read_text())
            return {"inserted": int(pin["inserted"]), "snapshot": int(pin["snapshot"])}
        except (ValueError, KeyError, TypeError) as err:
            self._warn(f"{PIN_FILE} is unreadable ({err}): keeping every file until the next checkpoint")
            return {"inserted": 0, "snapshot": 0}

    def _kept_from(self, n: int) -> int:
        """``n``, or the pinned snapshot's number where that is lower: deletions never go below it."""
        return n if self.pinned is None else min(n, self.pinned["snapshot"])

    def pin(self, inserted: int) -> None:
        """Keeps what rebuilds the rings as they were after ``inserted`` inserts (a checkpoint's replay
        position): the newest committed snapshot taken at or before it and every log segment from it on.
        The previous pin's files are released, to go at the next snapshot's deletions."""
        at_or_before = [n for n in self.snapshots() if self._snapshot_inserted(n) <= inserted]
        pin = {"inserted": int(inserted), "snapshot": at_or_before[-1] if at_or_before else 0}
        tmp = self.root / (PIN_FILE + ".tmp")
        with open(tmp, "w") as fh:
            json.dump(pin, fh)
            fh.flush()
            if self.fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, self.root / PIN_FILE)
        self.sync_dir()
        self.pinned = pin

    # ---- recovery ---------------------------------------------------------------------------------
    def snapshots(self) -> list[int]:
        return [n for kind, n in self.files() if kind == "snapshot"]

    def _snapshot_inserted(self, n: int) -> int:
        """The inserts a snapshot covers (from its schema metadata; a file that cannot say counts as
        covering more than any position, so it is never chosen for one)."""
        try:
            metadata = ipc.open_file(pa.memory_map(str(self.path("snapshot", n)))).schema.metadata or {}
            return int(metadata.get(b"inserted", b"0"))
        except (pa.ArrowInvalid, OSError, ValueError):
            return 1 << 62

    def recover(self, upto: int | None = None) -> Iterator[Record]:
        """Every record the files hold: the newest readable snapshot, then the log segments from it on.
        A snapshot that cannot be read falls back to the one before it, or to the log alone. With
        ``upto`` (a pinned checkpoint position), the newest snapshot taken at or before that position
        is the one read, so that the records before it rebuild the rings as they were then."""
        snaps = self.snapshots()
        first_log = 0
        for n in reversed(snaps):
            if upto is not None and self._snapshot_inserted(n) > upto:
                continue
            reader = self._open_snapshot(n)
            if reader is not None:
                first_log = n
                self.inserted_before = int((reader.schema.metadata or {}).get(b"inserted", b"0"))
                for i in range(reader.num_record_batches):
                    yield from from_record_batch(reader.get_batch(i), self._undecodable)
                break
        else:
            if snaps:
                at = "" if upto is None else f" at or before position {upto}"
                self._warn(f"no readable snapshot{at}: recovering from the log segments alone")
        for kind, n in self.files():
            if kind == "log" and n >= first_log:
                for record in self._read_stream(self.path("log", n)):
                    self.recovered_from_log += 1
                    yield record

    def _open_snapshot(self, n: int) -> ipc.RecordBatchFileReader | None:
        """The snapshot's reader if every batch of it reads back, else None (with a warning)."""
        path = self.path("snapshot", n)
        try:
            reader = ipc.open_file(pa.memory_map(str(path)))
            for i in range(reader.num_record_batches):
                reader.get_batch(i).validate(full=True)
            return reader
        except (pa.ArrowInvalid, OSError, ValueError) as err:
            self._warn(
                f"snapshot {path.name} is unreadable ({str(err).splitlines()[0][:80]}); "
                f"falling back to the snapshot before it and the log after that"
            )
            return None

    def _read_stream(self, path: Path) -> Iterator[Record]:
        try:
            with pa.OSFile(str(path), "rb") as src:
                reader = ipc.open_stream(src)
                while True:
                    try:
                        batch = reader.read_next_batch()
                    except StopIteration:
                        return
                    yield from from_record_batch(batch, self._undecodable)
        except (pa.ArrowInvalid, OSError):
            return  # an empty segment or a torn final record: written by a crash, never acknowledged

    # ---- writing ----------------------------------------------------------------------------------
    def append(self, traj: Trajectory, seq: int) -> None:
        if self._file is None:
            self._file = open(self.path("log", self.segment), "wb")
            self._write(SCHEMA.serialize().to_pybytes())
            self.sync_dir()
        self._write(to_record_batch([(seq, traj)]).serialize().to_pybytes())
        self.appended += 1

    def _write(self, data: bytes) -> None:
        self._file.write(data)
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())

    def start_snapshot(self, inserted: int) -> SnapshotWriter:
        """Ends the current log segment and opens the snapshot of the records before the next one."""
        self.close()
        self.segment += 1
        return SnapshotWriter(self, self.segment, inserted)

    def previous_snapshot(self) -> int:
        """The number of the snapshot before the newest one (0 if there is none): older files are stale."""
        snaps = self.snapshots()
        return snaps[-2] if len(snaps) >= 2 else 0

    def drop_older_than(self, n: int) -> None:
        """Deletes every snapshot and log segment numbered below ``n`` (never below the pinned snapshot)."""
        n = self._kept_from(n)
        for kind, k in self.files():
            if k < n:
                self.path(kind, k).unlink(missing_ok=True)
        self.sync_dir()

    def close(self) -> None:
        if self._file is not None:
            try:
                self._file.close()  # closes the file even where its last flush fails
            except OSError as err:
                # what is still buffered is the record whose append failed (a full disk): never
                # acknowledged, since an append is flushed before its acknowledgement, so it goes
                log.warning("replay log %s: its unacknowledged last record was not written (%s)", self.root, err)
        self._file = None
        self.appended = 0


class LogRead(NamedTuple):
    """What :func:`read_log` found: every intact record once, in insertion order, and what it skipped."""

    records: list[Record]
    torn: int  # log segments whose last record a crash cut short (never acknowledged)
    undecodable: int  # records whose bytes do not match their header
    unreadable_snapshots: int


def read_log(root: str | Path) -> LogRead:
    """Every record any snapshot or log segment under ``root`` still holds, once each by ``seq``, read
    without changing a file (unlike :class:`TrajectoryLog`, which tidies the directory as it opens it)."""
    root, found, counts = Path(root), {}, {"torn": 0, "undecodable": 0, "unreadable_snapshots": 0}

    def bad(_err: Exception) -> None:
        counts["undecodable"] += 1

    for p in sorted(root.iterdir()):
        m = _SEGMENT.match(p.name)
        if m is None:
            continue
        batches, ok = (_file_batches if m.group(1) == "snapshot" else _stream_batches)(p)
        if not ok:
            counts["unreadable_snapshots" if m.group(1) == "snapshot" else "torn"] += 1
        for batch in batches:
            for seq, traj in from_record_batch(batch, bad):
                found.setdefault(seq, traj)
    return LogRead(sorted(found.items()), **counts)


def _file_batches(path: Path) -> tuple[list[pa.RecordBatch], bool]:
    try:
        reader = ipc.open_file(pa.memory_map(str(path)))
        batches = [reader.get_batch(i) for i in range(reader.num_record_batches)]
        for b in batches:
            b.validate(full=True)
        return batches, True
    except (pa.ArrowInvalid, OSError, ValueError):
        return [], False


def _stream_batches(path: Path) -> tuple[list[pa.RecordBatch], bool]:
    """The segment's whole records, and False where its end is torn (an empty file is not)."""
    batches: list[pa.RecordBatch] = []
    try:
        with pa.OSFile(str(path), "rb") as src:
            reader = ipc.open_stream(src)
            while True:
                try:
                    batches.append(reader.read_next_batch())
                except StopIteration:
                    return batches, True
    except (pa.ArrowInvalid, OSError):
        return batches, path.stat().st_size == 0
