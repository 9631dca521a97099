"""The replay's Arrow log: round trip, torn tails, compaction bounds the files, recovery is exact."""
import numpy as np

from helpers import make_traj
from sami_ray.replay.durable import TrajectoryLog


def trajs(n, hidden=4):
    rng = np.random.default_rng(0)
    return [make_traj(i % 3, rng.normal(size=5 + i % 4), hidden=hidden, seed=i)._replace(uid=1000 + i)
            for i in range(n)]


def same(a, b):
    return (a.uid == b.uid and a.task_id == b.task_id and a.terminated == b.terminated
            and all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("obs", "actions", "rewards",
                                                                           "lstm_states")))


def test_round_trip_across_reopen(tmp_path):
    log = TrajectoryLog(tmp_path)
    written = trajs(7)
    for t in written:
        log.append(t)
    log.close()
    back = list(TrajectoryLog(tmp_path).recover())
    assert len(back) == 7 and all(same(a, b) for a, b in zip(written, back))


def test_without_encoder_states(tmp_path):
    log = TrajectoryLog(tmp_path)
    t = trajs(1, hidden=0)[0]
    log.append(t)
    (back,) = list(TrajectoryLog(tmp_path).recover())
    assert same(t, back) and back.lstm_states.shape == (0, 2, 0)


def test_a_torn_final_record_is_dropped_and_earlier_ones_survive(tmp_path):
    log = TrajectoryLog(tmp_path)
    for t in trajs(5):
        log.append(t)
    path = next(tmp_path.glob("log-*.arrow"))
    data = path.read_bytes()
    path.write_bytes(data[:-50])  # a crash in the middle of writing the last record
    back = list(TrajectoryLog(tmp_path).recover())
    assert [t.uid for t in back] == [1000, 1001, 1002, 1003]


def test_appends_after_recovery_go_to_a_new_segment(tmp_path):
    log = TrajectoryLog(tmp_path)
    for t in trajs(3):
        log.append(t)
    log2 = TrajectoryLog(tmp_path)
    assert len(list(log2.recover())) == 3
    log2.append(trajs(4)[3])
    assert len(list(tmp_path.glob("log-*.arrow"))) == 2
    assert [t.uid for t in TrajectoryLog(tmp_path).recover()] == [1000, 1001, 1002, 1003]


def test_compaction_snapshots_the_ring_and_deletes_covered_segments(tmp_path):
    log = TrajectoryLog(tmp_path)
    written = trajs(10)
    for t in written:
        log.append(t)
    ring = written[4:]  # the ring evicted the first four
    log.compact(ring, inserted=10)
    log.append(trajs(11)[10])
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["log-000001.arrow", "snapshot-000001.arrow"]
    reopened = TrajectoryLog(tmp_path)
    back = list(reopened.recover())
    assert [t.uid for t in back] == [t.uid for t in ring] + [1010]
    assert reopened.inserted_before == 10 and reopened.recovered_from_log == 1  # 11 inserts in all
