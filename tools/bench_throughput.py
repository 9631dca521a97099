"""Throughput of sami-ray against the limits of this machine (and, where installed, its peers).

Measures in one run, on the same machine:
  bare-env        gymnasium HalfCheetah-v5, random actions, one process
  rollout-worker  our environment loop: M task envs + batched policy inference (encoder + actor)
  bare-update     one learner update in a plain single-process loop on a pre-made batch of tensors
  learner-actor   the learner actor pulling batches from the replay actor (prefetch) in a real Ray run
  sami-ray-<m>    the whole system (driver, workers, replay, learner) for method m and a schedule,
                  steady state after learning starts

Rows go to results/bench/throughput.json (replacing rows of the same system and schedule, keeping
the others) and a Markdown table beside it.

    python tools/bench_throughput.py                      # the default set
    python tools/bench_throughput.py --systems bare-env,bare-update --quick
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sami_ray.algo.learner import Learner, _as_tensors  # noqa: E402
from sami_ray.algo.policy import Policy  # noqa: E402
from sami_ray.algo.rollout import EnvLoop  # noqa: E402
from sami_ray.algo.specs import env_factory, learner_spec, probe_env, replay_spec  # noqa: E402
from sami_ray.config import Config, load_config  # noqa: E402
from sami_ray.replay.buffer import TrajectoryReplay  # noqa: E402
from sami_ray.types import ContrastBatch, LearnerBatch  # noqa: E402

# Same network sizes and batch for every system: MLP 256x256, 256 transitions per RL batch.
SCHEDULES = {"utd1": ["algo.train_every=1", "algo.gradient_steps=1"],
             "reference": ["algo.train_every=128", "algo.gradient_steps=16"]}
COMMON = ["env.family=HalfCheetah", "sac.hidden=[256,256]", "sac.gamma=0.99", "log.progress=false"]
METHOD_PRESETS = {
    # plain SAC: 256 independent transitions
    "sac": ["algo.method=sac", "replay.batch_trajectories=256", "replay.window=1", "replay.burn_in=0"],
    # CPU preset of the encoder methods: 16 windows x 16 steps = 256 transitions, LSTM 64
    "tesac": ["algo.method=tesac", "encoder.hidden=64", "replay.batch_trajectories=16", "replay.window=16",
              "replay.burn_in=16"],
    "satesac": ["algo.method=satesac", "encoder.hidden=64", "replay.batch_trajectories=16",
                "replay.window=16", "replay.burn_in=16", "contrast.k=16", "contrast.window=32"],
}


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {"cores": os.cpu_count(), "cpu": cpu, "gpu": gpu, "torch": torch.__version__}


def row(system: str, schedule: str, env_steps_per_s: float | None, updates_per_s: float | None,
        **extra) -> dict:
    return {"system": system, "schedule": schedule,
            "env_steps_per_s": None if env_steps_per_s is None else round(env_steps_per_s, 2),
            "updates_per_s": None if updates_per_s is None else round(updates_per_s, 2),
            "machine": machine(), "date": datetime.date.today().isoformat(), **extra}


def config(method: str, schedule: str = "reference", extra: list[str] | None = None) -> Config:
    return load_config(None, COMMON + METHOD_PRESETS[method] + SCHEDULES[schedule] + (extra or []))


# ---- the limits of this machine -------------------------------------------------------------------
def bench_bare_env(steps: int) -> dict:
    import gymnasium as gym

    env = gym.make("HalfCheetah-v5")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return row("bare-env", "-", steps / (time.perf_counter() - t), None, steps=steps)


def bench_rollout_worker(steps: int, method: str = "satesac", envs: int = 4) -> dict:
    torch.set_num_threads(1)
    cfg = config(method)
    spec = learner_spec(cfg, probe_env(cfg))
    loop = EnvLoop(env_factory(cfg), envs, Policy(spec), cfg.replay.state_stride, seed=0)
    loop.collect(envs * 50)
    t = time.perf_counter()
    loop.collect(steps)
    return row("rollout-worker", "-", steps / (time.perf_counter() - t), None, method=method, envs=envs,
               notes=f"{envs} HalfCheetah task envs, one batched encoder+actor call per step, 1 thread")


def _random_trajectories(cfg: Config, steps: int) -> tuple[list, Learner]:
    learner = Learner(learner_spec(cfg, probe_env(cfg)))
    loop = EnvLoop(env_factory(cfg), 4, Policy.from_learner(learner), cfg.replay.state_stride, seed=0)
    trajs, _ = loop.collect(steps, random_actions=True)
    return trajs, learner


def bench_bare_update(method: str, updates: int, threads: int) -> dict:
    torch.set_num_threads(threads)
    cfg = config(method)
    trajs, learner = _random_trajectories(cfg, 8000)
    replay = TrajectoryReplay(replay_spec(cfg, probe_env(cfg)))
    for traj in trajs:
        replay.add(traj)
    b = replay.sample()
    pre = LearnerBatch(_as_tensors(b.rl, learner.device),
                       None if b.contrast is None else ContrastBatch(*(_as_tensors(x, learner.device)
                                                                      for x in b.contrast)))
    for _ in range(10):
        learner.update(pre)
    t = time.perf_counter()
    for _ in range(updates):
        learner.update(pre)
    return row("bare-update", method, None, updates / (time.perf_counter() - t), threads=threads,
               notes="Learner.update on one pre-made batch of tensors, no sampling")


def bench_learner_actor(method: str, updates: int, threads: int) -> dict:
    import ray

    from sami_ray.runtime.actors import LearnerActor, ReplayActor

    cfg = config(method)
    trajs, _ = _random_trajectories(cfg, 8000)
    env = probe_env(cfg)
    replay_actor = ReplayActor.options(num_cpus=0).remote(replay_spec(cfg, env))
    ray.get([replay_actor.add.remote(traj) for traj in trajs])
    actor = LearnerActor.options(num_cpus=1).remote(learner_spec(cfg, env), replay_actor, threads, "cpu")
    ray.get(actor.train.remote(10))
    t = time.perf_counter()
    ray.get(actor.train.remote(updates))
    rate = updates / (time.perf_counter() - t)
    for a in (actor, replay_actor):
        ray.kill(a)
    return row("learner-actor", method, None, rate, threads=threads,
               notes="LearnerActor.train pulling every batch from the ReplayActor, next one prefetched")


# ---- the whole system ---------------------------------------------------------------------------
def bench_system(method: str, schedule: str, measured_steps: int, learning_starts: int,
                 learner_threads: int) -> dict:
    from sami_ray.runtime.driver import run

    with tempfile.TemporaryDirectory() as tmp:
        cfg = config(method, schedule, [f"algo.learning_starts={learning_starts}",
                                        f"algo.total_env_steps={learning_starts + measured_steps}",
                                        f"runtime.learner_threads={learner_threads}",
                                        f"log.root={tmp}", "log.name=bench", "env.eval_splits=[]"])
        summary = run(cfg, eval_episodes=0)
    steady = summary["steady"]
    return row(f"sami-ray-{method}", schedule, steady["env_steps_per_s"], steady["updates_per_s"],
               env_steps=steady["env_steps"], updates=steady["updates"], seconds=round(steady["seconds"], 1),
               learner_threads=learner_threads,
               notes="driver + 1 rollout worker (4 envs) + replay + learner actors, after learning starts")


# ---- output ---------------------------------------------------------------------------------------
def write(rows: list[dict], out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    old = json.loads(out.read_text()) if out.exists() else []
    key = lambda r: (r["system"], r["schedule"])  # noqa: E731
    fresh = {key(r) for r in rows}
    merged = [r for r in old if key(r) not in fresh] + rows
    out.write_text(json.dumps(merged, indent=1) + "\n")
    lines = ["| system | schedule | env steps/s | updates/s | date | machine | notes |",
             "|---|---|---:|---:|---|---|---|"]
    for r in merged:
        m = r["machine"]
        mach = f"{m['cores']} cores, {m['cpu']}" + (f", {m['gpu']}" if m.get("gpu") else "")
        fmt = lambda v: "" if v is None else f"{v:,.1f}"  # noqa: E731
        lines.append(f"| {r['system']} | {r['schedule']} | {fmt(r['env_steps_per_s'])} | "
                     f"{fmt(r['updates_per_s'])} | {r['date']} | {mach} | {r.get('notes', '')} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--systems", default="bare-env,rollout-worker,bare-update,learner-actor,sami-ray")
    p.add_argument("--methods", default="sac,tesac,satesac")
    p.add_argument("--schedules", default="utd1,reference")
    p.add_argument("--quick", action="store_true", help="small step counts (a smoke test of the tool)")
    p.add_argument("--threads", type=int, default=1, help="torch threads of the learner")
    p.add_argument("--out", type=Path, default=ROOT / "results/bench/throughput.json")
    args = p.parse_args()
    systems, methods = args.systems.split(","), args.methods.split(",")
    q = args.quick
    rows = []

    def emit(r: dict) -> None:
        print(json.dumps({k: v for k, v in r.items() if k != "machine"}), flush=True)
        rows.append(r)

    if "bare-env" in systems:
        emit(bench_bare_env(2000 if q else 20000))
    if "rollout-worker" in systems:
        emit(bench_rollout_worker(400 if q else 8000))
    for method in methods:
        if "bare-update" in systems:
            emit(bench_bare_update(method, 10 if q else 200, args.threads))
    needs_ray = {"learner-actor", "sami-ray"} & set(systems)
    if needs_ray:
        import ray

        ray.init(address="local", num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
        for method in methods:
            if "learner-actor" in systems:
                emit(bench_learner_actor(method, 10 if q else 200, args.threads))
        if "sami-ray" in systems:
            for schedule in args.schedules.split(","):
                for method in methods:
                    steps = (256 if q else 2000) if schedule == "utd1" else (512 if q else 8192)
                    emit(bench_system(method, schedule, steps, 1000 if q else 5000, args.threads))
        ray.shutdown()
    write(rows, args.out)
    print(f"wrote {args.out} and {args.out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
