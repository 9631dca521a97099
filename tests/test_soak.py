"""tools/dev/soak_tests.py on a small selection: every run of every test counted per condition, the
burner started and stopped by the tool, exit 1 and the failure's first line when a test fails, and a
later call continuing the same soak with only its missing runs."""

import json
import subprocess
import sys
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]


def _rows(table: str) -> dict:
    # test ids are dotted from pytest's rootdir, which may vary
    return {
        line.split("`")[1].rsplit(".", 1)[-1]: line.split("|")[2:4]
        for line in table.splitlines()
        if line.startswith("| `")
    }


def test_the_soak_counts_passes_idle_and_loaded_and_fails_on_a_failure(tmp_path):
    tests, seen = tmp_path / "test_probe.py", tmp_path / "niceness.txt"
    tests.write_text(
        "import os\n\n"
        "def test_passes():\n"
        f"    with open({str(seen)!r}, 'a') as f:\n"
        "        f.write(os.environ.get('RAY_worker_niceness', '-') + '\\n')\n\n"
        "def test_fails():\n    assert 1 == 2, 'the probe fails on purpose'\n"
    )
    out = tmp_path / "soak.md"
    before = {p.pid for p in psutil.process_iter()}
    command = [sys.executable, "-m", "tools.dev.soak_tests", "--tests", str(tests), "--out", str(out)]
    done = subprocess.run(command + ["--runs", "2"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert done.returncode == 1, done.stdout + done.stderr
    table = out.read_text()
    assert _rows(table) == {
        "test_probe::test_passes": [" 2 / 2 (0 s) ", " 2 / 2 (0 s) "],
        "test_probe::test_fails": [" 0 / 2 (0 s) ", " 0 / 2 (0 s) "],
    }, table
    assert "Failures: idle 2, loaded 2." in table and "the probe fails on purpose" in table
    results = json.loads(out.with_suffix(".json").read_text())
    assert set(results["conditions"]) == {"idle", "loaded"} and results["runs"] == 2
    assert [len(c["runs"]) for c in results["conditions"].values()] == [2, 2]
    assert all(r["passed"] == 1 and r["failed"] == 1 for c in results["conditions"].values() for r in c["runs"])
    (failure, _) = next(
        v for k, v in results["conditions"]["loaded"]["tests"].items() if k.endswith("test_probe::test_fails")
    )
    assert "assert 1 == 2" in failure["details"]  # the whole report, beyond the message's first line
    assert _soak_processes(before) == []  # the burner processes ended with the tool
    # runs alternate; a loaded one gives Ray's workers the burner's priority, an idle one leaves Ray's default
    assert seen.read_text().split() == ["-", "0", "-", "0"]
    # a later call goes on with the same soak: one more run per condition, not three
    more = subprocess.run(command + ["--runs", "3"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert more.returncode == 1 and more.stdout.count("soak: ") == 3, more.stdout + more.stderr
    assert _rows(out.read_text())["test_probe::test_passes"] == [" 3 / 3 (0 s) ", " 3 / 3 (0 s) "]
    assert "Runs so far (of 3 each): idle 3, loaded 3." in out.read_text()
    fresh = subprocess.run(
        command + ["--runs", "1", "--load", "idle", "--fresh"], capture_output=True, text=True, timeout=600, cwd=ROOT
    )
    assert fresh.returncode == 1 and _rows(out.read_text())["test_probe::test_fails"] == [" 0 / 1 (0 s) ", ""]


def _soak_processes(before: set[int]) -> list:
    found = []
    for p in psutil.process_iter():
        try:
            if p.pid not in before and "soak_tests" in " ".join(p.cmdline()):
                found.append(p)
        except psutil.Error:  # gone meanwhile
            pass
    return found
