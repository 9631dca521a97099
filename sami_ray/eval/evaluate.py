"""Deterministic zero-shot evaluation, one episode at a time: the maths every evaluation runs.

An episode starts from a zero LSTM state and a_{-1} = 0, and the context encoder is updated online
from the first state on, exactly as in training; the actor takes the mean action. Every episode has
its own seed, derived from (base seed, split, task, episode index), so a result does not depend on
which worker ran it or in which order.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import gymnasium as gym
import numpy as np

from sami_ray.algo.policy import Policy


@dataclass(frozen=True)
class EpisodeJob:
    split: str
    task_id: int
    episode: int
    seed: int


@dataclass
class EpisodeResult:
    split: str
    task_id: int
    episode: int
    seed: int
    episode_return: float
    length: int
    features: dict[str, Any]
    success: bool | None = None          # families that report ``info["is_success"]`` (Fetch)
    skill: str | None = None             # families that label skills (Fetch): the label at the last step
    context: list[float] = field(default_factory=list)  # the encoder's context after the whole episode


def eval_seed(run_seed: int) -> int:
    """The evaluation's base seed: apart from the run's training seeds (``algo.seed`` + worker id)."""
    return 100 + run_seed


def episode_seed(base: int, split: str, task_id: int, episode: int) -> int:
    """A reset seed unique to (base, split, task, episode), stable across processes and runs."""
    return int(np.random.SeedSequence([base, zlib.crc32(split.encode()), task_id, episode]).generate_state(1)[0])


def episode_jobs(splits: dict[str, int], episodes: int, base_seed: int) -> list[EpisodeJob]:
    """Every (split, task, episode) of ``splits`` (split name -> number of tasks)."""
    return [EpisodeJob(split, t, e, episode_seed(base_seed, split, t, e))
            for split, n in splits.items() for t in range(n) for e in range(episodes)]


def run_episode(policy: Policy, env: gym.Env, job: EpisodeJob,
                on_step: Callable[[gym.Env, dict], None] | None = None) -> EpisodeResult:
    """One deterministic episode of task ``job.task_id``; ``on_step(env, info)`` sees every state (render)."""
    obs, info = env.reset(seed=job.seed, options={"task_id": job.task_id})
    features = dict(info.get("features", {}))
    if on_step is not None:
        on_step(env, info)
    state, prev = policy.initial_state(1), np.zeros((1, policy.act_dim), np.float32)
    start, total, length, done = np.ones(1, bool), 0.0, 0, False
    while not done:
        action, state = policy.act(np.asarray(obs, np.float32)[None], prev, state, start, True)
        obs, reward, terminated, truncated, info = env.step(action[0])
        prev, start = action.astype(np.float32), np.zeros(1, bool)
        total, length, done = total + float(reward), length + 1, terminated or truncated
        if on_step is not None:
            on_step(env, info)
    context = policy.context(np.asarray(obs, np.float32)[None], prev, state)[0]
    success = info.get("is_success")
    return EpisodeResult(job.split, job.task_id, job.episode, job.seed, total, length, features,
                         None if success is None else bool(success), info.get("skill"),
                         [float(x) for x in context])


class EpisodeRunner:
    """A policy and one environment per split (built on first use by ``make_env(split)``), reused for
    every episode it runs: what an evaluation worker holds."""

    def __init__(self, policy: Policy, make_env: Callable[[str], gym.Env]):
        self.policy, self.make_env = policy, make_env
        self.envs: dict[str, gym.Env] = {}

    def run(self, jobs: Iterable[EpisodeJob]) -> list[EpisodeResult]:
        out = []
        for job in jobs:
            if job.split not in self.envs:
                self.envs[job.split] = self.make_env(job.split)
            out.append(run_episode(self.policy, self.envs[job.split], job))
        return out
