"""Deterministic evaluation of a policy on every task of a split, the context updated online."""
from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from sami_ray.algo.policy import Policy


def evaluate_split(policy: Policy, make_env: Callable[[], gym.Env], episodes_per_task: int,
                   seed: int = 100) -> dict[int, float]:
    """Mean return per task id over ``episodes_per_task`` episodes with the deterministic policy."""
    env = make_env()
    returns: dict[int, list[float]] = {}
    try:
        num_tasks = int(env.get_wrapper_attr("num_tasks"))
        for task_id in range(num_tasks):
            for ep in range(episodes_per_task):
                obs, _ = env.reset(seed=seed + 1000 * task_id + ep, options={"task_id": task_id})
                state, prev = policy.initial_state(1), np.zeros((1, policy.act_dim), np.float32)
                start, total, done = np.ones(1, bool), 0.0, False
                while not done:
                    action, state = policy.act(obs[None].astype(np.float32), prev, state, start, True)
                    obs, reward, terminated, truncated, _ = env.step(action[0])
                    prev, start = action.astype(np.float32), np.zeros(1, bool)
                    total += float(reward)
                    done = terminated or truncated
                returns.setdefault(task_id, []).append(total)
    finally:
        env.close()
    return {t: float(np.mean(r)) for t, r in returns.items()}
