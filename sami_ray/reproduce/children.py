"""The project's commands and git, each run as a child process that a stop of this one ends cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from sami_ray.reproduce.claims import ROOT


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "sami_ray.cli", *args]


def child_env() -> dict:
    """This checkout's code for every command and the Ray workers they start."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}


def run_child(command: list[str], check: bool = False) -> int:
    """Runs one of the project's commands and waits for it; stopped (SIGTERM or Ctrl-C here), it passes
    the stop on as SIGTERM (a child started in the background ignores SIGINT) and waits until the child
    has stopped cleanly, so that nothing it started outlives this process."""
    child = subprocess.Popen(command, env=child_env())
    try:
        child.wait()
    finally:
        stop_child(child)
    if check and child.returncode:
        raise subprocess.CalledProcessError(child.returncode, command)
    return child.returncode


def stop_child(child: subprocess.Popen) -> None:
    """SIGTERM to a child still running (this process failed or was stopped), then its clean end."""
    if child.poll() is None:
        child.send_signal(signal.SIGTERM)
        child.wait()


def _git(args: list[str], repo: Path) -> int:
    """One git command, always let finish: a stop that arrives meanwhile waits for it, since a killed
    git leaves its index locked."""
    child = subprocess.Popen(["git", *args], cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return child.wait()
    finally:
        child.wait()


def git_commit(out: Path, message: str, repo: Path = ROOT) -> None:
    """Commits the output folder alone (retrying while another git command holds the index)."""
    for _ in range(10):
        done = _git(["add", "--", str(out)], repo) == 0 and _git(
            ["commit", "-q", "-m", message, "--", str(out)], repo
        ) in (0, 1)
        if done:
            return
        time.sleep(3)
    print(f"sami-ray reproduce: could not commit {out} (git index busy)", file=sys.stderr)
