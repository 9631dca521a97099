"""Where results go inside a Ray job (log.root under $SAMI_RAY_RESULTS, or refused), log.storage's
values, and `sami-ray fetch` from an experiment directory. Fast: no Ray starts."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from sami_ray import cli
from sami_ray.config import ConfigError, load_config
from sami_ray.runtime.result_storage import (
    JOB_CONFIG_ENV,
    RESULTS_LINE,
    ResultsError,
    download_results,
    in_ray_job,
    job_log_root,
    job_submission_id,
    results_from_logs,
)

ROOT = Path(__file__).resolve().parents[1]
JOB = {JOB_CONFIG_ENV: json.dumps({"runtime_env": {}, "metadata": {"job_submission_id": "raysubmit_abc"}})}


@pytest.fixture
def ray_copy(tmp_path) -> Path:
    """A directory laid out as Ray's copy of a job's uploaded working directory."""
    path = tmp_path / "ray" / "session_1" / "runtime_resources" / "working_dir_files" / "_ray_pkg_0123"
    path.mkdir(parents=True)
    return path


def test_outside_a_job_log_root_is_kept_as_given(tmp_path):
    assert not in_ray_job({}, tmp_path)
    assert job_log_root("runs", {"SAMI_RAY_RESULTS": "/elsewhere"}, tmp_path) == "runs"


def test_a_job_is_seen_by_its_environment_or_by_its_working_directory(tmp_path, ray_copy):
    assert in_ray_job(JOB, tmp_path) and job_submission_id(JOB) == "raysubmit_abc"
    assert in_ray_job({}, ray_copy) and in_ray_job({}, ray_copy / "configs")
    assert job_submission_id({}) == "" and job_submission_id({JOB_CONFIG_ENV: "not json"}) == ""


def test_in_a_job_a_relative_log_root_goes_under_sami_ray_results(tmp_path, ray_copy, monkeypatch):
    env = {**JOB, "SAMI_RAY_RESULTS": str(tmp_path / "results")}
    assert job_log_root("runs", env, ray_copy) == str(tmp_path / "results" / "runs")
    assert job_log_root("a/b", env, ray_copy) == str(tmp_path / "results" / "a" / "b")
    assert job_log_root("/mnt/shared/runs", env, ray_copy) == "/mnt/shared/runs"  # absolute: as given
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert job_log_root("runs", {}, ray_copy) == str(tmp_path / "home" / "sami-ray-results" / "runs")


def test_in_a_job_log_root_in_rays_copy_or_a_relative_sami_ray_results_is_refused(tmp_path, ray_copy):
    with pytest.raises(ResultsError, match=r"^log\.root='runs': .*SAMI_RAY_RESULTS.*'results'$"):
        job_log_root("runs", {**JOB, "SAMI_RAY_RESULTS": "results"}, tmp_path)
    with pytest.raises(ResultsError, match=r"^log\.root=.*inside Ray's temporary copy"):
        job_log_root(str(ray_copy / "runs"), JOB, tmp_path)


def _as_job(monkeypatch, cwd: Path, results: str) -> None:
    for key, value in {**JOB, "SAMI_RAY_RESULTS": results}.items():
        monkeypatch.setenv(key, value)
    monkeypatch.chdir(cwd)


def test_a_sweep_in_a_job_refuses_a_log_root_it_cannot_keep_in_one_line_exit_2_writing_nothing(
    ray_copy, monkeypatch, capsys
):
    _as_job(monkeypatch, ray_copy, "relative/results")
    code = cli.main(
        ["sweep", "--config", str(ROOT / "configs/quickstart.yaml"), "--grid", str(ROOT / "configs/sweeps/smoke.yaml")]
    )
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("sami-ray: error: log.root="), lines
    assert list(ray_copy.iterdir()) == []


def test_train_in_a_job_puts_a_relative_log_root_under_sami_ray_results(tmp_path, ray_copy, monkeypatch, capsys):
    _as_job(monkeypatch, ray_copy, str(tmp_path / "results"))
    assert cli.main(["train", "--config", str(ROOT / "configs/quickstart.yaml"), "--dry-run"]) == 0
    assert f"root: {tmp_path / 'results' / 'runs'}\n" in capsys.readouterr().out


@pytest.mark.parametrize("storage", ["", "/mnt/shared/sami", "s3://bucket/sami", "file:///tmp/sami", "gs://b/x"])
def test_log_storage_takes_an_absolute_path_or_a_uri(storage):
    assert load_config(None, [f"log.storage={storage!r}"]).log.storage == storage


@pytest.mark.parametrize("storage", ["runs", "./shared", "~/shared", "s3:/bucket", "://x"])
def test_log_storage_refuses_a_relative_path(storage):
    with pytest.raises(ConfigError, match=r"^log\.storage=.*expected empty, an absolute path or a URI"):
        load_config(None, [f"log.storage={storage!r}"])


def _experiment(path: Path) -> Path:
    """An experiment directory as a sweep leaves it: index, one trial's run directory, Tune's state."""
    path.mkdir()
    pd.DataFrame([{"trial_id": "t0", "run_dir": "/x/trials/run-0"}]).to_parquet(path / "index.parquet")
    run = path / "trials" / "run-0"
    (run / "eval" / "ckpt-000000000600").mkdir(parents=True)
    (run / "eval" / "ckpt-000000000600" / "per_split.json").write_text("{}")
    (run / "summary.json").write_text('{"status": "completed"}')
    (run / "config.yaml").write_text("env: {}\n")
    (run / "replay").mkdir()
    (run / "replay" / "segment-0.bin").write_bytes(b"0" * 1000)
    (path / "train_trial_0" / "checkpoint_000000").mkdir(parents=True)
    return path


def test_download_copies_the_index_and_each_trials_results_only(tmp_path):
    source = _experiment(tmp_path / "exp")
    copied = download_results(f"file://{source}", tmp_path / "here")
    got = sorted(str(p.relative_to(tmp_path / "here")) for p in (tmp_path / "here").rglob("*") if p.is_file())
    assert (
        got
        == [
            "index.parquet",
            "trials/run-0/config.yaml",
            "trials/run-0/eval/ckpt-000000000600/per_split.json",
            "trials/run-0/summary.json",
        ]
        and len(copied) == 4
    )
    with pytest.raises(ResultsError, match="no index.parquet"):
        download_results(str(tmp_path / "here" / "trials"), tmp_path / "again")


def test_the_results_line_is_found_in_a_jobs_logs():
    logs = f"Ray started\n{RESULTS_LINE}s3://bucket/sami/smoke\nsami-ray: run directories: /r\n"
    assert results_from_logs(logs) == "s3://bucket/sami/smoke"
    with pytest.raises(ResultsError, match="no line"):
        results_from_logs("a train job's logs\n")


def test_fetch_from_a_path_and_its_errors(tmp_path):
    source = _experiment(tmp_path / "exp")
    fetch = [sys.executable, "-m", "sami_ray.cli", "fetch"]
    ok = subprocess.run(
        fetch + [str(source), "--to", str(tmp_path / "got")], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert ok.returncode == 0 and (tmp_path / "got" / "trials" / "run-0" / "summary.json").is_file(), ok.stderr
    bad = subprocess.run(
        fetch + [str(tmp_path / "got" / "trials"), "--to", str(tmp_path / "x")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (
        bad.returncode == 2
        and bad.stderr.startswith("sami-ray fetch: error: ")
        and len(bad.stderr.strip().splitlines()) == 1
    ), bad.stderr
    # the older spelling, `python cluster/submit.py fetch`, runs the same command
    shim = subprocess.run(
        [sys.executable, "cluster/submit.py", "fetch", str(source), "--to", str(tmp_path / "shim")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert shim.returncode == 0 and (tmp_path / "shim" / "trials" / "run-0" / "summary.json").is_file(), shim.stderr
