"""Sweep (grid) and search files: read, check every trial's config before anything starts, map to Tune.

A sweep file (``configs/sweeps/*.yaml``)::

    grid:                       # one trial per combination (tune.grid_search axes)
      algo.method: [tesac, satesac]
      algo.seed: [100, 101, 102, 103, 104]
    set: {algo.total_env_steps: 400}     # fields every trial shares (optional)
    resources:                  # Ray resources per bundle of one trial (optional)
      driver: {CPU: 0.5}
      replay: {CPU: 0.1}
      learner: {CPU: 1, GPU: 1}          # or a custom resource, e.g. {CPU: 1, learner: 1}
      worker: {CPU: 1}
    placement_strategy: PACK    # of each trial's bundles (STRICT_PACK: the whole trial on one node)
    max_concurrent_trials: 0    # 0 = as many as the cluster fits
    eval_episodes: 1            # per task and split in each trial's final evaluation
    preset: halfcheetah-cpu     # the base config of every trial, as --preset (optional)

The trials' base config is ``--config`` and ``--preset`` (or the file's ``preset``), or a ``base`` axis
over config files (``grid: {base: [configs/a.yaml, configs/b.yaml]}``) or a ``preset`` axis over presets
(``grid: {preset: [crippledhalfcheetah, halfcheetah]}``; in a search ``{choice: [...]}``), whose trials
start from the file or preset alone. An experiment names one of the axes, and a ``preset`` key only
without either.

A search file (``configs/search/*.yaml``) has the same optional keys, and instead of ``grid``::

    space: {contrast.weight_coef: {loguniform: [0.01, 1.0]}, contrast.k: {choice: [8, 16]}}
    metric: return_recent       # any reported metric, e.g. eval/extreme/return_mean
    mode: max
    num_samples: 8
    scheduler: {type: asha, max_t: 8, grace_period: 2}   # fifo | asha | pbt
    searcher: optuna            # optional (pip install ".[tune]")
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sami_ray.config import Config, ConfigError, learner_resources, read_yaml_mapping, task_document, task_family
from sami_ray.runtime.trial import BASE_AXIS, PRESET_AXIS, ROLES, trial_bundles, trial_config, trial_resources
from sami_ray.tasks import TaskError
from sami_ray.tasks.tasksets import parse_task_sets

COMMON_KEYS = {"set", "resources", "placement_strategy", "max_concurrent_trials", "eval_episodes", "preset"}
SWEEP_KEYS = COMMON_KEYS | {"grid"}
SEARCH_KEYS = COMMON_KEYS | {"space", "metric", "mode", "num_samples", "scheduler", "searcher"}
DISTRIBUTIONS = ("loguniform", "uniform", "choice", "randint")
SCHEDULERS = {
    "fifo": (),
    "asha": ("max_t", "grace_period", "reduction_factor"),
    "pbt": ("perturbation_interval", "mutations", "quantile_fraction", "resample_probability"),
}
STRATEGIES = ("PACK", "SPREAD", "STRICT_PACK", "STRICT_SPREAD")


@dataclass(frozen=True)
class ExperimentFile:
    path: Path
    fixed: dict  # field -> value for every trial
    axes: dict  # sweep: field -> values; search: field -> {distribution: args}
    resources: dict
    placement_strategy: str = "PACK"
    max_concurrent_trials: int = 0
    eval_episodes: int = 1
    metric: str = "return_recent"
    mode: str = "max"
    num_samples: int = 1
    scheduler: dict = field(default_factory=lambda: {"type": "fifo"})
    searcher: str = ""
    preset: str = ""  # the base config of every trial (as --preset); "" = none


def _read(path: Path, allowed: set) -> dict:
    data = read_yaml_mapping(path, str(path))
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f"{path}: unknown key {unknown[0]!r}: allowed keys are {', '.join(sorted(allowed))}")
    return data


def _mapping(path: Path, data: dict, key: str, required: bool = False) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict) or (required and not value):
        raise ConfigError(f"{path}: {key} must be a non-empty mapping of section.field to values")
    return value


def _resources(path: Path, data: dict) -> dict:
    res = _mapping(path, data, "resources")
    for role, bundle in res.items():
        if role not in ROLES:
            raise ConfigError(f"{path}: resources.{role} is not a role: choose one of {', '.join(ROLES)}")
        if (
            not isinstance(bundle, dict)
            or not bundle
            or not all(isinstance(v, (int, float)) and v >= 0 for v in bundle.values())
            or not any(bundle.values())
        ):
            raise ConfigError(f"{path}: resources.{role} must map resource names to amounts, e.g. {{CPU: 0.5}}")
    return res


def _common(path: Path, data: dict) -> dict:
    strategy = data.get("placement_strategy", "PACK")
    if strategy not in STRATEGIES:
        raise ConfigError(
            f"{path}: placement_strategy={strategy!r} is not allowed: choose one of {', '.join(STRATEGIES)}"
        )
    for key in ("max_concurrent_trials", "eval_episodes"):
        if not isinstance(data.get(key, 0), int) or data.get(key, 0) < 0:
            raise ConfigError(f"{path}: {key} must be an integer >= 0")
    if not isinstance(data.get("preset", ""), str) or data.get("preset") == "":
        raise ConfigError(f"{path}: preset must be a preset's name, e.g. halfcheetah-satesac-cpu")
    return {
        "fixed": _mapping(path, data, "set"),
        "resources": _resources(path, data),
        "placement_strategy": strategy,
        "max_concurrent_trials": data.get("max_concurrent_trials", 0),
        "eval_episodes": data.get("eval_episodes", 1),
        "preset": data.get("preset", ""),
    }


def read_sweep_file(path: Path) -> ExperimentFile:
    data = _read(Path(path), SWEEP_KEYS)
    grid = _mapping(Path(path), data, "grid", required=True)
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: grid.{name} must be a non-empty list of values")
    return ExperimentFile(Path(path), axes=grid, **_common(Path(path), data))


def _check_distribution(path: Path, name: str, spec: Any) -> None:
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise ConfigError(f"{path}: space.{name} must be one of {{{': [...]}, {'.join(DISTRIBUTIONS)}: [...]}}")
    kind, args = next(iter(spec.items()))
    if not isinstance(args, list) or not args:
        raise ConfigError(f"{path}: space.{name}.{kind} needs a list of values")
    if kind != "choice" and (len(args) != 2 or not args[0] < args[1] or (kind == "loguniform" and args[0] <= 0)):
        raise ConfigError(
            f"{path}: space.{name}.{kind} needs [low, high] with low < high"
            + (" and low > 0" if kind == "loguniform" else "")
        )


def read_search_file(path: Path) -> ExperimentFile:
    path = Path(path)
    data = _read(path, SEARCH_KEYS)
    space = _mapping(path, data, "space", required=True)
    for name, spec in space.items():
        _check_distribution(path, name, spec)
    sched = data.get("scheduler", {"type": "fifo"})
    if not isinstance(sched, dict) or sched.get("type") not in SCHEDULERS:
        raise ConfigError(f"{path}: scheduler.type must be one of {', '.join(SCHEDULERS)}")
    unknown = sorted(set(sched) - {"type", *SCHEDULERS[sched["type"]]})
    if unknown:
        allowed = ", ".join(SCHEDULERS[sched["type"]]) or "none"
        raise ConfigError(
            f"{path}: scheduler.{unknown[0]} is not an option of the {sched['type']} scheduler: allowed {allowed}"
        )
    for name, spec in sched.get("mutations", {}).items():
        _check_distribution(path, f"scheduler.mutations.{name}", spec)
    if data.get("mode", "max") not in ("max", "min"):
        raise ConfigError(f"{path}: mode must be max or min")
    if data.get("searcher", "") not in ("", "optuna"):
        raise ConfigError(f"{path}: searcher={data['searcher']!r} is not allowed: choose optuna or leave it out")
    if not isinstance(data.get("num_samples", 1), int) or data.get("num_samples", 1) < 1:
        raise ConfigError(f"{path}: num_samples must be an integer >= 1")
    return ExperimentFile(
        path,
        axes=space,
        metric=str(data.get("metric", "return_recent")),
        mode=data.get("mode", "max"),
        num_samples=data.get("num_samples", 1),
        scheduler=sched,
        searcher=data.get("searcher", ""),
        **_common(path, data),
    )


def validate_trial(bases: dict, fields: dict) -> Config:
    """The one check every trial's config passes before an experiment starts: the config validator
    of `train`, and the splits it names exist in the family's task sets."""
    cfg = trial_config(bases, fields, Path("runs"))
    family = task_family(cfg)
    splits = parse_task_sets(family.name, task_document(cfg), family.features(), cfg.env.task_file or family.name)
    for split in (cfg.env.train_split, *cfg.env.eval_splits):
        if split not in splits:
            raise ConfigError(
                f"env split {split!r} is not in the {family.name} task sets: choose one of {', '.join(splits)}"
            )
    return cfg


