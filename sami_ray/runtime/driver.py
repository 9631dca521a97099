"""The one place that wires every component: Ray, the actors, the run directory and the loop.

``run(cfg)`` starts Ray in-process (or joins ``runtime.address``), builds the replay, learner and
rollout-worker actors, runs the :class:`~sami_ray.runtime.trainer.Trainer` loop until
``total_env_steps``, checkpoints on schedule, and on Ctrl-C or a fatal error writes a final
checkpoint and shuts the actors down. ``run(cfg, resume=RUN_DIR)`` continues a stopped or crashed
run: the learner reloads its newest checkpoint and the replay its Arrow log.
"""
from __future__ import annotations

import logging
import os
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
from tqdm import tqdm

from sami_ray import metrics as M
from sami_ray.algo.policy import Policy
from sami_ray.algo.specs import EnvSpec, env_factory, learner_spec, probe_env, replay_spec
from sami_ray.checkpoint import load_checkpoint
from sami_ray.config import Config
from sami_ray.eval.evaluate import evaluate_split
from sami_ray.runtime.actors import LearnerActor, ReplayActor, RolloutWorker
from sami_ray.runtime.trainer import Actors, Counters, Trainer, TrainingStopped
from sami_ray.rundir import RunDir
from sami_ray.tasks.tasksets import freeze_task_sets

log = logging.getLogger("sami_ray")
# Hooks for a caller that runs the driver inside something else (a Tune trial): where each actor goes
# ((role, index) -> Ray actor options, e.g. a placement-group bundle), and what to do with each checkpoint.
Placement = Callable[[str, int], dict]
OnCheckpoint = Callable[[Path, dict], None]


def init_ray(cfg: Config) -> None:
    if ray.is_initialized():
        return
    if cfg.runtime.address:
        ray.init(address=cfg.runtime.address, log_to_driver=True)
    else:  # local mode: a new in-process Ray, never a cluster found here (README: what listens)
        # torch's CPU allocator in the actors (which inherit this environment) uses huge pages for
        # large tensors: ~20% on big learner batches (docs/performance.md)
        os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")
        ray.init(address="local", num_cpus=cfg.runtime.num_cpus or None, include_dashboard=False,
                 dashboard_host="127.0.0.1", _node_ip_address="127.0.0.1", log_to_driver=True)


def _on_this_node() -> NodeAffinitySchedulingStrategy:
    """Replay and learner write the run directory: keep them on the driver's node."""
    return NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=False)


def _placed(placement: Placement | None, role: str, index: int, **default) -> dict:
    return {**default, **placement(role, index)} if placement else default


def build_actors(cfg: Config, env: EnvSpec, run: RunDir, placement: Placement | None = None,
                 tasks: dict | None = None) -> Actors:
    lspec, rspec, rt = learner_spec(cfg, env), replay_spec(cfg, env), cfg.runtime
    cpus = ray.cluster_resources().get("CPU", 2)
    learner_cpus = min(rt.learner_threads, max(cpus - 1, 1))
    worker_cpus = min(1.0, max(cpus - learner_cpus, 0.5) / rt.num_workers)
    restarts = rt.max_actor_restarts
    name = f"sami-ray/{run.path.name}/"  # named actors: visible in `ray list actors`, found by tests
    replay_log = str(run.path / "replay") if cfg.replay.durable else None
    replay_name = name + "replay"
    replay = ReplayActor.options(name=replay_name, max_restarts=restarts, max_task_retries=-1, **_placed(
        placement, "replay", 0, num_cpus=0, scheduling_strategy=_on_this_node())).remote(
        rspec, replay_log, cfg.replay.fsync, cfg.replay.snapshot_every)
    learner = LearnerActor.options(name=name + "learner", max_restarts=restarts, **_placed(
        placement, "learner", 0, num_cpus=learner_cpus, num_gpus=1 if rt.device == "cuda" else 0,
        scheduling_strategy=_on_this_node())).remote(
        lspec, replay_name, rt.learner_threads, rt.device, str(run.path), rt.max_consecutive_skips)
    workers = [RolloutWorker.options(name=f"{name}worker-{i}", max_restarts=restarts, **_placed(
        placement, "worker", i, num_cpus=worker_cpus, scheduling_strategy="SPREAD")).remote(
        cfg, lspec, i, replay_name, tasks) for i in range(rt.num_workers)]
    return Actors(replay, learner, workers)


