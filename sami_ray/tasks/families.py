"""Task families: a base gymnasium environment plus the context features it randomizes.

Adding a family is one ``TaskFamily`` entry here and one YAML file of task sets in ``configs/tasks/``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import gymnasium as gym

from sami_ray.tasks.features import (ContextFeature, TaskError, attribute_scale, damping_scale,
                                     mass_scale)


@dataclass(frozen=True)
class TaskFamily:
    name: str
    base_env_id: str
    max_episode_steps: int
    make_features: Callable[[], dict[str, ContextFeature]]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def features(self) -> dict[str, ContextFeature]:
        return self.make_features()

    def make_base(self, render_mode: str | None = None) -> gym.Env:
        # max_episode_steps is enforced by our own TimeLimit so the family controls it.
        return gym.make(self.base_env_id, render_mode=render_mode, max_episode_steps=None,
                        disable_env_checker=True, **self.env_kwargs).unwrapped


def _mass_damping() -> dict[str, ContextFeature]:
    return {"mass": mass_scale(), "damping": damping_scale()}


def _pendulum() -> dict[str, ContextFeature]:
    return {"mass": attribute_scale("mass", "m", 0.0, 10.0, "scale of the pole mass"),
            "length": attribute_scale("length", "l", 0.0, 10.0, "scale of the pole length")}


FAMILIES: dict[str, TaskFamily] = {}


def register_family(family: TaskFamily) -> TaskFamily:
    FAMILIES[family.name] = family
    return family


register_family(TaskFamily("HalfCheetah", "HalfCheetah-v5", 1000, _mass_damping,
                           description="HalfCheetah-v5 with body mass and joint damping scaled"))
register_family(TaskFamily("Pendulum", "Pendulum-v1", 200, _pendulum,
                           description="cheap test family: Pendulum-v1 with pole mass and length scaled"))


def get_family(name: str) -> TaskFamily:
    if name not in FAMILIES:
        raise TaskError(f"unknown task family {name!r}: choose one of {', '.join(sorted(FAMILIES))}")
    return FAMILIES[name]
