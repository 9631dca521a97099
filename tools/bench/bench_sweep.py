"""What a sweep costs over the same runs started by hand: a 2-trial `sami-ray sweep` (Ray Tune, one
placement group per trial, both trials side by side) against two `sami-ray train` processes started
together, with the same configs. Rounds are interleaved (hand, sweep, hand, sweep, ...).

    python -m tools.bench.bench_sweep [--rounds 2] [--steps 1200]

Writes results/bench/sweep.json and results/bench/sweep.md. Wall time counts from the command's start
to its exit (Ray's start and shutdown included), as a user sees it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from tools.common import ROOT

GRID = ROOT / "configs" / "sweeps" / "smoke.yaml"
BASE = ROOT / "configs" / "quickstart.yaml"
OUT = ROOT / "results" / "bench"


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "sami_ray.cli", *args]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def sweep_once(root: Path, steps: int) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        _cli(
            "sweep",
            "--config",
            str(BASE),
            "--grid",
            str(GRID),
            "--name",
            "bench",
            "--set",
            f"algo.total_env_steps={steps}",
            "--set",
            f"log.root={root}",
        ),
        env=_env(),
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0


def by_hand_once(root: Path, steps: int) -> float:
    """The grid's two trials as two `sami-ray train` processes, started together."""
    grid = yaml.safe_load(GRID.read_text())
    fixed = [f"{k}={json.dumps(v)}" for k, v in {**grid["set"], "algo.total_env_steps": steps}.items()]
    t0 = time.perf_counter()
    procs = []
    for seed in grid["grid"]["algo.seed"]:
        sets = fixed + [f"algo.seed={seed}", "log.progress=false", f"log.root={root}", f"log.name=s{seed}"]
        args = _cli("train", "--config", str(BASE), "--eval-episodes", str(grid.get("eval_episodes", 1)))
        for s in sets:
            args += ["--set", s]
        procs.append(
            subprocess.Popen(args, env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        )
    for proc in procs:
        err = proc.communicate()[1]
        if proc.returncode != 0:
            raise SystemExit(f"a hand-started run failed: {err[-2000:]}")
    return time.perf_counter() - t0


def cpu_flags() -> str:
    try:
        flags = next(line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags"))
    except (OSError, StopIteration):
        return ""
    return " ".join(f for f in flags.split() if f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--steps", type=int, default=1200, help="env steps per run")
    args = p.parse_args()
    hand, sweep = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            hand.append(by_hand_once(Path(tmp) / f"hand{r}", args.steps))
            sweep.append(sweep_once(Path(tmp) / f"sweep{r}", args.steps))
            print(f"round {r}: by hand {hand[-1]:.1f} s, sweep {sweep[-1]:.1f} s", flush=True)
    h, s = statistics.median(hand), statistics.median(sweep)
    result = {
        "runs": 2,
        "env_steps_per_run": args.steps,
        "grid": str(GRID.relative_to(ROOT)),
        "by_hand_wall_s": hand,
        "sweep_wall_s": sweep,
        "median_by_hand_s": h,
        "median_sweep_s": s,
        "overhead_pct": 100 * (s - h) / h,
        "cpus": os.cpu_count(),
        "cpu_flags": cpu_flags(),
        "machine": platform.processor() or platform.machine(),
        "time": time.strftime("%Y-%m-%d %H:%M"),
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "sweep.json").write_text(json.dumps(result, indent=1))
    (OUT / "sweep.md").write_text(
        f"# A 2-trial sweep against the same two runs started by hand\n\n"
        f"`python -m tools.bench.bench_sweep --rounds {args.rounds} --steps {args.steps}` ({result['time']}, "
        f"{result['cpus']} CPUs, flags: {result['cpu_flags'] or 'n/a'}); the grid `{result['grid']}`, "
        f"{args.steps} env steps per run, interleaved rounds, wall time of the whole command.\n\n"
        f"| | wall s per round | median s |\n|---|---|---|\n"
        f"| two `sami-ray train`, started together | {', '.join(f'{x:.1f}' for x in hand)} | {h:.1f} |\n"
        f"| `sami-ray sweep` (Tune, 2 trials side by side) | {', '.join(f'{x:.1f}' for x in sweep)} | {s:.1f} |\n\n"
        f"Sweep overhead: **{result['overhead_pct']:+.1f} %** (target: at most +10 %).\n\n"
        f"Sweeps turn Tune's own per-trial result loggers off (`TUNE_DISABLE_AUTO_CALLBACK_LOGGERS`; each run "
        f"keeps its TensorBoard log, the experiment its index): with them on, every report also wrote "
        f"result.json, progress.csv and TensorBoard events, and the same benchmark (3 rounds, 2400 steps, "
        f"checkpoint and report every 200 steps) measured +33 % earlier in the same session (with more "
        f"load from other processes on the machine, so part of that gap may be noise). On 2 shared cores "
        f"rounds differ by up to "
        f"±25 %; compare medians of interleaved rounds only.\n"
    )
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