def _progress(cfg: Config, c: Counters) -> tqdm:
    return tqdm(total=cfg.algo.total_env_steps, initial=c.env_steps, unit="step", dynamic_ncols=True,
                disable=not cfg.log.progress, desc=f"{cfg.env.family}/{cfg.algo.method}")


def _evaluate(cfg: Config, actors: Actors, env: EnvSpec, trainer: Trainer, episodes: int,
              tasks: dict | None = None) -> dict:
    policy = Policy(learner_spec(cfg, env))
    policy.load_weights(*ray.get(actors.learner.weights.remote()))
    results = {}
    for split in cfg.env.eval_splits:
        make = env_factory(cfg, split, tasks=tasks)
        per_task = evaluate_split(policy, make, episodes, seed=100 + cfg.algo.seed)
        results[split] = {"mean": sum(per_task.values()) / len(per_task), "per_task": per_task}
        trainer.tb.scalars({M.EVAL_RETURN.format(split=split): results[split]["mean"]}, trainer.c.env_steps)
    return results


def _loop(cfg: Config, trainer: Trainer, bar: tqdm, on_checkpoint: OnCheckpoint | None = None) -> None:
    c, every = trainer.c, cfg.log.checkpoint_every
    next_ckpt = (c.env_steps // every + 1) * every if every else None
    while not trainer.finished():
        before = c.env_steps
        trainer.step()
        if c.env_steps == before:
            continue
        bar.update(c.env_steps - before)
        rates = trainer.log_rates()
        bar.set_postfix(sps=f"{rates[M.ENV_STEPS_PER_S]:.0f}", ret20=f"{trainer.recent_return():.1f}",
                        upd=c.updates, refresh=False)
        if next_ckpt and c.env_steps >= next_ckpt:
            trainer.drain()
            path = trainer.checkpoint()
            if on_checkpoint:
                on_checkpoint(path, {"counters": asdict(c), "return_recent": trainer.recent_return()})
            next_ckpt += every


def run(cfg: Config, resume: Path | None = None, eval_episodes: int = 1, placement: Placement | None = None,
        on_checkpoint: OnCheckpoint | None = None) -> dict:
    """Trains until ``total_env_steps``. Returns the run summary (also written to summary.json).

    ``on_checkpoint(path, info)`` is called after every checkpoint, the last time with the summary."""
    run_dir = RunDir.resume(resume) if resume else RunDir.create(cfg)
    counters = Counters()
    if resume:
        saved = load_checkpoint(run_dir.path)[1]
        counters = Counters(**{k: v for k, v in saved.items() if k in Counters.__dataclass_fields__})
    tasks = freeze_task_sets(cfg.env.family, run_dir.path)
    env = probe_env(cfg, tasks)
    init_ray(cfg)
    actors = build_actors(cfg, env, run_dir, placement, tasks)
    trainer = Trainer(cfg, run_dir, actors, counters)
    bar = _progress(cfg, counters)
    status = "completed"
    log.info("run directory %s", run_dir.path)
    try:
        _loop(cfg, trainer, bar, on_checkpoint)
        trainer.drain()  # the last inserts' acknowledgements
    except KeyboardInterrupt:
        status = "interrupted"
        log.warning("interrupted: writing a checkpoint and shutting down")
        trainer.drain()
    except TrainingStopped as err:
        status = f"stopped: {err}"
        log.error("%s", err)
    finally:
        bar.close()
    rates, steady = trainer.log_rates(), trainer.steady_rates()  # of the training, not of the final save
    summary = {"run_dir": str(run_dir.path), "status": status, "interrupted": status == "interrupted",
               "checkpoint": str(trainer.checkpoint()), "counters": asdict(counters),
               "rates": rates, "steady": steady,
               "replay": ray.get(actors.replay.stats.remote()), "delivery": trainer.delivery_report(),
               "learner": trainer.last_learner_metrics}
    if status == "completed" and eval_episodes > 0:
        summary["eval"] = _evaluate(cfg, actors, env, trainer, eval_episodes, tasks)
    trainer.tb.close()
    run_dir.write_summary(summary)
    if on_checkpoint:
        on_checkpoint(Path(summary["checkpoint"]), {**summary, "return_recent": trainer.recent_return()})
    for actor in [actors.learner, actors.replay, *actors.workers]:
        ray.kill(actor, no_restart=True)
    return summary
