"""Task families: a base gymnasium environment plus the context features it randomizes.

Adding a family is one ``TaskFamily`` entry here and one YAML file of task sets in ``configs/tasks/``.

Against the reference environments (the paper's code): episode lengths are the reference's; Hopper,
Walker and SlimHumanoid (and the crippled Hopper and Walker) never end early, as in the reference
(``terminate_when_unhealthy=False``; ``env.early_termination`` switches it); Hopper's control
cost is the reference's 0.1 (gymnasium: 0.001). Every other reward term is gymnasium v5's default,
which the reference's descriptions do not contradict: forward reward weight 1, control costs 0.1
(HalfCheetah, Humanoid, HumanoidStandup), 0.001 (Walker), 0.5 (Ant), healthy rewards 1 (Hopper,
Walker, Ant) and 5 (Humanoid), contact costs as gymnasium. Ant keeps gymnasium's early termination
(the reference gives no other rule for it).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

from sami_ray.tasks.features import (
    ContextFeature,
    TaskError,
    attribute_scale,
    body_mass_absolute,
    contact_friction,
    cripple,
    damping_scale,
    leg_damping_scale,
    leg_mass_scale,
    mass_scale,
)
from sami_ray.tasks.tasksets import read_task_document


@dataclass(frozen=True)
class TaskFamily:
    name: str
    base_env_id: str
    max_episode_steps: int
    make_features: Callable[[], dict[str, ContextFeature]]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    # Builds the base env itself (render_mode=..., **env_kwargs) instead of gym.make(base_env_id);
    # base_env_id then names the bare gymnasium env it derives from (for benchmarks and docs).
    base_factory: Callable[..., gym.Env] | None = None
    # The reference's choice for base envs with a health check (``terminate_when_unhealthy``); None: the
    # base env has none.
    terminate_when_unhealthy: bool | None = None
    # A goal-reaching manipulation task: the reference trains it on its manipulation schedule (a fixed
    # budget, large contrastive batches), not the per-task locomotion one (sami_ray.presets).
    manipulation: bool = False
    # The reference's config for this family sends the contrastive keys through its bilinear projection
    # (encoder.key_projection in the family's presets).
    key_projection: bool = False
    # Where the family's task sets are when the config names no env.task_file (a family from outside the
    # package keeps its file beside its module); None: configs/tasks/<name lowercased>.yaml.
    task_file: str | None = None
    # Builds the task-set document itself when there is no task file (the mujoco family's default splits).
    default_tasks: Callable[[], dict] | None = field(default=None, compare=False)

    def features(self) -> dict[str, ContextFeature]:
        return self.make_features()

    def make_base(self, render_mode: str | None = None, terminate_when_unhealthy: bool | None = None) -> gym.Env:
        """The bare simulator; ``terminate_when_unhealthy`` overrides the family's reference choice."""
        kwargs = dict(self.env_kwargs)
        if self.terminate_when_unhealthy is not None:
            kwargs["terminate_when_unhealthy"] = (
                self.terminate_when_unhealthy if terminate_when_unhealthy is None else terminate_when_unhealthy
            )
        elif terminate_when_unhealthy is not None:
            raise TaskError(f"{self.name} has no health check: unhealthy termination cannot be switched")
        if self.base_factory is not None:
            return self.base_factory(render_mode=render_mode, **kwargs)
        # max_episode_steps is enforced by our own TimeLimit so the family controls it.
        return gym.make(
            self.base_env_id, render_mode=render_mode, max_episode_steps=None, disable_env_checker=True, **kwargs
        ).unwrapped


def _mass_damping() -> dict[str, ContextFeature]:
    return {"mass": mass_scale(), "damping": damping_scale()}


def _pendulum() -> dict[str, ContextFeature]:
    return {
        "mass": attribute_scale("mass", "m", 0.0, 10.0, "scale of the pole mass"),
        "length": attribute_scale("length", "l", 0.0, 10.0, "scale of the pole length"),
    }


def _ant() -> dict[str, ContextFeature]:
    return {"mass": leg_mass_scale(), "damping": leg_damping_scale()}


# Ant-v5 actuators are ordered hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3. Leg k of
# the crippling feature (as in the reference's crippled Ant) is XML leg k+1: legs 0..2 are front-left,
# front-right and back, leg 3 is right-back (actuators 0, 1).
ANT_LEGS = ((2, 3), (4, 5), (6, 7), (0, 1))


def _crippled(
    nu: int,
    base: Callable[[], dict[str, ContextFeature]],
    groups=None,
    unit: str = "joint",
    shrink: float | None = None,
) -> Callable[[], dict[str, ContextFeature]]:
    def make() -> dict[str, ContextFeature]:
        return {"cripple": cripple(nu, groups, unit=unit, shrink=shrink), **base()}

    return make


