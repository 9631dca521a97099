"""Zero-shot evaluation on Ray: episodes spread over evaluation-worker actors, results to the run dir.

The per-episode maths is :mod:`sami_ray.eval.evaluate`; this module only fans the episodes of every
(split, task, episode) out to ``workers`` actors in small chunks, keeps each actor two chunks ahead,
and gathers the results in a fixed order, so the output does not depend on the number of workers.
``sami-ray eval`` and the training run's final evaluation both call :func:`evaluate_checkpoint`.
"""
from __future__ import annotations

from pathlib import Path

import ray
from tqdm import tqdm

from sami_ray.algo.learner import LearnerSpec
from sami_ray.algo.policy import Policy
from sami_ray.config import Config
from sami_ray.eval import store
from sami_ray.eval.evaluate import EpisodeJob, EpisodeResult, EpisodeRunner, episode_jobs, eval_seed
from sami_ray.eval.runs import Run, Weights, acting_weights, checkpoint_steps, run_spec
from sami_ray.eval.targets import make_target_env
from sami_ray.runtime.actors import _limit_threads
from sami_ray.tasks.tasksets import TaskSet

CHUNKS_PER_WORKER = 8   # enough chunks to balance uneven episode lengths (early success ends Fetch)
AHEAD = 2               # chunks in flight per worker: the next is queued while one runs


@ray.remote
class EvalWorker:
    """A thin shell around :class:`~sami_ray.eval.evaluate.EpisodeRunner`."""

    def __init__(self, cfg: Config, spec: LearnerSpec, task_sets: dict[str, TaskSet], weights: tuple):
        _limit_threads(1)
        policy = Policy(spec)
        policy.load_weights(*weights)
        self.runner = EpisodeRunner(policy, lambda split: make_target_env(cfg, task_sets[split]))

    def run(self, jobs: list[EpisodeJob]) -> list[EpisodeResult]:
        return self.runner.run(jobs)


def default_workers() -> int:
    """One evaluation worker per CPU of the cluster."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def run_parallel(cfg: Config, spec: LearnerSpec, weights: tuple[int, Weights], task_sets: dict[str, TaskSet],
                 jobs: list[EpisodeJob], workers: int, cpus_per_worker: float = 1.0, desc: str = "eval",
                 progress: bool = True) -> list[EpisodeResult]:
    """Every job, on ``workers`` actors; results sorted by (split, task, episode)."""
    n = max(1, min(workers, len(jobs)))
    size = max(1, min(20, -(-len(jobs) // (n * CHUNKS_PER_WORKER))))
    chunks = iter([jobs[i:i + size] for i in range(0, len(jobs), size)])
    weights_ref = ray.put(weights)
    actors = [EvalWorker.options(num_cpus=cpus_per_worker).remote(cfg, spec, task_sets, weights_ref)
              for _ in range(n)]
    pending: dict[ray.ObjectRef, ray.actor.ActorHandle] = {}

    def submit(actor: ray.actor.ActorHandle) -> None:
        chunk = next(chunks, None)
        if chunk is not None:
            pending[actor.run.remote(chunk)] = actor

    results: list[EpisodeResult] = []
    with tqdm(total=len(jobs), unit="episode", desc=desc, disable=not progress, dynamic_ncols=True) as bar:
        try:
            for actor in actors * AHEAD:
                submit(actor)
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                actor = pending.pop(ref)
                batch = ray.get(ref)
                results.extend(batch)
                bar.update(len(batch))
                submit(actor)
        finally:
            for actor in actors:
                ray.kill(actor, no_restart=True)
    return sorted(results, key=lambda r: (r.split, r.task_id, r.episode))


def evaluate_checkpoint(run: Run, ckpt: Path, task_sets: dict[str, TaskSet], episodes: int, workers: int = 0,
                        weights: tuple[int, Weights] | None = None, cpus_per_worker: float = 1.0,
                        progress: bool = True) -> dict:
    """Evaluates ``ckpt`` of ``run`` on ``task_sets``; writes ``<run>/eval/<ckpt>/``; returns per split
    ``{"mean", "per_task" (task id -> mean return), ...}`` of the splits evaluated now."""
    jobs = episode_jobs({s: len(ts) for s, ts in task_sets.items()}, episodes, eval_seed(run.seed))
    if not jobs:
        return {}
    results = run_parallel(run.cfg, run_spec(run), weights or acting_weights(ckpt), task_sets, jobs,
                           workers or default_workers(), cpus_per_worker, f"eval {run.path.name}", progress)
    meta = {"method": run.method, "family": run.family, "run_seed": run.seed, "checkpoint": ckpt.name,
            "env_steps": checkpoint_steps(ckpt)}
    out_dir = run.path / "eval" / ckpt.name
    table = store.write_episodes(out_dir, store.to_rows(results, meta))
    per_split = store.write_summaries(out_dir, table)
    per_task, _ = store.summarize(store.to_rows(results, meta))
    return {s: {**per_split[s], "per_task": {t: v["return_mean"] for t, v in per_task[s].items()}}
            for s in task_sets}


def evaluate_in_run(cfg: Config, ckpt: Path, weights: tuple[int, Weights], episodes: int) -> dict:
    """The training run's final evaluation: ``cfg.env.eval_splits`` of its last checkpoint. The training
    actors still hold their CPUs (idle by now), so the evaluation workers reserve none."""
    from sami_ray.eval.targets import run_splits

    run = Run(ckpt.parent.parent, cfg)
    return evaluate_checkpoint(run, ckpt, run_splits(cfg, None), episodes, cfg.eval.workers, weights,
                               cpus_per_worker=0, progress=cfg.log.progress)
