"""The replay's Arrow log and DurableReplay, without Ray: round trips, torn tails at every byte, empty
segments, damaged snapshots, bad records, incremental snapshots, real SIGKILLs mid-append and
mid-snapshot, and truncation to a checkpoint."""

import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from helpers import make_replay, make_traj

from sami_ray.replay import replay_files
from sami_ray.replay.durable_replay import DurableReplay
from sami_ray.replay.replay_files import TrajectoryLog

ROOT = Path(__file__).resolve().parents[1]


def trajs(n, hidden=4, start=0):
    rng = np.random.default_rng(0)
    return [
        make_traj(i % 3, rng.normal(size=5 + i % 4), hidden=hidden, seed=i)._replace(uid=1000 + i)
        for i in range(start, start + n)
    ]


def same(a, b):
    return (
        a.uid == b.uid
        and a.task_id == b.task_id
        and a.terminated == b.terminated
        and all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("obs", "actions", "rewards", "lstm_states"))
    )


def durable_replay(path, capacity=10, snapshot_every=0, max_len=20, fsync=False, chunk=16):
    return DurableReplay(
        make_replay(capacity=capacity, max_len=max_len),
        TrajectoryLog(path, fsync),
        snapshot_every,
        snapshot_chunk=chunk,
    )


def ring(dr):
    """The rings' contents in order: what sampling sees."""
    return [(t.task_id, t.uid) for t in dr.replay.storage.trajectories()]


def test_round_trip_across_reopen(tmp_path):
    log = TrajectoryLog(tmp_path)
    written = trajs(7)
    for i, t in enumerate(written):
        log.append(t, i)
    log.close()
    back = list(TrajectoryLog(tmp_path).recover())
    assert [s for s, _ in back] == list(range(7)) and all(same(a, b) for a, (_, b) in zip(written, back))


def test_without_encoder_states(tmp_path):
    t = trajs(1, hidden=0)[0]
    TrajectoryLog(tmp_path).append(t, 0)
    ((_, back),) = list(TrajectoryLog(tmp_path).recover())
    assert same(t, back) and back.lstm_states.shape == (0, 2, 0)


def test_a_record_torn_at_every_byte_offset_drops_only_that_record(tmp_path):
    log = TrajectoryLog(tmp_path / "src")
    for i, t in enumerate(trajs(4)):
        log.append(t, i)
    size_before_last = log.path("log", 0).stat().st_size
    log.append(trajs(5)[4], 4)
    data = log.path("log", 0).read_bytes()
    assert len(data) - size_before_last > 100
    for cut in range(size_before_last, len(data)):
        d = tmp_path / f"cut{cut}"
        d.mkdir()
        (d / "log-000000.arrow").write_bytes(data[:cut])
        assert [s for s, _ in TrajectoryLog(d).recover()] == [0, 1, 2, 3], cut
    whole = tmp_path / "whole"
    whole.mkdir()
    (whole / "log-000000.arrow").write_bytes(data)
    assert len(list(TrajectoryLog(whole).recover())) == 5


def test_an_empty_segment_and_leftover_tmp_files_are_harmless(tmp_path):
    dr = durable_replay(tmp_path)
    for t in trajs(5):
        assert dr.add(t)
    (tmp_path / "log-000007.arrow").write_bytes(b"")  # created, then the crash
    (tmp_path / "snapshot-000008.arrow.tmp").write_bytes(b"half a snapshot")
    back = durable_replay(tmp_path)
    assert ring(back) == ring(dr) and back.inserted_total == 5
    assert not list(tmp_path.glob("*.tmp"))


