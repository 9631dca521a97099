"""The command line as a user runs it: a subprocess, exit codes, nothing written on bad input."""
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def sami(*args, cwd):
    return subprocess.run([sys.executable, "-m", "sami_ray.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def test_dry_run_prints_the_resolved_config_and_starts_nothing(tmp_path):
    out = sami("train", "--config", str(ROOT / "configs/quickstart.yaml"), "--set", "algo.seed=5",
               "--set", f"log.root={tmp_path}/runs", "--dry-run", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    cfg = yaml.safe_load(out.stdout)
    assert cfg["algo"]["seed"] == 5 and cfg["env"]["family"] == "Pendulum"
    assert not (tmp_path / "runs").exists()


def test_every_shipped_config_validates():
    for path in sorted((ROOT / "configs").glob("*.yaml")):
        out = sami("train", "--config", str(path), "--dry-run", cwd=ROOT)
        assert out.returncode == 0, f"{path.name}: {out.stderr}"


def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path):
    for args in (["--set", "sac.tau=0"], ["--set", "env.family=Nope"], ["--set", "replay.window=abc"],
                 ["--config", str(tmp_path / "missing.yaml")], ["--resume", str(tmp_path / "no-run")]):
        out = sami("train", *args, "--set", f"log.root={tmp_path}/runs", cwd=tmp_path)
        assert out.returncode == 2, (args, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("sami-ray: error: "), out.stderr
    assert not (tmp_path / "runs").exists()


def test_envs_lists_the_families(tmp_path):
    out = sami("envs", cwd=tmp_path)
    assert out.returncode == 0 and "sami/HalfCheetah-v0" in out.stdout and "sami/Pendulum-v0" in out.stdout
