"""Throughput of sami-ray against the limits of this machine and against its peers, in one run.

Measures, on the same machine and in the same process tree:
  bare-env        gymnasium HalfCheetah-v5, random actions, one process
  rollout-worker  our environment loop: M task envs + batched policy inference (encoder + actor)
  bare-update     one learner update in a plain single-process loop on a pre-made batch of tensors
  learner-actor   the learner actor pulling batches from the replay actor (prefetch) in a real Ray run
  sami-ray-<m>    the whole system (driver, workers, replay, learner) for method m and a schedule,
                  steady state after learning starts
  sb3-sac         stable-baselines3 SAC, same networks, batch and schedule (tools/bench_peers.py)
  rllib-sac       RLlib SAC, same networks, batch and schedule (tools/bench_peers.py)

Schedules: ``utd1`` (one gradient step per env step) and ``reference`` (16 every 128 env steps), both
HalfCheetah-v5 with MLP 256x256 and batch 256; ``reference-manipulation`` is the reference code's
manipulation batch on our Fetch task with 4 training tasks: 256 whole trajectories (<= 50 steps) per
RL batch, contrastive K 256, MLP 512x3, LSTM 128, 16 gradient steps every 512 env steps.

sami-ray-sac and sb3-sac are measured twice, in the order sb3, ours, ours, sb3 (ABBA), and averaged,
so that a drifting load on this shared machine does not favour either. Every torch process runs with
``--threads`` threads (default 1: the host is shared; 2-thread timings are unreliable under load).

Rows go to results/bench/throughput.json (replacing rows of the same system, schedule and method,
keeping the others) and a Markdown table with the ratios against the targets beside it.

    python tools/bench_throughput.py --manipulation-threads 2   # everything (~20 min on 2 cores)
    python tools/bench_throughput.py --quick          # a smoke test of the tool (~4 min)
    python tools/bench_throughput.py --systems bare-env,bare-update --quick
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))
# Large tensors (the manipulation batch) on transparent huge pages: 2 MB pages instead of 4 kB page
# faults on every fresh allocation. Read once by torch's CPU allocator, so set before torch loads;
# Ray workers inherit it through ray.init's runtime_env below.
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
import yaml  # noqa: E402

from sami_ray.algo.learner import Learner  # noqa: E402
from sami_ray.algo.policy import Policy  # noqa: E402
from sami_ray.algo.rollout import EnvLoop  # noqa: E402
from sami_ray.algo.specs import env_factory, learner_spec, probe_env, replay_spec  # noqa: E402
from sami_ray.config import PRECISIONS, Config, load_config  # noqa: E402
from sami_ray.replay.buffer import TrajectoryReplay  # noqa: E402
from sami_ray.runtime.actors import PREFETCH_BATCHES  # noqa: E402
from sami_ray.types import LearnerBatch  # noqa: E402

# HalfCheetah: the same network sizes and batch for every system: MLP 256x256, 256 transitions per batch.
SCHEDULES = {"utd1": ["algo.train_every=1", "algo.gradient_steps=1"],
             "reference": ["algo.train_every=128", "algo.gradient_steps=16"],
             "reference-manipulation": ["algo.train_every=512", "algo.gradient_steps=16"]}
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
# The reference code's manipulation batch, on our Fetch task restricted to 4 training tasks.
MANIPULATION = ["env.family=Fetch", f"env.train_split={'train4'}", "sac.hidden=[512,512,512]",
                "encoder.hidden=128", "replay.batch_mode=full", "replay.batch_trajectories=256",
                "contrast.k=256", "contrast.window=0", "log.progress=false"]
# What the reference code reached on 2 such cores (updates/s, env steps/s), and our targets.
PAPER_MANIPULATION = {"satesac": (0.32, 10.0), "tesac": (0.78, 23.0)}
TARGETS = [  # (name, numerator row, denominator row, field, target ratio)
    ("sami-ray-sac / sb3-sac, utd1", ("sami-ray-sac", "utd1"), ("sb3-sac", "utd1"), "env_steps_per_s", 1.15),
    ("sami-ray-sac / sb3-sac, reference", ("sami-ray-sac", "reference"), ("sb3-sac", "reference"),
     "env_steps_per_s", 1.4),
    ("sami-ray-sac / rllib-sac, utd1", ("sami-ray-sac", "utd1"), ("rllib-sac", "utd1"), "env_steps_per_s", 3.0),
    ("sami-ray-sac / rllib-sac, reference", ("sami-ray-sac", "reference"), ("rllib-sac", "reference"),
     "env_steps_per_s", 3.0),
    ("learner-actor / bare-update, sac", ("learner-actor", "-", "sac"), ("bare-update", "-", "sac"),
     "updates_per_s", 0.9),
    ("rollout-worker (4 envs) / bare-env", ("rollout-worker", "-", "satesac", 4), ("bare-env", "-"),
     "env_steps_per_s", 0.5),
    ("rollout-worker (8 envs) / bare-env", ("rollout-worker", "-", "satesac", 8), ("bare-env", "-"),
     "env_steps_per_s", 0.5),
    ("rollout-worker (16 envs) / bare-env", ("rollout-worker", "-", "satesac", 16), ("bare-env", "-"),
     "env_steps_per_s", 0.5),
]


def manipulation_tasks_dir() -> str:
    """A copy of configs/tasks whose Fetch file has a 4-task training split ``train4`` (configs untouched)."""
    tmp = Path(tempfile.mkdtemp(prefix="sami-bench-tasks-"))
    for f in (ROOT / "configs" / "tasks").glob("*.yaml"):
        shutil.copy(f, tmp / f.name)
    fetch = yaml.safe_load((tmp / "fetch.yaml").read_text())
    fetch["splits"]["train4"] = {"tasks": fetch["splits"]["train"]["tasks"][:4]}
    (tmp / "fetch.yaml").write_text(yaml.safe_dump(fetch, sort_keys=False))
    return str(tmp)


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
            "env_steps_per_s": None if env_steps_per_s is None else round(env_steps_per_s, 3),
            "updates_per_s": None if updates_per_s is None else round(updates_per_s, 3),
            "machine": machine(), "date": datetime.date.today().isoformat(),
            "loadavg1": round(os.getloadavg()[0], 2), **extra}


def config(method: str, schedule: str = "reference", extra: list[str] | None = None,
           precision: str = "fp32") -> Config:
    extra = (extra or []) + [f"runtime.learner_precision={precision}"]
    if schedule == "reference-manipulation":
        return load_config(None, MANIPULATION + [f"algo.method={method}"] + SCHEDULES[schedule] + extra)
    return load_config(None, COMMON + METHOD_PRESETS[method] + SCHEDULES[schedule] + extra)


def shape_of(method: str) -> str:
    """The batch shape a learner row is measured at: HalfCheetah presets ('-') or the manipulation batch."""
    return "-" if method == "sac" else "reference-manipulation"


def learner_config(method: str, precision: str = "fp32") -> tuple[str, Config]:
    """(batch shape, config) of a learner row: the SAC batch of the reference schedule, or the manipulation one."""
    shape = shape_of(method)
    return shape, config(method, "reference" if shape == "-" else shape, precision=precision)


# ---- the limits of this machine -------------------------------------------------------------------
def bench_bare_env(steps: int) -> dict:
    import gymnasium as gym

    env = gym.make("HalfCheetah-v5")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
    t, c = time.perf_counter(), time.thread_time()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return row("bare-env", "-", steps / (time.perf_counter() - t), None, steps=steps,
               cpu_steps_per_s=round(steps / (time.thread_time() - c), 1))


def bench_rollout_worker(steps: int, method: str = "satesac", envs: int = 4) -> dict:
    torch.set_num_threads(1)
    cfg = config(method)
    spec = learner_spec(cfg, probe_env(cfg))
    loop = EnvLoop(env_factory(cfg), envs, Policy(spec), cfg.replay.state_stride, seed=0)
    loop.collect(envs * 50)
    t, c = time.perf_counter(), time.thread_time()
    loop.collect(steps)
    return row("rollout-worker", "-", steps / (time.perf_counter() - t), None, method=method, envs=envs,
               cpu_steps_per_s=round(steps / (time.thread_time() - c), 1),
               notes=f"{envs} HalfCheetah task envs, one batched encoder+actor call per step, 1 thread")


def _random_trajectories(cfg: Config, steps: int) -> tuple[list, Learner]:
    learner = Learner(learner_spec(cfg, probe_env(cfg)))
    loop = EnvLoop(env_factory(cfg), 4, Policy.from_learner(learner), cfg.replay.state_stride, seed=0)
    trajs, _ = loop.collect(steps, random_actions=True)
    return trajs, learner


def _premade_batch(cfg: Config, data_steps: int) -> tuple[Learner, list, LearnerBatch, LearnerBatch]:
    """A learner, random-action trajectories, one replay batch of them (numpy) and that batch as tensors."""
    trajs, learner = _random_trajectories(cfg, data_steps)
    replay = TrajectoryReplay(replay_spec(cfg, probe_env(cfg)))
    for traj in trajs:
        replay.add(traj)
    b = replay.sample()
    return learner, trajs, b, learner.to_device(b)


def _batch_note(batch: LearnerBatch) -> dict:
    rl = batch.rl
    out = {"rl_transitions": int(np.asarray(rl.mask).sum()), "rl_padded": int(np.asarray(rl.mask).size)}
    if batch.contrast is not None:
        out["contrast_steps"] = [int(np.asarray(x.mask).sum()) for x in batch.contrast]
    return out


def bench_bare_update(method: str, updates: int, threads: int, data_steps: int, precision: str = "fp32") -> dict:
    torch.set_num_threads(threads)
    shape, cfg = learner_config(method, precision)
    learner, _, b, pre = _premade_batch(cfg, data_steps)
    for _ in range(min(10, updates)):
        learner.update(pre)
    t, c = time.perf_counter(), time.thread_time()
    for _ in range(updates):
        learner.update(pre)
    wall, cpu = time.perf_counter() - t, time.thread_time() - c
    return row("bare-update", shape, None, updates / wall, method=method, threads=threads, precision=precision,
               cpu_ms_per_update=round(1e3 * cpu / updates, 2), **_batch_note(b),
               notes="Learner.update on one pre-made batch of tensors, no sampling")


def _learner_actor(cfg: Config, trajs: list, threads: int, warmup: int) -> tuple:
    """(learner actor, replay actor holding ``trajs``), the learner warmed up by ``warmup`` updates."""
    import ray

    from sami_ray.runtime.actors import LearnerActor, ReplayActor

    env = probe_env(cfg)
    replay_actor = ReplayActor.options(num_cpus=0).remote(replay_spec(cfg, env))
    ray.get([replay_actor.add.remote(traj) for traj in trajs])
    actor = LearnerActor.options(num_cpus=1).remote(learner_spec(cfg, env), replay_actor, threads, "cpu")
    ray.get(actor.train.remote(warmup))
    return actor, replay_actor


LEARNER_ACTOR_NOTE = (f"LearnerActor.train pulling every batch from the ReplayActor, "
                      f"{PREFETCH_BATCHES} batches per round trip, the next ones requested at once")


def bench_learner_actor(method: str, updates: int, threads: int, data_steps: int, precision: str = "fp32") -> dict:
    import ray

    shape, cfg = learner_config(method, precision)
    trajs, _ = _random_trajectories(cfg, data_steps)
    actor, replay_actor = _learner_actor(cfg, trajs, threads, min(10, updates))
    t = time.perf_counter()
    ray.get(actor.train.remote(updates))
    rate = updates / (time.perf_counter() - t)
    for a in (actor, replay_actor):
        ray.kill(a)
    return row("learner-actor", shape, None, rate, method=method, threads=threads, precision=precision,
               notes=LEARNER_ACTOR_NOTE)


def bench_learner_pair(method: str, updates: int, threads: int, data_steps: int, rounds: int = 3) -> list[dict]:
    """bare-update and learner-actor interleaved (bare, actor, bare, actor, ...) on the same data, so that
    a change of load between the two does not decide their ratio. Means over the rounds."""
    import ray

    torch.set_num_threads(threads)
    shape, cfg = learner_config(method)
    learner, trajs, b, pre = _premade_batch(cfg, data_steps)
    actor, replay_actor = _learner_actor(cfg, trajs, threads, min(10, updates))
    for _ in range(min(10, updates)):
        learner.update(pre)
    bare, remote, cpu = [], [], []
    for _ in range(rounds):
        t, c = time.perf_counter(), time.thread_time()
        for _ in range(updates):
            learner.update(pre)
        bare.append(updates / (time.perf_counter() - t))
        cpu.append(1e3 * (time.thread_time() - c) / updates)
        t = time.perf_counter()
        ray.get(actor.train.remote(updates))
        remote.append(updates / (time.perf_counter() - t))
    for a in (actor, replay_actor):
        ray.kill(a)
    mean = lambda v: sum(v) / len(v)  # noqa: E731
    return [row("bare-update", shape, None, mean(bare), method=method, threads=threads,
                cpu_ms_per_update=round(mean(cpu), 2), rounds=[round(x, 2) for x in bare], **_batch_note(b),
                notes="Learner.update on one pre-made batch of tensors, no sampling; interleaved with "
                      "learner-actor"),
            row("learner-actor", shape, None, mean(remote), method=method, threads=threads,
                rounds=[round(x, 2) for x in remote],
                notes=LEARNER_ACTOR_NOTE + "; interleaved with bare-update")]


# ---- the whole system ---------------------------------------------------------------------------
def bench_system(method: str, schedule: str, measured_steps: int, learning_starts: int,
                 learner_threads: int, precision: str = "fp32") -> dict:
    from sami_ray.runtime.driver import run

    with tempfile.TemporaryDirectory() as tmp:
        cfg = config(method, schedule, [f"algo.learning_starts={learning_starts}",
                                        f"algo.total_env_steps={learning_starts + measured_steps}",
                                        f"runtime.learner_threads={learner_threads}",
                                        f"log.root={tmp}", "log.name=bench", "env.eval_splits=[]"],
                     precision)
        summary = run(cfg, eval_episodes=0)
    steady = summary["steady"]
    return row(f"sami-ray-{method}", schedule, steady["env_steps_per_s"], steady["updates_per_s"],
               env_steps=steady["env_steps"], updates=steady["updates"], seconds=round(steady["seconds"], 1),
               learner_threads=learner_threads, precision=precision,
               notes="driver + 1 rollout worker (4 envs) + replay + learner actors, after learning starts")


def bench_peer(name: str, schedule: str, steps: int, learning_starts: int, threads: int) -> dict:
    import bench_peers

    fn = {"sb3-sac": bench_peers.bench_sb3, "rllib-sac": bench_peers.bench_rllib}[name]
    r = fn(schedule, steps, learning_starts, threads=threads)
    torch.set_num_threads(threads)
    return row(name, schedule, r["env_steps_per_s"], r["updates_per_s"], env_steps=r["env_steps"],
               updates=r["updates"], seconds=round(r["seconds"], 1), threads=threads, notes=r["notes"])


def mean_rows(rows: list[dict]) -> dict:
    """One row from repeated measurements: mean rates, the repeats kept."""
    out = dict(rows[-1])
    for k in ("env_steps_per_s", "updates_per_s", "cpu_steps_per_s"):
        vals = [r[k] for r in rows if r.get(k) is not None]
        if vals or k in out:
            out[k] = round(sum(vals) / len(vals), 3) if vals else None
    out["repeats"] = [{k: r.get(k) for k in ("env_steps_per_s", "updates_per_s", "cpu_steps_per_s", "loadavg1")}
                      for r in rows]
    return out


# ---- output ---------------------------------------------------------------------------------------
def _threads(r: dict):
    return r.get("threads", r.get("learner_threads", ""))


def _precision(r: dict) -> str:
    return r.get("precision", "fp32")


def _key(r: dict) -> tuple:
    return (r["system"], r["schedule"], r.get("method", ""), r.get("envs", ""), _threads(r), _precision(r))


def _find(rows: list[dict], key: tuple, field: str | None = None, precision: str = "fp32") -> dict | None:
    """The row of ``precision`` matching ``key`` (a prefix of ``_key`` without the precision); of several
    (thread counts), the fastest in ``field``."""
    found = [r for r in rows if _key(r)[: len(key)] == key and _precision(r) == precision]
    if field is not None:
        found = [r for r in found if r.get(field)] or found
        found.sort(key=lambda r: -(r.get(field) or 0))
    return found[0] if found else None


def add_ratios(rows: list[dict]) -> None:
    """Ratio fields vs each peer (same schedule), vs the machine limits, vs the reference code."""
    for r in rows:
        if r["system"].startswith("sami-ray-") and r["schedule"] in ("utd1", "reference"):
            for peer in ("sb3-sac", "rllib-sac"):
                p = _find(rows, (peer, r["schedule"]), "env_steps_per_s")
                if p and p["env_steps_per_s"]:
                    r[f"ratio_vs_{peer.replace('-', '_')}"] = round(r["env_steps_per_s"] / p["env_steps_per_s"], 3)
        if r["system"] == "learner-actor":
            p = _find(rows, ("bare-update", r["schedule"], r.get("method", ""), "", _threads(r)),
                      precision=_precision(r))
            if p and p["updates_per_s"]:
                r["ratio_vs_bare_update"] = round(r["updates_per_s"] / p["updates_per_s"], 3)
        if r["system"] == "rollout-worker":
            p = _find(rows, ("bare-env", "-"))
            if p:
                r["ratio_vs_bare_env"] = round(r["env_steps_per_s"] / p["env_steps_per_s"], 3)
        method = r.get("method") or r["system"].removeprefix("sami-ray-")
        if r["schedule"] == "reference-manipulation" and method in PAPER_MANIPULATION:
            upd, env = PAPER_MANIPULATION[method]
            r["ratio_vs_paper_updates"] = round(r["updates_per_s"] / upd, 3)
            if r["env_steps_per_s"] is not None:
                r["ratio_vs_paper_env_steps"] = round(r["env_steps_per_s"] / env, 3)


def target_table(rows: list[dict]) -> list[str]:
    lines = ["| comparison | ratio | target | passed |", "|---|---:|---:|---|"]

    def line(name, num, den, field, target):
        if num is None or den is None or not num.get(field) or not den.get(field):
            lines.append(f"| {name} | not measured | >= {target:g} | |")
            return
        ratio = num[field] / den[field]
        th = f" ({_threads(num)} thread{'s' if _threads(num) != 1 else ''})" if _threads(num) != "" else ""
        lines.append(f"| {name}{th} | {ratio:.2f} | >= {target:g} | {'yes' if ratio >= target else 'NO'} |")

    for name, num, den, field, target in TARGETS:
        line(name, _find(rows, num, field), _find(rows, den, field), field, target)
    for precision in PRECISIONS:
        tag = "" if precision == "fp32" else f", learner in {precision}"
        for method, (upd, env) in PAPER_MANIPULATION.items():
            for field, ref in (("updates_per_s", upd), ("env_steps_per_s", env)):
                r = _find(rows, (f"sami-ray-{method}", "reference-manipulation"), field, precision)
                label = "updates/s" if field == "updates_per_s" else "env steps/s"
                line(f"sami-ray-{method} / reference code ({ref:g} {label}), reference-manipulation{tag}", r,
                     {field: ref}, field, 2.0)
            b = _find(rows, ("bare-update", "reference-manipulation", method), "updates_per_s", precision)
            line(f"bare-update {method} / reference code ({upd:g} updates/s), manipulation batch{tag}", b,
                 {"updates_per_s": upd}, "updates_per_s", 2.0)
    return lines


def write(rows: list[dict], out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    old = json.loads(out.read_text()) if out.exists() else []
    fresh = {_key(r) for r in rows}
    merged = [r for r in old if _key(r) not in fresh] + rows
    add_ratios(merged)
    out.write_text(json.dumps(merged, indent=1) + "\n")
    m = merged[-1]["machine"]
    mach = f"{m['cores']} cores, {m['cpu']}" + (f", {m['gpu']}" if m.get("gpu") else ", no GPU")
    fmt = lambda v: "" if v is None else (f"{v:,.1f}" if v >= 10 else f"{v:.3g}")  # noqa: E731
    lines = [f"# Throughput ({mach}, torch {m['torch']})", "",
             "Generated by `tools/bench_throughput.py` on one machine. Rows can come from several invocations "
             "(the file keeps rows it did not re-measure); every ratio below is between rows measured side by "
             "side in one invocation (sb3-sac and sami-ray-sac interleaved sb3, ours, ours, sb3; bare-update and "
             "learner-actor interleaved), or against the reference code's published rates. Thread counts are "
             "those of the learners (ours and the peers'); where several were measured the table takes the "
             "faster row.", "",
             "## Ratios against the targets", ""] + target_table(merged) + [
             "", "## Rows", "",
             "| system | schedule | method | envs | env steps/s | updates/s | threads | precision | load (1 min) "
             "| date |",
             "|---|---|---|---:|---:|---:|---:|---|---:|---|"]
    for r in merged:
        threads = r.get("threads", r.get("learner_threads", ""))
        lines.append(f"| {r['system']} | {r['schedule']} | {r.get('method', '')} | {r.get('envs', '')} | "
                     f"{fmt(r['env_steps_per_s'])} | "
                     f"{fmt(r['updates_per_s'])} | {threads} | {_precision(r)} | {r.get('loadavg1', '')} | "
                     f"{r['date']} |")
    lines += ["", "Notes per row are in `throughput.json`."]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--systems", default="bare-env,rollout-worker,bare-update,learner-actor,sami-ray,sb3-sac,"
                                        "rllib-sac,sami-ray-cpu-preset",
                   help="sami-ray-cpu-preset: TESAC and SaTESAC with the CPU preset on HalfCheetah at utd1 "
                        "and reference")
    p.add_argument("--methods", default="sac,tesac,satesac",
                   help="sac runs at utd1 and reference (HalfCheetah); tesac and satesac at reference-manipulation")
    p.add_argument("--quick", action="store_true", help="small step counts (a smoke test of the tool)")
    p.add_argument("--threads", type=int, default=1, help="torch threads of every learner (ours and peers)")
    p.add_argument("--manipulation-threads", type=int, default=0,
                   help="learner threads at the manipulation batch; 0 = --threads")
    p.add_argument("--manipulation-precisions", default="fp32,bf16",
                   help="learner precisions measured at the manipulation batch (runtime.learner_precision)")
    p.add_argument("--out", type=Path, default=ROOT / "results/bench/throughput.json")
    args = p.parse_args()
    systems, methods = args.systems.split(","), args.methods.split(",")
    q, th = args.quick, args.threads
    mth = args.manipulation_threads or th
    precisions = args.manipulation_precisions.split(",")
    os.environ["SAMI_TASKS_DIR"] = manipulation_tasks_dir()
    rows = []

    def emit(r: dict) -> dict:
        print(json.dumps({k: v for k, v in r.items() if k not in ("machine", "notes")}), flush=True)
        return r

    def guarded(fn, *a) -> list[dict]:
        """One measurement; a failing system is reported and skipped, not fatal to the whole run."""
        try:
            return [emit(fn(*a))]
        except Exception as err:  # noqa: BLE001
            print(f"FAILED {fn.__name__}{a}: {type(err).__name__}: {str(err).splitlines()[0][:300]}", flush=True)
            return []

    # bare-env and the rollout worker interleaved over rounds: the host's per-core speed drifts by tens
    # of percent within minutes (neighbours), and the ratio must not depend on when each was measured
    sampling: dict = {}
    for _ in range(1 if q else 5):
        if "bare-env" in systems:
            sampling.setdefault("bare", []).extend(guarded(bench_bare_env, 2000 if q else 20000))
        if "rollout-worker" in systems:
            for envs in (4, 8, 16):  # the default 4 envs per worker; more amortise each policy call
                sampling.setdefault(envs, []).extend(
                    guarded(bench_rollout_worker, (100 if q else 3000) * envs, "satesac", envs))
    rows += [mean_rows(v) for v in sampling.values() if v]
    paired = {"bare-update", "learner-actor"} <= set(systems)
    if "bare-update" in systems:
        for method in methods:
            if paired and method == "sac":
                continue  # measured below, interleaved with learner-actor
            manip = method != "sac"
            n = (2 if manip else 20) if q else (3 if manip else 300)
            for precision in precisions if manip else ["fp32"]:
                rows += guarded(bench_bare_update, method, n, mth if manip else th, 3000 if manip else 8000,
                                precision)
    import ray

    ray.init(address="local", num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(ROOT), "SAMI_TASKS_DIR": os.environ["SAMI_TASKS_DIR"],
                                       "THP_MEM_ALLOC_ENABLE": os.environ["THP_MEM_ALLOC_ENABLE"]}})
    where = ray.get(ray.remote(lambda: __import__("sami_ray").__file__).remote())
    print(f"sami_ray inside Ray workers: {where}", flush=True)
    assert where.startswith(str(ROOT)), f"Ray workers import sami_ray from {where}, not {ROOT}"
    if paired and "sac" in methods:
        for r in bench_learner_pair("sac", 5 if q else 200, th, 8000, 2 if q else 5):
            rows.append(emit(r))
    if "learner-actor" in systems:
        for method in methods:
            if paired and method == "sac":
                continue
            manip = method != "sac"
            n = (2 if manip else 20) if q else (3 if manip else 300)
            for precision in precisions if manip else ["fp32"]:
                rows += guarded(bench_learner_actor, method, n, mth if manip else th, 3000 if manip else 8000,
                                precision)
        write(rows, args.out)
    # HalfCheetah episodes are 1000 steps and our worker steps 4 envs: learning may start only once
    # the replay holds a finished episode (4000 steps). Every system gets the same warm-up.
    starts = 5000
    if "sac" in methods:
        for schedule in ("utd1", "reference"):
            steps = (300 if q else 1000) if schedule == "utd1" else (1024 if q else 4096)
            ours, sb3 = [], []
            if "sb3-sac" in systems:
                sb3 += guarded(bench_peer, "sb3-sac", schedule, steps, starts, th)
            if "sami-ray" in systems:
                ours += guarded(bench_system, "sac", schedule, steps, starts, th)
                ours += guarded(bench_system, "sac", schedule, steps, starts, th)
            if "sb3-sac" in systems:
                sb3 += guarded(bench_peer, "sb3-sac", schedule, steps, starts, th)
            rows += [mean_rows(x) for x in (ours, sb3) if x]
            if "rllib-sac" in systems:
                steps = (100 if q else 200) if schedule == "utd1" else (512 if q else 1024)
                rows += guarded(bench_peer, "rllib-sac", schedule, steps, starts, th)
            write(rows, args.out)
    if "sami-ray-cpu-preset" in systems:
        for schedule in ("utd1", "reference"):
            steps = (300 if q else 1000) if schedule == "utd1" else (1024 if q else 4096)
            for method in ("tesac", "satesac"):
                rows += guarded(bench_system, method, schedule, steps, starts, th)
            write(rows, args.out)
    if "sami-ray" in systems:
        for method in (m for m in methods if m != "sac"):
            for precision in precisions:
                rows += guarded(bench_system, method, "reference-manipulation", 512 if q else 1536, 1000, mth,
                                precision)
                write(rows, args.out)
    ray.shutdown()
    write(rows, args.out)
    print(f"wrote {args.out} and {args.out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
