"""Registers every task family with gymnasium under the ``sami/`` namespace."""

from __future__ import annotations

import gymnasium as gym

from sami_ray.tasks.families import FAMILIES


def env_id(family: str) -> str:
    return f"sami/{family}-v0"


def register_envs() -> None:
    """``gymnasium.make("sami/HalfCheetah-v0", split="extreme")`` works after ``import sami_ray.tasks``."""
    for name in FAMILIES:
        if env_id(name) in gym.registry:
            continue
        # TimeLimit is applied by make_task_env itself, so the spec carries no max_episode_steps.
        gym.register(
            env_id(name),
            entry_point="sami_ray.tasks.env:make_task_env",
            kwargs={"family": name},
            disable_env_checker=True,
        )
