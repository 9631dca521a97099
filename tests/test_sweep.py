"""`sami-ray sweep`: every trial checked before Ray starts; an interrupted sweep continues where it stopped,
and an errored trial resumes from its checkpoint; each trial's nested actors live in that trial's placement
group."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from helpers import as_foreground_job, wait_for

from sami_ray.cli import main

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "sweeps" / "smoke.yaml"
QUICKSTART = ROOT / "configs" / "quickstart.yaml"


def _grid_file(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load(SMOKE.read_text())
    data.update(changes)
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_one_bad_value_in_the_grid_stops_everything_before_it_starts(tmp_path, capsys, monkeypatch):
    from sami_ray.runtime import sweep

    started = []
    monkeypatch.setattr(sweep, "init_ray", started.append)  # Ray is the first thing a sweep starts
    grid = _grid_file(tmp_path, grid={"algo.seed": [100, 101], "algo.method": ["satesac", "bogus"]})
    code = main(["sweep", "--config", str(QUICKSTART), "--grid", str(grid), "--set", f"log.root={tmp_path}/out"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "algo.method='bogus'" in err and "satesac" in err
    assert not (tmp_path / "out").exists() and started == []


def test_a_split_missing_from_the_task_sets_is_a_config_error(tmp_path, capsys):
    grid = _grid_file(tmp_path, grid={"env.eval_splits": [["extreme"], ["nowhere"]]})
    assert main(["sweep", "--config", str(QUICKSTART), "--grid", str(grid), "--set", f"log.root={tmp_path}/out"]) == 2
    assert "'nowhere'" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_search_file_errors_are_one_line(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"space": {"contrast.weight_coef": {"loguniform": [0.0, 1.0]}}}))
    assert main(["tune", "--config", str(QUICKSTART), "--search", str(path)]) == 2
    assert "low > 0" in capsys.readouterr().err
    path.write_text(yaml.safe_dump({"space": {"contrast.temperature": {"choice": [0.1, -1.0]}}}))
    assert main(["tune", "--config", str(QUICKSTART), "--search", str(path)]) == 2
    assert "contrast.temperature=-1.0" in capsys.readouterr().err
    path.write_text(
        yaml.safe_dump({"space": {"contrast.k": {"choice": [4]}}, "scheduler": {"type": "asha", "max_T": 3}})
    )
    assert main(["tune", "--config", str(QUICKSTART), "--search", str(path)]) == 2
    assert "scheduler.max_T is not an option of the asha scheduler" in capsys.readouterr().err


def _sweep_cmd(grid: Path, root: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "sami_ray.cli",
        "sweep",
        "--config",
        str(QUICKSTART),
        "--grid",
        str(grid),
        "--name",
        "sweep",
        "--set",
        f"log.root={root}",
    ]


def _trial_dirs(root: Path) -> list[Path]:
    return sorted((root / "sweep" / "trials").glob("pendulum-*"))


def test_a_cuda_learner_needs_a_gpu_in_its_bundle(tmp_path, capsys):
    grid = _grid_file(tmp_path, grid={"algo.seed": [100]})  # the smoke file's learner bundle: {CPU: 0.3}
    assert (
        main(
            [
                "sweep",
                "--config",
                str(QUICKSTART),
                "--grid",
                str(grid),
                "--set",
                "runtime.device=cuda",
                "--set",
                f"log.root={tmp_path}/out",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "runtime.device=cuda" in err[0] and "resources.learner" in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.timeout(300)
def test_a_trial_learner_runs_with_the_resource_its_bundle_reserved(tmp_path):
    """On a Ray whose node declares a custom `learner` resource (as cluster/aws.yaml's GPU node type
    does), a trial whose learner asks for it (runtime.learner_resources) runs: the trial process itself
    holds none of it, its learner's bundle does. With --json, stdout holds the index's rows alone (Tune's
    progress goes to stderr)."""
    resources = {k: v for k, v in yaml.safe_load(SMOKE.read_text())["resources"].items() if k != "learner"}
    grid = _grid_file(tmp_path, grid={"algo.seed": [100]}, eval_episodes=0, resources=resources)
    root = tmp_path / "runs"
    script = (
        "import sys, ray; from sami_ray.cli import main; "
        "ray.init(num_cpus=2, resources={'learner': 1}, include_dashboard=False); "
        f"sys.exit(main({_sweep_cmd(grid, root)[3:] + ['--set', 'runtime.learner_resources=[learner=1]', '--json']!r}))"
    )
    done = subprocess.run(
        [sys.executable, "-c", script],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=280,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    (run,) = _trial_dirs(root)
    assert json.loads((run / "summary.json").read_text())["status"] == "completed"
    (row,) = json.loads(done.stdout)
    assert row["status"] == "TERMINATED" and row["run_dir"] == str(run) and "Trial status" in done.stderr
    assert yaml.safe_load((run / "config.yaml").read_text())["runtime"]["learner_resources"] == ["learner=1"]


@pytest.mark.timeout(600)
def test_an_interrupted_sweep_continues_without_rerunning_finished_trials(tmp_path):
    """Run one at a time, the grid's third trial does not exist yet when the sweep is stopped during the
    second: the rerun finishes the second from its checkpoint and then creates and runs the third."""
    # long enough that the second trial is still running when the interrupt arrives
    fixed = {**yaml.safe_load(SMOKE.read_text())["set"], "algo.total_env_steps": 1400}
    grid = _grid_file(
        tmp_path, max_concurrent_trials=1, eval_episodes=0, set=fixed, grid={"algo.seed": [100, 101, 102]}
    )
    root, env = tmp_path / "runs", {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        _sweep_cmd(grid, root),
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        preexec_fn=as_foreground_job,
    )
    try:
        # stop it once the first trial has finished and the second has written a checkpoint
        wait_for(
            lambda: (
                len(_trial_dirs(root)) == 2
                and list((_trial_dirs(root)[1] / "checkpoints").glob("ckpt-*"))
                and (_trial_dirs(root)[0] / "summary.json").is_file()
            ),
            420,
            proc,
            "a finished first trial and a checkpoint of the second",
        )
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130  # stopped, not done
    first, second = _trial_dirs(root)  # the third: not created
    assert not (second / "summary.json").exists()
    stopped = pd.read_parquet(root / "sweep" / "index.parquet").sort_values("seed")
    assert list(stopped["status"]) == ["TERMINATED", "STOPPED"], stopped  # Tune holds both as TERMINATED
    before = {p: p.stat().st_mtime_ns for p in first.rglob("*")}
    done = subprocess.run(_sweep_cmd(grid, root), env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert {p: p.stat().st_mtime_ns for p in first.rglob("*")} == before  # the finished trial: untouched
    summary = json.loads((second / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["counters"]["env_steps"] == 1400
    assert summary["learner"]["restored_from"]  # the unfinished trial resumed from its checkpoint
    third = next(d for d in _trial_dirs(root) if d not in (first, second))
    assert json.loads((third / "summary.json").read_text())["status"] == "completed"
    index = pd.read_parquet(root / "sweep" / "index.parquet")
    assert sorted(index["status"]) == ["TERMINATED"] * 3 and sorted(index["seed"]) == [100, 101, 102]
    # Tune holds both trials as done; a run directory without its summary is still not a finished run
    (second / "summary.json").unlink()
    again = subprocess.run(_sweep_cmd(grid, root), env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 1, again.stdout[-2000:] + again.stderr[-2000:]
    assert f"trial ended without a completed run: {second}: no final summary" in again.stdout


def _node_addresses(driver: subprocess.Popen) -> set[str]:
    """The node addresses the raylets among the driver's descendants were started with."""
    import psutil

    found = set()
    for p in psutil.Process(driver.pid).children(recursive=True):
        try:
            found |= {a.split("=", 1)[1] for a in p.cmdline() if a.startswith("--node_ip_address=")}
        except psutil.Error:
            pass
    return found


