"""tools/bench/bench_gpu.py's dry run on the CPU: the whole plan (every learner row, each compile mode traced
once, the system run stopped by a signal) in one call, written as JSON and Markdown; without a GPU and
without --dry-run, a one-line error."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOOL = [sys.executable, "-m", "tools.bench.bench_gpu"]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def test_the_dry_run_measures_the_whole_plan_on_the_cpu(tmp_path):
    out = tmp_path / "gpu.json"
    done = subprocess.run(
        TOOL + ["--dry-run", "--out", str(out)], capture_output=True, text=True, timeout=900, cwd=tmp_path, env=ENV
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["dry_run"] and result["device"] == "cpu"
    rows = {(r["scale"], r["method"], r["precision"], r["mode"]): r for r in result["rows"]}
    for scale in ("cpu-preset", "full-batch"):
        for method in ("tesac", "satesac"):
            for precision in ("fp32", "tf32", "bf16"):
                assert rows[(scale, method, precision, "eager")]["updates_per_s"] > 0, (scale, method, precision)
    for mode in ("compiled", "cudagraphs"):
        measured = [r for k, r in rows.items() if k[3] == mode and "updates_per_s" in r]
        skipped = [r for k, r in rows.items() if k[3] == mode and "updates_per_s" not in r]
        assert len(measured) == 1 and measured[0]["updates_per_s"] > 0, (mode, measured)
        assert skipped and all(r["error"].startswith("skipped: a dry run") for r in skipped)
    system = rows[("cpu-preset", "satesac", "fp32", "system")]
    assert system["status"] == "interrupted" and system["exit"] == 130, system  # stopped as a user would
    assert system["env_steps"] > 0 and system["env_steps_per_s"] > 0
    table = out.with_suffix(".md").read_text()
    assert "DRY RUN" in table and "none (dry run on the CPU)" in table
    assert table.count("| eager |") == 12


def test_without_a_gpu_the_real_run_is_a_one_line_error(tmp_path):
    no_gpu = {**ENV, "CUDA_VISIBLE_DEVICES": ""}  # none visible, on any machine
    done = subprocess.run(
        TOOL + ["--out", str(tmp_path / "gpu.json")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=no_gpu,
    )
    assert done.returncode == 2 and done.stderr.strip().count("\n") == 0, done.stderr
    assert "no CUDA device" in done.stderr and not (tmp_path / "gpu.json").exists()
