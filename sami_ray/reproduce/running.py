"""A reproduction from start to end: the claim's sweep as a child process, each run evaluated and
published as it finishes, resumable (the same command again continues the sweep and reuses what the
output folder kept)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from sami_ray.reproduce.children import child_env, cli, git_commit, stop_child
from sami_ray.reproduce.claims import ROOT, sweep_file, total_trials
from sami_ray.reproduce.publish import publish
from sami_ray.reproduce.sitting import Reproduction


def run(rep: Reproduction, poll_s: float = 20.0) -> int:
    """Exit code: the sweep's, else 1 while a finished run is not evaluated."""
    grid = sweep_file(rep.claim, rep.budget, rep.out)
    total = total_trials(grid)
    rep.kept.mkdir(parents=True, exist_ok=True)
    command = cli(
        "sweep",
        "--grid",
        str(grid),
        "--name",
        rep.name,
        "--set",
        f"log.root={rep.root}",
        "--reuse",
        str(rep.kept),
        *(["--address", rep.address] if rep.address else []),
    )
    print("sami-ray reproduce: " + " ".join(command[2:]), flush=True)
    sweep = subprocess.Popen(command, cwd=ROOT, env=child_env())
    try:
        failures = follow(rep, sweep, total, poll_s)
    finally:
        stop_child(sweep)  # this process failed or was stopped: Tune saves its state, then ends
    if sweep.returncode or failures:
        print(
            f"sami-ray reproduce: the sweep exited with {sweep.returncode}, {failures} runs not evaluated; "
            f"run the same command again to continue",
            file=sys.stderr,
        )
    return sweep.returncode or (1 if failures else 0)


def follow(rep: Reproduction, sweep: subprocess.Popen, total: int, poll_s: float) -> int:
    """Evaluates and publishes each run as it finishes, until the sweep ends; returns the runs left."""
    while True:
        running = sweep.poll() is None  # read first: once it is False, ``finished`` holds every run
        finished = rep.finished_runs()
        if [r for r in finished if r not in rep.evaluated and rep.evaluate(r)]:
            publish_progress(rep, total)
        if not running:
            print_ending(rep)
            return len([r for r in finished if r not in rep.evaluated])
        time.sleep(poll_s)


def publish_progress(rep: Reproduction, total: int) -> None:
    """The output folder for the runs evaluated so far, said in one line and, with ``--commit``, committed."""
    word = publish(rep, total)
    so_far = " so far" if len(rep.evaluated) < total else ""  # provisional until every run is in
    print(f"sami-ray reproduce: {len(rep.evaluated)} of {total} runs evaluated; verdict{so_far}: {word}", flush=True)
    if rep.commit:
        git_commit(
            rep.out,
            f"Reproduction of the {rep.claim} claim ({rep.budget} budget): "
            f"{len(rep.evaluated)} of {total} runs, verdict{so_far} {word}",
        )


def print_ending(rep: Reproduction) -> None:
    from sami_ray.command_output import reproduce_ending

    verdict = rep.out / "verdict.json"
    print(
        reproduce_ending(json.loads(verdict.read_text()) if verdict.is_file() else None, rep.out / "report.md"),
        flush=True,
    )