def _fetch() -> dict[str, ContextFeature]:
    from sami_ray.tasks.fetch import cube_geoms, table_geoms

    return {
        "friction": contact_friction(lambda env: cube_geoms(env.model) + table_geoms(env.model), default=1.0),
        "mass": body_mass_absolute("object0", default=2.0),
    }


def _fetch_base(render_mode: str | None = None, **kwargs: Any) -> gym.Env:
    from sami_ray.tasks.fetch import FetchTableEnv

    return FetchTableEnv(render_mode=render_mode, **kwargs)


def _panda() -> dict[str, ContextFeature]:
    from sami_ray.tasks.panda import cube_dynamics, set_cube_mass, set_table_friction, table_friction

    return {
        "friction": ContextFeature(
            "friction",
            1.0,
            "the table's lateral friction (PyBullet; the cube's stays 1)",
            table_friction,
            set_table_friction,
            low=0.0,
            high=1000.0,
            low_open=True,
        ),
        "mass": ContextFeature(
            "mass",
            1.0,
            "the cube's mass in kg (inertia scaled alike)",
            cube_dynamics,
            set_cube_mass,
            low=0.0,
            high=1000.0,
            low_open=True,
        ),
    }


def _panda_base(render_mode: str | None = None, **kwargs: Any) -> gym.Env:
    from sami_ray.tasks.panda import make_panda_env

    return make_panda_env(render_mode=render_mode, **kwargs)


# Families whose simulator comes with an optional extra: family -> (extra, its packages). Such a family is
# registered only where its extra is installed; elsewhere naming it is a one-line error naming the extra.
OPTIONAL_FAMILIES = {"PandaPushOrPick": ("panda", "panda-gym 3.0.7 and pybullet")}


def missing_extra(family: str) -> str | None:
    """The one-line error for a family whose extra is not installed, or None."""
    if family not in OPTIONAL_FAMILIES or family in FAMILIES:
        return None
    extra, packages = OPTIONAL_FAMILIES[family]
    return f'env.family={family} needs the {extra} extra ({packages}): pip install -e ".[{extra}]"'


FAMILIES: dict[str, TaskFamily] = {}
# Every family defined here, also one whose extra is not installed (its presets still name it, so that
# loading one fails with the extra's name)
KNOWN_FAMILIES: dict[str, TaskFamily] = {}


def register_family(family: TaskFamily, installed: bool = True) -> TaskFamily:
    KNOWN_FAMILIES[family.name] = family
    if installed:
        FAMILIES[family.name] = family
    return family


register_family(
    TaskFamily(
        "HalfCheetah",
        "HalfCheetah-v5",
        1000,
        _mass_damping,
        description="HalfCheetah-v5 with body mass and joint damping scaled",
    )
)
HOPPER_REFERENCE = dict(ctrl_cost_weight=0.1)  # the reference Hopper's control cost

register_family(
    TaskFamily(
        "Ant",
        "Ant-v5",
        2000,
        _ant,
        terminate_when_unhealthy=True,
        key_projection=True,
        description="Ant-v5; legs 1-2 mass/damping x s, legs 3-4 x 1/s",
    )
)
register_family(
    TaskFamily(
        "Hopper",
        "Hopper-v5",
        2000,
        _mass_damping,
        env_kwargs=HOPPER_REFERENCE,
        terminate_when_unhealthy=False,
        description="Hopper-v5 with body mass and joint damping scaled",
    )
)
register_family(
    TaskFamily(
        "Walker",
        "Walker2d-v5",
        2000,
        _mass_damping,
        terminate_when_unhealthy=False,
        description="Walker2d-v5 with body mass and joint damping scaled",
    )
)
# SlimHumanoid (as in CaDM): Humanoid without cinert/cvel/qfrc_actuator/cfrc_ext in the observation (45-d).
register_family(
    TaskFamily(
        "SlimHumanoid",
        "Humanoid-v5",
        1000,
        _mass_damping,
        env_kwargs=dict(
            include_cinert_in_observation=False,
            include_cvel_in_observation=False,
            include_qfrc_actuator_in_observation=False,
            include_cfrc_ext_in_observation=False,
        ),
        terminate_when_unhealthy=False,
        description="Humanoid-v5 with the slim 45-d observation, mass and damping scaled",
    )
)
register_family(
    TaskFamily(
        "HumanoidStandup",
        "HumanoidStandup-v5",
        2000,
        _mass_damping,
        description="HumanoidStandup-v5 with body mass and joint damping scaled",
    )
)
register_family(
    TaskFamily(
        "CrippledHalfCheetah",
        "HalfCheetah-v5",
        1000,
        _crippled(6, _mass_damping),
        description="HalfCheetah-v5 with crippled joints (and mass/damping scales)",
    )
)
register_family(
    TaskFamily(
        "CrippledAnt",
        "Ant-v5",
        2000,
        _crippled(8, _ant, groups=ANT_LEGS, unit="leg", shrink=0.5),
        terminate_when_unhealthy=True,
        key_projection=True,
        description="Ant-v5 with crippled (masked, red, shrunk) legs",
    )
)
register_family(
    TaskFamily(
        "CrippledHopper",
        "Hopper-v5",
        1000,
        _crippled(3, _mass_damping),
        env_kwargs=HOPPER_REFERENCE,
        terminate_when_unhealthy=False,
        description="Hopper-v5 with crippled joints",
    )
)
register_family(
    TaskFamily(
        "CrippledWalker",
        "Walker2d-v5",
        2000,
        _crippled(6, _mass_damping, shrink=0.5),
        terminate_when_unhealthy=False,
        description="Walker2d-v5 with crippled (masked, red, shrunk) joints",
    )
)
register_family(
    TaskFamily(
        "Fetch",
        "FetchPickAndPlace-v4",
        50,
        _fetch,
        base_factory=_fetch_base,
        manipulation=True,
        description="Fetch pick-and-place, goal on the table: cube mass (kg) and cube/table sliding friction",
    )
)
register_family(
    TaskFamily(
        "PandaPushOrPick",
        "PandaPickAndPlace-v3",
        50,
        _panda,
        manipulation=True,
        base_factory=_panda_base,
        description="Panda (panda-gym, PyBullet) pick-and-place, goal on the table: "
        "cube mass (kg) and table lateral friction",
    ),
    installed=importlib.util.find_spec("panda_gym") is not None,
)
register_family(
    TaskFamily(
        "Pendulum",
        "Pendulum-v1",
        200,
        _pendulum,
        description="cheap test family: Pendulum-v1 with pole mass and length scaled",
    )
)


