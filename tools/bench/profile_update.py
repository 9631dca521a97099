"""Where one learner update's time goes: thread-CPU timings and an operator profile by category.

    python -m tools.bench.profile_update tesac                    # the -cpu preset's batch
    python -m tools.bench.profile_update sac --data-steps 8000    # the HalfCheetah SAC batch

One pre-made batch of random-action data (the batch shapes of ``tools/bench/bench_throughput.py``), one torch
thread, warm-up updates first. Prints the update's time per round, the profiled operators' self CPU
time grouped into matmuls, the LSTM, the fused Adam and the rest, the top operators, and the rates of
the LSTM and of two matmul shapes alone, the numbers docs/performance.md's FLOP account compares against.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import torch

from tools.bench.bench_configs import METHOD_PRESETS, config
from tools.bench.bench_throughput import _premade_batch as premade_batch
from tools.common import Timer

CATEGORIES = {
    "matmul": {"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::addmv", "aten::mv"},
    "lstm": {
        "aten::mkldnn_rnn_layer",
        "aten::mkldnn_rnn_layer_backward",
        "aten::_thnn_fused_lstm_cell",
        "aten::_thnn_fused_lstm_cell_backward_impl",
    },
    "adam": {"aten::_fused_adam_"},
}


def cpu_ms_per_update(update, batch, n: int) -> float:
    with Timer() as t:
        for _ in range(n):
            update(batch)
    return 1e3 * t.cpu / n


def operator_profile(update, batch, n: int) -> dict:
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        for _ in range(n):
            update(batch)
    ops = sorted(
        ((e.key, e.count / n, e.self_cpu_time_total / 1e3 / n) for e in prof.key_averages()), key=lambda op: -op[2]
    )
    by_category = defaultdict(float)
    for name, _, ms in ops:
        by_category[next((c for c, names in CATEGORIES.items() if name in names), "other")] += ms
    return {
        "self_cpu_ms": sum(ms for *_, ms in ops),
        "calls": sum(c for _, c, _ in ops),
        "by_category_ms": dict(by_category),
        "top": ops[:25],
    }


def lstm_rates(lstm: torch.nn.LSTM, sequences: int, steps: int, n: int = 200) -> dict:
    """GFLOP/s of the encoder's LSTM alone at the batch's shape, forward and forward + backward."""
    x = torch.randn(sequences, steps, lstm.input_size)
    mac = 4 * lstm.hidden_size * (lstm.input_size + lstm.hidden_size) * sequences * steps
    out = {}
    for label, passes in (("forward", 1), ("forward_backward", 3)):

        def step(passes=passes):
            if passes == 1:
                with torch.no_grad():
                    lstm(x)
            else:
                lstm(x)[0].sum().backward()

        for _ in range(20):
            step()
        with Timer() as t:
            for _ in range(n):
                step()
        ms = 1e3 * t.cpu / n
        out[label] = {"ms": round(ms, 3), "gflop_per_s": round(2 * passes * mac / ms / 1e6, 1)}
    return out


def matmul_rate(rows: int, n: int = 2000) -> float:
    a, w = torch.randn(rows, 256), torch.randn(256, 256)
    for _ in range(50):
        a @ w
    with Timer() as t:
        for _ in range(n):
            a @ w
    return round(2 * rows * 256 * 256 * n / t.cpu / 1e9, 1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("method", choices=sorted(METHOD_PRESETS))
    p.add_argument(
        "--data-steps",
        type=int,
        default=40000,
        help="random-action env steps in the replay (enough for a contrastive draw; default 40000)",
    )
    p.add_argument("--updates", type=int, default=100, help="updates per timed round (3 rounds; default 100)")
    p.add_argument("--out", type=Path, help="also write the numbers as JSON here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    cfg = config(args.method, "reference")
    try:
        learner, _, _, batch = premade_batch(cfg, args.data_steps)
    except ValueError as err:
        p.error(f"--data-steps: {err}")
    cpu_ms_per_update(learner.update, batch, 30)  # warm-up
    rounds = [round(cpu_ms_per_update(learner.update, batch, args.updates), 2) for _ in range(3)]
    result = {
        "method": args.method,
        "ms_per_update_rounds": rounds,
        "profile": operator_profile(learner.update, batch, 20),
        "matmul_gflop_per_s": {"16x256x256": matmul_rate(16), "256x256x256": matmul_rate(256)},
    }
    encoder = getattr(learner, "encoder", None)
    if encoder is not None and isinstance(getattr(encoder, "lstm", None), torch.nn.LSTM):
        r = cfg.replay
        result["lstm"] = lstm_rates(encoder.lstm, r.batch_trajectories, r.burn_in + r.window + 1)
    prof = result["profile"]
    print(f"{args.method}: {rounds} ms CPU per update (rounds of {args.updates})")
    print(
        f"profiled: {prof['self_cpu_ms']:.2f} ms self CPU over {prof['calls']:.0f} operator calls per update; "
        + ", ".join(f"{k} {v:.2f} ms" for k, v in prof["by_category_ms"].items())
    )
    for name, calls, ms in prof["top"]:
        print(f"  {name:45s} {calls:7.1f} calls {ms:7.3f} ms")
    print("matmul GFLOP/s:", result["matmul_gflop_per_s"], "| LSTM:", result.get("lstm", "-"))
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
