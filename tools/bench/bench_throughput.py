"""Throughput of sami-ray against the limits of this machine and against its peers, in one run.

Measures, on the same machine and in the same process tree:
  bare-env        gymnasium HalfCheetah-v5, random actions, one process
  rollout-worker  our environment loop: M task envs + batched policy inference (encoder + actor)
  bare-vector-env W task envs of HalfCheetah or Hopper stepped in turn, random actions, one process
  evaluation      the evaluation's lockstep on the same W envs: deterministic episodes, one policy call
                  per step for all W (W = 16, the default eval.width, and 1: one episode at a time)
  bare-update     one learner update in a plain single-process loop on a pre-made batch of tensors
  learner-actor   the learner actor pulling batches from the replay actor (prefetch) in a real Ray run
  sami-ray-<m>    the whole system (driver, workers, replay, learner) for method m and a schedule,
                  steady state after learning starts
  sami-ray-sac-bounded
                  sami-ray-sac at utd1 with runtime.max_policy_lag = --lag-bound (default 16), measured
                  between the two unbounded runs: what bounding the acting policy's lag costs
  sb3-sac         stable-baselines3 SAC, same networks, batch and schedule (tools/bench/bench_peers.py)
  rllib-sac       RLlib SAC, same networks, batch and schedule (tools/bench/bench_peers.py)

Schedules: ``utd1`` (one gradient step per env step) and ``reference`` (16 every 128 env steps), both
HalfCheetah-v5 with MLP 256x256 and batch 256; ``reference-manipulation`` is the reference code's
manipulation batch on our Fetch task with 4 training tasks: 256 whole trajectories (<= 50 steps) per
RL batch, contrastive K 256, MLP 512x3, LSTM 128, 16 gradient steps every 512 env steps.

sami-ray-sac and sb3-sac are measured twice, in the order sb3, ours, ours, sb3 (ABBA), and averaged,
so that a drifting load on this shared machine does not favour either. Every torch process runs with
``--threads`` threads (default 1: the host is shared; 2-thread timings are unreliable under load).

Rows go to results/bench/throughput.json (replacing rows of the same system, schedule and method,
keeping the others) and a Markdown table with the ratios against the targets beside it
(tools/bench/throughput_report.py). ``main`` runs the ``PHASES`` table in order: sampling (bare-env and
rollout-worker interleaved), bare-update, Ray start (the project's own ``init_ray``), the interleaved
learner pair, learner-actor, sami-ray-sac against its peers, the CPU presets, the manipulation batch.
Run it from the repository root, as a module:

    python -m tools.bench.bench_throughput --manipulation-threads 2   # everything (~20 min on 2 cores)
    python -m tools.bench.bench_throughput --quick          # a smoke test of the tool (~4 min)
    python -m tools.bench.bench_throughput --systems bare-env,bare-update --quick
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

# Large tensors (the manipulation batch) on transparent huge pages: 2 MB pages instead of 4 kB page
# faults on every fresh allocation. Read once by torch's CPU allocator, so set before torch loads;
# Ray workers inherit it (and SAMI_TASKS_DIR) from this process's environment.
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from sami_ray.algo.learner import Learner  # noqa: E402
from sami_ray.algo.policy import Policy  # noqa: E402
from sami_ray.algo.rollout import EnvLoop  # noqa: E402
from sami_ray.algo.task_envs import env_factory, probe_env  # noqa: E402
from sami_ray.config import Config  # noqa: E402
from sami_ray.replay.buffer import TrajectoryReplay  # noqa: E402
from sami_ray.runtime.actors import PREFETCH_BATCHES  # noqa: E402
from sami_ray.types import LearnerBatch  # noqa: E402
from tools.bench.bench_configs import (  # noqa: E402
    MANIPULATION_DATA_STEPS,
    SAC_DATA_STEPS,
    config,
    learner_config,
    manipulation_tasks_dir,
)
from tools.bench.throughput_report import write  # noqa: E402
from tools.common import ROOT, Timer, emit, guarded, machine, start_ray, today  # noqa: E402


def row(system: str, schedule: str, env_steps_per_s: float | None, updates_per_s: float | None, **extra) -> dict:
    return {
        "system": system,
        "schedule": schedule,
        "env_steps_per_s": None if env_steps_per_s is None else round(env_steps_per_s, 3),
        "updates_per_s": None if updates_per_s is None else round(updates_per_s, 3),
        "machine": machine(),
        "date": today(),
        "loadavg1": round(os.getloadavg()[0], 2),
        **extra,
    }


# ---- the limits of this machine -------------------------------------------------------------------
def bench_bare_env(steps: int) -> dict:
    import gymnasium as gym

    env = gym.make("HalfCheetah-v5")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
    with Timer() as t:
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
    return row("bare-env", "-", steps / t.wall, None, steps=steps, cpu_steps_per_s=round(steps / t.cpu, 1))


def bench_rollout_worker(steps: int, method: str = "satesac", envs: int = 4) -> dict:
    torch.set_num_threads(1)
    torch.manual_seed(0)  # the same (untrained) policy in every round
    cfg = config(method)
    loop = EnvLoop(env_factory(cfg), envs, Policy(cfg, probe_env(cfg)), cfg.replay.state_stride, seed=0)
    loop.collect(envs * 50)
    with Timer() as t:
        loop.collect(steps)
    return row(
        "rollout-worker",
        "-",
        steps / t.wall,
        None,
        method=method,
        envs=envs,
        cpu_steps_per_s=round(steps / t.cpu, 1),
        notes=f"{envs} HalfCheetah task envs, one batched encoder+actor call per step, 1 thread",
    )


def _eval_setup(family: str, width: int):
    """The SaTESAC -cpu policy (untrained: speed, not skill) and ``width`` evaluation envs of ``family``."""
    from sami_ray.eval.targets import make_target_env, run_splits

    torch.manual_seed(0)
    cfg = config("satesac", extra=[f"env.family={family}"])
    task_set = run_splits(cfg, ["train"])["train"]
    return cfg, Policy(cfg, probe_env(cfg)), [make_target_env(cfg, task_set) for _ in range(width)], task_set


def bench_bare_vector_env(family: str, width: int, steps: int) -> dict:
    """``width`` of the evaluation's task envs stepped in turn with random actions, no policy: the most
    an evaluation of that width can reach in one process."""
    _, _, envs, task_set = _eval_setup(family, width)
    for i, env in enumerate(envs):
        env.reset(seed=i, options={"task_id": i % len(task_set)})
    rng = np.random.default_rng(0)
    rounds = -(-steps // width)
    actions = rng.uniform(-1, 1, (rounds, width, envs[0].action_space.shape[0])).astype(np.float32)
    with Timer() as t:
        for row_actions in actions:
            for env, a in zip(envs, row_actions):
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset()
    return row(
        "bare-vector-env",
        family,
        rounds * width / t.wall,
        None,
        envs=width,
        cpu_steps_per_s=round(rounds * width / t.cpu, 1),
        notes=f"{width} {family} task envs (the evaluation's wrappers), random actions, one process",
    )


def bench_evaluation(family: str, width: int, episodes: int) -> dict:
    """The evaluation's lockstep: ``episodes`` deterministic episodes, ``width`` at a time, 1 thread."""
    from sami_ray.eval.evaluate import episode_jobs, run_lockstep

    _, policy, envs, task_set = _eval_setup(family, width)
    jobs = episode_jobs({"train": len(task_set)}, -(-episodes // len(task_set)), 100)[:episodes]
    with Timer() as t:
        results = run_lockstep(policy, envs, jobs)
    steps = sum(r.length for r in results)
    return row(
        "evaluation",
        family,
        steps / t.wall,
        None,
        method="satesac",
        envs=width,
        cpu_steps_per_s=round(steps / t.cpu, 1),
        episodes=len(results),
        notes=f"{len(results)} {family} episodes, {width} in lockstep, SaTESAC -cpu policy (untrained), 1 thread",
    )


def _random_trajectories(cfg: Config, steps: int, device: str = "cpu") -> tuple[list, Learner]:
    learner = Learner(cfg, probe_env(cfg), device)
    loop = EnvLoop(env_factory(cfg), 4, Policy.from_learner(learner), cfg.replay.state_stride, seed=0)
    trajs, _ = loop.collect(steps, random_actions=True)
    return trajs, learner


def _premade_batches(
    cfg: Config, data_steps: int, count: int, device: str = "cpu"
) -> tuple[Learner, list, list[LearnerBatch], list[LearnerBatch]]:
    """A learner on ``device``, random-action trajectories, ``count`` replay batches of them (numpy) and
    those batches as tensors there."""
    trajs, learner = _random_trajectories(cfg, data_steps, device)
    replay = TrajectoryReplay(cfg, probe_env(cfg))
    for traj in trajs:
        replay.add(traj)
    batches = [replay.sample() for _ in range(count)]
    if batches[0] is None:
        raise ValueError(f"{data_steps} random-action env steps fill no {cfg.algo.method} batch")
    return learner, trajs, batches, [learner.to_device(b) for b in batches]


def _premade_batch(
    cfg: Config, data_steps: int, device: str = "cpu"
) -> tuple[Learner, list, LearnerBatch, LearnerBatch]:
    """A learner on ``device``, random-action trajectories, one replay batch of them (numpy) and that
    batch as tensors there."""
    learner, trajs, (b,), (pre,) = _premade_batches(cfg, data_steps, 1, device)
    return learner, trajs, b, pre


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
    with Timer() as t:
        for _ in range(updates):
            learner.update(pre)
    return row(
        "bare-update",
        shape,
        None,
        updates / t.wall,
        method=method,
        threads=threads,
        precision=precision,
        cpu_ms_per_update=round(1e3 * t.cpu / updates, 2),
        **_batch_note(b),
        notes="Learner.update on one pre-made batch of tensors, no sampling",
    )


def _learner_actor(cfg: Config, trajs: list, threads: int, warmup: int) -> tuple:
    """(learner actor, replay actor holding ``trajs``), the learner warmed up by ``warmup`` updates."""
    import ray

    from sami_ray.runtime.actors import LearnerActor, ReplayActor

    env = probe_env(cfg)
    replay_actor = ReplayActor.options(num_cpus=0).remote(cfg, env)
    ray.get([replay_actor.add.remote(traj) for traj in trajs])
    actor = LearnerActor.options(num_cpus=1).remote(cfg, env, replay_actor, threads, "cpu")
    ray.get(actor.train.remote(warmup))
    return actor, replay_actor


LEARNER_ACTOR_NOTE = (
    f"LearnerActor.train pulling every batch from the ReplayActor, "
    f"{PREFETCH_BATCHES} batches per round trip, the next ones requested at once"
)


def bench_learner_actor(method: str, updates: int, threads: int, data_steps: int, precision: str = "fp32") -> dict:
    import ray

    shape, cfg = learner_config(method, precision)
    trajs, _ = _random_trajectories(cfg, data_steps)
    actor, replay_actor = _learner_actor(cfg, trajs, threads, min(10, updates))
    with Timer() as t:
        ray.get(actor.train.remote(updates))
    for a in (actor, replay_actor):
        ray.kill(a)
    return row(
        "learner-actor",
        shape,
        None,
        updates / t.wall,
        method=method,
        threads=threads,
        precision=precision,
        notes=LEARNER_ACTOR_NOTE,
    )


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
        with Timer() as t:
            for _ in range(updates):
                learner.update(pre)
        bare.append(updates / t.wall)
        cpu.append(1e3 * t.cpu / updates)
        with Timer() as t:
            ray.get(actor.train.remote(updates))
        remote.append(updates / t.wall)
    for a in (actor, replay_actor):
        ray.kill(a)
    mean = lambda v: sum(v) / len(v)  # noqa: E731
    return [
        row(
            "bare-update",
            shape,
            None,
            mean(bare),
            method=method,
            threads=threads,
            cpu_ms_per_update=round(mean(cpu), 2),
            rounds=[round(x, 2) for x in bare],
            **_batch_note(b),
            notes="Learner.update on one pre-made batch of tensors, no sampling; interleaved with learner-actor",
        ),
        row(
            "learner-actor",
            shape,
            None,
            mean(remote),
            method=method,
            threads=threads,
            rounds=[round(x, 2) for x in remote],
            notes=LEARNER_ACTOR_NOTE + "; interleaved with bare-update",
        ),
    ]


# ---- the whole system ---------------------------------------------------------------------------
def bench_system(
    method: str,
    schedule: str,
    measured_steps: int,
    learning_starts: int,
    learner_threads: int,
    precision: str = "fp32",
    max_policy_lag: int = 0,
) -> dict:
    """A row ``sami-ray-<method>``, or ``sami-ray-<method>-bounded`` with ``runtime.max_policy_lag``."""
    from sami_ray.runtime.driver import run

    with tempfile.TemporaryDirectory() as tmp:
        cfg = config(
            method,
            schedule,
            [
                f"algo.learning_starts={learning_starts}",
                f"algo.total_env_steps={learning_starts + measured_steps}",
                f"runtime.learner_threads={learner_threads}",
                f"runtime.max_policy_lag={max_policy_lag}",
                f"log.root={tmp}",
                "log.name=bench",
                "env.eval_splits=[]",
            ],
            precision,
        )
        summary = run(cfg, eval_episodes=0)
    steady = summary["steady"]
    return row(
        f"sami-ray-{method}" + ("-bounded" if max_policy_lag else ""),
        schedule,
        steady["env_steps_per_s"],
        steady["updates_per_s"],
        env_steps=steady["env_steps"],
        updates=steady["updates"],
        seconds=round(steady["seconds"], 1),
        learner_threads=learner_threads,
        precision=precision,
        max_policy_lag=max_policy_lag or None,
        policy_lag={k: round(v, 1) if isinstance(v, float) else v for k, v in summary["policy_lag"].items()},
        notes="driver + 1 rollout worker (4 envs) + replay + learner actors, after learning starts",
    )


def bench_peer(name: str, schedule: str, steps: int, learning_starts: int, threads: int) -> dict:
    from tools.bench import bench_peers

    fn = {"sb3-sac": bench_peers.bench_sb3, "rllib-sac": bench_peers.bench_rllib}[name]
    # The peers run as their users run them: without the flush-to-zero mode that building one of our
    # learners sets for this process (sami_ray.algo.learner), which would speed their updates up too.
    torch.set_flush_denormal(False)
    r = fn(schedule, steps, learning_starts, threads=threads)
    torch.set_num_threads(threads)
    return row(
        name,
        schedule,
        r["env_steps_per_s"],
        r["updates_per_s"],
        env_steps=r["env_steps"],
        updates=r["updates"],
        seconds=round(r["seconds"], 1),
        threads=threads,
        notes=r["notes"],
    )


def mean_rows(rows: list[dict]) -> dict:
    """One row from repeated measurements: mean rates, the repeats kept."""
    out = dict(rows[-1])
    for k in ("env_steps_per_s", "updates_per_s", "cpu_steps_per_s"):
        vals = [r[k] for r in rows if r.get(k) is not None]
        if vals or k in out:
            out[k] = round(sum(vals) / len(vals), 3) if vals else None
    out["repeats"] = [
        {k: r.get(k) for k in ("env_steps_per_s", "updates_per_s", "cpu_steps_per_s", "loadavg1")} for r in rows
    ]
    return out


# ---- the run: a table of phases -------------------------------------------------------------------
@dataclass
class Bench:
    """What every phase reads (the command line) and the rows it adds."""

    systems: list[str]
    methods: list[str]
    quick: bool
    threads: int
    manipulation_threads: int
    precisions: list[str]
    out: Path
    cpu_preset_methods: list[str] = field(default_factory=lambda: ["tesac", "satesac", "pearl", "rnn_sac"])
    lag_bound: int = 16
    rows: list[dict] = field(default_factory=list)

    def wants(self, *systems: str) -> bool:
        return all(s in self.systems for s in systems)

    def learner_runs(self, method: str) -> list[tuple]:
        """(updates, threads, data steps, precision) of the learner rows of ``method``."""
        manip = method != "sac"
        n = (2 if manip else 20) if self.quick else (3 if manip else 300)
        threads = self.manipulation_threads if manip else self.threads
        return [
            (n, threads, MANIPULATION_DATA_STEPS if manip else SAC_DATA_STEPS, p)
            for p in (self.precisions if manip else ["fp32"])
        ]

    def system_steps(self, schedule: str) -> int:
        """Measured env steps of a whole-system row on a HalfCheetah schedule."""
        if schedule == "utd1":
            return 300 if self.quick else 2000
        return 1024 if self.quick else 4096


# HalfCheetah episodes are 1000 steps and our worker steps 4 envs: learning may start only once the
# replay holds a finished episode (4000 steps). Every system gets the same warm-up.
STARTS = 5000


def phase_sampling(b: Bench) -> None:
    """bare-env and the rollout worker interleaved over rounds: the host's per-core speed drifts by tens
    of percent within minutes (neighbours), and the ratio must not depend on when each was measured."""
    sampling: dict = {}
    for _ in range(1 if b.quick else 5):
        if b.wants("bare-env"):
            sampling.setdefault("bare", []).extend(guarded(bench_bare_env, 2000 if b.quick else 20000))
        if b.wants("rollout-worker"):
            for envs in (4, 8, 16):  # the default 4 envs per worker; more amortise each policy call
                sampling.setdefault(envs, []).extend(
                    guarded(bench_rollout_worker, (100 if b.quick else 3000) * envs, "satesac", envs)
                )
    b.rows += [mean_rows(v) for v in sampling.values() if v]


# (family, lockstep width) of the evaluation rows: the default width, and one episode at a time
EVAL_ROWS = [(family, width) for family in ("HalfCheetah", "Hopper") for width in (16, 1)]


def phase_evaluation(b: Bench) -> None:
    """The evaluation's lockstep against the same envs stepped bare, interleaved over rounds."""
    if not b.wants("evaluation"):
        return
    measured: dict = {}
    for _ in range(1 if b.quick else 3):
        for family, width in EVAL_ROWS:
            episodes = width if b.quick else 2 * width
            if width > 1:
                measured.setdefault(("bare", family, width), []).extend(
                    guarded(bench_bare_vector_env, family, width, (200 if b.quick else 1000) * episodes)
                )
            measured.setdefault(("eval", family, width), []).extend(guarded(bench_evaluation, family, width, episodes))
    b.rows += [mean_rows(v) for v in measured.values() if v]


def _paired(b: Bench, method: str) -> bool:
    """sac's bare-update and learner-actor rows are measured interleaved (phase_learner_pair)."""
    return method == "sac" and b.wants("bare-update", "learner-actor")


def phase_bare_update(b: Bench) -> None:
    for method in b.methods if b.wants("bare-update") else []:
        for run in [] if _paired(b, method) else b.learner_runs(method):
            b.rows += guarded(bench_bare_update, method, *run)


def phase_learner_pair(b: Bench) -> None:
    if _paired(b, "sac") and "sac" in b.methods:
        for r in bench_learner_pair("sac", 5 if b.quick else 200, b.threads, SAC_DATA_STEPS, 2 if b.quick else 5):
            b.rows.append(emit(r))


def phase_learner_actor(b: Bench) -> None:
    if not b.wants("learner-actor"):
        return
    for method in b.methods:
        for run in [] if _paired(b, method) else b.learner_runs(method):
            b.rows += guarded(bench_learner_actor, method, *run)
    write(b.rows, b.out)


def _sac_rows(system: str, schedule: str, steps: int, bound: int, threads: int) -> list[dict]:
    """One measurement of sb3-sac, sami-ray-sac or (``system`` "bounded") sami-ray-sac-bounded."""
    if system == "sb3-sac":
        return guarded(bench_peer, "sb3-sac", schedule, steps, STARTS, threads)
    lag = bound if system == "bounded" else 0
    return guarded(bench_system, "sac", schedule, steps, STARTS, threads, max_policy_lag=lag)


def phase_sac_against_peers(b: Bench) -> None:
    """sami-ray-sac and sb3-sac in the order sb3, ours, ours, sb3 (ABBA); at utd1 with ``--lag-bound``,
    sb3, ours, bounded, bounded, ours, sb3; then rllib-sac."""
    if "sac" not in b.methods:
        return
    for schedule in ("utd1", "reference"):
        steps, bound = b.system_steps(schedule), b.lag_bound if schedule == "utd1" else 0
        middle = ("sami-ray", "bounded", "bounded", "sami-ray") if bound else ("sami-ray", "sami-ray")
        rows: dict[str, list] = {"sb3-sac": [], "sami-ray": [], "bounded": []}
        for system in ("sb3-sac", *middle, "sb3-sac"):
            if b.wants("sami-ray" if system == "bounded" else system):
                rows[system] += _sac_rows(system, schedule, steps, bound, b.threads)
        b.rows += [mean_rows(x) for x in rows.values() if x]
        if b.wants("rllib-sac"):
            steps = (100 if b.quick else 200) if schedule == "utd1" else (512 if b.quick else 1024)
            b.rows += guarded(bench_peer, "rllib-sac", schedule, steps, STARTS, b.threads)
        write(b.rows, b.out)


def phase_cpu_preset(b: Bench) -> None:
    if not b.wants("sami-ray-cpu-preset"):
        return
    for schedule in ("utd1", "reference"):
        for method in b.cpu_preset_methods:
            b.rows += guarded(bench_system, method, schedule, b.system_steps(schedule), STARTS, b.threads)
        write(b.rows, b.out)


def phase_manipulation(b: Bench) -> None:
    for method in (m for m in b.methods if m != "sac") if b.wants("sami-ray") else []:
        for precision in b.precisions:
            b.rows += guarded(
                bench_system,
                method,
                "reference-manipulation",
                512 if b.quick else 1536,
                1000,
                b.manipulation_threads,
                precision,
            )
            write(b.rows, b.out)


def phase_start_ray(b: Bench) -> None:
    """One local Ray for every phase after this one (the project's own init_ray)."""
    start_ray()


# In order: what needs no Ray, then Ray started once for everything that does.
PHASES = [
    phase_sampling,
    phase_evaluation,
    phase_bare_update,
    phase_start_ray,
    phase_learner_pair,
    phase_learner_actor,
    phase_sac_against_peers,
    phase_cpu_preset,
    phase_manipulation,
]


def parse_args(argv: list[str] | None = None) -> Bench:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--systems",
        default="bare-env,rollout-worker,evaluation,bare-update,learner-actor,sami-ray,"
        "sb3-sac,rllib-sac,sami-ray-cpu-preset",
        help="sami-ray-cpu-preset: --cpu-preset-methods with the CPU preset on HalfCheetah at "
        "utd1 and reference; evaluation: the lockstep and the bare vectorised envs, HalfCheetah "
        "and Hopper",
    )
    p.add_argument(
        "--methods",
        default="sac,tesac,satesac",
        help="sac runs at utd1 and reference (HalfCheetah); tesac and satesac at reference-manipulation",
    )
    p.add_argument(
        "--cpu-preset-methods",
        default="tesac,satesac,pearl,rnn_sac",
        help="the methods of the sami-ray-cpu-preset rows (the paper's TESAC and SaTESAC, the "
        "baselines PEARL and the recurrent SAC)",
    )
    p.add_argument("--quick", action="store_true", help="small step counts (a smoke test of the tool)")
    p.add_argument("--threads", type=int, default=1, help="torch threads of every learner (ours and peers)")
    p.add_argument(
        "--manipulation-threads", type=int, default=0, help="learner threads at the manipulation batch; 0 = --threads"
    )
    p.add_argument(
        "--manipulation-precisions",
        default="fp32,bf16",
        help="learner precisions measured at the manipulation batch (runtime.learner_precision)",
    )
    p.add_argument(
        "--lag-bound",
        type=int,
        default=16,
        help="runtime.max_policy_lag of the sami-ray-sac-bounded row at utd1, measured beside the unbounded "
        "one (0: no such row)",
    )
    p.add_argument("--out", type=Path, default=ROOT / "results/bench/throughput.json")
    a = p.parse_args(argv)
    systems = a.systems.split(",")
    if "sb3-sac" in systems and importlib.util.find_spec("stable_baselines3") is None:
        p.error(
            '--systems: sb3-sac needs stable-baselines3 (pip install -e ".[bench]"), or leave sb3-sac out of --systems'
        )
    return Bench(
        systems,
        a.methods.split(","),
        a.quick,
        a.threads,
        a.manipulation_threads or a.threads,
        a.manipulation_precisions.split(","),
        a.out,
        a.cpu_preset_methods.split(","),
        a.lag_bound,
    )


def main(argv: list[str] | None = None) -> None:
    bench = parse_args(argv)
    os.environ["SAMI_TASKS_DIR"] = manipulation_tasks_dir()
    for phase in PHASES:
        phase(bench)
    import ray

    ray.shutdown()
    write(bench.rows, bench.out)
    print(f"wrote {bench.out} and {bench.out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
