"""Run the process-level tests many times, on an idle machine and beside a CPU burner, and count passes.

    python -m tools.dev.soak_tests                      # up to 10 runs idle and 10 beside a burner on every core
    python -m tools.dev.soak_tests --stop-after 90      # start no run after 90 min; the next call goes on
    python -m tools.dev.soak_tests --runs 2 --load loaded -k stop_signal

The tests that start processes or Ray and wait on them (sweeps, searches, the reproduction, Ray Jobs,
faults, resume, the CLI's signal handling) are the ones whose timing a slow or a busy machine can
upset; each run of them here is one pytest session, as the README's test command runs them. The burner
is one busy-looping process per core, started and stopped by this tool. Idle and loaded runs alternate.

In a loaded run Ray's worker processes run at the burner's priority (``RAY_worker_niceness=0``): Ray
starts them at niceness 15, where a busy loop at niceness 0 leaves them about 3% of a core, a machine
some 30 times slower than any this suite is meant for. At equal priority the burner takes about half of
every process's CPU, as a machine half as fast would.

The result goes to ``results/bench/soak.md`` and ``soak.json`` after every run: per test and condition,
passes out of runs, the median duration and, for a failure, the first line of its message (the JSON
keeps the end of its whole report, with the output the test saw); and per run
its commit, start and outcome. A soak is a long job that may span sittings on different machines: a
later call with the same tests continues the one in ``soak.json`` (``--fresh`` starts over) and runs
only the missing runs.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from tools.common import ROOT

# the process-level tests: pytest node ids (files or single tests)
DETAILS_CHARS = 6000  # of a failure's report kept in soak.json
# what a loaded run's pytest session gets in its environment (see above)
LOADED_ENV = {"RAY_worker_niceness": "0"}
PROCESS_TESTS = [
    "tests/test_sweep.py",
    "tests/test_search.py",
    "tests/test_reproduce.py",
    "tests/test_jobs.py",
    "tests/test_faults.py",
    "tests/test_resume.py",
    "tests/test_multinode.py",
    "tests/test_cli.py",
    "tests/test_stopping.py",
]


def _burn() -> None:
    while True:
        pass


class Burner:
    """One busy loop per core, for as long as the ``with`` block runs."""

    def __init__(self, cores: int):
        self.procs = [multiprocessing.Process(target=_burn, daemon=True) for _ in range(cores)]

    def __enter__(self) -> Burner:
        for p in self.procs:
            p.start()
        return self

    def __exit__(self, *exc) -> None:
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            p.join(timeout=30)


def run_once(tests: list[str], keyword: str, junit: Path, extra_env: dict | None = None) -> dict[str, dict]:
    """One pytest session over ``tests``; per test id: outcome, duration and the failure's first line."""
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}", *tests]
    command += ["-k", keyword] if keyword else []
    env = {
        **os.environ,
        **(extra_env or {}),
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
    }
    subprocess.run(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    outcomes = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        test_id = f"{case.get('classname')}::{case.get('name')}"
        failed = next((c for c in case if c.tag in ("failure", "error")), None)
        skipped = next((c for c in case if c.tag == "skipped"), None)
        outcome = "failed" if failed is not None else "skipped" if skipped is not None else "passed"
        message = (failed.get("message") or "").strip().splitlines()[:1] if failed is not None else []
        outcomes[test_id] = {
            "outcome": outcome,
            "seconds": float(case.get("time", 0)),
            "message": message[0][:200] if message else "",
        }
        if failed is not None:  # the whole report, for the JSON: what the test saw (its output's tail)
            outcomes[test_id]["details"] = (failed.text or "")[-DETAILS_CHARS:]
    return outcomes


def _commit(own: list[Path]) -> str:
    """The checkout's commit, with ``+`` where it has uncommitted changes other than the soak's own
    result files ``own`` (which it rewrites after every run)."""

    def git(*args: str) -> str:
        done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
        return done.stdout.strip() if done.returncode == 0 else ""

    head = git("rev-parse", "--short", "HEAD") or "unknown"
    mine = [f":(exclude){p.resolve()}" for p in own]
    return head + ("+" if git("status", "--porcelain", "--untracked-files=no", "--", ".", *mine) else "")


def write(results: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown(results))
    out.with_suffix(".json").write_text(json.dumps(results, indent=1))


def load(out: Path, tests: list[str], keyword: str, runs: int, fresh: bool) -> dict:
    """The soak to continue: the one in ``out``'s JSON if it ran the same tests, else a new one."""
    path = out.with_suffix(".json")
    if not fresh and path.is_file():
        earlier = json.loads(path.read_text())
        if earlier.get("tests") == tests and earlier.get("keyword") == keyword:
            earlier["runs"] = runs
            return earlier
    return {
        "runs": runs,
        "tests": tests,
        "keyword": keyword,
        "conditions": {},
        "cores": os.cpu_count(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def soak(
    tests: list[str],
    keyword: str,
    runs: int,
    loads: list[str],
    out: Path,
    fresh: bool = False,
    stop_after_s: float = float("inf"),
) -> dict:
    """Alternates idle and loaded runs until each condition has ``runs``; every run's outcomes are
    written to ``out`` as soon as it ends, so a soak cut short keeps them."""
    results = load(out, tests, keyword, runs, fresh)
    for name in loads:
        results["conditions"].setdefault(name, {"seconds": 0.0, "tests": {}, "runs": []})
    began = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        while True:
            todo = [n for n in loads if len(results["conditions"][n]["runs"]) < runs]
            if not todo or time.monotonic() - began > stop_after_s:
                break
            for name in todo:
                if time.monotonic() - began > stop_after_s:
                    break
                condition = results["conditions"][name]
                junit = Path(tmp) / f"{name}-{len(condition['runs'])}.xml"
                started, commit, t0 = (
                    time.strftime("%Y-%m-%d %H:%M:%S"),
                    _commit([out, out.with_suffix(".json")]),
                    time.monotonic(),
                )
                if name == "loaded":
                    with Burner(os.cpu_count() or 2):
                        outcomes = run_once(tests, keyword, junit, LOADED_ENV)
                else:
                    outcomes = run_once(tests, keyword, junit)
                seconds = round(time.monotonic() - t0, 1)
                for test_id, o in outcomes.items():
                    condition["tests"].setdefault(test_id, []).append(o)
                failed = sum(o["outcome"] == "failed" for o in outcomes.values())
                condition["runs"].append(
                    {
                        "commit": commit,
                        "started": started,
                        "seconds": seconds,
                        "passed": sum(o["outcome"] == "passed" for o in outcomes.values()),
                        "failed": failed,
                    }
                )
                condition["seconds"] = round(condition["seconds"] + seconds, 1)
                write(results, out)
                print(
                    f"soak: {name} run {len(condition['runs'])}/{runs}: {len(outcomes) - failed} passed, "
                    f"{failed} failed ({seconds / 60:.1f} min)",
                    flush=True,
                )
    return results


def _env_text() -> str:
    return ", ".join(f"`{k}={v}`" for k, v in LOADED_ENV.items())


def markdown(results: dict) -> str:
    loads = list(results["conditions"])
    ids = sorted({t for c in results["conditions"].values() for t in c["tests"]})
    done = ", ".join(f"{name} {len(c['runs'])}" for name, c in results["conditions"].items())
    lines = [
        f"# Soak of the process-level tests (from {results['started']}, {results['cores']} cores)",
        "",
        f"Each run: one pytest session over {', '.join(results['tests'])}"
        + (f" (-k {results['keyword']})" if results["keyword"] else "")
        + "; `loaded` runs beside one "
        f"busy loop per core, with Ray's workers at its priority ({_env_text()}; Ray's default "
        f"niceness 15 would leave them about 3% of a core). Runs so far (of {results['runs']} each): {done}. "
        "Cells: passes / runs (median seconds).",
        "",
        "| test | " + " | ".join(loads) + " |",
        "|---|" + "---|" * len(loads),
    ]
    failures = []
    for test_id in ids:
        cells = []
        for name in loads:
            outcomes = results["conditions"][name]["tests"].get(test_id, [])
            passed = sum(o["outcome"] == "passed" for o in outcomes)
            median = statistics.median(o["seconds"] for o in outcomes) if outcomes else 0.0
            cells.append(f"{passed} / {len(outcomes)} ({median:.0f} s)")
            failures += [f"- {test_id} ({name}): {o['message']}" for o in outcomes if o["outcome"] == "failed"]
        lines.append(f"| `{test_id}` | " + " | ".join(cells) + " |")
    totals = {
        name: sum(o["outcome"] == "failed" for os_ in c["tests"].values() for o in os_)
        for name, c in results["conditions"].items()
    }
    lines += [
        "",
        "Failures: "
        + ", ".join(f"{name} {n}" for name, n in totals.items())
        + ". Wall time: "
        + ", ".join(f"{name} {c['seconds'] / 60:.1f} min" for name, c in results["conditions"].items())
        + ".",
    ]
    lines += ["", "| run | condition | commit | started | minutes | passed | failed |", "|---|---|---|---|---|---|---|"]
    for name, c in results["conditions"].items():
        lines += [
            f"| {i + 1} | {name} | {r['commit']} | {r['started']} | {r['seconds'] / 60:.1f} | {r['passed']} | "
            f"{r['failed']} |"
            for i, r in enumerate(c.get("runs", []))
        ]
    return "\n".join(lines + ([""] + failures if failures else [])) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=10, help="pytest sessions per condition (default 10)")
    p.add_argument("--load", choices=("idle", "loaded", "both"), default="both")
    p.add_argument("-k", dest="keyword", default="", help="pytest -k expression to select tests")
    p.add_argument(
        "--tests", nargs="+", default=PROCESS_TESTS, help="pytest node ids (default: the process-level test files)"
    )
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "soak.md")
    p.add_argument("--fresh", action="store_true", help="start over instead of continuing the soak in --out")
    p.add_argument(
        "--stop-after",
        type=float,
        default=0.0,
        metavar="MINUTES",
        help="start no new run after this many minutes (0 = no limit); a later call goes on",
    )
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error(f"--runs={args.runs}: allowed >= 1")
    if args.stop_after < 0:
        p.error(f"--stop-after={args.stop_after}: allowed >= 0")
    loads = ["idle", "loaded"] if args.load == "both" else [args.load]
    results = soak(
        args.tests,
        args.keyword,
        args.runs,
        loads,
        args.out,
        args.fresh,
        args.stop_after * 60 if args.stop_after else float("inf"),
    )
    print(f"soak: {args.out}")
    failed = sum(
        o["outcome"] == "failed" for c in results["conditions"].values() for os_ in c["tests"].values() for o in os_
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
