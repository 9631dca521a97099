"""A real head on loopback: a sweep submitted as a Ray job, `cluster/submit.py`, `train --address auto`,
what the head listens on, and `ray stop`. The README's commands, on free ports."""
import json
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pandas as pd
import pytest

from listening import check_against_readme, listening
from ray_head import ROOT, loopback_head  # noqa: F401  (fixture)

pytestmark = pytest.mark.timeout(400)
TRIAL_FILES = ("config.yaml", "tasks.yaml", "train.log", "summary.json", "tb", "checkpoints", "replay")
NESTED = ("ReplayActor", "LearnerActor", "RolloutWorker")


def _ray(head, *args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run(["ray", *args], env=head.env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _nested_actor_groups(head) -> dict[str, set]:
    """run name -> placement group ids of that run's replay, learner and workers (from Ray's state API)."""
    from ray.util.state import list_actors

    groups: dict[str, set] = {}
    for actor in list_actors(address=head.address, filters=[("state", "=", "DEAD")], detail=True, limit=1000):
        if actor.class_name in NESTED and actor.name.startswith("sami-ray/"):
            groups.setdefault(actor.name.split("/")[1], set()).add(actor.placement_group_id)
    return groups


def test_a_sweep_submitted_as_a_ray_job(loopback_head, tmp_path):
    head = loopback_head
    sweep = ["sami-ray", "sweep", "--config", "configs/quickstart.yaml", "--grid", "configs/sweeps/smoke.yaml",
             "--set", f"log.root={tmp_path}"]
    done = _ray(head, "job", "submit", "--address", head.address, "--submission-id", "smoke-sweep",
                "--working-dir", ".", "--", *sweep)
    assert "smoke-sweep" in done.stdout, done.stdout[-3000:] + done.stderr[-3000:]
    from ray.job_submission import JobStatus, JobSubmissionClient
    assert JobSubmissionClient(head.address).get_job_status("smoke-sweep") == JobStatus.SUCCEEDED, done.stdout[-3000:]
    index = pd.read_parquet(tmp_path / "smoke" / "index.parquet")
    assert list(index["status"]) == ["TERMINATED"] * 2 and sorted(index["seed"]) == [100, 101]
    assert index[["eval_train", "eval_extreme"]].notna().all().all()
    for run_dir in index["run_dir"]:
        assert all((tmp_path / "smoke" / "trials" / run_dir.split("/")[-1] / f).exists() for f in TRIAL_FILES)
        assert json.loads((tmp_path / "smoke" / "trials" / run_dir.split("/")[-1] / "summary.json")
                          .read_text())["status"] == "completed"
    # each trial's replay, learner and worker ran in one placement group, its own
    groups = _nested_actor_groups(head)
    assert len(groups) == 2 and all(len(g) == 1 and None not in g for g in groups.values())
    assert len(set.union(*groups.values())) == 2
    assert "logs" in _ray(head, "job", "--help").stdout and _ray(head, "job", "logs", "--address", head.address,
                                                                  "smoke-sweep").returncode == 0


def test_submit_py_reports_the_job_status(loopback_head):
    head = loopback_head
    base = [sys.executable, "cluster/submit.py", "--address", head.address, "--no-requirements",
            "--entrypoint-num-cpus", "0.1", "--"]
    # the task ids work in the job's own process after `import sami_ray` only (the gymnasium convention)
    ok = subprocess.run(base + ["python", "-c", "import gymnasium; gymnasium.make('sami_ray:sami/Pendulum-v0')"
                                ".reset(seed=0); print('made')"],
                        env=head.env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0 and "submission id: raysubmit_" in ok.stdout and "made" in ok.stdout, ok.stdout
    failed = subprocess.run(base + ["python", "-c", "raise SystemExit(4)"], env=head.env, cwd=ROOT,
                            capture_output=True, text=True, timeout=300)
    assert failed.returncode == 1 and "FAILED" in failed.stdout
    # the README's `ray job stop` of a running job: submit.py, following it, exits 3
    stopped = subprocess.Popen(base[:-1] + ["--submission-id", "stop-me", "--", "python", "-c",
                                            "import time; print('started', flush=True); time.sleep(300)"],
                               env=head.env, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while "RUNNING" not in _ray(head, "job", "status", "--address", head.address, "stop-me").stdout:
        assert time.monotonic() < deadline and stopped.poll() is None
        time.sleep(1)
    assert _ray(head, "job", "stop", "--address", head.address, "stop-me").returncode == 0
    out, _ = stopped.communicate(timeout=120)
    assert stopped.returncode == 3 and "STOPPED" in out, out


def test_train_joins_a_running_head_with_address_auto(loopback_head, tmp_path):
    head = loopback_head
    done = subprocess.run(
        [sys.executable, "-m", "sami_ray.cli", "train", "--config", "configs/quickstart.yaml", "--address", "auto",
         "--eval-episodes", "0", "--set", "algo.total_env_steps=400", "--set", "algo.learning_starts=200",
         "--set", "sac.hidden=[16,16]", "--set", "encoder.hidden=8", "--set", "contrast.k=4",
         "--set", "log.progress=false", "--set", f"log.root={tmp_path}", "--set", "log.name=joined"],
        env=head.env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Connecting to existing Ray cluster" in done.stderr
    assert json.loads((tmp_path / "joined" / "summary.json").read_text())["status"] == "completed"


def test_the_head_listens_where_the_readme_says_and_asks_for_the_token(loopback_head):
    head = loopback_head
    seen = listening(head.pids(), head.ports["dashboard"])
    assert ("dashboard", "loopback") in seen and ("gcs_server", "all") in seen
    assert check_against_readme(seen, "head command") == []
    with pytest.raises(urllib.error.HTTPError) as err:  # the Jobs API without Ray's token
        urllib.request.urlopen(f"{head.address}/api/jobs/", timeout=10)
    assert err.value.code in (401, 403)


def test_ray_stop_leaves_nothing_behind(loopback_head):
    result = loopback_head.stop()
    assert result["left"] == [], result["left"]
    # the next in-process Ray starts cleanly, though `ray start --temp-dir` left its address file
    assert result["next_init_rc"] == 0, result["next_init_log"][-2000:]
