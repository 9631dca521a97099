"""The ``mujoco`` family: any gymnasium MuJoCo environment, its features named in the config.

Each feature is one string, ``[name=]kind[:target+target...]``: ``mass`` scales the mass and inertia of
the named bodies, ``damping`` the damping of the named joints' degrees of freedom, ``friction`` the
sliding friction of the named geoms (no targets: every body, joint or geom), and ``cripple`` takes the
named actuators (an unnamed one by the joint it drives, an unnamed object by ``#<index>``); a crippling value is a list of indices into those, each
crippled actuator's gain and bias set to 0. The name is the kind unless given (two features of a kind
need names). Every value is applied from the pristine model at every reset, so resets never compound.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from sami_ray.tasks.families import TaskFamily
from sami_ray.tasks.features import ContextFeature, TaskError

MUJOCO_FAMILY = "mujoco"
KINDS = ("mass", "damping", "friction", "cripple")
SCALE_HIGH = 10.0
# The default task sets when no task file is given: every scale feature on a grid of values around 1
DEFAULT_SPLITS = {"train": [0.75, 1.0, 1.25], "moderate": [0.5, 1.5], "extreme": [0.25, 2.0]}
_SPEC = re.compile(r"(?:([A-Za-z_][A-Za-z0-9_]*)=)?([a-z]+)(?::(.+))?")


@dataclass(frozen=True)
class FeatureSpec:
    name: str
    kind: str
    targets: tuple[str, ...]


def parse_feature(text: str, where: str) -> FeatureSpec:
    """One ``[name=]kind[:a+b]`` string; a one-line TaskError naming ``where`` otherwise."""
    m = _SPEC.fullmatch(text.strip())
    if not m or m.group(2) not in KINDS:
        raise TaskError(
            f"{where}={text!r} is not allowed: expected [name=]kind[:name+name...] with kind one of "
            f"{', '.join(KINDS)}, e.g. mass:pole+pole2"
        )
    targets = tuple(t.strip() for t in (m.group(3) or "").split("+") if t.strip())
    if m.group(2) == "cripple" and not targets:
        raise TaskError(f"{where}={text!r}: cripple needs the actuators it may cripple, e.g. cripple:hinge")
    return FeatureSpec(m.group(1) or m.group(2), m.group(2), targets)


def parse_features(texts: tuple[str, ...], where: str = "env.features") -> list[FeatureSpec]:
    specs = [parse_feature(t, f"{where}[{i}]") for i, t in enumerate(texts)]
    names = [s.name for s in specs]
    for name in names:
        if names.count(name) > 1:
            raise TaskError(f"{where}: feature {name!r} is named twice: name one of them, e.g. tip=mass:pole2")
    return specs


_OBJECTS = {"mass": ("body", "nbody"), "damping": ("joint", "njnt"), "friction": ("geom", "ngeom")}


def _names(model: Any, kind: str) -> list[str]:
    import mujoco

    if kind == "cripple":  # an actuator without a name goes by the joint it drives
        joint = mujoco.mjtObj.mjOBJ_JOINT
        return [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
            or mujoco.mj_id2name(model, joint, int(model.actuator_trnid[i, 0]))
            or f"#{i}"
            for i in range(model.nu)
        ]
    obj, count = _OBJECTS[kind]
    enum = getattr(mujoco.mjtObj, f"mjOBJ_{obj.upper()}")
    return [mujoco.mj_id2name(model, enum, i) or f"#{i}" for i in range(getattr(model, count))]


def _ids(env: Any, spec: FeatureSpec, env_id: str) -> np.ndarray:
    """The model's ids of the spec's targets (all, when it names none)."""
    if not hasattr(env, "model") or not hasattr(env.model, "body_mass"):
        raise TaskError(f"env.id={env_id} is not a MuJoCo environment: env.family=mujoco needs one")
    names = _names(env.model, spec.kind)
    if not spec.targets:
        return np.arange(len(names))
    missing = [t for t in spec.targets if t not in names]
    if missing:
        obj = {"cripple": "actuator"}.get(spec.kind) or _OBJECTS[spec.kind][0]
        plural = {"body": "bodies"}.get(obj, obj + "s")
        raise TaskError(
            f"env.features: {spec.name}: {env_id} has no {obj} {missing[0]!r}: its {plural} are {', '.join(names)}"
        )
    return np.asarray([names.index(t) for t in spec.targets], dtype=int)


def _dofs(model: Any, joints: np.ndarray) -> np.ndarray:
    """The degrees of freedom of the given joints (a free joint has 6, a ball 3, hinge and slide 1)."""
    width = {0: 6, 1: 3, 2: 1, 3: 1}
    return np.asarray(
        [int(model.jnt_dofadr[j]) + k for j in joints for k in range(width[int(model.jnt_type[j])])], dtype=int
    )


def _scale_feature(spec: FeatureSpec, env_id: str) -> ContextFeature:
    fields = {"mass": ("body_mass", "body_inertia"), "damping": ("dof_damping",), "friction": ("geom_friction",)}[
        spec.kind
    ]

    def capture(env: Any) -> dict:
        ids = _ids(env, spec, env_id)
        ids = _dofs(env.model, ids) if spec.kind == "damping" else ids
        return {"ids": ids, **{f: getattr(env.model, f).copy() for f in fields}}

    def apply(env: Any, pristine: dict, scale: float) -> None:
        ids = pristine["ids"]
        for f in fields:
            getattr(env.model, f)[:] = pristine[f]
            column = (ids, 0) if f == "geom_friction" else ids  # sliding friction; torsion and rolling stay
            getattr(env.model, f)[column] = pristine[f][column] * scale

    where = ", ".join(spec.targets) or "all"
    what = {"mass": "body mass and inertia", "damping": "joint damping", "friction": "geom sliding friction"}
    return ContextFeature(
        spec.name, 1.0, f"scale of the {what[spec.kind]} of {where}", capture, apply, 0.0, SCALE_HIGH, low_open=True
    )


class _Cripple:
    """A crippling value: indices into the named actuators, whose gain and bias become 0 (so their force
    is 0 whatever the action)."""

    def __init__(self, spec: FeatureSpec, env_id: str):
        self.spec, self.env_id = spec, env_id

    def check(self, value: Any) -> None:
        n = len(self.spec.targets)
        ok = isinstance(value, (list, tuple)) and all(isinstance(i, int) and not isinstance(i, bool) for i in value)
        if not ok or any(not 0 <= i < n for i in value) or len(set(value)) != len(value):
            allowed = f"indices 0..{n - 1} of {', '.join(self.spec.targets)}"
            raise TaskError(f"feature {self.spec.name}={value!r}: expected a list of distinct {allowed}")

    def capture(self, env: Any) -> dict:
        ids = _ids(env, self.spec, self.env_id)
        return {"ids": ids, "gain": env.model.actuator_gainprm.copy(), "bias": env.model.actuator_biasprm.copy()}

    def apply(self, env: Any, pristine: dict, value: Any) -> None:
        env.model.actuator_gainprm[:] = pristine["gain"]
        env.model.actuator_biasprm[:] = pristine["bias"]
        for i in value:
            env.model.actuator_gainprm[pristine["ids"][i]] = 0.0
            env.model.actuator_biasprm[pristine["ids"][i]] = 0.0

    def validate(self, env: Any, value: Any) -> None:
        _ids(env, self.spec, self.env_id)
        self.check(value)

    def encode(self, value: Any) -> np.ndarray:
        mask = np.ones(len(self.spec.targets), dtype=np.float32)
        mask[list(value)] = 0.0
        return mask


def _cripple_feature(spec: FeatureSpec, env_id: str) -> ContextFeature:
    c = _Cripple(spec, env_id)
    where = ", ".join(spec.targets)
    return ContextFeature(
        spec.name,
        (),
        f"crippled actuators among {where} (gain and bias 0)",
        c.capture,
        c.apply,
        validate=c.validate,
        check=c.check,
        encode=c.encode,
    )


def default_document(specs: list[FeatureSpec]) -> dict:
    """Every scale feature on DEFAULT_SPLITS' values, one task per combination; crippling off."""
    scales = [s.name for s in specs if s.kind != "cripple"]
    splits = {}
    for split, values in DEFAULT_SPLITS.items():
        splits[split] = {"grid": {n: list(values) for n in scales}} if scales else {"tasks": [{}]}
    return {"family": MUJOCO_FAMILY, "splits": splits}


def mujoco_family(env_id: str, features: tuple[str, ...]) -> TaskFamily:
    """The family of ``env.id`` with ``env.features``; a one-line TaskError for an unknown id or spec."""
    if not env_id:
        raise TaskError("env.id: env.family=mujoco needs a gymnasium MuJoCo id, e.g. InvertedDoublePendulum-v5")
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as err:
        raise TaskError(f"env.id={env_id!r}: not a registered gymnasium environment ({err})".splitlines()[0]) from None
    specs = parse_features(features)
    makers = {s.name: (_cripple_feature if s.kind == "cripple" else _scale_feature) for s in specs}
    return TaskFamily(
        MUJOCO_FAMILY,
        env_id,
        int(spec.max_episode_steps or 1000),
        lambda: {s.name: makers[s.name](s, env_id) for s in specs},
        description=f"{env_id} with {', '.join(features) or 'no features'}",
        default_tasks=lambda: default_document(specs),
    )
