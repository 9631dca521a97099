"""Context features: named physical parameters of a simulator that a task randomizes.

Shaped like CARL's context features: each feature declares its name, default, allowed range and how it
is applied to the simulator. Scale features always rescale from the *pristine* values captured when the
environment was built, so repeated resets never compound (MuJoCo's ``mj_resetData`` leaves the model
untouched).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sami_ray.ranges import range_violation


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
    # Optional extensions (all default to "plain scalar feature"):
    # check(value) validates a non-numeric value at parse time (raises TaskError);
    # encode(value) gives the fixed-size numeric vector for feature_vector (default: the value itself);
    # action_mask(value) gives a multiplier for the action (or None): TaskEnv.step applies it.
    check: Callable[[Any], None] | None = field(default=None, compare=False)
    encode: Callable[[Any], np.ndarray] | None = field(default=None, compare=False)
    action_mask: Callable[[Any], np.ndarray | None] | None = field(default=None, compare=False)

    def check_value(self, value: Any) -> None:
        if self.check is not None:
            self.check(value)
            return
        if self.low is None:
            return
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise TaskError(f"feature {self.name}: expected a number, got {value!r}")
        problem = range_violation(value, self.low, self.high, self.low_open)
        if problem:
            raise TaskError(f"feature {self.name}={value!r} {problem}")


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
    return ContextFeature(
        "mass",
        1.0,
        "scale of every body_mass and body_inertia",
        _model_fields("body_mass", "body_inertia"),
        _apply_mass_scale,
        low=low,
        high=high,
        low_open=True,
    )


def damping_scale(low: float = 0.0, high: float = 10.0) -> ContextFeature:
    return ContextFeature(
        "damping",
        1.0,
        "scale of every dof_damping",
        _model_fields("dof_damping"),
        _apply_damping_scale,
        low=low,
        high=high,
        low_open=False,
    )


# ---- plain Python attributes (classic-control envs) -----------------------------------------------
def attribute_scale(name: str, attr: str, low: float, high: float, description: str) -> ContextFeature:
    def capture(env: Any) -> float:
        return float(getattr(env, attr))

    def apply(env: Any, pristine: float, scale: float) -> None:
        setattr(env, attr, pristine * scale)

    return ContextFeature(name, 1.0, description, capture, apply, low=low, high=high, low_open=True)


def feature_vector(features: dict[str, ContextFeature], values: dict[str, Any]) -> np.ndarray:
    """The numeric context (for the oracle baseline and for plots), in the family's feature order.

    Fixed-size for a family: a crippling feature encodes as its 0/1 action mask over all actuators.
    """
    out = []
    for name, f in features.items():
        v = values[name]
        vec = f.encode(v) if f.encode is not None else np.asarray(v, dtype=np.float32)
        out.extend(np.atleast_1d(np.asarray(vec, dtype=np.float32)).ravel().tolist())
    return np.asarray(out, dtype=np.float32)


# ---- Ant: per-leg scheme (legs 1-2 x s, legs 3-4 x 1/s) ------------------------------------------
def _leg_subtrees(model: Any) -> list[list[int]]:
    """Body ids of each leg: the subtree under each child of the torso (body 1), in model order."""
    parent = np.asarray(model.body_parentid)
    roots = [b for b in range(model.nbody) if parent[b] == 1 and b != 1]
    legs = []
    for r in roots:
        members, frontier = [r], [r]
        while frontier:
            kids = [b for b in range(model.nbody) if parent[b] in frontier and b not in members]
            members += kids
            frontier = kids
        legs.append(sorted(members))
    return legs


def _leg_factors(model: Any, per_body: bool) -> Callable[[float], np.ndarray]:
    """Returns s -> a per-body (or per-dof) factor vector: 1 off the legs, s on legs 1-2, 1/s on 3-4."""
    legs = _leg_subtrees(model)
    if len(legs) != 4:
        raise TaskError(f"per-leg features need a 4-legged model (Ant); found {len(legs)} legs")
    n = model.nbody if per_body else model.nv
    owner = np.arange(model.nbody) if per_body else np.asarray(model.dof_bodyid)
    up = np.isin(owner, legs[0] + legs[1])
    down = np.isin(owner, legs[2] + legs[3])

    def factors(s: float) -> np.ndarray:
        f = np.ones(n)
        f[up] = s
        f[down] = 1.0 / s
        return f

    return factors


def _capture_leg(*names: str, per_body: bool) -> Callable[[Any], dict]:
    def capture(env: Any) -> dict:
        d = {n: getattr(env.model, n).copy() for n in names}
        d["factors"] = _leg_factors(env.model, per_body)
        return d

    return capture


def _apply_leg_mass(env: Any, pristine: dict, scale: float) -> None:
    f = pristine["factors"](scale)
    env.model.body_mass[:] = pristine["body_mass"] * f
    env.model.body_inertia[:] = pristine["body_inertia"] * f[:, None]


def _apply_leg_damping(env: Any, pristine: dict, scale: float) -> None:
    env.model.dof_damping[:] = pristine["dof_damping"] * pristine["factors"](scale)


def leg_mass_scale(low: float = 0.0, high: float = 10.0) -> ContextFeature:
    """Ant: mass and inertia of legs 1-2 (front) times s, of legs 3-4 (back) times 1/s; torso unchanged."""
    return ContextFeature(
        "mass",
        1.0,
        "legs 1-2 body_mass/inertia x s, legs 3-4 x 1/s",
        _capture_leg("body_mass", "body_inertia", per_body=True),
        _apply_leg_mass,
        low=low,
        high=high,
        low_open=True,
    )


def leg_damping_scale(low: float = 0.0, high: float = 10.0) -> ContextFeature:
    """Ant: dof_damping of the joints of legs 1-2 times s, of legs 3-4 times 1/s."""
    return ContextFeature(
        "damping",
        1.0,
        "legs 1-2 dof_damping x s, legs 3-4 x 1/s",
        _capture_leg("dof_damping", per_body=False),
        _apply_leg_damping,
        low=low,
        high=high,
        low_open=True,
    )


# ---- crippling ---------------------------------------------------------------------------------------
RED = np.array([1.0, 0.0, 0.0])


class _Crippling:
    """What the crippling feature does with its value (a tuple of actuator or group indices)."""

    def __init__(self, num_actuators: int, groups: Sequence[Sequence[int]] | None, unit: str, shrink: float | None):
        self.num_actuators, self.unit, self.shrink = num_actuators, unit, shrink
        self.groups = [tuple(g) for g in (groups or [(i,) for i in range(num_actuators)])]
        self.allowed = f"{unit} indices 0..{len(self.groups) - 1}"
        self.masks: dict[tuple, np.ndarray] = {}

    def parse(self, value: Any) -> tuple[int, ...]:
        if not isinstance(value, (tuple, list)) or not all(
            isinstance(i, (int, np.integer)) and not isinstance(i, bool) for i in value
        ):
            raise TaskError(f"feature cripple={value!r}: expected a list of {self.allowed}")
        bad = [int(i) for i in value if not 0 <= int(i) < len(self.groups)]
        if bad:
            raise TaskError(f"feature cripple: {self.unit} {bad[0]} does not exist: allowed {self.allowed}")
        if len(set(value)) != len(value):
            raise TaskError(f"feature cripple={list(value)!r}: repeated {self.unit} index")
        return tuple(int(i) for i in value)

    def mask(self, value: Any) -> np.ndarray:
        key = tuple(value)
        if key not in self.masks:
            m = np.ones(self.num_actuators)
            for g in self.parse(key):
                m[list(self.groups[g])] = 0.0
            self.masks[key] = m
        return self.masks[key]

    def action_mask(self, value: Any) -> np.ndarray | None:
        return self.mask(value) if len(value) else None

    def encode(self, value: Any) -> np.ndarray:
        return self.mask(value).astype(np.float32)

    def validate(self, env: Any, value: Any) -> None:
        self.parse(value)
        nu = int(env.action_space.shape[0])
        if nu != self.num_actuators:
            raise TaskError(
                f"feature cripple: family declares {self.num_actuators} actuators but the "
                f"environment has {nu}: allowed {self.unit} indices follow the env's action dim"
            )

    def capture(self, env: Any) -> dict:
        """The pristine geoms and, per group, the geoms its actuators move with their joints' anchors."""
        model = env.model
        if model.nu != self.num_actuators:
            raise TaskError(f"feature cripple: expected {self.num_actuators} actuators, env has {model.nu}")
        group_geoms, group_anchor = [], []
        for g in self.groups:
            geoms, anchors = [], []
            for a in g:
                joint = int(model.actuator_trnid[a, 0])
                body = int(model.jnt_bodyid[joint])
                for gid in np.flatnonzero(np.asarray(model.geom_bodyid) == body):
                    geoms.append(int(gid))
                    anchors.append(np.array(model.jnt_pos[joint]))
            group_geoms.append(np.asarray(geoms, dtype=int))
            group_anchor.append(np.asarray(anchors).reshape(-1, 3))
        return {
            "geom_rgba": model.geom_rgba.copy(),
            "geom_size": model.geom_size.copy(),
            "geom_pos": model.geom_pos.copy(),
            "geoms": group_geoms,
            "anchors": group_anchor,
        }

    def apply(self, env: Any, pristine: dict, value: Any) -> None:
        model = env.model
        model.geom_rgba[:] = pristine["geom_rgba"]
        if self.shrink is not None:
            model.geom_size[:] = pristine["geom_size"]
            model.geom_pos[:] = pristine["geom_pos"]
        for g in self.parse(value):
            ids = pristine["geoms"][g]
            model.geom_rgba[ids, :3] = RED
            if self.shrink is not None:
                model.geom_size[ids, :2] = pristine["geom_size"][ids, :2] * self.shrink
                anchor = pristine["anchors"][g]
                model.geom_pos[ids] = anchor + (pristine["geom_pos"][ids] - anchor) * self.shrink