def _trial_processes(driver: subprocess.Popen, title: str = "ImplicitFunc") -> list:
    """The Tune trial actors (function trainables) of this sweep: descendants of its driver only. Ray
    titles an actor's process ``ray::<class>.<method>`` while it executes a method."""
    import psutil

    found = []
    for p in psutil.Process(driver.pid).children(recursive=True):
        try:
            if title in " ".join(p.cmdline()):
                found.append(p)
        except psutil.Error:
            pass
    return found


def _alive(process) -> bool:
    import psutil

    try:
        return process.is_running() and process.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


@pytest.mark.timeout(600)
def test_an_errored_trial_resumes_from_its_newest_checkpoint_on_a_rerun(tmp_path):
    """The trial's process killed once it has checkpointed (as a lost node takes it): Tune books the trial
    as errored and the sweep exits 1; the same command again resumes it from that checkpoint.

    The kill waits on events, not on the trial's speed: a function trial reports to Tune synchronously
    (after each report it waits until Tune asks for the next result), so with the sweep's own process
    (Tune's controller) paused while the trial computes its first result, the trial saves its first
    checkpoint, reports it and waits, unable to finish, until it is killed."""
    # checkpoints at 600 and 1200 env steps of 1400: the first is never the run's last report
    fixed = {**yaml.safe_load(SMOKE.read_text())["set"], "algo.total_env_steps": 1400, "log.checkpoint_every": 600}
    grid = _grid_file(tmp_path, grid={"algo.seed": [100]}, eval_episodes=0, set=fixed)
    root, env = tmp_path / "runs", {**os.environ, "PYTHONPATH": str(ROOT)}
    output = tmp_path / "first.out"  # a file, not a pipe: nobody reads while the sweep runs
    with output.open("w") as out:
        proc = subprocess.Popen(
            _sweep_cmd(grid, root), env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    paused = False
    try:
        # Tune asked the trial for its first result (the trial process executes ``train``)
        (trial,) = wait_for(
            lambda: _trial_processes(proc, "ImplicitFunc.train"),
            420,
            proc,
            "the trial computing its first result",
            poll=0.05,
            seen=lambda: output.read_text()[-3000:],
        )
        assert _node_addresses(proc) == {"127.0.0.1"}  # the sweep's own Ray listens on loopback, as train's
        os.kill(proc.pid, signal.SIGSTOP)  # Tune's controller only; its Ray (raylet, GCS) and the trial go on
        paused = True
        # the first checkpoint's complete copy in the experiment, written by the trial before it reports
        copied = {"learner.pt", "counters.json", "config.yaml", "metadata.json", "trial.json"}
        wait_for(
            lambda: (
                _alive(trial)
                and any(
                    copied <= {f.name for f in d.iterdir()}
                    for d in (root / "sweep").glob("train_trial_*/checkpoint_000000")
                )
            ),
            420,
            None,
            "Tune's complete copy of the first checkpoint while the trial runs",
            seen=lambda: f"trial alive: {_alive(trial)}\n" + output.read_text()[-3000:],
        )
        trial.kill()
        trial.wait(timeout=60)
        os.kill(proc.pid, signal.SIGCONT)
        paused = False
        proc.wait(timeout=300)
    finally:
        if paused:
            os.kill(proc.pid, signal.SIGCONT)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    first = output.read_text()
    assert proc.returncode == 1 and "1 of 1 trials failed" in first, first[-3000:]
    (run,) = _trial_dirs(root)
    assert not (run / "summary.json").exists()
    (errored,) = pd.read_parquet(root / "sweep" / "index.parquet").to_dict("records")
    assert errored["status"] == "ERROR" and errored["error"] in Path(errored["error_file"]).read_text()
    assert f"{errored['trial_id']}: {errored['error']}" in first and errored["error_file"] in first  # the ending
    done = subprocess.run(_sweep_cmd(grid, root), env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert _trial_dirs(root) == [run]  # the same trial and run directory, not a new one
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["counters"]["env_steps"] == 1400
    assert summary["learner"]["restored_from"]
    (resumed,) = pd.read_parquet(root / "sweep" / "index.parquet").to_dict("records")
    assert resumed["status"] == "TERMINATED" and resumed["error"] == resumed["error_file"] == ""


@pytest.mark.parametrize(
    "name, trials", [("paper-mujoco", 300), ("paper-fetch", 30), ("smoke", 2), ("methods-pendulum", 21)]
)
def test_shipped_grids_validate_every_trial(name, trials, monkeypatch):
    from sami_ray.runtime.experiment import check_all, grid_combinations, read_sweep_file
    from sami_ray.runtime.sweep import load_bases

    monkeypatch.chdir(ROOT)  # base files are named relative to the repository, like --config
    exp = read_sweep_file(ROOT / "configs" / "sweeps" / f"{name}.yaml")
    configs = check_all(load_bases(QUICKSTART, [], exp, None), exp, grid_combinations(exp))
    assert len(configs) == trials
    assert len({(c.env.family, c.algo.method, c.algo.seed) for c in configs}) == trials


def test_shipped_search_file_validates():
    from sami_ray.runtime.experiment import check_all, read_search_file, search_combinations
    from sami_ray.runtime.sweep import load_bases

    exp = read_search_file(ROOT / "configs" / "search" / "contrastive.yaml")
    assert set(exp.axes) == {"contrast.weight_coef", "contrast.temperature", "contrast.k"}
    assert check_all(load_bases(QUICKSTART, [], exp, None), exp, search_combinations(exp))


def test_a_trial_counts_as_finished_only_with_a_completed_run(tmp_path):
    """What the sweep checks after Tune's own status: the final report says ``completed`` and, where
    this machine sees the run directory, so does its summary.json; an errored trial is counted apart,
    and a scheduler that stops trials early (ASHA) ends runs on purpose."""
    from ray.tune import Result

    from sami_ray.runtime.sweep import unfinished_trials

    def run_dir(name: str, status: str | None) -> str:
        path = tmp_path / name
        path.mkdir()
        if status:
            (path / "summary.json").write_text(json.dumps({"status": status}))
        return str(path)

    final = {"final": True, "status": "completed"}
    results = [
        Result({**final, "run_dir": run_dir("done", "completed")}, None, None, "t/done"),
        Result({**final, "run_dir": run_dir("no-summary", None)}, None, None, "t/no-summary"),
        Result({**final, "run_dir": run_dir("stopped", "interrupted")}, None, None, "t/stopped"),
        Result({"final": False, "run_dir": str(tmp_path / "elsewhere")}, None, None, "t/mid-run"),
        Result({**final, "run_dir": str(tmp_path / "on-another-node")}, None, None, "t/remote"),
        Result(None, None, None, "t/never-reported"),
        Result({"final": False}, None, RuntimeError("boom"), "t/errored"),
    ]
    assert unfinished_trials(results, early_stopping=False) == [
        f"{tmp_path / 'no-summary'}: no final summary",
        f"{tmp_path / 'stopped'}: interrupted",
        f"{tmp_path / 'elsewhere'}: no final summary",
        "never-reported: no final summary",
    ]
    assert unfinished_trials(results, early_stopping=True) == []


def test_a_trial_reuses_only_a_completed_run_of_its_own_config(tmp_path):
    from sami_ray.config import load_config, to_yaml
    from sami_ray.runtime.trial import completed_run_like

    def kept(name: str, status: str, *overrides: str) -> Path:
        run = tmp_path / "kept" / name
        run.mkdir(parents=True)
        (run / "config.yaml").write_text(to_yaml(load_config(None, ["algo.seed=101", *overrides])))
        (run / "summary.json").write_text(json.dumps({"status": status}))
        return run

    kept("a-stopped", "interrupted")
    kept("b-other-k", "completed", "contrast.k=8")
    match = kept("c-same", "completed", "log.name=elsewhere", "runtime.num_workers=2")  # where and how: ignored
    trial = load_config(None, ["algo.seed=101", "log.name=trial", "log.root=/somewhere"])
    assert completed_run_like(trial, tmp_path / "kept") == match
    assert completed_run_like(load_config(None, ["algo.seed=102"]), tmp_path / "kept") is None
    assert completed_run_like(trial, tmp_path / "nothing-here") is None


def test_reuse_must_be_a_folder(tmp_path, capsys):
    grid = _grid_file(tmp_path)
    assert main(["sweep", "--grid", str(grid), "--reuse", str(tmp_path / "missing")]) == 2
    assert "--reuse" in capsys.readouterr().err


def test_a_rerun_forgets_tunes_decisions_for_saves_that_ended_with_the_last_run(tmp_path):
    from sami_ray.runtime.sweep import forget_pending_decisions

    state = {
        "trial_data": [['{"trial_id": "a"}', "{}"]],
        "stats": {"start_time": 1.5},
        "runner_data": {
            "_cached_trial_decisions": {"a_00000": "STOP"},
            "_queued_trial_decisions": {},
            "_iteration": 7,
            "payload": {"_type": "CLOUDPICKLE_FALLBACK", "value": "8005"},
        },
    }
    newest = tmp_path / "experiment_state-2026-12-18_10-00-00.json"
    newest.write_text(json.dumps(state))
    untouched = tmp_path / "experiment_state-2026-12-18_09-00-00.json"
    untouched.write_text(json.dumps({**state, "runner_data": {"_iteration": 3}}))
    before = untouched.read_text()
    assert forget_pending_decisions(str(tmp_path)) == ["a_00000"]
    cleaned = json.loads(newest.read_text())
    assert cleaned["runner_data"] == {**state["runner_data"], "_cached_trial_decisions": {}}
    assert cleaned["trial_data"] == state["trial_data"] and cleaned["stats"] == state["stats"]
    assert untouched.read_text() == before and sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [newest.name, untouched.name]
    )  # no temporary file left
    assert forget_pending_decisions(str(tmp_path)) == []