def test_incremental_snapshots_recover_the_exact_rings(tmp_path):
    # capacity 4 per task, 3 tasks; a snapshot every 5 inserts, 2 slots written per later add: adds
    # overwrite slots while a snapshot is being written
    dr = durable_replay(tmp_path, capacity=4, snapshot_every=5, chunk=2)
    for i, t in enumerate(trajs(60)):
        assert dr.add(t)
        if i % 7 == 3:
            copy = tmp_path.parent / f"{tmp_path.name}-at{i}"  # as a crash would leave it
            shutil.copytree(tmp_path, copy)
            assert ring(durable_replay(copy, capacity=4)) == ring(dr), i
    assert dr.snapshots >= 4
    snaps = sorted(tmp_path.glob("snapshot-*.arrow"))
    assert len(snaps) <= 2 and len(list(tmp_path.glob("log-*.arrow"))) <= 4  # two generations on disk
    assert durable_replay(tmp_path, capacity=4).inserted_total == 60


def test_closing_mid_snapshot_leaves_committed_files_only_and_loses_nothing(tmp_path):
    # the end of a run: a snapshot still being written is deleted, not left behind as a temp file
    dr = durable_replay(tmp_path, capacity=4, snapshot_every=5, chunk=1)
    for t in trajs(23):
        assert dr.add(t)
    assert list(tmp_path.glob("*.tmp")) and dr.snapshots >= 1  # one in progress, one committed
    dr.close()
    assert not list(tmp_path.glob("*.tmp")) and len(list(tmp_path.glob("snapshot-*.arrow"))) <= 2
    again = durable_replay(tmp_path, capacity=4)
    assert ring(again) == ring(dr) and again.inserted_total == 23
    again.close()
    assert all(p.suffix == ".arrow" for p in tmp_path.iterdir())


def test_a_damaged_snapshot_falls_back_to_the_previous_one_and_the_log(tmp_path):
    dr = durable_replay(tmp_path, capacity=4, snapshot_every=5, chunk=100)
    for t in trajs(23):
        dr.add(t)
    newest = sorted(tmp_path.glob("snapshot-*.arrow"))[-1]
    newest.write_bytes(newest.read_bytes()[:-30])  # truncated
    back = durable_replay(tmp_path, capacity=4)
    assert ring(back) == ring(dr)
    assert back.stats()["recovery_warnings"] and "unreadable" in back.stats()["recovery_warnings"][0]
    for snap in tmp_path.glob("snapshot-*.arrow"):  # no snapshot readable: the log alone
        snap.write_bytes(b"\0" * 64)
    alone = durable_replay(tmp_path, capacity=4)
    assert set(ring(alone)) <= set(ring(dr)) and len(ring(alone)) > 0
    assert any("log segments alone" in w for w in alone.stats()["recovery_warnings"])


def test_a_bad_trajectory_is_rejected_before_the_log(tmp_path):
    dr = durable_replay(tmp_path)
    good = trajs(2)
    bad_task = good[0]._replace(task_id=7, uid=5)
    nan = good[0]._replace(rewards=np.full(5, np.nan, np.float32), uid=6)
    too_long = make_traj(0, np.ones(21), seed=9)._replace(uid=7)
    for t in (good[0], bad_task, nan, too_long, good[1]):
        dr.add(t)
    assert dr.rejected == 3
    assert [t.uid for _, t in TrajectoryLog(tmp_path).recover()] == [1000, 1001]


def test_records_that_no_longer_fit_are_skipped_and_counted_on_recovery(tmp_path):
    dr = durable_replay(tmp_path, max_len=20)
    dr.add(make_traj(0, np.ones(15), seed=1)._replace(uid=1))
    dr.add(make_traj(1, np.ones(8), seed=2)._replace(uid=2))
    shorter = durable_replay(tmp_path, max_len=10)  # e.g. resumed with shorter episodes
    assert shorter.skipped_on_recovery == 1 and ring(shorter) == [(1, 2)]
    assert shorter.stats()["skipped_on_recovery"] == 1


