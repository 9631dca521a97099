"""The training schedule as pure arithmetic on counters: no Ray, no clock, no I/O.

After ``learning_starts`` env steps, ``gradient_steps`` updates are due per completed ``train_every``
env steps. Sampling may run at most one round of worker chunks ahead of learning (the policy-lag
limit), so sampling overlaps learning without changing the update-to-data ratio. The driver asks this
module what to submit next; the same schedule runs on Ray and in one process.

With ``runtime.max_policy_lag`` (B updates) the acting weights never trail the learner by more than B:
a worker call's steps need at most B/2 updates of all workers together (calls shrink to fit), the
learner is asked for at most B updates per call, and none that would take it more than B past the
weights a busy worker acts with (the learner waits for that call; the worker switches at once).
"""

from __future__ import annotations

import math

from sami_ray.config import AlgoConfig

MAX_UPDATES_PER_CALL = 64  # the learner reports back (metrics, new weights) at least this often


def worker_chunk(chunk_steps: int, envs_per_worker: int) -> int:
    """Env steps per worker call: a worker steps all its envs together, so a multiple of them."""
    return -(-chunk_steps // envs_per_worker) * envs_per_worker


def chunk_for_lag(chunk_steps: int, max_policy_lag: int, algo: AlgoConfig, num_workers: int) -> int:
    """``chunk_steps``, or under a lag bound the env steps whose updates (of every worker's call
    together) fill half of it, so that a worker is back for newer weights before the learner must wait."""
    if max_policy_lag <= 0:
        return chunk_steps
    steps = max_policy_lag * algo.train_every // (2 * algo.gradient_steps * num_workers)
    return max(1, min(chunk_steps, steps))


class Schedule:
    def __init__(self, algo: AlgoConfig, chunk: int, num_workers: int, max_policy_lag: int = 0):
        self.algo, self.chunk, self.num_workers = algo, chunk, num_workers
        self.max_policy_lag = max_policy_lag

    def updates_due(self, env_steps: int) -> int:
        """Gradient steps due after ``env_steps``: gradient_steps per completed train_every round."""
        a = self.algo
        if env_steps < a.learning_starts:
            return 0
        return ((env_steps - a.learning_starts) // a.train_every + 1) * a.gradient_steps

    @property
    def lag_limit(self) -> int:
        """Updates the learner may owe before sampling waits: one round of chunks ahead, plus the
        round that learning_starts itself makes due."""
        ahead = self.chunk * self.num_workers
        return (math.ceil(ahead / self.algo.train_every) + 1) * self.algo.gradient_steps

    def next_chunk(self, submitted_steps: int, updates: int, can_learn: bool) -> int:
        """Env steps for the next worker call; 0 = submit none now (done, or learning is behind)."""
        chunk = min(self.chunk, self.algo.total_env_steps - submitted_steps)
        if chunk <= 0:
            return 0
        behind = self.updates_due(submitted_steps + chunk) - updates > self.lag_limit
        return 0 if behind and can_learn else chunk  # before any data, waiting would not help

    def random_actions(self, submitted_steps: int) -> bool:
        return submitted_steps < self.algo.learning_starts

    def updates_to_request(
        self, env_steps: int, updates: int, version: int = 0, oldest_acting: int | None = None
    ) -> int:
        """Updates for the next train call. Under a lag bound: at most the bound, and none that would
        take the learner's ``version`` more than the bound past ``oldest_acting``, the oldest weights a
        busy worker acts with (None: no call is out)."""
        n = min(self.updates_due(env_steps) - updates, MAX_UPDATES_PER_CALL)
        if self.max_policy_lag > 0:
            oldest = version if oldest_acting is None else min(oldest_acting, version)
            n = min(n, oldest + self.max_policy_lag - version)
        return max(0, n)

    def caught_up(self, env_steps: int, updates: int) -> bool:
        """Learning has begun and owes no more than the lag limit: the steady regime."""
        return updates > 0 and self.updates_due(env_steps) - updates <= self.lag_limit

    def sampling_done(self, env_steps: int) -> bool:
        return env_steps >= self.algo.total_env_steps

    def learning_done(self, env_steps: int, updates: int) -> bool:
        return updates >= self.updates_due(env_steps)
