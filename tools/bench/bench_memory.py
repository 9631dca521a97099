"""Memory over a long run: the driver's and the replay actor's resident memory, sampled while a real
`sami-ray train` runs on Ray, and the longest replay `add` (snapshots are written incrementally).

    python -m tools.bench.bench_memory --minutes 30      # writes results/bench/memory.{json,md}

The run is stopped with Ctrl-C (SIGINT) after ``--minutes``; it ends with a final checkpoint.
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

import psutil

from tools.common import ROOT

# small rings (filled within minutes, then evicting) and a snapshot every ring's worth of inserts
OVERRIDES = [
    "env.family=Pendulum",
    "env.eval_splits=[]",
    "algo.method=satesac",
    "algo.total_env_steps=100000000",
    "algo.learning_starts=1000",
    "algo.train_every=64",
    "algo.gradient_steps=4",
    "sac.hidden=[64,64]",
    "encoder.hidden=16",
    "contrast.k=8",
    "replay.capacity_per_task=8",
    "replay.batch_trajectories=8",
    "replay.window=16",
    "replay.burn_in=16",
    "runtime.num_workers=1",
    "runtime.envs_per_worker=4",
    "runtime.chunk_steps=200",
    "log.progress=false",
    "log.checkpoint_every=20000",
]


def _rss_mb(pred) -> float | None:
    for p in psutil.process_iter(["cmdline"]):
        try:
            if pred(" ".join(p.info["cmdline"] or [])):
                return p.memory_info().rss / 2**20
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return None


def measure(minutes: float, every_s: float, root: Path) -> dict:
    args = [
        sys.executable,
        "-m",
        "sami_ray.cli",
        "train",
        *sum((["--set", o] for o in OVERRIDES), []),
        "--set",
        f"log.root={root}",
        "--set",
        "log.name=memory",
        "--eval-episodes",
        "0",
    ]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    driver = psutil.Process(proc.pid)
    samples, t0 = [], time.monotonic()
    while time.monotonic() - t0 < minutes * 60 and proc.poll() is None:
        time.sleep(every_s)
        samples.append(
            {
                "t_s": round(time.monotonic() - t0, 1),
                "driver_mb": driver.memory_info().rss / 2**20,
                "replay_mb": _rss_mb(lambda c: "ReplayActor" in c),
            }
        )
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=300)
    summary = json.loads((root / "memory" / "summary.json").read_text())
    return {
        "minutes": round((time.monotonic() - t0) / 60, 1),
        "every_s": every_s,
        "samples": samples,
        "exit_code": proc.returncode,
        "counters": summary["counters"],
        "replay": summary["replay"],
    }


def _flat(samples: list, key: str) -> str:
    vals = [s[key] for s in samples if s[key] is not None]
    if not vals:
        return "not found"
    half = vals[len(vals) // 2 :]
    return f"{vals[0]:.0f} MB first, {min(half):.0f}-{max(half):.0f} MB over the second half, {vals[-1]:.0f} MB last"


def write(result: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "memory.json").write_text(json.dumps(result, indent=1))
    r, c = result["replay"], result["counters"]
    (out / "memory.md").write_text(f"""# Memory over a long run

`python -m tools.bench.bench_memory --minutes {result["minutes"]}`: a real `sami-ray train` on Ray (Pendulum
SaTESAC, rings of 8 trajectories per task, a snapshot every ring's worth of inserts), stopped with
Ctrl-C after **{result["minutes"]} minutes** on a shared 2-core machine (other jobs were running; a
longer run is `--minutes 30`). Resident memory sampled every {result["every_s"]:.0f} s (the first sample
falls in the start-up):

| process | resident memory |
|---|---|
| driver | {_flat(result["samples"], "driver_mb")} |
| replay actor | {_flat(result["samples"], "replay_mb")} |

The run made {c["env_steps"]} env steps, {c["episodes"]} episodes and {c["updates"]} updates; the replay
took {r["inserted_total"]} inserts into {r["capacity_per_task"]} x {len(r["per_task"])} ring slots (so
it evicted {r["inserted_total"] - r["trajectories"]}) and wrote {r["snapshots"]} snapshots. The longest
`add` (log append + store + one snapshot step; wall time inside the actor, so it includes the other
jobs' preemption) took **{r["max_add_s"] * 1000:.1f} ms**, not counting the actor's first `add`
({(r["first_add_s"] or 0) * 1000:.0f} ms: opening the log and Arrow's first-use costs); over the last
{min(r["inserted_total"] - 1, 4096)} adds the median was {r["recent_add_s_p50_p99"][0] * 1000:.2f} ms and the
99th percentile {r["recent_add_s_p50_p99"][1] * 1000:.2f} ms.
Exit code {result["exit_code"]} (130: stopped by Ctrl-C, as intended).
""")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--every", type=float, default=10.0, help="seconds between memory samples")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        write(measure(args.minutes, args.every, Path(tmp)), args.out)


if __name__ == "__main__":
    main()