def _check_learner_bundle(cfg: Config, resources: dict) -> None:
    """A trial's learner runs with its bundle's resources: a ``cuda`` learner needs a GPU in it."""
    bundle = trial_bundles(cfg.runtime.num_workers, resources, learner_resources(cfg))[ROLES.index("learner")]
    if cfg.runtime.device == "cuda" and bundle.get("GPU", 0) <= 0:
        raise ConfigError(
            f"runtime.device=cuda but the learner's bundle {bundle} has no GPU: give "
            f"resources.learner a GPU (e.g. {{CPU: 1, GPU: 1}}) or set runtime.learner_resources=[GPU=1]"
        )


def grid_combinations(exp: ExperimentFile) -> list[dict]:
    names = list(exp.axes)
    return [{**exp.fixed, **dict(zip(names, combo))} for combo in itertools.product(*exp.axes.values())]


def distribution_extremes(spec: dict) -> list:
    """The values of a search distribution that bound it (each is checked like a grid value)."""
    kind, args = next(iter(spec.items()))
    if kind == "choice":
        return list(args)
    return [args[0], args[1] - 1] if kind == "randint" else list(args)


def search_combinations(exp: ExperimentFile) -> list[dict]:
    space = {**exp.axes, **exp.scheduler.get("mutations", {})}
    return [{**exp.fixed, name: v} for name, spec in space.items() for v in distribution_extremes(spec)]


