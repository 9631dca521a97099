"""Zero-shot evaluation episodes on Ray: spread over evaluation-worker actors.

The per-episode maths is :mod:`sami_ray.eval.evaluate` and the protocol (jobs, files, summaries)
:mod:`sami_ray.eval.protocol`; this module only fans the episodes of every (split, task, episode) out
to ``workers`` actors in chunks of up to ``eval.width`` episodes (each actor runs a chunk in lockstep)
and keeps each actor two chunks ahead. Each episode has its own seed and is computed alike at any
width, so the results do not depend on the number of workers.
"""

from __future__ import annotations

from collections.abc import Iterator

import ray
from tqdm import tqdm

from sami_ray.algo.policy import Policy
from sami_ray.config import Config
from sami_ray.eval.evaluate import EpisodeJob, EpisodeResult, EpisodeRunner
from sami_ray.eval.protocol import JobRunner
from sami_ray.eval.runs import Weights
from sami_ray.eval.targets import make_target_env
from sami_ray.runtime.actors import setup_actor_process
from sami_ray.tasks.tasksets import TaskSet
from sami_ray.types import EnvSpec

CHUNKS_PER_WORKER = 8  # enough chunks to balance uneven episode lengths (early success ends Fetch)
AHEAD = 2  # chunks in flight per worker: the next is queued while one runs


@ray.remote
class EvalWorker:
    """A thin shell around :class:`~sami_ray.eval.evaluate.EpisodeRunner`."""

    def __init__(self, cfg: Config, env: EnvSpec, task_sets: dict[str, TaskSet], weights: tuple):
        setup_actor_process(1)
        policy = Policy(cfg, env)
        policy.load_weights(*weights)
        self.runner = EpisodeRunner(policy, lambda split: make_target_env(cfg, task_sets[split]), cfg.eval.width)

    def run(self, jobs: list[EpisodeJob]) -> list[EpisodeResult]:
        return self.runner.run(jobs)


def default_workers() -> int:
    """One evaluation worker per CPU of the cluster."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def run_parallel(
    cfg: Config,
    env: EnvSpec,
    weights: tuple[int, Weights],
    task_sets: dict[str, TaskSet],
    jobs: list[EpisodeJob],
    workers: int,
    cpus_per_worker: float = 1.0,
    desc: str = "eval",
    progress: bool = True,
) -> list[EpisodeResult]:
    """Every job, on ``workers`` actors; results sorted by (split, task, episode)."""
    n = max(1, min(workers, len(jobs)))
    weights_ref = ray.put(weights)
    actors = [EvalWorker.options(num_cpus=cpus_per_worker).remote(cfg, env, task_sets, weights_ref) for _ in range(n)]
    with tqdm(total=len(jobs), unit="episode", desc=desc, disable=not progress, dynamic_ncols=True) as bar:
        try:
            results = _drain(actors, _chunks(cfg, jobs, n), bar)
        finally:
            for actor in actors:
                ray.kill(actor, no_restart=True)
    return sorted(results, key=lambda r: (r.split, r.task_id, r.episode))


def _chunks(cfg: Config, jobs: list[EpisodeJob], n: int) -> Iterator[list[EpisodeJob]]:
    # a chunk fills an actor's lockstep, unless there are too few episodes to balance the actors
    size = max(1, min(cfg.eval.width, -(-len(jobs) // (n * CHUNKS_PER_WORKER))))
    return iter([jobs[i : i + size] for i in range(0, len(jobs), size)])


def _drain(actors: list, chunks: Iterator[list[EpisodeJob]], bar: tqdm) -> list[EpisodeResult]:
    """Keeps ``AHEAD`` chunks queued on every actor until none is left; the results as they come."""
    pending: dict[ray.ObjectRef, ray.actor.ActorHandle] = {}

    def submit(actor: ray.actor.ActorHandle) -> None:
        chunk = next(chunks, None)
        if chunk is not None:
            pending[actor.run.remote(chunk)] = actor

    results: list[EpisodeResult] = []
    for actor in actors * AHEAD:
        submit(actor)
    while pending:
        (ref,), _ = ray.wait(list(pending), num_returns=1)
        actor = pending.pop(ref)
        batch = ray.get(ref)
        results.extend(batch)
        bar.update(len(batch))
        submit(actor)
    return results


def ray_runner(workers: int = 0, cpus_per_worker: float = 1.0) -> JobRunner:
    """A job runner for :func:`~sami_ray.eval.protocol.evaluate_checkpoint` on ``workers`` evaluation
    actors (0 = one per CPU of the cluster)."""

    def run_jobs(
        cfg: Config,
        env: EnvSpec,
        weights: tuple[int, Weights],
        task_sets: dict[str, TaskSet],
        jobs: list[EpisodeJob],
        progress: bool,
    ) -> list[EpisodeResult]:
        return run_parallel(
            cfg, env, weights, task_sets, jobs, workers or default_workers(), cpus_per_worker, progress=progress
        )

    return run_jobs
