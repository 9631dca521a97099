"""Deterministic zero-shot evaluation: the maths every evaluation runs.

An episode starts from a zero LSTM state and a_{-1} = 0, and the context encoder is updated online
from the first state on, exactly as in training; the actor takes the mean action. Every episode has
its own seed, derived from (base seed, split, task, episode index), so a result does not depend on
which worker ran it or in which order.

Episodes run ``width`` at a time in lockstep (training's :class:`~sami_ray.algo.rollout.Lockstep`):
one policy call per step and block of :data:`ACT_BLOCK` rows (rows without an episode padded), and a
finished episode's environment takes the next episode at once. Each episode runs at the row position
its job names (``EpisodeJob.row``, from the job alone), so its numbers depend neither on its
batch-mates nor on the width, the number of workers or the backend: they are computed by products of
one shape, at one position, on one thread.
"""

from __future__ import annotations

import contextlib
import zlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from itertools import islice
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from sami_ray.algo.policy import Policy
from sami_ray.algo.rollout import Lockstep

# Rows of every evaluation policy call. 16 rows of the small -cpu networks cost about what one row
# does (the call's fixed overhead dominates), so a narrow evaluation (render: one episode) loses little.
ACT_BLOCK = 16
# How far down the queue a free environment looks for an episode whose row position is free before
# the lockstep takes another block of rows.
_LOOKAHEAD = 2 * ACT_BLOCK


@dataclass(frozen=True)
class EpisodeJob:
    split: str
    task_id: int
    episode: int
    seed: int
    row: int = 0  # the row position in a block of ACT_BLOCK rows that the episode runs at


@dataclass
class EpisodeResult:
    split: str
    task_id: int
    episode: int
    seed: int
    episode_return: float
    length: int
    features: dict[str, Any]
    success: bool | None = None  # families that report ``info["is_success"]`` (Fetch)
    skill: str | None = None  # families that label skills (Fetch): the label at the last step
    context: list[float] = field(default_factory=list)  # the encoder's context after the whole episode


def eval_seed(run_seed: int) -> int:
    """The evaluation's base seed: apart from the run's training seeds (``algo.seed`` + worker id)."""
    return 100 + run_seed


def episode_seed(base: int, split: str, task_id: int, episode: int) -> int:
    """A reset seed unique to (base, split, task, episode), stable across processes and runs."""
    return int(np.random.SeedSequence([base, zlib.crc32(split.encode()), task_id, episode]).generate_state(1)[0])


def episode_row(task_id: int, episode: int, episodes: int) -> int:
    """The row position of episode ``episode`` of task ``task_id`` in an evaluation of ``episodes`` per
    task: consecutive jobs take consecutive positions, so a lockstep of up to ACT_BLOCK of them fills one block."""
    return (task_id * episodes + episode) % ACT_BLOCK


def episode_jobs(splits: dict[str, int], episodes: int, base_seed: int) -> list[EpisodeJob]:
    """Every (split, task, episode) of ``splits`` (split name -> number of tasks)."""
    return [
        EpisodeJob(split, t, e, episode_seed(base_seed, split, t, e), episode_row(t, e, episodes))
        for split, n in splits.items()
        for t in range(n)
        for e in range(episodes)
    ]


