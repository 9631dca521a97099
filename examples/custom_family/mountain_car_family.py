"""A task family from outside sami-ray: MountainCarContinuous-v0 with its engine power and its top speed
randomized at every episode.

``env.family: mountain_car_family:make_family`` names it; sami-ray imports this module by that name in
every process that builds the env (the driver, each rollout and evaluation worker), so the module must
be importable there: the working directory, ``PYTHONPATH``, an installed package (``pip install -e .``
here also declares the ``MountainCarPower`` entry point), or a Ray job's ``working_dir``/``py_modules``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym

from sami_ray.tasks import ContextFeature, TaskFamily


def _scale(attr: str, description: str) -> ContextFeature:
    """A scale of one attribute of the simulator, always applied to its pristine value, so that resets
    never compound."""

    def capture(env: Any) -> float:
        return float(getattr(env, attr))

    def apply(env: Any, pristine: float, scale: float) -> None:
        setattr(env, attr, pristine * scale)

    return ContextFeature(attr, 1.0, description, capture, apply, low=0.0, high=10.0, low_open=True)


def _features() -> dict[str, ContextFeature]:
    return {
        "power": _scale("power", "scale of the engine's power (the action's force)"),
        "max_speed": _scale("max_speed", "scale of the car's top speed"),
    }


class _ReportsSuccess(gym.Wrapper):
    """``info["is_success"]``: the car reached the flag. The evaluation then scores the success rate."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, {**info, "is_success": False}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "is_success": bool(terminated)}


def _base(render_mode: str | None = None, **kwargs: Any) -> gym.Env:
    env = gym.make("MountainCarContinuous-v0", render_mode=render_mode, max_episode_steps=None, **kwargs)
    return _ReportsSuccess(env.unwrapped)


def make_family() -> TaskFamily:
    return TaskFamily(
        "MountainCarPower",
        "MountainCarContinuous-v0",
        200,
        _features,
        base_factory=_base,
        task_file=str(Path(__file__).with_name("tasks.yaml")),
        description="MountainCarContinuous-v0 with engine power and top speed scaled",
    )
