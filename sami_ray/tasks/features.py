"""Context features: named physical parameters of a simulator that a task randomizes.

Shaped like CARL's context features: each feature declares its name, default, allowed range and how it
is applied to the simulator. Scale features always rescale from the *pristine* values captured when the
environment was built, so repeated resets never compound (MuJoCo's ``mj_resetData`` leaves the model
untouched).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np


class TaskError(ValueError):
    """An unknown family, feature or split, or a feature value outside its range. One line."""


@dataclass(frozen=True)
class ContextFeature:
    """One randomizable feature.

    ``capture(unwrapped_env)`` returns the pristine state it needs; ``apply(unwrapped_env, pristine, value)``
    sets the simulator from pristine and a value. ``low``/``high`` bound the allowed values (inclusive
    unless ``low_open``). ``validate`` may check a value against the built environment (e.g. joint indices).
    """

    name: str
    default: Any
    description: str
    capture: Callable[[Any], Any]
    apply: Callable[[Any, Any, Any], None]
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    validate: Callable[[Any, Any], None] | None = field(default=None, compare=False)

    def check_value(self, value: Any) -> None:
        if self.low is None:
            return
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise TaskError(f"feature {self.name}: expected a number, got {value!r}")
        too_low = value <= self.low if self.low_open else value < self.low
        if too_low or (self.high is not None and value > self.high):
            lo = f"{self.low} < x" if self.low_open else f"{self.low} <= x"
            allowed = f"{lo} <= {self.high}" if self.high is not None else lo
            raise TaskError(f"feature {self.name}={value!r} is out of range: allowed {allowed}")


# ---- MuJoCo model fields --------------------------------------------------------------------------
def _model_fields(*names: str) -> Callable[[Any], dict]:
    return lambda env: {n: getattr(env.model, n).copy() for n in names}


def _apply_mass_scale(env: Any, pristine: dict, scale: float) -> None:
    env.model.body_mass[:] = pristine["body_mass"] * scale
    env.model.body_inertia[:] = pristine["body_inertia"] * scale


def _apply_damping_scale(env: Any, pristine: dict, scale: float) -> None:
    env.model.dof_damping[:] = pristine["dof_damping"] * scale


def mass_scale(low: float = 0.0, high: float = 10.0) -> ContextFeature:
    """Every body's mass and inertia times s (inertia scales with mass at fixed geometry)."""
    return ContextFeature("mass", 1.0, "scale of every body_mass and body_inertia",
                          _model_fields("body_mass", "body_inertia"), _apply_mass_scale,
                          low=low, high=high, low_open=True)


def damping_scale(low: float = 0.0, high: float = 10.0) -> ContextFeature:
    return ContextFeature("damping", 1.0, "scale of every dof_damping",
                          _model_fields("dof_damping"), _apply_damping_scale,
                          low=low, high=high, low_open=False)


# ---- plain Python attributes (classic-control envs) -----------------------------------------------
def attribute_scale(name: str, attr: str, low: float, high: float, description: str) -> ContextFeature:
    def capture(env: Any) -> float:
        return float(getattr(env, attr))

    def apply(env: Any, pristine: float, scale: float) -> None:
        setattr(env, attr, pristine * scale)

    return ContextFeature(name, 1.0, description, capture, apply, low=low, high=high, low_open=True)


def feature_vector(features: dict[str, ContextFeature], values: dict[str, Any]) -> np.ndarray:
    """The numeric context (for the oracle baseline and for plots), in the family's feature order."""
    out = []
    for name in features:
        v = values[name]
        out.extend(np.atleast_1d(np.asarray(v, dtype=np.float32)).ravel().tolist())
    return np.asarray(out, dtype=np.float32)