def cripple(
    num_actuators: int,
    groups: Sequence[Sequence[int]] | None = None,
    *,
    unit: str = "joint",
    shrink: float | None = None,
) -> ContextFeature:
    """Crippling: the value is a tuple of indices (of actuators, or of ``groups`` of actuators, e.g. Ant
    legs). The crippled actuators' actions are multiplied by 0 (TaskEnv.step applies the mask); the
    geoms of the bodies those actuators move are coloured red and, with ``shrink``, scaled down
    (radius and half-length times ``shrink``, towards the joint) -- always from the pristine geoms.
    The feature vector is the fixed-size 0/1 action mask (1 = working actuator)."""
    c = _Crippling(num_actuators, groups, unit, shrink)
    return ContextFeature(
        "cripple",
        (),
        f"crippled {unit}s: their actions are masked to 0",
        c.capture,
        c.apply,
        validate=c.validate,
        check=c.parse,
        encode=c.encode,
        action_mask=c.action_mask,
    )


# ---- Fetch: cube mass and cube/table friction ------------------------------------------------------
def body_mass_absolute(body: str, default: float, low: float = 0.0, high: float = 1000.0) -> ContextFeature:
    """Mass of one body in kg (absolute); its inertia scales with it (same shape)."""

    def capture(env: Any) -> dict:
        import mujoco

        bid = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise TaskError(f"feature mass: body {body!r} not found in the model")
        return {"id": bid, "mass": float(env.model.body_mass[bid]), "inertia": env.model.body_inertia[bid].copy()}

    def apply(env: Any, pristine: dict, kg: float) -> None:
        bid = pristine["id"]
        env.model.body_mass[bid] = kg
        env.model.body_inertia[bid] = pristine["inertia"] * (kg / pristine["mass"])

    return ContextFeature(
        "mass",
        default,
        f"mass of body {body} in kg (inertia scaled alike)",
        capture,
        apply,
        low=low,
        high=high,
        low_open=True,
    )


def contact_friction(
    geoms: Callable[[Any], Sequence[int]], default: float, low: float = 0.0, high: float = 1000.0
) -> ContextFeature:
    """Sliding friction coefficient set on every geom of ``geoms(env)`` (MuJoCo takes the max of the two
    geoms in contact, so both sides of a contact pair must be set). Torsional/rolling stay pristine."""

    def capture(env: Any) -> dict:
        ids = np.asarray(list(geoms(env)), dtype=int)
        return {"ids": ids, "friction": env.model.geom_friction.copy()}

    def apply(env: Any, pristine: dict, value: float) -> None:
        ids = pristine["ids"]
        env.model.geom_friction[ids] = pristine["friction"][ids]
        env.model.geom_friction[ids, 0] = value

    return ContextFeature(
        "friction",
        default,
        "sliding friction of the cube and table geoms",
        capture,
        apply,
        low=low,
        high=high,
        low_open=True,
    )
