"""Presets: every task family's config at the reference scale and one sized for a 2-core machine.

A config selects one with ``preset: <family>[-<method>][-cpu]`` (or ``--preset``; ``sami_ray.config``):
``halfcheetah`` is HalfCheetah at the reference scale, ``halfcheetah-cpu`` the 2-core size,
``halfcheetah-satesac-cpu`` the same with ``algo.method=satesac``. The schedules follow each family's task
file (its number of training tasks and its splits) and two facts of its ``TaskFamily``: ``manipulation``
and ``key_projection``.

Reference schedule (the reference code counts per task; the config's fields count over all tasks):
learning starts after 2000 steps per task, 16 gradient steps every 128 steps per task, 500k steps per
task (the paper reports 1.6M steps per environment: ``algo.total_env_steps=1600000``). The manipulation
families follow the reference's manipulation schedule: 4M steps, 16 gradient steps every 512, contrastive
batches of K=256 whole trajectories.

The 2-core size: 256x256 MLPs, an LSTM of 64, RL batches of 16-step windows (16 of burn-in) instead of
whole episodes, 200k env steps over all tasks with 16 updates every 128 (manipulation: 100k, every 64).
"""

from __future__ import annotations

from typing import Any

from sami_ray.fieldspec import ConfigError, short
from sami_ray.tasks.families import KNOWN_FAMILIES, TaskFamily
from sami_ray.tasks.tasksets import split_sizes

CPU = "cpu"  # the suffix of the 2-core presets
WITHOUT_PRESETS = ("Pendulum",)  # the cheap test family: configs/quickstart.yaml sizes it
STEPS_PER_TASK, LEARNING_STARTS_PER_TASK, TRAIN_EVERY_PER_TASK = 500_000, 2000, 128


def preset_families() -> dict[str, TaskFamily]:
    """The families that have presets, by the name presets give them (the family's, in lower case)."""
    return {name.lower(): fam for name, fam in sorted(KNOWN_FAMILIES.items()) if name not in WITHOUT_PRESETS}


def reference(family: TaskFamily) -> dict:
    """The family's reference-scale config as data; evaluated on every split of its task file."""
    sizes = split_sizes(family.name)
    n_tasks = sizes["train"]
    env = {"family": family.name, "eval_splits": list(sizes)}
    common = {
        "runtime": {"num_workers": 4, "envs_per_worker": 4, "device": "auto"},
        "log": {"checkpoint_every": 100_000},
    }
    if family.manipulation:
        return {
            "env": env,
            **common,
            "algo": {
                "total_env_steps": 4_000_000,
                "learning_starts": LEARNING_STARTS_PER_TASK * n_tasks,
                "train_every": 512,
                "gradient_steps": 16,
            },
            "contrast": {"k": 256, "weight_coef": 0.01, "window": 0},
            "replay": {"capacity_per_task": 1000, "batch_mode": "full", "batch_trajectories": 256},
        }
    return {
        "env": env,
        **common,
        "algo": {
            "total_env_steps": STEPS_PER_TASK * n_tasks,
            "learning_starts": LEARNING_STARTS_PER_TASK * n_tasks,
            "train_every": TRAIN_EVERY_PER_TASK * n_tasks,
            "gradient_steps": 16,
        },
        "encoder": {"key_projection": family.key_projection},
        "contrast": {"k": 16, "weight_coef": 0.1, "window": 0},
        "replay": {"capacity_per_task": 100, "batch_mode": "full", "batch_trajectories": 16},
    }


def two_core(family: TaskFamily) -> dict:
    """What the 2-core size changes of the family's reference config."""
    manipulation = family.manipulation
    return {
        "algo": {
            "total_env_steps": 100_000 if manipulation else 200_000,
            "learning_starts": 5000,
            "train_every": 64 if manipulation else 128,
            "gradient_steps": 16,
        },
        "sac": {"hidden": [256, 256]},
        "encoder": {"hidden": 64},
        "contrast": {"k": 16, "window": 0 if manipulation else 32},
        "replay": {
            "batch_mode": "window",
            "batch_trajectories": 16,
            "window": 16,
            "burn_in": 16,
            "capacity_per_task": 100,
        },
        "runtime": {"num_workers": 1, "envs_per_worker": 4, "chunk_steps": 400, "device": "cpu"},
        "log": {"checkpoint_every": 20_000},
    }


def _overlay(base: dict, top: dict) -> dict:
    """Section by section, ``top``'s fields over ``base``'s (a config's sections hold plain fields)."""
    return {sec: {**base.get(sec, {}), **top.get(sec, {})} for sec in {**base, **top}}


def preset(name: Any, methods: tuple[str, ...]) -> dict:
    """The config data ``name`` stands for, or a one-line ConfigError naming ``preset`` and what it allows."""
    families = preset_families()
    parts = name.split("-") if isinstance(name, str) else []
    cpu = parts[-1:] == [CPU]
    family, *method = (parts[:-1] if cpu else parts) or [""]
    if family not in families or len(method) > 1 or not set(method) <= set(methods):
        raise ConfigError(
            f"preset={short(name)} is not allowed: expected <family>[-<method>][-{CPU}] "
            f"(e.g. halfcheetah-satesac-{CPU}) with family one of {', '.join(families)} and "
            f"method one of {', '.join(methods)}"
        )
    data = reference(families[family])
    data = _overlay(data, two_core(families[family])) if cpu else data
    return _overlay(data, {"algo": {"method": method[0]}}) if method else data


def preset_names(methods: tuple[str, ...]) -> list[str]:
    """Every preset's name: per family its two sizes, and each with every method."""
    return [
        f"{family}{f'-{m}' if m else ''}{suffix}"
        for family in preset_families()
        for m in ("", *methods)
        for suffix in ("", f"-{CPU}")
    ]
