"""The command line as a user runs it: a subprocess, exit codes, nothing written on bad input."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from helpers import as_foreground_job, exit_and_stderr, sami, wait_for

ROOT = Path(__file__).resolve().parents[1]


def test_dry_run_prints_the_resolved_config_and_starts_nothing(tmp_path):
    out = sami(
        "train",
        "--config",
        str(ROOT / "configs/quickstart.yaml"),
        "--set",
        "algo.seed=5",
        "--set",
        f"log.root={tmp_path}/runs",
        "--dry-run",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    cfg = yaml.safe_load(out.stdout)
    assert cfg["algo"]["seed"] == 5 and cfg["env"]["family"] == "Pendulum"
    assert not (tmp_path / "runs").exists()


def test_every_shipped_config_validates():
    from sami_ray.config import METHODS, load_config, preset_values
    from sami_ray.presets import preset_names
    from sami_ray.tasks.families import missing_extra

    top = sorted((ROOT / "configs").glob("*.yaml"))
    presets = preset_names(METHODS)
    assert len(presets) >= 11 * 16  # every family: reference + cpu bases, and 7 methods at both scales
    for path in top:
        load_config(path)
    for name in presets:
        # a family whose extra is not installed here (its presets are refused with the extra's name)
        if not missing_extra(preset_values(name)["env"]["family"]):
            load_config(preset=name)
    out = sami("train", "--config", str(top[0]), "--dry-run", cwd=ROOT)
    assert out.returncode == 0, out.stderr


def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, monkeypatch):
    """The first case as a real command line (the exit status of the process), the others through the
    same entry point in this process."""
    monkeypatch.chdir(tmp_path)
    for i, args in enumerate(
        (
            ["--set", "sac.tau=0"],
            ["--set", "env.family=Nope"],
            ["--set", "replay.window=abc"],
            ["--config", str(tmp_path / "missing.yaml")],
            ["--resume", str(tmp_path / "no-run")],
        )
    ):
        code, err = exit_and_stderr(
            ["train", *args, "--set", f"log.root={tmp_path}/runs"], tmp_path, capsys, as_process=i == 0
        )
        assert code == 2, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("sami-ray: error: "), err
    assert not (tmp_path / "runs").exists()


def test_envs_lists_the_families(tmp_path):
    out = sami("envs", cwd=tmp_path)
    assert out.returncode == 0 and "sami/HalfCheetah-v0" in out.stdout and "sami/Pendulum-v0" in out.stdout


@pytest.mark.parametrize("command", ["reproduce", "submit", "fetch", "export", "dataset"])
def test_the_product_commands_describe_their_arguments(command, tmp_path):
    out = sami(command, "--help", cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.startswith(f"usage: sami-ray {command} "), out.stderr
    assert {
        "reproduce": "--claim",
        "submit": "--no-requirements",
        "fetch": "--to",
        "export": "--checkpoint",
        "dataset": "--allow-torn",
    }[command] in out.stdout


@pytest.mark.parametrize("how", ["ctrl-c", "kill"])
def test_a_stop_signal_writes_a_checkpoint_and_shuts_down(tmp_path, how):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) and ``kill`` (SIGTERM to the
    process alone) end a run alike: a final checkpoint, status ``interrupted``, exit 130, no traceback,
    and every process the run started gone."""
    import json
    import os
    import signal

    import psutil

    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sami_ray.cli",
            "train",
            "--config",
            str(ROOT / "configs/quickstart.yaml"),
            "--set",
            f"log.root={tmp_path}",
            "--set",
            "log.name=r",
            "--set",
            "log.progress=false",
            "--set",
            "log.checkpoint_every=400",
            "--set",
            "algo.total_env_steps=1000000",
        ],  # more than it can do
        cwd=tmp_path,
        start_new_session=True,
        stdout=(tmp_path / "stdout.txt").open("w"),
        stderr=(tmp_path / "stderr.txt").open("w"),
        preexec_fn=as_foreground_job,
    )
    # training has started once the first periodic checkpoint is there
    wait_for(lambda: list(tmp_path.glob("r/checkpoints/ckpt-*")), 300, proc, "first checkpoint")
    started = psutil.Process(proc.pid).children(recursive=True)
    if how == "ctrl-c":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=180)
    err = (tmp_path / "stderr.txt").read_text()
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err, err[-3000:]
    out = (tmp_path / "stdout.txt").read_text()
    assert out.startswith("sami-ray train: interrupted\n") and f"sami-ray train --resume {tmp_path / 'r'}" in out
    summary = json.loads((tmp_path / "r/summary.json").read_text())
    assert summary["interrupted"] is True
    ckpt = Path(summary["checkpoint"])
    assert (ckpt / "learner.pt").is_file() and ckpt.name == f"ckpt-{summary['counters']['env_steps']:012d}"
    _, alive = psutil.wait_procs(started, timeout=60)
    assert alive == [], alive


def test_train_ends_with_a_short_summary_and_prints_the_full_one_as_json_on_request(tmp_path):
    """A tiny run (in process: seconds) ends with the few lines a person reads; its resume on Ray with
    --json prints the whole summary, and nothing else (Ray's own lines go to stderr), on stdout."""
    import json

    tiny = ["--config", str(ROOT / "configs/quickstart.yaml"), "--eval-episodes", "1"] + sum(
        (
            ["--set", o]
            for o in (
                "algo.total_env_steps=600",
                "algo.learning_starts=200",
                "algo.train_every=100",
                "algo.gradient_steps=2",
                "sac.hidden=[16,16]",
                "encoder.hidden=8",
                "contrast.k=4",
                "log.progress=false",
                f"log.root={tmp_path}",
                "log.name=r",
            )
        ),
        [],
    )
    out = sami("train", *tiny, "--set", "runtime.backend=inprocess", cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    lines, run = out.stdout.strip().splitlines(), tmp_path / "r"
    assert lines[0] == "sami-ray train: completed" and len(lines) < 25, out.stdout
    flat = "\n".join(" ".join(x.split()) for x in lines)  # the block's alignment aside
    for needed in (
        f"run directory {run}\n",
        f"checkpoint {run}/checkpoints/ckpt-000000000600\n",
        "env steps 600\n",
        " env steps/s, ",
        "return (mean ± std over tasks)",
        f"tensorboard --logdir {run}/tb --host 127.0.0.1",
        f"sami-ray eval {run}\n",
        f"sami-ray report {run} --out report/",
    ):
        assert needed in flat, (needed, out.stdout)
    assert [x.split()[0] for x in lines if x.split()[0] in ("train", "moderate", "extreme")] == [
        "train",
        "moderate",
        "extreme",
    ]
    resumed = sami(
        "train",
        "--resume",
        str(run),
        "--set",
        "algo.total_env_steps=800",
        "--set",
        "runtime.backend=ray",
        "--json",
        cwd=tmp_path,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "Ray instance" in resumed.stderr
    summary = json.loads(resumed.stdout)
    assert summary == json.loads((run / "summary.json").read_text())
    assert {
        "run_dir",
        "status",
        "checkpoint",
        "counters",
        "rates",
        "steady",
        "replay",
        "delivery",
        "learner",
        "eval",
        "wall_s",
    } <= set(summary) and summary["counters"]["env_steps"] == 800
