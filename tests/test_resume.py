"""Stop + resume continues from the last checkpoint and the replay log and reproduces the counters of an
uninterrupted run exactly (on a config whose checkpoints fall on episode boundaries)."""

import json
import subprocess
import sys

import pytest
from helpers import TINY_MODEL

from sami_ray.config import load_config
from sami_ray.replay.replay_files import PIN_FILE

DETERMINISTIC = [
    "env.family=Pendulum",
    "env.eval_splits=[]",
    "algo.method=satesac",
    "algo.learning_starts=400",
    "algo.train_every=100",
    "algo.gradient_steps=8",
    *TINY_MODEL,
    "contrast.window=16",
    "runtime.num_workers=1",
    "runtime.envs_per_worker=2",
    "runtime.chunk_steps=400",  # one whole 200-step episode per env per chunk
    "log.progress=false",
]
KEYS = ("env_steps", "episodes", "updates", "version", "acknowledged")


@pytest.mark.timeout(400)
def test_stop_and_resume_reproduces_the_uninterrupted_counters(ray_session, tmp_path):
    from sami_ray.rundir import RunDir
    from sami_ray.runtime.driver import run

    full = run(
        load_config(None, DETERMINISTIC + ["algo.total_env_steps=2400", f"log.root={tmp_path}", "log.name=full"]),
        eval_episodes=0,
    )
    half = run(
        load_config(None, DETERMINISTIC + ["algo.total_env_steps=1200", f"log.root={tmp_path}", "log.name=split"]),
        eval_episodes=0,
    )
    # a status first: a run that ended otherwise (a fault, a test timeout caught as one) says how
    assert (full["status"], half["status"]) == ("completed", "completed")
    assert half["counters"]["env_steps"] == 1200
    cfg = RunDir.load_config(tmp_path / "split", ["algo.total_env_steps=2400"])
    resumed = run(cfg, resume=tmp_path / "split", eval_episodes=0)
    assert resumed["status"] == "completed"
    for key in KEYS:
        assert resumed["counters"][key] == full["counters"][key], key
    assert resumed["replay"]["trajectories"] == full["replay"]["trajectories"] == 2400 // 200
    assert resumed["replay"]["recovered"] == 1200 // 200  # the first half came back from the Arrow log
    assert resumed["delivery"]["lost_acknowledged"] == 0
    pin = json.loads((tmp_path / "split" / "replay" / PIN_FILE).read_text())  # the final checkpoint's
    assert pin["inserted"] == resumed["counters"]["replay_position"] == 2400 // 200


def test_resume_of_a_missing_run_is_a_clear_error(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "sami_ray.cli", "train", "--resume", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and "not a run directory" in out.stderr


def _logged_beyond_checkpoint(run_dir) -> bool:
    """A checkpoint exists and the replay log holds a trajectory acknowledged after it."""
    import shutil
    import tempfile

    from sami_ray.checkpoint import list_checkpoints
    from sami_ray.replay.replay_files import TrajectoryLog

    found = list_checkpoints(run_dir)
    if not found or not (run_dir / "replay").is_dir():
        return False
    position = json.loads((found[-1] / "counters.json").read_text())["replay_position"]
    with tempfile.TemporaryDirectory() as tmp:  # a copy: opening a log removes its unfinished snapshots
        try:
            shutil.copytree(run_dir / "replay", f"{tmp}/replay")
        except (shutil.Error, FileNotFoundError):  # a file the running replay deleted while it was copied
            return False
        return any(seq >= position for seq, _ in TrajectoryLog(f"{tmp}/replay").recover())


@pytest.mark.timeout(400)
def test_resume_after_kill_9_of_the_process_group_keeps_only_what_the_checkpoint_covers(ray_session, tmp_path):
    """The rule: a checkpoint records the replay's log position; a resume cuts the replay back to it, so
    the trajectories acknowledged after the checkpoint are dropped and their env steps collected again."""
    import os
    import signal

    from helpers import wait_for

    from sami_ray.rundir import RunDir
    from sami_ray.runtime.driver import run

    overrides = DETERMINISTIC + [
        "algo.total_env_steps=4000",
        "log.checkpoint_every=800",
        f"log.root={tmp_path}",
        "log.name=killed",
    ]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sami_ray.cli",
            "train",
            *sum((["--set", o] for o in overrides), []),
            "--eval-episodes",
            "0",
        ],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    run_dir = tmp_path / "killed"
    wait_for(
        lambda: _logged_beyond_checkpoint(run_dir), 240, proc, "a replay log beyond the first checkpoint", poll=0.2
    )
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(30)
    assert not (run_dir / "summary.json").exists()
    resumed = run(RunDir.load_config(run_dir), resume=run_dir, eval_episodes=0)
    c, r = resumed["counters"], resumed["replay"]
    assert resumed["status"] == "completed" and resumed["resume"]["replay_dropped_after_checkpoint"] > 0
    assert r["inserted_total"] == c["acknowledged"] == c["episodes"] == 4000 // 200  # nothing twice
    assert r["trajectories"] == 4000 // 200 and c["env_steps"] == 4000
    assert c["updates"] == ((4000 - 400) // 100 + 1) * 8


@pytest.mark.timeout(300)
def test_a_resume_whose_replay_lost_what_the_checkpoint_covers_learns_from_new_episodes(tmp_path, caplog):
    """A replay directory holding none of the trajectories its checkpoint covers (written before
    checkpoints pinned their replay files, or deleted) while the learner owes updates: the resumed run
    collects new episodes and learns from them instead of waiting for the lost ones."""
    import shutil

    from sami_ray.checkpoint import list_checkpoints
    from sami_ray.rundir import RunDir
    from sami_ray.runtime.driver import run

    base = DETERMINISTIC + ["runtime.backend=inprocess", f"log.root={tmp_path}", "log.name=emptied"]
    first = run(load_config(None, base + ["algo.total_env_steps=1200"]), eval_episodes=0)
    assert first["status"] == "completed"
    run_dir = tmp_path / "emptied"
    shutil.rmtree(run_dir / "replay")
    counters = list_checkpoints(run_dir)[-1] / "counters.json"
    saved = json.loads(counters.read_text())
    assert saved["acknowledged"] == 1200 // 200 and saved["updates"] == ((1200 - 400) // 100 + 1) * 8
    saved["updates"] -= 16  # as a checkpoint taken while the learner owed more than one chunk's updates
    counters.write_text(json.dumps(saved))
    cfg = RunDir.load_config(run_dir, ["algo.total_env_steps=2400"])
    with caplog.at_level("WARNING", logger="sami_ray"):
        resumed = run(cfg, resume=run_dir, eval_episodes=0)
    assert resumed["status"] == "completed" and "holds none of the 6 trajectories" in caplog.text
    c = resumed["counters"]
    assert c["env_steps"] == 2400 and c["updates"] == ((2400 - 400) // 100 + 1) * 8
    assert resumed["replay"]["trajectories"] == (2400 - 1200) // 200
