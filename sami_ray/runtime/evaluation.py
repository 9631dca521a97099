"""Zero-shot evaluation episodes on Ray: spread over evaluation-worker actors.

The per-episode maths is :mod:`sami_ray.eval.evaluate` and the protocol (jobs, files, summaries)
:mod:`sami_ray.eval.protocol`; this module only fans the episodes of every (split, task, episode) out
to ``workers`` actors in chunks of up to ``eval.width`` episodes (each actor runs a chunk in lockstep)
and keeps each actor two chunks ahead. Each episode has its own seed and is computed alike at any
width, so the results do not depend on the number of workers. Workers that ask for no CPUs (the final
evaluation, beside the idle training actors that keep theirs) are spread over the live nodes by their
CPUs, as many on a node as it has CPUs; in a Tune trial they stay in the trial's placement group.

A worker that is lost (its node died, or its process) costs only time: its chunks go back to the queue
and run on the other workers or on a replacement placed on the driver's own node (a node that is
alive while this runs), with the same jobs and so the same seeds and rows. When every worker and
every replacement is lost, :class:`~sami_ray.eval.protocol.EvalIncomplete` says how many episodes
are missing.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator

import ray
from ray.exceptions import ActorUnavailableError, ObjectLostError, RayActorError, WorkerCrashedError
from ray.util.placement_group import get_current_placement_group
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
from tqdm import tqdm

from sami_ray.algo.policy import Policy
from sami_ray.config import Config
from sami_ray.eval.evaluate import EpisodeJob, EpisodeResult, EpisodeRunner
from sami_ray.eval.protocol import EvalIncomplete, JobRunner
from sami_ray.eval.runs import Weights
from sami_ray.eval.targets import make_target_env
from sami_ray.runtime.actors import setup_actor_process
from sami_ray.tasks.tasksets import TaskSet
from sami_ray.types import EnvSpec

CHUNKS_PER_WORKER = 8  # enough chunks to balance uneven episode lengths (early success ends Fetch)
AHEAD = 2  # chunks in flight per worker: the next is queued while one runs
LOST = (RayActorError, ActorUnavailableError, WorkerCrashedError, ObjectLostError)  # a worker or its node is gone
log = logging.getLogger("sami_ray")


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


def spread_over(nodes: list[dict], n: int) -> list[str]:
    """Node ids for ``n`` evaluation workers that ask for no CPUs: the live nodes with CPUs take them in
    turn, a node taking as many turns as it has CPUs. Ray places an actor that asks for nothing wherever
    its scheduler prefers, and can put all of them on the driver's node; this follows the cluster's CPUs.
    ``nodes``: as ``ray.nodes()`` gives them. Empty where no live node has a CPU."""
    cpus = {node["NodeID"]: math.ceil(node["Resources"].get("CPU", 0)) for node in nodes if node.get("Alive")}
    turns = [node for turn in range(max(cpus.values(), default=0)) for node, c in cpus.items() if c > turn]
    return [turns[i % len(turns)] for i in range(n)] if turns else []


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
    # Workers that ask for CPUs go where Ray finds them free, and a Tune trial's stay in its placement
    # group, which captures them where no strategy is given; those that ask for none, outside a trial,
    # are spread by hand.
    by_hand = cpus_per_worker == 0 and get_current_placement_group() is None
    placed = spread_over(ray.nodes(), n) if by_hand else []
    strategies = [NodeAffinitySchedulingStrategy(node, soft=True) for node in placed] or [None] * n
    actors = [
        EvalWorker.options(num_cpus=cpus_per_worker, scheduling_strategy=where).remote(cfg, env, task_sets, weights_ref)
        for where in strategies
    ]
    here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=True)

    def spawn() -> ray.actor.ActorHandle:  # a replacement, on this (live) node where it has room
        actor = EvalWorker.options(num_cpus=cpus_per_worker, scheduling_strategy=here)
        actors.append(actor.remote(cfg, env, task_sets, weights_ref))
        return actors[-1]

    with tqdm(total=len(jobs), unit="episode", desc=desc, disable=not progress, dynamic_ncols=True) as bar:
        try:
            results = _drain(list(actors), _chunks(cfg, jobs, n), bar, spawn, replacements=n + 1)
        finally:
            for actor in actors:
                ray.kill(actor, no_restart=True)
    if len(results) < len(jobs):
        raise EvalIncomplete(len(jobs) - len(results), len(jobs), "every evaluation worker was lost")
    return sorted(results, key=lambda r: (r.split, r.task_id, r.episode))


def _chunks(cfg: Config, jobs: list[EpisodeJob], n: int) -> Iterator[list[EpisodeJob]]:
    # a chunk fills an actor's lockstep, unless there are too few episodes to balance the actors
    size = max(1, min(cfg.eval.width, -(-len(jobs) // (n * CHUNKS_PER_WORKER))))
    return iter([jobs[i : i + size] for i in range(0, len(jobs), size)])


def _drain(
    actors: list,
    chunks: Iterator[list[EpisodeJob]],
    bar: tqdm,
    spawn: Callable[[], ray.actor.ActorHandle] | None = None,
    replacements: int = 0,
) -> list[EpisodeResult]:
    """Keeps ``AHEAD`` chunks queued on every live actor until none is left; the results as they come.
    A lost actor's chunks are queued again, and up to ``replacements`` actors from ``spawn`` take its
    place; what no actor is left to run is missing from the results."""
    pending: dict[ray.ObjectRef, tuple[ray.actor.ActorHandle, list[EpisodeJob]]] = {}
    again: list[list[EpisodeJob]] = []
    live, results = list(actors), []

    def submit(actor: ray.actor.ActorHandle) -> None:
        chunk = again.pop() if again else next(chunks, None)
        if chunk is not None:
            pending[actor.run.remote(chunk)] = (actor, chunk)

    for actor in live * AHEAD:
        submit(actor)
    while pending:
        (ref,), _ = ray.wait(list(pending), num_returns=1)
        actor, chunk = pending.pop(ref)
        try:
            batch = ray.get(ref)
        except LOST as err:
            again.append(chunk)  # the same jobs elsewhere: the same seeds, the same rows
            if any(a is actor for a in live):
                live = [a for a in live if a is not actor]
                log.warning("evaluation worker lost (%s); its episodes run again on another", type(err).__name__)
                if spawn is not None and replacements > 0:
                    replacements -= 1
                    live.append(spawn())
            _refill(live, pending, submit)
            continue
        results.extend(batch)
        bar.update(len(batch))
        submit(actor)
    return results


def _refill(live: list, pending: dict, submit: Callable) -> None:
    """Gives every live actor with fewer than ``AHEAD`` chunks in flight another one."""
    for actor in live:
        for _ in range(AHEAD - sum(1 for a, _ in pending.values() if a is actor)):
            submit(actor)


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
