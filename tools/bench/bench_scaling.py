"""Sampling throughput against the number of rollout workers, on a simulated multi-node Ray cluster,
and object-store usage over time in a longer local run.

  scaling   for W in --workers: a ``ray.cluster_utils.Cluster`` with a head node (driver, replay,
            learner; 1 CPU) and W worker nodes (1 CPU each; SPREAD puts one rollout worker on each).
            Learning is light (one update per --train-every env steps) so the number is the sampling
            throughput of the whole system: workers stepping M envs with batched policy inference,
            trajectory inserts into the replay, driver bookkeeping. Rates are steady-state (from the
            first training round on, actor start-up excluded). Object-store bytes are sampled every
            second from every raylet; the row keeps the peak.
  series    one local Ray (this machine's cores), 2 workers, the reference schedule with small
            networks, for --series-seconds; every --every seconds it records the object-store bytes
            in use, the replay's size and the env steps, to show the store stays flat while the replay
            grows (workers hold at most max_inflight_inserts unacknowledged inserts; the replay copies
            every trajectory out of the store).

All raylets run on this one machine: with 2 cores, more than ~2 busy processes only share the same
cores, so the curve shows the runtime's overhead per worker, not the speed-up of real extra nodes.

    python -m tools.bench.bench_scaling                     # 1, 2, 4 workers and a 120 s series
    python -m tools.bench.bench_scaling --quick             # a smoke test of the tool
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
import threading
import time
from pathlib import Path

import ray

from sami_ray.config import load_config
from tools.bench.bench_configs import COMMON, METHOD_PRESETS
from tools.common import RESULTS, machine, machine_line, markdown_table, start_ray, today, write_results

os.environ.setdefault("RAY_DEDUP_LOGS", "0")

# The CPU preset of SaTESAC (MLP 256x256, LSTM 64, 16 windows x 16 steps), 200-step episodes.
BASE = (
    COMMON
    + METHOD_PRESETS["satesac"]
    + ["env.max_episode_steps=200", "env.eval_splits=[]", "runtime.envs_per_worker=4", "runtime.chunk_steps=200"]
)


def object_store_bytes(needed: bool = False) -> int | None:
    """Bytes in the object stores of all nodes (the raylets' own stats, as `ray memory`). ``used``
    counts every sealed object, also released ones the store keeps as an evictable cache until it
    needs the room; ``needed`` (primary copies) counts only objects some reference still holds."""
    try:
        from ray._private.internal_api import get_memory_info_reply, get_state_from_address

        reply = get_memory_info_reply(get_state_from_address(ray.get_runtime_context().gcs_address))
        st = reply.store_stats
        return int(st.object_store_bytes_primary_copy if needed else st.object_store_bytes_used)
    except Exception:  # noqa: BLE001 - private API: fall back to the text summary
        try:
            from ray._private.internal_api import memory_summary

            if needed:
                return None
            m = re.search(r"Plasma memory usage (\d+) MiB", memory_summary(stats_only=True))
            return int(m.group(1)) << 20 if m else None
        except Exception:  # noqa: BLE001
            return None


class Poller(threading.Thread):
    """Every ``every`` s: time, object-store bytes, and the named replay's size (once it exists)."""

    def __init__(self, run_name: str, every: float):
        super().__init__(daemon=True)
        self.run_name, self.every, self.rows, self.stop = run_name, every, [], threading.Event()
        self.t0 = time.monotonic()

    def run(self) -> None:
        replay = None
        while not self.stop.is_set():
            row = {
                "t_s": round(time.monotonic() - self.t0, 1),
                "object_store_bytes": object_store_bytes(),
                "object_store_needed_bytes": object_store_bytes(needed=True),
            }
            try:
                replay = replay or ray.get_actor(f"sami-ray/{self.run_name}/replay")
                st = ray.get(replay.stats.remote(), timeout=5)
                row.update(replay_trajectories=st["trajectories"], replay_transitions=st["transitions"])
            except (ValueError, ray.exceptions.RayError):
                replay = None
            self.rows.append(row)
            self.stop.wait(self.every)


def timed_run(cfg, run_name: str, every: float) -> tuple[dict, list]:
    from sami_ray.runtime.driver import run

    poller = Poller(run_name, every)
    poller.start()
    try:
        summary = run(cfg, eval_episodes=0)
    finally:
        poller.stop.set()
        poller.join(10)
    return summary, poller.rows


def bench_workers(workers: int, steps: int, train_every: int) -> dict:
    from ray.cluster_utils import Cluster

    store = 200 << 20
    cluster = Cluster(
        initialize_head=True,
        connect=False,
        head_node_args={"num_cpus": 1, "include_dashboard": False, "object_store_memory": store},
    )
    try:
        for _ in range(workers):
            cluster.add_node(num_cpus=1, object_store_memory=store)
        cluster.wait_for_nodes()
        start_ray(address=cluster.address)
        with tempfile.TemporaryDirectory() as tmp:
            name = f"scale-w{workers}"
            # learning starts once every env has finished two 200-step episodes: a replay with no
            # trajectory yet cannot serve the learner's first batch
            starts = max(train_every, 2 * workers * 4 * 200)
            cfg = load_config(
                None,
                BASE
                + [
                    f"runtime.num_workers={workers}",
                    f"algo.learning_starts={starts}",
                    f"algo.train_every={train_every}",
                    "algo.gradient_steps=1",
                    f"algo.total_env_steps={starts + steps}",
                    f"log.root={tmp}",
                    f"log.name={name}",
                ],
            )
            summary, polls = timed_run(cfg, name, 1.0)
        steady = summary["steady"]
        used = [p["object_store_bytes"] for p in polls if p["object_store_bytes"] is not None]
        return {
            "workers": workers,
            "nodes": workers + 1,
            "env_steps_per_s": round(steady["env_steps_per_s"], 1),
            "updates_per_s": round(steady["updates_per_s"], 3),
            "object_store_bytes": max(used) if used else None,
            "object_store_bytes_median": sorted(used)[len(used) // 2] if used else None,
            "steady_env_steps": steady["env_steps"],
            "steady_seconds": round(steady["seconds"], 1),
            "worker_failures": summary["counters"]["worker_failures"],
            "machine": machine(),
            "date": today(),
        }
    finally:
        ray.shutdown()
        cluster.shutdown()
        marker = Path("/tmp/ray/ray_current_cluster")
        if marker.exists() and marker.read_text().strip() == cluster.address:
            marker.unlink()


def bench_series(seconds: float, every: float) -> dict:
    """A longer local run (reference schedule, 2 workers) sampled every ``every`` s."""
    start_ray()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            # the run's length is a step budget: ~220 env steps/s is this preset's rate on the reference
            # schedule on 2 cores (the learner is the bottleneck), so the run lasts about ``seconds``
            name = "scale-series"
            cfg = load_config(
                None,
                BASE
                + [
                    "runtime.num_workers=2",
                    "algo.learning_starts=2000",
                    "algo.train_every=128",
                    "algo.gradient_steps=16",
                    f"algo.total_env_steps={2000 + int(seconds * 220)}",
                    "replay.capacity_per_task=200",
                    f"log.root={tmp}",
                    f"log.name={name}",
                ],
            )
            summary, polls = timed_run(cfg, name, every)
        used = [p["object_store_bytes"] for p in polls if p["object_store_bytes"] is not None]
        half = used[len(used) // 2 :]
        needed = [p["object_store_needed_bytes"] for p in polls if p["object_store_needed_bytes"] is not None]
        return {
            "workers": 2,
            "nodes": 1,
            "schedule": "reference (16 updates / 128 env steps)",
            "seconds": round(summary["steady"].get("seconds", 0), 1),
            "env_steps": summary["counters"]["env_steps"],
            "updates": summary["counters"]["updates"],
            "max_inflight_inserts": cfg.runtime.max_inflight_inserts,
            "object_store_bytes_max": max(used) if used else None,
            "object_store_bytes_median_second_half": sorted(half)[len(half) // 2] if half else None,
            "object_store_needed_bytes_max": max(needed) if needed else None,
            "replay_trajectories_end": summary["replay"]["trajectories"],
            "every_s": every,
            "samples": polls,
            "machine": machine(),
            "date": today(),
        }
    finally:
        ray.shutdown()


def mib(b) -> str:
    return "" if b is None else f"{b / 2**20:.1f}"


def write(rows: list[dict], series: dict | None, out: Path) -> None:
    first = (rows or [series])[0]
    lines = [
        f"# Sampling throughput vs rollout workers ({machine_line(first['machine'])}, {first['date']})",
        "",
        "Simulated multi-node cluster: every node is a raylet on this one machine. Head node: driver, "
        "replay and learner (1 CPU); one worker node (1 CPU) per rollout worker. SaTESAC CPU preset "
        "(MLP 256x256, LSTM 64), 4 envs per worker, learning light (1 update per 2000 env steps). "
        "With 2 physical cores, rows beyond 2 workers share the same cores: they measure the "
        "runtime's overhead per worker, not the speed-up real extra machines would give.",
        "",
    ]
    lines += markdown_table(
        ["workers", "nodes", "env steps/s", "updates/s", "object store peak (MiB)", "steady s"],
        "rrrrrr",
        [
            [
                r["workers"],
                r["nodes"],
                f"{r['env_steps_per_s']:,.0f}",
                f"{r['updates_per_s']:.2f}",
                mib(r["object_store_bytes"]),
                r["steady_seconds"],
            ]
            for r in rows
        ],
    )
    if series:
        lines += [
            "",
            f"## Object store over a {series['seconds']} s local run (2 workers, {series['schedule']})",
            "",
            f"{series['env_steps']:,} env steps, {series['updates']:,} updates; replay ends with "
            f"{series['replay_trajectories_end']} trajectories; object store max "
            f"{mib(series['object_store_bytes_max'])} MiB, median of the second half "
            f"{mib(series['object_store_bytes_median_second_half'])} MiB; needed (objects still "
            f"referenced) max {mib(series.get('object_store_needed_bytes_max'))} MiB.",
            "",
        ]
        lines += markdown_table(
            ["t (s)", "object store used (MiB)", "needed (MiB)", "replay trajectories"],
            "rrrr",
            [
                [
                    p["t_s"],
                    mib(p["object_store_bytes"]),
                    mib(p.get("object_store_needed_bytes")),
                    p.get("replay_trajectories", ""),
                ]
                for p in series["samples"]
            ],
        )
    write_results(out, {"scaling": rows, "object_store_series": series}, lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workers", default="1,2,4")
    p.add_argument("--steps", type=int, default=40000, help="measured env steps per scaling run")
    p.add_argument("--train-every", type=int, default=2000)
    p.add_argument("--series-seconds", type=float, default=120.0)
    p.add_argument("--every", type=float, default=2.0)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", type=Path, default=RESULTS / "scaling.json")
    args = p.parse_args()
    steps = 4000 if args.quick else args.steps
    rows = []
    for w in [int(x) for x in args.workers.split(",") if x]:
        rows.append(bench_workers(w, steps, args.train_every))
        print(json.dumps({k: v for k, v in rows[-1].items() if k != "machine"}), flush=True)
    if not rows and args.out.exists():  # --workers "": rerun only the series, keep the rows
        rows = json.loads(args.out.read_text())["scaling"]
    series = None
    if args.series_seconds > 0:
        series = bench_series(20.0 if args.quick else args.series_seconds, args.every)
        print(json.dumps({k: v for k, v in series.items() if k not in ("machine", "samples")}), flush=True)
    write(rows, series, args.out)
    print(f"wrote {args.out} and {args.out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
