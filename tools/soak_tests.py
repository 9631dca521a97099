"""Run the process-level tests many times, on an idle machine and beside a CPU burner, and count passes.

    python tools/soak_tests.py                      # 10 runs idle, then 10 beside a burner on every core
    python tools/soak_tests.py --runs 2 --load loaded -k stop_signal

The tests that start processes or Ray and wait on them (sweeps, searches, the reproduction, Ray Jobs,
faults, resume, the CLI's signal handling) are the ones whose timing a slow or a busy machine can
upset; each run of them here is one pytest session, as the README's test command runs them. The burner
is one busy-looping process per core, started and stopped by this tool. The result goes to
``results/bench/soak.md`` and ``soak.json``: per test and condition, passes out of runs, the median
duration and, for a failure, the first line of its message.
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

ROOT = Path(__file__).resolve().parents[1]
# the process-level tests: pytest node ids (files or single tests)
PROCESS_TESTS = ["tests/test_sweep.py", "tests/test_search.py", "tests/test_reproduce.py", "tests/test_jobs.py",
                 "tests/test_faults.py", "tests/test_resume.py", "tests/test_multinode.py",
                 "tests/test_cli.py", "tests/test_stopping.py"]


def _burn() -> None:
    while True:
        pass


class Burner:
    """One busy loop per core, for as long as the ``with`` block runs."""

    def __init__(self, cores: int):
        self.procs = [multiprocessing.Process(target=_burn, daemon=True) for _ in range(cores)]

    def __enter__(self) -> "Burner":
        for p in self.procs:
            p.start()
        return self

    def __exit__(self, *exc) -> None:
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            p.join(timeout=30)


def run_once(tests: list[str], keyword: str, junit: Path) -> dict[str, dict]:
    """One pytest session over ``tests``; per test id: outcome, duration and the failure's first line."""
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}", *tests]
    command += ["-k", keyword] if keyword else []
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    subprocess.run(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    outcomes = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        test_id = f"{case.get('classname')}::{case.get('name')}"
        failed = next((c for c in case if c.tag in ("failure", "error")), None)
        skipped = next((c for c in case if c.tag == "skipped"), None)
        outcome = "failed" if failed is not None else "skipped" if skipped is not None else "passed"
        message = (failed.get("message") or "").strip().splitlines()[:1] if failed is not None else []
        outcomes[test_id] = {"outcome": outcome, "seconds": float(case.get("time", 0)),
                             "message": message[0][:200] if message else ""}
    return outcomes


def write(results: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown(results))
    out.with_suffix(".json").write_text(json.dumps(results, indent=1))


def soak(tests: list[str], keyword: str, runs: int, loads: list[str], out: Path) -> dict:
    """Every run's outcomes are written to ``out`` as soon as it ends, so a soak cut short keeps them."""
    results: dict = {"runs": runs, "tests": tests, "keyword": keyword, "conditions": {}, "cores": os.cpu_count(),
                     "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    with tempfile.TemporaryDirectory() as tmp:
        for load in loads:
            per_test: dict[str, list] = {}
            started = time.monotonic()
            results["conditions"][load] = {"seconds": 0.0, "tests": per_test}
            for i in range(runs):
                junit = Path(tmp) / f"{load}-{i}.xml"
                if load == "loaded":
                    with Burner(os.cpu_count() or 2):
                        outcomes = run_once(tests, keyword, junit)
                else:
                    outcomes = run_once(tests, keyword, junit)
                for test_id, o in outcomes.items():
                    per_test.setdefault(test_id, []).append(o)
                failed = sum(o["outcome"] == "failed" for o in outcomes.values())
                print(f"soak: {load} run {i + 1}/{runs}: {len(outcomes) - failed} passed, {failed} failed",
                      flush=True)
                results["conditions"][load]["seconds"] = round(time.monotonic() - started, 1)
                write(results, out)
    return results


def markdown(results: dict) -> str:
    loads = list(results["conditions"])
    ids = sorted({t for c in results["conditions"].values() for t in c["tests"]})
    lines = [f"# Soak of the process-level tests ({results['started']}, {results['cores']} cores)", "",
             f"Each condition: {results['runs']} pytest sessions over {', '.join(results['tests'])}"
             + (f" (-k {results['keyword']})" if results["keyword"] else "") + "; `loaded` runs beside one "
             "busy loop per core. Cells: passes / runs (median seconds).", "",
             "| test | " + " | ".join(loads) + " |", "|---|" + "---|" * len(loads)]
    failures = []
    for test_id in ids:
        cells = []
        for load in loads:
            outcomes = results["conditions"][load]["tests"].get(test_id, [])
            passed = sum(o["outcome"] == "passed" for o in outcomes)
            median = statistics.median(o["seconds"] for o in outcomes) if outcomes else 0.0
            cells.append(f"{passed} / {len(outcomes)} ({median:.0f} s)")
            failures += [f"- {test_id} ({load}): {o['message']}" for o in outcomes if o["outcome"] == "failed"]
        lines.append(f"| `{test_id}` | " + " | ".join(cells) + " |")
    totals = {load: sum(o["outcome"] == "failed" for os_ in c["tests"].values() for o in os_)
              for load, c in results["conditions"].items()}
    lines += ["", "Failures: " + ", ".join(f"{load} {n}" for load, n in totals.items()) + ". Wall time: "
              + ", ".join(f"{load} {c['seconds'] / 60:.1f} min" for load, c in results["conditions"].items()) + "."]
    return "\n".join(lines + ([""] + failures if failures else [])) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=10, help="pytest sessions per condition (default 10)")
    p.add_argument("--load", choices=("idle", "loaded", "both"), default="both")
    p.add_argument("-k", dest="keyword", default="", help="pytest -k expression to select tests")
    p.add_argument("--tests", nargs="+", default=PROCESS_TESTS, help="pytest node ids (default: the "
                                                                      "process-level test files)")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "soak.md")
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error(f"--runs={args.runs}: allowed >= 1")
    loads = ["idle", "loaded"] if args.load == "both" else [args.load]
    results = soak(args.tests, args.keyword, args.runs, loads, args.out)
    print(f"soak: {args.out}")
    failed = sum(o["outcome"] == "failed" for c in results["conditions"].values() for os_ in c["tests"].values()
                 for o in os_)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