def family_task_document(family: TaskFamily, path: str | None = None) -> dict:
    """The family's task sets as plain data: the file at ``path``, else the family's own file, else the
    document it builds itself, else ``configs/tasks/<name>.yaml`` (or ``$SAMI_TASKS_DIR``)."""
    if path is None and family.task_file is None and family.default_tasks is not None:
        return family.default_tasks()
    return read_task_document(family.name, path or family.task_file)


ENTRY_POINT_GROUP = "sami_ray.families"
# Families from outside the package, by the name the config gives them, loaded once per process
_LOADED: dict[str, TaskFamily] = {}


def get_family(name: str | TaskFamily) -> TaskFamily:
    """A family of this package, or one from outside it: ``package.module:factory`` or the name of an
    entry point in the ``sami_ray.families`` group. Imported on lookup, so that every process (a Ray
    worker too) finds it by name alone."""
    if isinstance(name, TaskFamily):
        return name
    if name in FAMILIES:
        return FAMILIES[name]
    if name not in _LOADED:
        _LOADED[name] = _load_family(name)
    return _LOADED[name]


def _load_family(name: str) -> TaskFamily:
    factory = _import_factory(name) if ":" in name else _entry_point(name)
    if factory is None:
        raise TaskError(
            missing_extra(name)
            or f"env.family={name!r} is not allowed: choose one of {', '.join(sorted(FAMILIES))}, mujoco, "
            f"package.module:factory, or an entry point of the {ENTRY_POINT_GROUP} group"
        )
    try:
        family = factory if isinstance(factory, TaskFamily) else factory()
    except Exception as err:  # the user's code: its failure is reported as the field's error
        raise TaskError(f"env.family={name}: the factory raised {type(err).__name__}: {err}".splitlines()[0]) from None
    if not isinstance(family, TaskFamily):
        raise TaskError(
            f"env.family={name}: the factory returned {type(family).__name__}, not a sami_ray.tasks.TaskFamily"
        )
    return family


def _import_factory(name: str) -> Any:
    module_name, _, attr = name.partition(":")
    if os.getcwd() not in sys.path and "" not in sys.path:
        # The console script's path lacks the working directory that ``python -m`` has (and that a Ray
        # Job's working_dir is, on every worker).
        sys.path.append(os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except Exception as err:  # ImportError, or the module's own code failing while it is imported
        raise TaskError(
            f"env.family={name}: cannot import {module_name!r} ({type(err).__name__}: {err}); "
            f"put it on PYTHONPATH, in the working directory, or in a Ray job's working_dir or py_modules".splitlines()[
                0
            ]
        ) from None
    if not attr or not hasattr(module, attr):
        raise TaskError(f"env.family={name}: module {module_name} has no attribute {attr!r}")
    return getattr(module, attr)


def _entry_point(name: str) -> Any:
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            try:
                return ep.load()
            except Exception as err:
                raise TaskError(
                    f"env.family={name}: entry point {ep.value} failed to load ({type(err).__name__}: {err})".splitlines()[
                        0
                    ]
                ) from None
    return None
