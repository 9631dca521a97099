"""A run's summary names the code it trained on: the commit of the checkout the package sits in."""

import subprocess
from pathlib import Path

from sami_ray.provenance import code_version

ROOT = Path(__file__).resolve().parents[1]


def test_a_runs_summary_names_the_commit_it_trained_on(pendulum_run):
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
    _, summary = pendulum_run
    assert summary["code"]["commit"] == head.stdout.strip() == code_version()["commit"]
    assert isinstance(summary["code"]["dirty"], bool)
    run_dir, _ = pendulum_run
    assert f"code: commit {head.stdout.strip()}" in (run_dir / "train.log").read_text()


def test_outside_a_checkout_the_commit_is_none(tmp_path, monkeypatch):
    from sami_ray import provenance

    monkeypatch.setattr(provenance, "PACKAGE", tmp_path)  # a copy without .git, as a Ray job's
    assert code_version() == {"commit": None, "dirty": None}
