"""A real head on loopback: a sweep submitted as a Ray job (its results outlive the head's temp dir),
`sami-ray submit` (and `sami-ray fetch`), `train --address auto`, what the head listens on, and `ray stop`.
The README's commands, on free ports."""

import json
import shutil
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import pandas as pd
import pytest
from helpers import wait_for
from listening import check_against_readme, listening
from ray_head import ROOT, LoopbackHead, can_unshare, loopback_head  # noqa: F401  (fixture)

from sami_ray.runtime.jobs import upload_excludes

pytestmark = pytest.mark.timeout(400)
TRIAL_FILES = ("config.yaml", "tasks.yaml", "train.log", "summary.json", "tb", "checkpoints", "replay")
NESTED = ("ReplayActor", "LearnerActor", "RolloutWorker")


def _ray(head, *args, timeout=900) -> subprocess.CompletedProcess:
    return subprocess.run(["ray", *args], env=head.env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _nested_actor_groups(head) -> dict[str, set]:
    """run name -> placement group ids of that run's replay, learner and workers (from Ray's state API)."""
    from ray.util.state import list_actors

    groups: dict[str, set] = {}
    for actor in list_actors(address=head.address, filters=[("state", "=", "DEAD")], detail=True, limit=1000):
        if actor.class_name in NESTED and actor.name.startswith("sami-ray/"):
            groups.setdefault(actor.name.split("/")[1], set()).add(actor.placement_group_id)
    return groups


def _submit_sweep(head, results: Path, storage: Path) -> subprocess.CompletedProcess:
    """The README's smoke sweep as a job, with the default (relative) log.root, $SAMI_RAY_RESULTS set
    for the job, and a local directory as the "shared" log.storage."""
    # the excludes `sami-ray submit` gives (every virtual environment, whatever its name), so that the
    # upload stays under Ray's limit wherever this checkout keeps one
    env_vars = json.dumps({"env_vars": {"SAMI_RAY_RESULTS": str(results)}, "excludes": upload_excludes(ROOT)})
    sweep = [
        "sami-ray",
        "sweep",
        "--config",
        "configs/quickstart.yaml",
        "--grid",
        "configs/sweeps/smoke.yaml",
        "--set",
        f"log.storage=file://{storage}",
    ]
    return _ray(
        head,
        "job",
        "submit",
        "--address",
        head.address,
        "--submission-id",
        "smoke-sweep",
        "--working-dir",
        ".",
        "--runtime-env-json",
        env_vars,
        "--",
        *sweep,
    )


def _check_kept(stored: Path, run_dirs: Path) -> None:
    index = pd.read_parquet(stored / "index.parquet")
    assert list(index["status"]) == ["TERMINATED"] * 2 and sorted(index["seed"]) == [100, 101]
    assert index[["eval_train", "eval_extreme"]].notna().all().all()
    for run in (Path(r).name for r in index["run_dir"]):
        assert all((run_dirs / run / f).exists() for f in TRIAL_FILES), sorted(p.name for p in run_dirs.iterdir())
        kept = stored / "trials" / run
        assert json.loads((kept / "summary.json").read_text())["status"] == "completed"
        assert (kept / "config.yaml").is_file() and list(kept.glob("eval/ckpt-*/per_split.json")), list(kept.iterdir())
    tune_trials = [d for d in stored.iterdir() if d.name.startswith("train_trial")]
    assert len(tune_trials) == 2 and all(list(d.glob("checkpoint_*/learner.pt")) for d in tune_trials)


@pytest.mark.timeout(900)  # ~50 s idle; several times that beside a CPU burner
def test_a_sweep_submitted_as_a_ray_job_keeps_its_results(tmp_path):
    """Every result is where the job said, after `ray stop` and the deletion of the head's temp dir
    (which held the job's copy of the working directory)."""
    if not can_unshare():
        pytest.skip("needs unprivileged `unshare` (user and PID namespaces) to stop only this test's head")
    head = LoopbackHead()
    try:
        done = _submit_sweep(head, tmp_path / "results", tmp_path / "shared")
        from ray.job_submission import JobStatus, JobSubmissionClient

        info = JobSubmissionClient(head.address).get_job_info("smoke-sweep")
        logs = _ray(head, "job", "logs", "--address", head.address, "smoke-sweep").stdout
        assert info.status == JobStatus.SUCCEEDED, f"{info.message}\n{logs[-3000:]}\n{done.stderr[-2000:]}"
        assert f"sami-ray: experiment results: file://{tmp_path}/shared/smoke" in logs, logs[-3000:]
        assert f"sami-ray: run directories: {tmp_path}/results/runs/smoke/trials (job smoke-sweep)" in logs
        # each trial's replay, learner and worker ran in one placement group, its own
        groups = _nested_actor_groups(head)
        assert len(groups) == 2 and all(len(g) == 1 and None not in g for g in groups.values())
        assert len(set.union(*groups.values())) == 2
        fetched = subprocess.run(
            [
                sys.executable,
                "-m",
                "sami_ray.cli",
                "fetch",
                "smoke-sweep",
                "--address",
                head.address,
                "--to",
                str(tmp_path / "fetched"),
            ],
            env=head.env,
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert fetched.returncode == 0, fetched.stderr
        assert list(head.temp_dir.glob("session_*/runtime_resources/working_dir_files/_ray_pkg_*"))
        assert head.stop()["left"] == []
        shutil.rmtree(head.temp_dir)
        _check_kept(tmp_path / "shared" / "smoke", tmp_path / "results" / "runs" / "smoke" / "trials")
        fetched_files = {str(p.relative_to(tmp_path / "fetched")) for p in (tmp_path / "fetched").rglob("*")}
        assert "index.parquet" in fetched_files and not any("checkpoint" in f for f in fetched_files)
        assert len([f for f in fetched_files if f.endswith("/summary.json")]) == 2, sorted(fetched_files)
    finally:
        head.cleanup()


def test_submit_reports_the_job_status(loopback_head):
    head = loopback_head
    base = [
        sys.executable,
        "-m",
        "sami_ray.cli",
        "submit",
        "--address",
        head.address,
        "--no-requirements",
        "--entrypoint-num-cpus",
        "0.1",
        "--",
    ]
    # the task ids work in the job's own process after `import sami_ray` only (the gymnasium convention)
    ok = subprocess.run(
        base
        + [
            "python",
            "-c",
            "import gymnasium; gymnasium.make('sami_ray:sami/Pendulum-v0').reset(seed=0); print('made')",
        ],
        env=head.env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert ok.returncode == 0 and "submission id: raysubmit_" in ok.stdout and "made" in ok.stdout, ok.stdout
    failed = subprocess.run(
        base + ["python", "-c", "raise SystemExit(4)"],
        env=head.env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert failed.returncode == 1 and "FAILED" in failed.stdout
    # the README's `ray job stop` of a running job: `sami-ray submit`, following it, exits 3
    stopped = subprocess.Popen(
        base[:-1]
        + [
            "--submission-id",
            "stop-me",
            "--",
            "python",
            "-c",
            "import time; print('started', flush=True); time.sleep(300)",
        ],
        env=head.env,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    wait_for(
        lambda: "RUNNING" in _ray(head, "job", "status", "--address", head.address, "stop-me").stdout,
        120,
        stopped,
        "job stop-me RUNNING",
        poll=1,
    )
    assert _ray(head, "job", "stop", "--address", head.address, "stop-me").returncode == 0
    out, _ = stopped.communicate(timeout=120)
    assert stopped.returncode == 3 and "STOPPED" in out, out


def test_train_joins_a_running_head_with_address_auto(loopback_head, tmp_path):
    head = loopback_head
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sami_ray.cli",
            "train",
            "--config",
            "configs/quickstart.yaml",
            "--address",
            "auto",
            "--eval-episodes",
            "0",
            "--set",
            "algo.total_env_steps=400",
            "--set",
            "algo.learning_starts=200",
            "--set",
            "sac.hidden=[16,16]",
            "--set",
            "encoder.hidden=8",
            "--set",
            "contrast.k=4",
            "--set",
            "log.progress=false",
            "--set",
            f"log.root={tmp_path}",
            "--set",
            "log.name=joined",
        ],
        env=head.env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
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


def test_a_family_from_outside_the_package_trains_as_a_ray_job(loopback_head, tmp_path):
    """The example family's module reaches the job's driver and every actor as the job's working
    directory (docs/extending.md): `sami-ray submit --working-dir` of its folder, nothing installed."""
    from test_custom_families import EXAMPLE, TINY

    head = loopback_head
    work = tmp_path / "custom_family"
    shutil.copytree(EXAMPLE, work, ignore=shutil.ignore_patterns("runs", "report", "__pycache__"))
    sets = [a for item in [*TINY, f"log.root={tmp_path / 'runs'}"] for a in ("--set", item)]
    submitted = subprocess.run(
        [sys.executable, "-m", "sami_ray.cli", "submit", "--address", head.address, "--working-dir", str(work)]
        + ["--no-requirements", "--submission-id", "outside-family", "--"]
        + ["sami-ray", "train", "--config", "config.yaml", "--address", "auto", *sets],
        env=head.env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=360,
    )
    logs = _ray(head, "job", "logs", "--address", head.address, "outside-family").stdout
    assert submitted.returncode == 0, f"{submitted.stderr[-2000:]}\n{logs[-3000:]}"
    summary = json.loads((tmp_path / "runs" / "mountaincar-satesac" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["counters"]["episodes"] >= 1
    assert set(summary["eval"]) == {"train", "moderate", "extreme"}  # the evaluation actors made its envs too
    assert (
        "family: mountain_car_family:make_family"
        in (tmp_path / "runs" / "mountaincar-satesac" / "config.yaml").read_text()
    )


# Last in this file: it stops the module's head, which every test above shares.
def test_ray_stop_leaves_nothing_behind(loopback_head):
    result = loopback_head.stop()
    assert result["left"] == [], result["left"]
    # the next in-process Ray starts cleanly, though `ray start --temp-dir` left its address file
    assert result["next_init_rc"] == 0, result["next_init_log"][-2000:]
