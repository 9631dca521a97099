"""Finished runs as evaluation inputs: their config, a chosen checkpoint, and its acting weights."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sami_ray.algo.task_envs import EnvSpec, probe_env
from sami_ray.checkpoint import PREFIX, CheckpointError, list_checkpoints, load_checkpoint
from sami_ray.config import Config, ConfigError, family_label, load_config

Weights = dict[str, dict[str, np.ndarray]]


class EvalError(ValueError):
    """A bad input to eval / report / render (no runs, no evaluation yet, a bad option). One line."""


@dataclass(frozen=True)
class Run:
    path: Path
    cfg: Config
    variant: str = ""  # e.g. ``k=8`` when a report groups runs by a config field besides the method

    @property
    def method(self) -> str:
        return self.cfg.algo.method

    @property
    def key(self) -> str:
        """The method, or ``method variant`` (``satesac k=8``): what a report groups runs by."""
        return f"{self.method} {self.variant}" if self.variant else self.method

    @property
    def family(self) -> str:
        return family_label(self.cfg)

    @property
    def seed(self) -> int:
        return self.cfg.algo.seed


def open_run(path: str | Path, group_by: str = "") -> Run:
    """The run at ``path``; ``group_by`` (``section.field``) names the field that tells its variant."""
    path = Path(path)
    if not (path / "config.yaml").is_file():
        raise ConfigError(f"{path}: not a run directory (no config.yaml)")
    cfg = load_config(path / "config.yaml")
    if not group_by:
        return Run(path, cfg)
    section, _, name = group_by.partition(".")
    value = getattr(getattr(cfg, section, None), name, None)
    if value is None:
        raise EvalError(f"--group-by {group_by!r}: not a config field (section.field, e.g. contrast.k)")
    return Run(path, cfg, f"{name}={value}")


def resolve_checkpoint(run: Run, which: str = "latest") -> Path:
    """``latest`` or a number of env steps -> that checkpoint's directory (one-line error otherwise)."""
    found = list_checkpoints(run.path)
    if not found:
        raise CheckpointError(f"{run.path}: the run has no checkpoints (checkpoints/{PREFIX}* is empty)")
    if which == "latest":
        return found[-1]
    if not which.isdigit():
        raise CheckpointError(f"--checkpoint {which!r}: expected latest or a number of env steps")
    for ckpt in found:
        if int(ckpt.name[len(PREFIX) :]) == int(which):
            return ckpt
    steps = ", ".join(str(int(c.name[len(PREFIX) :])) for c in found)
    raise CheckpointError(f"--checkpoint {which}: {run.path} has checkpoints at env steps {steps} (or latest)")


def acting_weights(ckpt: Path) -> tuple[int, Weights]:
    """(version, weights) of the actor and online encoder, read from a checkpoint's learner state."""
    state, _, _ = load_checkpoint(ckpt)
    weights = {k: {n: t.numpy() for n, t in state[k].items()} for k in ("actor", "encoder") if k in state}
    return int(state["counters"]["version"]), weights


def run_env(run: Run) -> EnvSpec:
    """The shapes of the run's environments (what its policy is built for)."""
    return probe_env(run.cfg)


def checkpoint_steps(ckpt: Path) -> int:
    return int(ckpt.name[len(PREFIX) :])
