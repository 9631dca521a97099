"""Registers every task family with gymnasium under the ``sami/`` namespace."""

from __future__ import annotations

import gymnasium as gym

from sami_ray.tasks.families import FAMILIES


def env_id(family: str) -> str:
    return f"sami/{family}-v0"


def family_env_id(family: str, mujoco_id: str = "", features: tuple[str, ...] = ()) -> str:
    """The gymnasium id of any family, registered on first use for a family from outside the package
    (``sami/<its name>-v0``) or the mujoco family of an id and features (``sami/mujoco-<id>-v0``)."""
    if family in FAMILIES:
        return env_id(family)
    from sami_ray.tasks.families import get_family
    from sami_ray.tasks.mujoco_any import MUJOCO_FAMILY

    mujoco = family == MUJOCO_FAMILY
    name = env_id(f"mujoco-{mujoco_id}" if mujoco else get_family(family).name)
    kwargs = {"family": family, **({"mujoco_id": mujoco_id, "features": list(features)} if mujoco else {})}
    if name in gym.registry and gym.registry[name].kwargs != kwargs:
        del gym.registry[name]  # the same id with other features: this run's own
    if name not in gym.registry:
        gym.register(name, entry_point="sami_ray.tasks.env:make_task_env", kwargs=kwargs, disable_env_checker=True)
    return name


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
