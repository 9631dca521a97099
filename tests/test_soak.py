"""tools/soak_tests.py on a small selection: every run of every test counted per condition, the
burner started and stopped by the tool, exit 1 and the failure's first line when a test fails."""
import json
import subprocess
import sys
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]


def test_the_soak_counts_passes_idle_and_loaded_and_fails_on_a_failure(tmp_path):
    tests = tmp_path / "test_probe.py"
    tests.write_text("def test_passes():\n    assert True\n\n"
                     "def test_fails():\n    assert 1 == 2, 'the probe fails on purpose'\n")
    out = tmp_path / "soak.md"
    before = {p.pid for p in psutil.process_iter()}
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "soak_tests.py"), "--runs", "2", "--tests", str(tests),
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 1, done.stdout + done.stderr
    table = out.read_text()
    rows = {line.split("`")[1].rsplit(".", 1)[-1]: line.split("|")[2:4] for line in table.splitlines()
            if line.startswith("| `")}  # test ids are dotted from pytest's rootdir, which may vary
    assert rows == {"test_probe::test_passes": [" 2 / 2 (0 s) ", " 2 / 2 (0 s) "],
                    "test_probe::test_fails": [" 0 / 2 (0 s) ", " 0 / 2 (0 s) "]}, table
    assert "Failures: idle 2, loaded 2." in table and "the probe fails on purpose" in table
    results = json.loads(out.with_suffix(".json").read_text())
    assert set(results["conditions"]) == {"idle", "loaded"} and results["runs"] == 2
    assert _soak_processes(before) == []  # the burner processes ended with the tool


def _soak_processes(before: set[int]) -> list:
    found = []
    for p in psutil.process_iter():
        try:
            if p.pid not in before and "soak_tests" in " ".join(p.cmdline()):
                found.append(p)
        except psutil.Error:  # gone meanwhile
            pass
    return found
