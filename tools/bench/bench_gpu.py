"""The learner and the whole system on a CUDA GPU, in one call of at most 8 minutes.

    python -m tools.bench.bench_gpu              # on a CUDA machine: results/bench/gpu.json and gpu.md
    python -m tools.bench.bench_gpu --dry-run    # the same plan on the CPU with tiny batches (a test of the tool)

Measures ``Learner.update`` on one pre-made batch, for TESAC and SaTESAC, at two scales:

  cpu-preset   the HalfCheetah -cpu preset: 16 windows x 16 steps, MLP 256x256, LSTM 64
  full-batch   the reference code's manipulation batch on Fetch (4 training tasks): 256 whole
               trajectories, contrastive K 256, MLP 512x3, LSTM 128

in fp32 (TF32 off), TF32 (matmuls and cuDNN's LSTM) and bf16 (``runtime.learner_precision=bf16``), each
eagerly; then, as the time left allows, compiled (``torch.compile``, inductor) and compiled with CUDA
graphs (``mode="reduce-overhead"``, where the graph breaks of the update's host syncs let them apply).
A row that fails (a compile error, out of memory) is written with its error instead of a rate. Last,
the whole system (``sami-ray train`` with ``runtime.device=cuda``, the learner on the GPU) runs for 2
minutes on the -cpu preset and is stopped with a signal, as a user would; its rates come from the run's
summary. Rows that would not fit in ``--budget`` are written as skipped, so one call never runs over.

The dry run keeps the plan (every row, both compile modes, the system run) but runs on the CPU with small
batches, few updates, torch.compile's ``eager`` backend (tracing without code generation) and a system
run stopped as soon as it has written its first checkpoint (600 env steps, 200 of them trained on): an
event, so that a slow machine still reaches it; it writes wherever ``--out`` says (default: a temporary
folder).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

import torch  # noqa: E402

from sami_ray import metrics as M  # noqa: E402
from sami_ray.config import Config  # noqa: E402
from tools.bench.bench_configs import MANIPULATION_DATA_STEPS, SAC_DATA_STEPS, config, manipulation_tasks_dir  # noqa: E402
from tools.bench.bench_throughput import _premade_batch as premade_batch  # noqa: E402
from tools.common import RESULTS, ROOT, machine, machine_line, markdown_table, today, write_results  # noqa: E402

METHODS = ("tesac", "satesac")
PRECISIONS = ("fp32", "tf32", "bf16")
# (scale, method, precision, mode) of the compiled rows, most wanted first: they run while time is left
COMPILED = [
    ("full-batch", m, p, mode) for mode in ("compiled", "cudagraphs") for p in ("bf16", "tf32") for m in METHODS
] + [("cpu-preset", m, "tf32", mode) for mode in ("compiled", "cudagraphs") for m in METHODS]
SYSTEM_S = 120  # the whole-system run
# what one row is expected to cost at most (a row that would not fit in the budget left is skipped)
EAGER_ROW_S, COMPILED_ROW_S, SYSTEM_ROW_S = 20, 75, SYSTEM_S + 60
# the dry system run: stopped at its first checkpoint, or failed after ``system_s`` without one
DRY = {
    "updates": 2,
    "warmup": 1,
    "system_s": 300,
    "shrink": ["replay.batch_trajectories=4", "contrast.k=4", "sac.hidden=[32,32]", "encoder.hidden=16"],
}


def scale_config(scale: str, method: str, precision: str, dry: bool) -> Config:
    schedule = "reference" if scale == "cpu-preset" else "reference-manipulation"
    shorter = ["env.max_episode_steps=100"] if dry and scale == "cpu-preset" else []  # HalfCheetah: 1000
    extra = (DRY["shrink"] + shorter if dry else []) + [
        f"runtime.learner_precision={'bf16' if precision == 'bf16' else 'fp32'}"
    ]
    return config(method, schedule, extra)


def set_tf32(on: bool) -> None:
    torch.backends.cuda.matmul.allow_tf32 = on
    torch.backends.cudnn.allow_tf32 = on


def _sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def bench_update(scale: str, method: str, precision: str, mode: str, device: str, dry: bool) -> dict:
    """One learner row: updates/s of ``mode`` (eager, compiled, cudagraphs) after its warm-up (and compile)."""
    set_tf32(precision == "tf32")
    cfg = scale_config(scale, method, precision, dry)
    learner, _, _, batch = premade_batch(
        cfg, 600 if dry else (MANIPULATION_DATA_STEPS if scale == "full-batch" else SAC_DATA_STEPS), device
    )
    update = learner.update
    if mode != "eager":
        backend = "eager" if dry else "inductor"
        kwargs = {"mode": "reduce-overhead"} if mode == "cudagraphs" and not dry else {}
        update = torch.compile(learner.update, backend=backend, **kwargs)
    updates = DRY["updates"] if dry else (50 if scale == "full-batch" else 300)
    t0 = time.perf_counter()
    for _ in range(DRY["warmup"] if dry else 10):  # the compile happens here
        update(batch)
    _sync(device)
    warmup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(updates):
        update(batch)
    _sync(device)
    seconds = time.perf_counter() - t0
    return {
        "scale": scale,
        "method": method,
        "precision": precision,
        "mode": mode,
        "updates_per_s": round(updates / seconds, 2),
        "ms_per_update": round(1e3 * seconds / updates, 3),
        "warmup_s": round(warmup_s, 1),
        "updates": updates,
        "peak_memory_mb": round(torch.cuda.max_memory_allocated() / 2**20) if device == "cuda" else None,
    }


def bench_system(device: str, seconds: float, dry: bool, out_dir: Path) -> dict:
    """``sami-ray train`` on the -cpu preset with the learner on ``device`` for ``seconds`` (a dry run: until
    its first checkpoint, at most ``seconds``), then SIGINT."""
    overrides = [
        "algo.total_env_steps=100000000",
        "log.progress=false",
        f"log.root={out_dir}",
        "log.name=system",
        f"runtime.device={device}",
        "env.eval_splits=[]",
    ] + (
        [
            "algo.learning_starts=400",
            "runtime.chunk_steps=200",
            "sac.hidden=[32,32]",
            "encoder.hidden=16",
            "log.checkpoint_every=600",
        ]
        if dry
        else []
    )
    command = [
        sys.executable,
        "-m",
        "sami_ray.cli",
        "train",
        "--config",
        str(ROOT / "configs" / "halfcheetah-satesac-cpu.yaml"),
        "--eval-episodes",
        "0",
        *sum((["--set", o] for o in overrides), []),
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    started, checkpoints = time.monotonic(), out_dir / "system" / "checkpoints"
    while proc.poll() is None and time.monotonic() - started < seconds:
        if dry and any(checkpoints.glob("ckpt-*")):
            break
        time.sleep(0.5 if dry else 1)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    summary_file = out_dir / "system" / "summary.json"
    if not summary_file.is_file():
        raise RuntimeError(f"no summary (exit {proc.returncode}): {err.strip().splitlines()[-1:] or ''}")
    summary = json.loads(summary_file.read_text())
    # the steady state (after learning starts) where the run reached it, else the whole run's rates
    steady = summary.get("steady") or {
        "env_steps_per_s": summary["rates"][M.ENV_STEPS_PER_S],
        "updates_per_s": summary["rates"][M.UPDATES_PER_S],
    }
    return {
        "scale": "cpu-preset",
        "method": "satesac",
        "precision": "fp32",
        "mode": "system",
        "seconds": round(time.monotonic() - started, 1),
        "exit": proc.returncode,
        "status": summary["status"],
        "env_steps": summary["counters"]["env_steps"],
        "updates": summary["counters"]["updates"],
        "env_steps_per_s": round(steady["env_steps_per_s"], 1),
        "updates_per_s": round(steady["updates_per_s"], 2),
        "steady_state": bool(summary.get("steady")),
    }


def plan() -> list[tuple]:
    eager = [(s, m, p, "eager") for s in ("cpu-preset", "full-batch") for m in METHODS for p in PRECISIONS]
    return eager + COMPILED + [("cpu-preset", "satesac", "fp32", "system")]


def _dry_skips(mode: str, done_modes: set) -> bool:
    """A dry run traces one compiled row per mode (each costs seconds of tracing), not all of them."""
    return mode in ("compiled", "cudagraphs") and mode in done_modes


def run_plan(device: str, dry: bool, budget_s: float, out_dir: Path) -> list[dict]:
    began, rows, done_modes = time.monotonic(), [], set()
    for scale, method, precision, mode in plan():
        left = budget_s - (time.monotonic() - began)
        # the system row is last and its time is kept for it
        reserve = 0 if mode == "system" else SYSTEM_ROW_S
        cost = {"eager": EAGER_ROW_S, "system": SYSTEM_ROW_S}.get(mode, COMPILED_ROW_S)
        base = {"scale": scale, "method": method, "precision": precision, "mode": mode}
        if dry:
            skip = "skipped: a dry run traces one row per compile mode" if _dry_skips(mode, done_modes) else ""
        else:
            skip = "" if left - reserve >= cost else f"skipped: {left:.0f} s of the budget left"
        if skip:
            rows.append({**base, "error": skip})
            print(json.dumps(rows[-1]), flush=True)
            continue
        done_modes.add(mode)
        try:
            if device == "cuda":
                torch.cuda.reset_peak_memory_stats()
            rows.append(
                bench_system(device, DRY["system_s"] if dry else SYSTEM_S, dry, out_dir)
                if mode == "system"
                else bench_update(scale, method, precision, mode, device, dry)
            )
        except Exception as err:  # noqa: BLE001 - a failing row is reported, the others still run
            rows.append({**base, "error": f"{type(err).__name__}: {(str(err).splitlines() or [''])[0][:200]}"})
        finally:
            torch._dynamo.reset()  # compiled graphs of one row are not reused by the next
            if device == "cuda":
                torch.cuda.empty_cache()
        print(json.dumps(rows[-1]), flush=True)
    return rows


def markdown(rows: list[dict], m: dict, device: str, dry: bool, seconds: float) -> list[str]:
    gpu = torch.cuda.get_device_name(0) if device == "cuda" else "none (dry run on the CPU)"
    table = markdown_table(
        ["scale", "method", "precision", "mode", "updates/s", "ms/update", "warm-up s", "env steps/s", "note"],
        "llllrrrrl",
        [
            [
                r["scale"],
                r["method"],
                r["precision"],
                r["mode"],
                r.get("updates_per_s", ""),
                r.get("ms_per_update", ""),
                r.get("warmup_s", ""),
                r.get("env_steps_per_s", ""),
                r.get("error", r.get("status", "")),
            ]
            for r in rows
        ],
    )
    return [
        f"# The learner on a GPU ({'DRY RUN, ' if dry else ''}device: {gpu})",
        "",
        f"`tools/bench/bench_gpu.py` on {machine_line(m)}, torch {m['torch']}, {today()}, in {seconds / 60:.1f} min. "
        "Learner rows: `Learner.update` on one pre-made batch on the device (eager; compiled with "
        "inductor; compiled with CUDA graphs), fp32 with TF32 off, TF32, bf16 autocast. The system row: "
        f"`sami-ray train` on the HalfCheetah -cpu preset with the learner on the device for "
        f"{'its first checkpoint' if dry else f'{SYSTEM_S} s'}, stopped by SIGINT; its rates are the run's "
        "steady state.",
        "",
    ] + table


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dry-run", action="store_true", help="the plan on the CPU, small and fast (a test of the tool)")
    p.add_argument(
        "--budget",
        type=float,
        default=450.0,
        metavar="SECONDS",
        help="rows that would not fit are skipped (default 450: one 8-minute call with set-up)",
    )
    p.add_argument(
        "--out",
        type=Path,
        help="JSON file (the Markdown beside it); default results/bench/gpu.json, or a temporary folder for a dry run",
    )
    args = p.parse_args(argv)
    device = "cpu" if args.dry_run else "cuda"
    if device == "cuda" and not torch.cuda.is_available():
        print(
            "bench_gpu: error: no CUDA device (torch.cuda.is_available() is False); --dry-run runs on the CPU",
            file=sys.stderr,
        )
        return 2
    out = args.out or (
        Path(tempfile.mkdtemp(prefix="bench-gpu-")) / "gpu.json" if args.dry_run else RESULTS / "gpu.json"
    )
    os.environ["SAMI_TASKS_DIR"] = manipulation_tasks_dir()  # the full batch's 4 training tasks
    began = time.monotonic()
    with tempfile.TemporaryDirectory() as runs:
        rows = run_plan(device, args.dry_run, args.budget, Path(runs))
    m = machine()
    seconds = time.monotonic() - began
    write_results(
        out,
        {"device": device, "dry_run": args.dry_run, "machine": m, "seconds": round(seconds, 1), "rows": rows},
        markdown(rows, m, device, args.dry_run, seconds),
    )
    print(f"bench_gpu: wrote {out} and {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
