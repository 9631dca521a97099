"""Fault injection on real Ray actors and real MuJoCo: every run completes and loses no acknowledged
trajectory. Counters come from the driver (acknowledged uids) and from the replay's Arrow log (which
survives the replay's own restarts)."""

import threading
import time
from pathlib import Path

import pytest
import ray
from helpers import poison_critic

from sami_ray.config import load_config
from sami_ray.replay.replay_files import PIN_FILE

TINY = [
    "env.family=HalfCheetah",
    "env.max_episode_steps=50",
    "env.eval_splits=[]",
    "algo.method=tesac",
    "algo.learning_starts=200",
    "algo.train_every=50",
    "algo.gradient_steps=4",
    "sac.hidden=[16,16]",
    "encoder.hidden=8",
    "replay.batch_trajectories=4",
    "replay.window=16",
    "replay.burn_in=16",
    "replay.capacity_per_task=1000",
    "runtime.envs_per_worker=2",
    "runtime.chunk_steps=100",
    "log.progress=false",
]


def tiny(tmp_path, name, steps=3000, workers=2, extra=()):
    return load_config(
        None,
        TINY
        + [
            f"algo.total_env_steps={steps}",
            f"runtime.num_workers={workers}",
            f"log.root={tmp_path}",
            f"log.name={name}",
            *extra,
        ],
    )


class Killer(threading.Thread):
    """Kills the named actor once ``ready()`` holds (polled from this side thread, for up to ``timeout``
    seconds). ``check()`` after the run fails with what it saw if the kill never happened."""

    def __init__(self, actor_name: str, ready, no_restart: bool, timeout: float):
        super().__init__(daemon=True)
        self.actor_name, self.ready, self.no_restart, self.timeout = actor_name, ready, no_restart, timeout
        self.killed, self.done, self.last_error, self.polls = False, False, "", 0

    def run(self) -> None:
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline and not self.done:
            self.polls += 1
            try:
                if self.ready():
                    ray.kill(ray.get_actor(self.actor_name), no_restart=self.no_restart)
                    self.killed = True
                    return
            except (ValueError, ray.exceptions.RayError) as e:  # not created yet, or busy starting up
                self.last_error = f"{type(e).__name__}: {e}"[:300]
            time.sleep(0.2)

    def check(self) -> None:
        self.done = True
        self.join(5)
        assert self.killed, (
            f"{self.actor_name} was never killed: its trigger did not hold in {self.polls} "
            f"polls over the run (last error: {self.last_error or 'none'})"
        )


def kill_when(actor_name: str, ready, no_restart: bool = False, timeout: float = 600.0) -> Killer:
    killer = Killer(actor_name, ready, no_restart, timeout)
    killer.start()
    return killer


def replay_inserted(run_name: str):
    def ready():
        stats = ray.get(ray.get_actor(f"sami-ray/{run_name}/replay").stats.remote(), timeout=10)
        return stats["inserted_total"] >= 10

    return ready


def replay_logged(run_dir: Path):
    """The replay has logged its first trajectory (read from disk: a busy replay answers calls late,
    possibly after sampling has ended and a killed worker would get no further call)."""

    def ready():
        try:
            return any(p.stat().st_size > 0 for p in (run_dir / "replay").glob("log-*.arrow"))
        except FileNotFoundError:  # a segment deleted by a compaction between listing and stat
            return False

    return ready


def assert_complete_and_lossless(summary, steps):
    c, d = summary["counters"], summary["delivery"]
    assert summary["status"] == "completed"
    assert c["env_steps"] >= steps
    assert c["updates"] > 0 and c["updates"] == c["version"]
    assert d["evicted"] == 0
    assert d["acknowledged"] > 0
    assert d["lost_acknowledged"] == 0, d
    return c, d


def run_cfg(cfg):
    from sami_ray.runtime.driver import run

    return run(cfg, eval_episodes=0)


@pytest.mark.timeout(900)
def test_env_crashes_in_step_cost_only_their_episodes(ray_session, tmp_path):
    cfg = tiny(tmp_path, "envcrash", extra=["env.crash_probability=0.01", "env.crash_workers=[0]"])
    c, d = assert_complete_and_lossless(run_cfg(cfg), 3000)
    assert c["env_crashes"] > 0
    assert c["worker_failures"] == 0
    # a crash costs its in-flight episode and nothing more: of the 3000 / 50 episodes a fault-free run
    # makes, at most one per crash (plus the 4 envs' episodes in flight at the end) is missing
    assert 3000 // 50 - c["env_crashes"] - 4 <= d["produced"] < 3000 // 50


@pytest.mark.timeout(900)
def test_killed_rollout_worker_restarts_and_the_run_goes_on(ray_session, tmp_path):
    killer = kill_when("sami-ray/wkill/worker-1", replay_logged(tmp_path / "wkill"))
    c, _ = assert_complete_and_lossless(run_cfg(tiny(tmp_path, "wkill")), 3000)
    killer.check()
    assert c["worker_failures"] >= 1
    # the other worker kept sampling with new weights while this one restarted (whether the restarted
    # one gets a chunk before the run ends depends on timing; its resync is tested in test_rollout.py)
    assert max(c["worker_versions"]) > 0