@dataclass
class _Running:
    """An episode in progress in one environment of the lockstep."""

    job: EpisodeJob
    features: dict[str, Any]
    total: float = 0.0
    length: int = 0


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """torch on one thread for the block: a matrix product split over threads may round differently."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def run_lockstep(
    policy: Policy,
    envs: list[gym.Env],
    jobs: Iterable[EpisodeJob],
    on_step: Callable[[int, gym.Env, dict], None] | None = None,
    on_result: Callable[[EpisodeResult], None] | None = None,
) -> list[EpisodeResult]:
    """Every episode of ``jobs``, ``len(envs)`` at a time (all jobs of the environments' split), in
    the order they finish. ``on_step(row, env, info)`` sees every state (render); ``on_result`` each
    finished episode (progress)."""
    run = _LockstepRun(policy, envs, jobs, on_step, on_result)
    with one_thread(), torch.inference_mode():
        run.start_episodes()
        while run.running:
            run.step()
            run.start_episodes()
    return run.results


class _LockstepRun:
    """The state of one ``run_lockstep``: queued jobs, idle environments, running episodes by row."""

    def __init__(self, policy: Policy, envs: list[gym.Env], jobs: Iterable[EpisodeJob], on_step, on_result):
        self.queue, self.results, self.idle = deque(jobs), [], list(envs)
        self.acting = Lockstep(policy, [None] * len(envs), ACT_BLOCK, envs[0].observation_space.shape)
        self.running: dict[int, _Running] = {}
        self.on_step, self.on_result = on_step, on_result

    def _free_row(self, job: EpisodeJob) -> int | None:
        acting = self.acting
        return next((i for i in range(job.row, acting.rows, ACT_BLOCK) if acting.envs[i] is None), None)

    def start_episodes(self) -> None:
        """Gives each idle environment the first queued episode whose row position is free."""
        while self.idle and self.queue:
            pick = next(
                (
                    (k, row)
                    for k, job in enumerate(islice(self.queue, _LOOKAHEAD))
                    if (row := self._free_row(job)) is not None
                ),
                None,
            )
            if pick is None:
                self.acting.add_block()
                continue
            k, i = pick
            job = self.queue[k]
            del self.queue[k]
            env = self.idle.pop()
            obs, info = env.reset(seed=job.seed, options={"task_id": job.task_id})
            self.acting.place(i, env)
            self.acting.begin(i, np.asarray(obs, np.float32))
            self.running[i] = _Running(job, dict(info.get("features", {})))
            if self.on_step is not None:
                self.on_step(i, env, info)

    def step(self) -> None:
        """One deterministic action in every running episode; finished episodes free their env."""
        acting = self.acting
        for i, outcome in enumerate(acting.step(acting.act(deterministic=True))):
            if outcome is None:
                continue
            if isinstance(outcome, Exception):  # an evaluation has no episode to spare
                raise outcome
            obs, reward, terminated, truncated, info = outcome
            episode = self.running[i]
            episode.total, episode.length = episode.total + float(reward), episode.length + 1
            if self.on_step is not None:
                self.on_step(i, acting.envs[i], info)
            if terminated or truncated:
                self.results.append(_result(acting, i, self.running.pop(i), info))
                self.idle.append(acting.envs[i])
                acting.place(i, None)
                if self.on_result is not None:
                    self.on_result(self.results[-1])


def _result(acting: Lockstep, i: int, episode: _Running, info: dict) -> EpisodeResult:
    """The finished episode in row ``i``, with the encoder's context after its last state."""
    context = acting.context(i)
    success, job = info.get("is_success"), episode.job
    return EpisodeResult(
        job.split,
        job.task_id,
        job.episode,
        job.seed,
        episode.total,
        episode.length,
        episode.features,
        None if success is None else bool(success),
        info.get("skill"),
        [float(x) for x in context],
    )


class EpisodeRunner:
    """A policy and ``width`` environments per split (built on first use by ``make_env(split)``),
    reused for every episode it runs: what an evaluation worker holds."""

    def __init__(self, policy: Policy, make_env: Callable[[str], gym.Env], width: int):
        self.policy, self.make_env, self.width = policy, make_env, width
        self.envs: dict[str, list[gym.Env]] = {}

    def run(
        self, jobs: Sequence[EpisodeJob], on_result: Callable[[EpisodeResult], None] | None = None
    ) -> list[EpisodeResult]:
        """Every job, split by split; results in the jobs' order."""
        out: list[EpisodeResult] = []
        for split in dict.fromkeys(job.split for job in jobs):
            mine = [job for job in jobs if job.split == split]
            envs = self.envs.setdefault(split, [])
            envs += [self.make_env(split) for _ in range(min(self.width, len(mine)) - len(envs))]
            out += run_lockstep(self.policy, envs[: len(mine)], mine, on_result=on_result)
        order = {(job.split, job.task_id, job.episode): n for n, job in enumerate(jobs)}
        return sorted(out, key=lambda r: order[(r.split, r.task_id, r.episode)])

    def close(self) -> None:
        for envs in self.envs.values():
            for env in envs:
                env.close()
        self.envs.clear()
