"""What an evaluation runs on: the run's splits, off-grid feature values, a task file, or a sweep.

Each target is a named :class:`TaskSet` of the run's family; every value is checked against the
feature's physical range, and a split or feature the family lacks is a one-line :class:`TaskError`.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml

from sami_ray.config import Config, task_document, task_family, terminate_when_unhealthy
from sami_ray.tasks.env import task_set_env
from sami_ray.tasks.families import TaskFamily, get_family
from sami_ray.tasks.features import TaskError
from sami_ray.tasks.tasksets import RUN_TASKS_FILE, Task, TaskSet, parse_task_sets, read_task_document

SWEEP_PREFIX = "sweep:"


def _number(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise TaskError(f"{where}: {text!r} is not a number") from None


def _check_feature(family: str | TaskFamily, name: str, value: float) -> None:
    features = get_family(family).features()
    if name not in features:
        raise TaskError(
            f"unknown feature {name!r} for {get_family(family).name}: allowed features are {', '.join(features)}"
        )
    features[name].check_value(value)


def _single_task_set(family: str | TaskFamily, split: str, rows: list[dict[str, float]]) -> TaskSet:
    defaults = {n: f.default for n, f in get_family(family).features().items()}
    tasks = tuple(Task(i, {n: (row.get(n, d),) for n, d in defaults.items()}) for i, row in enumerate(rows))
    return TaskSet(get_family(family).name, split, tasks)


def run_splits(cfg: Config, names: list[str] | None, run_dir: str | Path | None = None) -> dict[str, TaskSet]:
    """The run family's splits named in ``names`` (default: the run's ``env.eval_splits``), from the task
    sets saved in ``run_dir`` when it has them (what the run trained on), else from the task files."""
    fam = task_family(cfg)
    saved = Path(run_dir) / RUN_TASKS_FILE if run_dir is not None else None
    if saved is not None and saved.is_file():
        sets = parse_task_sets(fam.name, read_task_document(fam.name, saved), fam.features(), str(saved))
    else:
        sets = parse_task_sets(fam.name, task_document(cfg), fam.features(), cfg.env.task_file or fam.name)
    names = list(names or cfg.env.eval_splits)
    for name in names:
        if name not in sets:
            raise TaskError(f"unknown split {name!r} for {fam.name}: choose one of {', '.join(sets)}")
    return {name: sets[name] for name in names}


def feature_target(family: str | TaskFamily, spec: str) -> dict[str, TaskSet]:
    """``'mass=0.37,damping=1.9'``: one task with those values, the other features at their defaults."""
    values: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        if "=" not in item:
            raise TaskError(f"--features {spec!r}: expected name=value pairs, e.g. mass=0.37,damping=1.9")
        name, raw = (s.strip() for s in item.split("=", 1))
        values[name] = _number(raw, f"--features {name}")
        _check_feature(family, name, values[name])
    if not values:
        raise TaskError(f"--features {spec!r}: expected name=value pairs, e.g. mass=0.37,damping=1.9")
    split = "custom:" + ",".join(f"{n}={v:g}" for n, v in values.items())
    return {split: _single_task_set(family, split, [values])}


def task_file_target(family: str | TaskFamily, path: str | Path) -> dict[str, TaskSet]:
    """Every split of a task file (the ``configs/tasks`` format), named ``<file stem>:<split>``."""
    path = Path(path)
    if not path.is_file():
        raise TaskError(f"--task-file {path}: no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise TaskError(f"--task-file {path}: not valid YAML: {str(err).splitlines()[0]}") from None
    fam = get_family(family)
    sets = parse_task_sets(fam.name, data, fam.features(), str(path))
    return {f"{path.stem}:{name}": TaskSet(fam.name, f"{path.stem}:{name}", ts.tasks) for name, ts in sets.items()}


def parse_sweep(family: str | TaskFamily, spec: str) -> tuple[str, np.ndarray]:
    """``'mass=0.1:4:25'`` -> ("mass", 25 evenly spaced values from 0.1 to 4), each value range-checked."""
    name, _, rng = spec.partition("=")
    parts = rng.split(":")
    if not name or len(parts) != 3:
        raise TaskError(f"--sweep-feature {spec!r}: expected name=low:high:count, e.g. mass=0.1:4:25")
    low, high = (_number(p, f"--sweep-feature {name}") for p in parts[:2])
    count = int(_number(parts[2], f"--sweep-feature {name} count"))
    if count < 2 or high <= low:
        raise TaskError(f"--sweep-feature {spec!r}: need low < high and a count of at least 2")
    for value in (low, high):
        _check_feature(family, name.strip(), value)
    return name.strip(), np.linspace(low, high, count)


def sweep_target(family: str | TaskFamily, spec: str) -> dict[str, TaskSet]:
    name, values = parse_sweep(family, spec)
    split = SWEEP_PREFIX + name
    return {split: _single_task_set(family, split, [{name: float(v)} for v in values])}


def train_range(cfg: Config, feature: str) -> tuple[float, float]:
    """The smallest and largest value of ``feature`` in the run's training split (the shaded band)."""
    ts = run_splits(cfg, [cfg.env.train_split])[cfg.env.train_split]
    values = [float(v) for t in ts.tasks for v in t.values[feature]]
    return min(values), max(values)


def make_target_env(cfg: Config, task_set: TaskSet, render_mode: str | None = None) -> gym.Env:
    """TimeLimit(TaskEnv(base)) on any task set of the run's family, built like the run's own envs
    (episode length, the context in the observation, early termination)."""
    return task_set_env(
        task_family(cfg),
        task_set,
        max_episode_steps=cfg.env.max_episode_steps or None,
        expose_context=cfg.env.expose_context,
        render_mode=render_mode,
        terminate_when_unhealthy=terminate_when_unhealthy(cfg),
    )