@pytest.mark.timeout(900)
def test_killed_replay_reloads_its_log_and_loses_nothing(ray_session, tmp_path):
    killer = kill_when("sami-ray/rkill/replay", replay_inserted("rkill"))
    # snapshots every 7 inserts: recovery goes through a snapshot plus the log after it
    summary = run_cfg(tiny(tmp_path, "rkill", extra=["replay.snapshot_every=7"]))
    killer.check()
    _, d = assert_complete_and_lossless(summary, 3000)
    assert d["recovered_on_restart"] >= 10  # the restarted replay read its Arrow log back
    assert summary["replay"]["inserted_total"] == d["stored"]
    files = sorted(p.name for p in (tmp_path / "rkill" / "replay").iterdir())
    assert PIN_FILE in files  # the final checkpoint's position
    files.remove(PIN_FILE)
    assert all(f.endswith(".arrow") for f in files), files  # the run's end left no unfinished snapshot
    assert 1 <= sum(f.startswith("snapshot-") for f in files) <= 2  # two generations of snapshots...
    assert sum(f.startswith("log-") for f in files) <= 4  # ...and the logs from the older one


@pytest.mark.timeout(900)
def test_killed_learner_reloads_its_checkpoint(ray_session, tmp_path):
    import json

    import torch

    from sami_ray.runtime.actor_logic import weights_digest

    def checkpoint_written():
        return any((tmp_path / "lkill" / "checkpoints").glob("ckpt-*"))

    killer = kill_when("sami-ray/lkill/learner", checkpoint_written)
    cfg = tiny(tmp_path, "lkill", steps=4000, extra=["log.checkpoint_every=1000", "log.keep_checkpoints=10"])
    c, _ = assert_complete_and_lossless(run_cfg(cfg), 4000)
    killer.check()
    assert c["learner_restarts"] >= 1
    # the restarted learner loaded a checkpoint (not random weights): its counters and weights as loaded
    # are that checkpoint's
    restored = c["learner_restored"]
    assert restored["from"] and restored["from"].startswith(str(tmp_path / "lkill" / "checkpoints"))
    saved = torch.load(restored["from"] + "/learner.pt", weights_only=True)
    assert restored["digest"] == weights_digest(saved["actor"])
    assert restored["updates"] == json.loads((Path(restored["from"]) / "counters.json").read_text())["updates"] > 0
    # the restarted learner caught up with the schedule: every due update was made
    assert c["updates"] == ((c["env_steps"] - 200) // 50 + 1) * 4


@pytest.mark.timeout(900)
def test_non_finite_updates_stop_the_run_with_the_last_good_weights(ray_session, tmp_path):
    import torch

    from sami_ray.rundir import RunDir
    from sami_ray.runtime.driver import run

    first = run_cfg(tiny(tmp_path, "nan", steps=600, workers=1))
    run_dir = tmp_path / "nan"
    state = poison_critic(run_dir)
    cfg = RunDir.load_config(run_dir, ["algo.total_env_steps=3000", "runtime.max_consecutive_skips=5"])
    summary = run(cfg, resume=run_dir, eval_episodes=0)
    assert summary["status"].startswith("stopped:") and "NaN/Inf" in summary["status"], summary["status"]
    assert summary["counters"]["updates"] == first["counters"]["updates"]  # no update was applied
    final = torch.load(summary["checkpoint"] + "/learner.pt", weights_only=True)
    for k, v in final["actor"].items():
        assert torch.equal(v, state["actor"][k]), k  # the weights are untouched


@pytest.mark.timeout(900)
def test_a_full_disk_under_the_replay_log_ends_the_run_as_failed_and_loses_nothing(ray_session, tmp_path):
    """The replay log on a 192 KiB tmpfs: the append that fills it raises ENOSPC inside the replay actor.
    The run ends as failed (one line) with a final checkpoint; every acknowledged trajectory is logged."""
    import shutil
    import subprocess

    from sami_ray.replay.replay_files import TrajectoryLog

    small = tmp_path / "small"
    small.mkdir()
    if (
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=192k", "tmpfs", str(small)], capture_output=True).returncode
        != 0
    ):
        pytest.skip("mounting a tmpfs needs root")
    try:
        (tmp_path / "full").mkdir()
        (tmp_path / "full" / "replay").symlink_to(small)
        summary = run_cfg(tiny(tmp_path, "full", steps=6000, workers=1))
        shutil.copytree(small, tmp_path / "copy")
    finally:
        subprocess.run(["umount", "--lazy", str(small)], check=True)  # the killed replay may still hold it
    status = summary["status"]
    assert status.startswith("failed: OSError") and "No space left on device" in status, status
    assert "\n" not in status and summary["checkpoint"]
    logged = list(TrajectoryLog(tmp_path / "copy").recover())
    assert 0 < summary["counters"]["acknowledged"] <= len(logged)
    assert summary["delivery"]["lost_acknowledged"] == 0
