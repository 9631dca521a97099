"""Does a compiled learner update pay on this CPU? Eager against torch.compile (inductor, with the Python
or the C++ wrapper), per method, with the compile time cold and from the cache.

    python -m tools.bench.bench_compile                       # sac, tesac, satesac; ~15-30 min
    python -m tools.bench.bench_compile --methods tesac --modes eager inductor-cpp

Each (method, mode, cache) cell runs in a fresh process on one torch thread: 8 pre-made batches of
random-action data, cycled (the shapes of ``tools/bench/bench_throughput.py``), the first 3 updates timed on
the wall clock (that is where compiling happens; inductor compiles in worker processes, so thread CPU time
would miss it), warm-up updates, then 3 rounds of thread-CPU milliseconds per update. ``cold`` starts
from an empty inductor cache, ``warm`` from the cache the cold cell left, as a second run on the same
machine would. The first updates' losses are compared with eager's from the same seed (compiling
changes the order of floating-point operations, not the maths). Writes ``results/bench/compile.json``
and ``.md``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tools.common import RESULTS, ROOT, Timer, machine, machine_line, today, write_results

# (what is compiled, inductor options): the whole ``Learner.update`` (graph breaks at every host sync and
# optimiser step), or each network's forward on its own (``nn.Module.compile``: the losses, the masks and
# the optimiser steps stay eager)
MODES = {
    "eager": None,
    "inductor": ("update", {}),
    "inductor-cpp": ("update", {"cpp_wrapper": True}),
    "modules": ("modules", {}),
    "modules-cpp": ("modules", {"cpp_wrapper": True}),
}
BATCHES = 8  # distinct batches, cycled: their valid-step counts may differ, as in training
CHECKED_LOSSES = ("critic", "actor", "alpha", "contrastive")


def cell(method: str, mode: str, updates: int, data_steps: int) -> dict:
    """One cell, in this process: compile time, CPU ms per update, the first updates' losses."""
    import torch
    from bench_configs import config
    from bench_throughput import _premade_batches

    torch.set_num_threads(1)
    learner, _, _, batches = _premade_batches(config(method, "reference"), data_steps, BATCHES)
    update = learner.update
    if MODES[mode] is not None:
        import torch._inductor.config

        # the noise draws of eager torch, so that the first losses can be compared with eager's
        torch._inductor.config.fallback_random = True
        what, options = MODES[mode]
        if what == "update":
            update = torch.compile(learner.update, options=options)
        else:
            for module in learner._modules().values():
                module.compile(options=options)
    counter = itertools.count()

    def step():
        return update(batches[next(counter) % BATCHES])

    t0 = time.perf_counter()
    first = [step() for _ in range(3)]
    first_s = time.perf_counter() - t0
    for _ in range(20):
        step()
    rounds = []
    for _ in range(3):
        with Timer() as t:
            for _ in range(updates):
                step()
        rounds.append(1e3 * t.cpu / updates)
    return {
        "method": method,
        "mode": mode,
        "first_3_updates_s": round(first_s, 2),
        "ms_per_update_rounds": [round(r, 2) for r in rounds],
        "ms_per_update": round(statistics.median(rounds), 2),
        "first_losses": [{k: m[k] for k in CHECKED_LOSSES if k in m} for m in first],
    }


def run_cell(method: str, mode: str, cache: Path, updates: int, data_steps: int) -> dict:
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(cache)}
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "tools.bench.bench_compile",
            "--cell",
            method,
            mode,
            "--updates",
            str(updates),
            "--data-steps",
            str(data_steps),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    if done.returncode != 0:
        return {"method": method, "mode": mode, "error": (done.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def max_relative_difference(a: list[dict], b: list[dict]) -> float:
    return max(abs(x[k] - y[k]) / max(abs(y[k]), 1e-12) for x, y in zip(a, b) for k in y)


def markdown(rows: list[dict], m: dict) -> list[str]:
    lines = [
        f"# Compiled learner update ({today()}, {machine_line(m)}, torch {m['torch']})",
        "",
        "One torch thread, 8 pre-made batches cycled; each cell a fresh process. *inductor*: the whole update "
        "compiled; *modules*: each network's forward compiled, the rest eager; *-cpp*: inductor's C++ "
        "wrapper. *first 3 updates*: wall time, "
        "the compile included (`cold`: empty inductor cache; `warm`: the cache of the cold cell). "
        "*ms / update*: thread CPU, median of 3 rounds after 20 warm-up updates. *vs eager*: eager's "
        "ms over this mode's. *losses*: the largest relative difference of the first 3 updates' losses "
        "from eager's.",
        "",
        "| method | mode | cache | first 3 updates (s) | ms / update | vs eager | losses |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['method']} | {r['mode']} | {r.get('cache', '-')} | error: {r['error'][:120]} | | | |")
            continue
        lines.append(
            f"| {r['method']} | {r['mode']} | {r['cache']} | {r['first_3_updates_s']} | "
            f"{r['ms_per_update']} | {r.get('speedup', '-')} | {r.get('loss_difference', '-')} |"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--methods", nargs="+", default=["sac", "tesac", "satesac"])
    p.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    p.add_argument("--updates", type=int, default=100, help="updates per timed round (default 100)")
    p.add_argument(
        "--data-steps",
        type=int,
        default=40000,
        help="random-action env steps in the replay of tesac and satesac (sac always fills bench_configs.SAC_DATA_STEPS)",
    )
    p.add_argument("--out", type=Path, default=RESULTS / "compile.json")
    p.add_argument("--cell", nargs=2, metavar=("METHOD", "MODE"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    from bench_configs import SAC_DATA_STEPS

    if args.cell:
        print(json.dumps(cell(*args.cell, args.updates, args.data_steps)))
        return 0
    rows = []
    for method in args.methods:
        eager = None
        for mode in args.modes:
            cache = Path(tempfile.mkdtemp(prefix="inductor-cache-"))
            for label in ("cold",) if mode == "eager" else ("cold", "warm"):
                r = {
                    **run_cell(
                        method, mode, cache, args.updates, SAC_DATA_STEPS if method == "sac" else args.data_steps
                    ),
                    "cache": label,
                }
                if mode == "eager":
                    eager = r
                elif eager is not None and "error" not in r and "error" not in eager:
                    r["speedup"] = round(eager["ms_per_update"] / r["ms_per_update"], 2)
                    r["loss_difference"] = f"{max_relative_difference(r['first_losses'], eager['first_losses']):.1e}"
                rows.append(r)
                print(json.dumps({k: v for k, v in r.items() if k != "first_losses"}), flush=True)
    m = machine()
    write_results(args.out, {"machine": m, "date": today(), "rows": rows}, markdown(rows, m))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