def test_truncate_keeps_what_the_checkpoint_covers_durably(tmp_path):
    dr = durable_replay(tmp_path, capacity=4, snapshot_every=5, chunk=2)
    for t in trajs(17):
        dr.add(t)
    reference = durable_replay(tmp_path / "ref", capacity=4)
    for t in trajs(12):
        reference.add(t)
    assert dr.truncate(12) == 5
    assert ring(dr) == ring(reference) and dr.inserted_total == 12
    dr.add(trajs(1, start=40)[0])  # the resumed run goes on from seq 12
    back = durable_replay(tmp_path, capacity=4)
    reference.add(trajs(1, start=40)[0])
    assert ring(back) == ring(reference) and back.inserted_total == 13


def _past_a_pinned_checkpoint(path, pin: bool):
    """10 inserts, a checkpoint (pinned or not) at position 10, then 15 more: more than the 6 slots of the
    rings (2 per task), so that every trajectory stored at the checkpoint was evicted since."""
    dr = durable_replay(path, capacity=2, snapshot_every=4, chunk=2)
    for t in trajs(10):
        dr.add(t)
    if pin:
        dr.pin(10)
    for t in trajs(15, start=10):
        dr.add(t)
    assert dr.snapshots >= 3 and min(seq for seq in dr.replay.storage.seq if seq >= 0) >= 10
    return dr


def test_a_pinned_checkpoint_is_rebuilt_after_more_than_a_ring_went_past_it(tmp_path):
    reference = durable_replay(tmp_path / "ref", capacity=2)
    for t in trajs(10):
        reference.add(t)
    _past_a_pinned_checkpoint(tmp_path / "pinned", pin=True).close()
    resumed = durable_replay(tmp_path / "pinned", capacity=2, snapshot_every=4, chunk=2)  # a new process
    assert resumed.truncate(10) == 15
    assert ring(resumed) == ring(reference) and resumed.inserted_total == 10 and len(ring(resumed)) == 6
    again = durable_replay(tmp_path / "pinned", capacity=2)  # the cut is durable
    assert ring(again) == ring(reference) and again.inserted_total == 10
    # without the pin the rings' files at position 10 were deleted: the cut keeps what little is left
    _past_a_pinned_checkpoint(tmp_path / "unpinned", pin=False).close()
    unpinned = durable_replay(tmp_path / "unpinned", capacity=2)
    unpinned.truncate(10)
    assert ring(unpinned) != ring(reference)


def test_the_next_pin_releases_the_files_the_previous_one_kept(tmp_path):
    dr = _past_a_pinned_checkpoint(tmp_path, pin=True)
    kept_from = dr.log.pinned["snapshot"]
    assert min(n for _, n in dr.log.files()) <= kept_from  # still on disk, past two generations
    dr.pin(25)
    assert dr.log.pinned["snapshot"] > kept_from
    for t in trajs(10, start=25):  # two more snapshots commit
        dr.add(t)
    assert min(n for _, n in dr.log.files()) >= dr.log.pinned["snapshot"] > kept_from


def test_an_unreadable_pin_keeps_every_file(tmp_path):
    dr = durable_replay(tmp_path, capacity=2, snapshot_every=4, chunk=2)
    for t in trajs(6):
        dr.add(t)
    dr.pin(6)
    dr.close()
    (tmp_path / replay_files.PIN_FILE).write_text("{not json")
    reopened = TrajectoryLog(tmp_path)
    assert reopened.pinned == {"inserted": 0, "snapshot": 0} and any(
        replay_files.PIN_FILE in w for w in reopened.warnings
    )
    reopened.drop_older_than(100)
    assert reopened.files()  # nothing deleted


def test_fsync_also_syncs_the_directory(tmp_path, monkeypatch):
    synced = []
    monkeypatch.setattr(replay_files, "fsync_dir", lambda p: synced.append(p))
    dr = durable_replay(tmp_path, capacity=2, snapshot_every=3, fsync=True, chunk=100)
    dr.add(trajs(1)[0])
    assert len(synced) == 1  # the new segment's directory entry
    for t in trajs(8, start=1):
        dr.add(t)
    # each snapshot: its rename and its deletions; each new segment after the first: its creation
    # (the 9th insert committed the third snapshot; the segment after it is created by the next insert)
    assert dr.snapshots == 3 and len(synced) == 1 + 2 * 3 + 2


