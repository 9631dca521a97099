"""Tasks and task sets, read from YAML.

A *task* maps each feature to a list of candidate values; one value per feature is sampled at every
episode start. A *task set* (a split: train / moderate / extreme, or any name) is a list of tasks.
A split is written either as a ``grid`` (the Cartesian product of per-feature values, one task per
combination) or as an explicit ``tasks`` list::

    family: HalfCheetah
    splits:
      train:
        grid: {mass: [0.75, 1.0, 1.25], damping: [0.75, 1.0, 1.25]}
      custom:
        tasks:
          - {mass: [0.5, 0.6], damping: 1.0}
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sami_ray.tasks.features import ContextFeature, TaskError


@dataclass(frozen=True)
class Task:
    task_id: int
    values: dict[str, tuple]  # feature -> candidate values, one sampled per episode

    def sample(self, rng: np.random.Generator) -> dict[str, Any]:
        return {name: vals[int(rng.integers(len(vals)))] for name, vals in self.values.items()}


@dataclass(frozen=True)
class TaskSet:
    family: str
    split: str
    tasks: tuple[Task, ...]

    def __len__(self) -> int:
        return len(self.tasks)


def tasks_dir() -> Path:
    """Where the task YAML files live: $SAMI_TASKS_DIR, else the repository's configs/tasks."""
    env = os.environ.get("SAMI_TASKS_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "configs" / "tasks"


def _as_values(family: str, split: str, feature: str, raw: Any) -> tuple:
    vals = raw if isinstance(raw, list) else [raw]
    if not vals:
        raise TaskError(f"{family} split {split}: feature {feature} has an empty value list")
    return tuple(tuple(v) if isinstance(v, list) else v for v in vals)


def _split_tasks(family: str, split: str, spec: Any, features: dict[str, ContextFeature]) -> list[dict]:
    if not isinstance(spec, dict) or set(spec) - {"grid", "tasks"} or len(spec) != 1:
        raise TaskError(f"{family} split {split}: expected exactly one of 'grid' or 'tasks', got {spec!r}")
    if "grid" in spec:
        grid = spec["grid"]
        if not isinstance(grid, dict) or not grid:
            raise TaskError(f"{family} split {split}: grid must map features to value lists")
        names = list(grid)
        lists = [_as_values(family, split, n, grid[n]) for n in names]
        return [{n: (v,) for n, v in zip(names, combo)} for combo in itertools.product(*lists)]
    tasks = spec["tasks"]
    if not isinstance(tasks, list) or not tasks or not all(isinstance(t, dict) for t in tasks):
        raise TaskError(f"{family} split {split}: tasks must be a non-empty list of feature mappings")
    return [{n: _as_values(family, split, n, v) for n, v in t.items()} for t in tasks]


def parse_task_sets(
    family: str, data: Any, features: dict[str, ContextFeature], source: str = "<yaml>"
) -> dict[str, TaskSet]:
    """Validates a task-set document against the family's features. Errors are one line."""
    if not isinstance(data, dict) or not isinstance(data.get("splits"), dict):
        raise TaskError(f"{source}: expected a mapping with 'splits: {{name: {{grid|tasks: ...}}}}'")
    if data.get("family", family) != family:
        raise TaskError(f"{source}: file is for family {data['family']!r}, not {family!r}")
    out = {}
    for split, spec in data["splits"].items():
        raw_tasks = _split_tasks(family, split, spec, features)
        tasks = []
        for i, raw in enumerate(raw_tasks):
            unknown = sorted(set(raw) - set(features))
            if unknown:
                raise TaskError(
                    f"{family} split {split}: unknown feature {unknown[0]!r}; "
                    f"allowed features are {', '.join(features)}"
                )
            for name, vals in raw.items():
                for v in vals:
                    features[name].check_value(v)
            full = {n: raw.get(n, (f.default,)) for n, f in features.items()}
            tasks.append(Task(i, full))
        out[split] = TaskSet(family, split, tuple(tasks))
    return out


def read_task_document(family: str, path: str | Path | None = None) -> dict:
    """The task-set YAML of ``family`` as plain data (not yet validated)."""
    path = Path(path) if path else tasks_dir() / f"{family.lower()}.yaml"
    if not path.is_file():
        raise TaskError(
            f"no task file for family {family}: {path} does not exist (set SAMI_TASKS_DIR or pass task_file=)"
        )
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise TaskError(f"{path}: not valid YAML: {str(err).splitlines()[0]}") from None


def load_task_sets(
    family: str, features: dict[str, ContextFeature], path: str | Path | None = None
) -> dict[str, TaskSet]:
    return parse_task_sets(family, read_task_document(family, path), features, str(path or family))


def split_sizes(family: str) -> dict[str, int]:
    """Tasks per split of ``family``'s task file, in the file's order. Read without the family's features,
    which need its simulator: they are checked when a run loads the task sets."""
    source = str(tasks_dir() / f"{family.lower()}.yaml")
    data = read_task_document(family)
    if not isinstance(data, dict) or not isinstance(data.get("splits"), dict):
        raise TaskError(f"{source}: expected a mapping with 'splits: {{name: {{grid|tasks: ...}}}}'")
    return {split: len(_split_tasks(family, split, spec, {})) for split, spec in data["splits"].items()}


RUN_TASKS_FILE = "tasks.yaml"


def freeze_task_sets(family: str, run_dir: str | Path, read: Callable[[], dict] | None = None) -> dict:
    """The run's task sets as data: read once on the driver and saved as ``<run>/tasks.yaml``.

    A resumed run reads its own saved copy. The returned document travels to every actor with the
    run's other arguments, so no process on another node reads task files or ``SAMI_TASKS_DIR``.
    ``read`` gives the document (default: the family's file in ``configs/tasks``).
    """
    saved = Path(run_dir) / RUN_TASKS_FILE
    if saved.is_file():
        return read_task_document(family, saved)
    doc = read() if read is not None else read_task_document(family)
    tmp = saved.with_name(f".{RUN_TASKS_FILE}.tmp")
    tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
    tmp.replace(saved)
    return doc
