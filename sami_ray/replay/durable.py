"""Durable replay: an append-only Arrow IPC log of trajectories plus periodic Arrow snapshots.

    <run>/replay/
        snapshot-000003.arrow   # every stored trajectory when segment 3 was started (IPC file)
        log-000003.arrow        # trajectories acknowledged since (IPC stream, one record batch each)

A trajectory is appended (and flushed to the OS; fsync'd if asked) *before* the replay acknowledges
it. ``compact`` writes a new snapshot atomically (temp file + rename), starts a new log segment and
deletes what the snapshot covers, so the files stay bounded by the ring's size. ``recover`` reads the
newest snapshot and the log segments after it; a record torn by a crash mid-write was never
acknowledged and is dropped. Data is Arrow, never pickle.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

from sami_ray.types import Trajectory

SCHEMA = pa.schema([
    ("task_id", pa.int32()), ("policy_version", pa.int64()), ("terminated", pa.bool_()),
    ("worker_id", pa.int32()), ("uid", pa.int64()), ("length", pa.int32()), ("obs_dim", pa.int32()),
    ("act_dim", pa.int32()), ("hidden", pa.int32()),
    ("obs", pa.binary()), ("actions", pa.binary()), ("rewards", pa.binary()), ("lstm_states", pa.binary()),
])
_SEGMENT = re.compile(r"^(log|snapshot)-(\d{6})\.arrow$")


def to_record_batch(trajs: list[Trajectory]) -> pa.RecordBatch:
    cols = {name: [] for name in SCHEMA.names}
    for t in trajs:
        hidden = t.lstm_states.shape[-1] if t.lstm_states.size else 0
        for name, value in (("task_id", t.task_id), ("policy_version", t.policy_version),
                            ("terminated", bool(t.terminated)), ("worker_id", t.worker_id), ("uid", t.uid),
                            ("length", t.length), ("obs_dim", t.obs.shape[1]), ("act_dim", t.actions.shape[1]),
                            ("hidden", hidden)):
            cols[name].append(value)
        for name in ("obs", "actions", "rewards", "lstm_states"):
            cols[name].append(np.ascontiguousarray(getattr(t, name), np.float32).tobytes())
    return pa.RecordBatch.from_pydict(cols, schema=SCHEMA)


def from_record_batch(batch: pa.RecordBatch) -> Iterator[Trajectory]:
    d = batch.to_pydict()
    for i in range(batch.num_rows):
        T, O, A, H = d["length"][i], d["obs_dim"][i], d["act_dim"][i], d["hidden"][i]
        arr = lambda name, shape: np.frombuffer(d[name][i], np.float32).reshape(shape).copy()  # noqa: E731
        states = arr("lstm_states", (-1, 2, H)) if H else np.zeros((0, 2, 0), np.float32)
        yield Trajectory(arr("obs", (T + 1, O)), arr("actions", (T, A)), arr("rewards", (T,)),
                         bool(d["terminated"][i]), int(d["task_id"][i]), int(d["policy_version"][i]), states,
                         int(d["worker_id"][i]), int(d["uid"][i]))


class TrajectoryLog:
    def __init__(self, root: str | Path, fsync: bool = False):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.fsync = fsync
        # appends always go to a fresh segment: never after a possibly torn tail
        self.segment = max([n for _, n in self._files()], default=-1) + 1
        self.inserted_before = 0  # acknowledged inserts that the newest snapshot accounts for
        self.recovered_from_log = 0  # records read back from log segments (after the snapshot)
        self._sink: pa.OSFile | None = None
        self._writer: ipc.RecordBatchStreamWriter | None = None
        self.appended = 0  # records in the current segment

    def _files(self) -> list[tuple[str, int]]:
        out = []
        for p in self.root.iterdir():
            m = _SEGMENT.match(p.name)
            if m:
                out.append((m.group(1), int(m.group(2))))
        return sorted(out, key=lambda x: (x[1], x[0]))

    def _path(self, kind: str, n: int) -> Path:
        return self.root / f"{kind}-{n:06d}.arrow"

    # ---- recovery ---------------------------------------------------------------------------------
    def recover(self) -> Iterator[Trajectory]:
        """Every trajectory the log holds: the newest snapshot, then the log segments after it."""
        files = self._files()
        snaps = [n for kind, n in files if kind == "snapshot"]
        first_log = 0
        if snaps:
            first_log = snaps[-1]
            with pa.memory_map(str(self._path("snapshot", snaps[-1]))) as src:
                reader = ipc.open_file(src)
                meta = reader.schema.metadata or {}
                self.inserted_before = int(meta.get(b"inserted", b"0"))
                for i in range(reader.num_record_batches):
                    yield from from_record_batch(reader.get_batch(i))
        for kind, n in files:
            if kind == "log" and n >= first_log:
                for traj in self._read_stream(self._path("log", n)):
                    self.recovered_from_log += 1
                    yield traj

    @staticmethod
    def _read_stream(path: Path) -> Iterator[Trajectory]:
        try:
            with pa.OSFile(str(path), "rb") as src:
                reader = ipc.open_stream(src)
                while True:
                    try:
                        batch = reader.read_next_batch()
                    except StopIteration:
                        return
                    yield from from_record_batch(batch)
        except (pa.ArrowInvalid, OSError):
            return  # a torn final record: written by a crash, never acknowledged

    # ---- writing ----------------------------------------------------------------------------------
    def append(self, traj: Trajectory) -> None:
        if self._writer is None:
            self._sink = pa.OSFile(str(self._path("log", self.segment)), "wb")
            self._writer = ipc.new_stream(self._sink, SCHEMA)
        self._writer.write_batch(to_record_batch([traj]))
        self._sink.flush()
        if self.fsync:
            os.fsync(self._sink.fileno())
        self.appended += 1

    def compact(self, stored: Iterable[Trajectory], inserted: int, chunk: int = 64) -> None:
        """Snapshots ``stored`` (the ring's contents, after ``inserted`` acknowledged inserts in all)
        and drops the log segments it covers."""
        self.close()
        self.segment += 1
        final = self._path("snapshot", self.segment)
        tmp = final.with_suffix(".arrow.tmp")
        schema = SCHEMA.with_metadata({"inserted": str(inserted)})
        with pa.OSFile(str(tmp), "wb") as sink, ipc.new_file(sink, schema) as writer:
            buf: list[Trajectory] = []
            for traj in stored:
                buf.append(traj)
                if len(buf) == chunk:
                    writer.write_batch(to_record_batch(buf).replace_schema_metadata(schema.metadata))
                    buf = []
            if buf:
                writer.write_batch(to_record_batch(buf).replace_schema_metadata(schema.metadata))
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, final)
        for kind, n in self._files():
            if n < self.segment:
                self._path(kind, n).unlink(missing_ok=True)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._sink.close()
        self._writer = self._sink = None
        self.appended = 0