def axis_bases(exp: ExperimentFile) -> list[tuple[str, str]]:
    """(axis, value) for each base config that a ``base`` axis (config files) or a ``preset`` axis
    (presets by name) names, as grid values or search choices."""
    named = [axis for axis in (BASE_AXIS, PRESET_AXIS) if axis in exp.axes]
    if len(named) + bool(exp.preset) > 1:
        raise ConfigError(
            f"{exp.path}: the trials' base is named twice: keep one of a {BASE_AXIS} axis, a "
            f"{PRESET_AXIS} axis and a {PRESET_AXIS} key"
        )
    if not named:
        return []
    axis = exp.axes[named[0]]
    values = axis.get("choice", []) if isinstance(axis, dict) else axis
    if not values or not all(isinstance(v, str) for v in values):
        what = "config files" if named[0] == BASE_AXIS else "preset names"
        raise ConfigError(f"{exp.path}: {named[0]} must list {what} (a grid list or a choice)")
    return [(named[0], value) for value in values]


def trial_named(exp: ExperimentFile, fields: dict) -> str:
    """A trial as its swept fields' values, e.g. ``algo.seed=100, algo.method=tesac``."""
    shown = ", ".join(f"{k}={v}" for k, v in fields.items() if k in exp.axes or k in exp.scheduler.get("mutations", {}))
    return shown or "set"


def check_all(bases: dict, exp: ExperimentFile, combinations: list[dict]) -> list[Config]:
    """Every combination, validated; the first bad one is a one-line error naming it."""
    configs = []
    for combo in combinations:
        try:
            configs.append(validate_trial(bases, combo))
            _check_learner_bundle(configs[-1], exp.resources)
        except (ConfigError, TaskError, ValueError) as err:
            raise ConfigError(f"{exp.path}: trial {trial_named(exp, combo)}: {err}") from None
    return configs


class TrialSetupError(Exception):
    """An error while Tune creates a trial (its resource request); ``exit_code`` 2 for a config error,
    1 for a fault."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


def resources_of(bases: dict, exp: ExperimentFile, fields: dict):
    """A trial's placement group (Tune's resource request): an error in it is a TrialSetupError
    naming the trial, not an exception out of Tune's controller."""
    try:
        return trial_resources(trial_config(bases, fields, Path("runs")), exp.resources, exp.placement_strategy)
    except (ConfigError, TaskError, ValueError) as err:
        raise TrialSetupError(f"{exp.path}: trial {trial_named(exp, fields)}: {err}", 2) from None
    except Exception as err:  # noqa: BLE001 - any fault in Tune's callback becomes one line, exit 1
        raise TrialSetupError(f"{exp.path}: trial {trial_named(exp, fields)}: {type(err).__name__}: {err}", 1) from err