KILLER = textwrap.dedent("""
    import os, signal, sys
    sys.path[:0] = [{tests!r}, {root!r}]
    from test_durable import durable_replay, trajs
    from sami_ray.replay import replay_files, durable_replay as dr_mod
    where, after = sys.argv[1], int(sys.argv[2])
    dr = durable_replay({path!r}, capacity=4, snapshot_every=5, chunk=2)
    calls = [0]
    def kill_on(cls, name):
        original = getattr(cls, name)
        def wrapper(self, *a):
            calls[0] += 1
            if calls[0] == after:
                if name == "_write":                       # half the record reaches the file
                    self._file.write(a[0][: len(a[0]) // 2]); self._file.flush()
                os.kill(os.getpid(), signal.SIGKILL)
            return original(self, *a)
        setattr(cls, name, wrapper)
    if where == "append":
        kill_on(replay_files.TrajectoryLog, "_write")
    elif where == "prune":                                  # the snapshot renamed, the old files not deleted
        kill_on(replay_files.TrajectoryLog, "drop_older_than")
    else:
        kill_on(replay_files.SnapshotWriter, "write" if where == "snapshot" else "commit")
    for t in trajs(40):
        assert dr.add(t)
        print(t.uid, flush=True)                            # acknowledged
""")


@pytest.mark.parametrize(
    "where,after", [("append", 9), ("append", 23), ("snapshot", 2), ("snapshot", 9), ("commit", 3), ("prune", 3)]
)
def test_a_sigkill_mid_append_or_mid_snapshot_loses_nothing_acknowledged(tmp_path, where, after):
    script = KILLER.format(tests=str(ROOT / "tests"), root=str(ROOT), path=str(tmp_path / "replay"))
    out = subprocess.run([sys.executable, "-c", script, where, str(after)], capture_output=True, text=True, timeout=60)
    assert out.returncode == -signal.SIGKILL, out.stderr
    acked = [int(x) for x in out.stdout.split()]
    assert 0 < len(acked) < 40
    # a kill inside the snapshot step comes after the record was logged (not yet acknowledged: the
    # worker re-sends it, and the replay drops the duplicate by its uid); mid-append it is torn
    logged = len(acked) + (where != "append")
    left = len(list((tmp_path / "replay").glob("snapshot-*.arrow")))
    assert left == 3 if where == "prune" else left <= 2  # the third generation, killed before its deletion
    back = durable_replay(tmp_path / "replay", capacity=4)
    expected = durable_replay(tmp_path / "expected", capacity=4)
    for t in trajs(logged):
        expected.add(t)
    assert ring(back) == ring(expected) and back.inserted_total == logged
    assert not list((tmp_path / "replay").glob("*.tmp"))
    assert len(list((tmp_path / "replay").glob("snapshot-*.arrow"))) <= 2  # reopened: two generations again


def test_a_record_with_damaged_bytes_is_skipped_and_counted(tmp_path):
    dr = durable_replay(tmp_path)
    for t in trajs(3):
        dr.add(t)
    path = tmp_path / "log-000000.arrow"
    data = bytearray(path.read_bytes())
    # the second record claims a longer episode than its bytes hold: its header's length field
    batch = replay_files.to_record_batch([(1, trajs(2)[1]._replace(rewards=np.zeros(3, np.float32)))])
    forged = bytearray(batch.serialize().to_pybytes())
    original = replay_files.to_record_batch([(1, trajs(2)[1])]).serialize().to_pybytes()
    start = bytes(data).index(original)
    data[start : start + len(original)] = forged + b"\0" * (len(original) - len(forged))
    path.write_bytes(bytes(data[: start + len(forged)]) + bytes(data[start + len(original) :]))
    back = durable_replay(tmp_path)
    assert back.skipped_on_recovery == 1 and [uid for _, uid in ring(back)] == [1000, 1002]
