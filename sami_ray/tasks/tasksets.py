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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sami_ray.tasks.distributions import Bin, draw_context, parse_distribution, plain, task_bins
from sami_ray.tasks.features import ContextFeature, TaskError


@dataclass(frozen=True)
class Task:
    task_id: int
    values: dict[str, tuple]  # feature -> candidate values, one sampled per episode

    def sample(self, rng: np.random.Generator) -> dict[str, Any]:
        return {name: vals[int(rng.integers(len(vals)))] for name, vals in self.values.items()}


@dataclass(frozen=True)
class DrawnTask(Task):
    """A bin of a drawn split (:mod:`sami_ray.tasks.distributions`): every episode draws its context
    inside the bin; ``values`` holds each feature's bin bounds (or its one choice value)."""

    bins: dict[str, Bin] = field(default_factory=dict, compare=False)

    def sample(self, rng: np.random.Generator) -> dict[str, Any]:
        return draw_context(self.bins, rng)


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


SPLIT_KINDS = "'grid', 'tasks', 'contexts' (CARL's {id: {feature: value}}), 'draw' (with 'bins') or 'sample' (with 'seed' and 'draw')"


def _split_tasks(family: str, split: str, spec: Any, features: dict[str, ContextFeature]) -> list[dict]:
    if isinstance(spec, dict) and set(spec) == {"contexts"} and isinstance(spec["contexts"], dict):
        spec = {"tasks": list(spec["contexts"].values())}
    if not isinstance(spec, dict) or set(spec) - {"grid", "tasks"} or len(spec) != 1:
        raise TaskError(f"{family} split {split}: expected exactly one of {SPLIT_KINDS}, got {short_spec(spec)}")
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


def short_spec(spec: Any) -> str:
    text = repr(spec)
    return text if len(text) <= 120 else text[:100] + "..."


def _unknown(family: str, split: str, names: Any, features: dict[str, ContextFeature]) -> None:
    unknown = sorted(set(names) - set(features))
    if unknown:
        raise TaskError(
            f"{family} split {split}: unknown feature {unknown[0]!r}; allowed features are {', '.join(features)}"
        )


def _draws(family: str, split: str, spec: dict, features: dict[str, ContextFeature]) -> dict:
    draw = spec.get("draw")
    if not isinstance(draw, dict) or not draw:
        raise TaskError(f"{family} split {split}: 'draw' must map features to distributions")
    _unknown(family, split, draw, features)
    where = f"{family} split {split}: draw.{{}}"
    given = {n: parse_distribution(where.format(n), raw, features[n]) for n, raw in draw.items()}
    return {n: given.get(n, (f.default,)) for n, f in features.items()}


def _drawn_split(family: str, split: str, spec: dict, features: dict[str, ContextFeature]) -> tuple[Task, ...]:
    """A ``draw`` split: one DrawnTask per bin; a ``sample`` split: N fixed tasks drawn once."""
    allowed = {"draw", "bins"} if "sample" not in spec else {"draw", "sample", "seed"}
    if set(spec) - allowed:
        raise TaskError(f"{family} split {split}: unknown key {sorted(set(spec) - allowed)[0]!r}: allowed {allowed}")
    bins = spec.get("bins", 2)
    if "sample" in spec:
        return tuple(
            Task(i, {n: (v,) for n, v in c.items()}) for i, c in enumerate(_sample(family, split, spec, features))
        )
    if not isinstance(bins, int) or isinstance(bins, bool) or not 1 <= bins <= 64:
        raise TaskError(f"{family} split {split}: bins={bins!r}: expected an integer from 1 to 64")
    combos = task_bins(_draws(family, split, spec, features), bins)
    return tuple(DrawnTask(i, {n: b.edges() for n, b in c.items()}, c) for i, c in enumerate(combos))


def _sample(family: str, split: str, spec: dict, features: dict[str, ContextFeature]) -> list[dict]:
    n, seed = spec.get("sample"), spec.get("seed")
    for key, value, high in (("sample", n, 10_000), ("seed", seed, 2**63 - 1)):
        if (
            not isinstance(value, int)
            or isinstance(value, bool)
            or not 0 <= value <= high
            or (key == "sample" and not value)
        ):
            raise TaskError(
                f"{family} split {split}: {key}={value!r}: expected an integer from {int(key == 'sample')} to {high}"
            )
    rng = np.random.default_rng(seed)
    combos = task_bins(_draws(family, split, spec, features), 1)
    return [draw_context(combos[int(rng.integers(len(combos)))], rng) for _ in range(n)]


def _fixed_split(family: str, split: str, spec: Any, features: dict[str, ContextFeature]) -> tuple[Task, ...]:
    tasks = []
    for i, raw in enumerate(_split_tasks(family, split, spec, features)):
        _unknown(family, split, raw, features)
        for name, vals in raw.items():
            for v in vals:
                features[name].check_value(v)
        tasks.append(Task(i, {n: raw.get(n, (f.default,)) for n, f in features.items()}))
    return tuple(tasks)


def carl_contexts(data: Any) -> Any:
    """A CARL context set, ``{id: {feature: value}}``, read as a task document of one split, ``train``."""
    if isinstance(data, dict) and data and "splits" not in data and all(isinstance(v, dict) for v in data.values()):
        return {"splits": {"train": {"contexts": data}}}
    return data


def parse_task_sets(
    family: str, data: Any, features: dict[str, ContextFeature], source: str = "<yaml>"
) -> dict[str, TaskSet]:
    """Validates a task-set document against the family's features. Errors are one line."""
    data = carl_contexts(data)
    if not isinstance(data, dict) or not isinstance(data.get("splits"), dict):
        raise TaskError(f"{source}: expected a mapping with 'splits: {{name: {{grid|tasks|draw: ...}}}}'")
    if data.get("family", family) != family:
        raise TaskError(f"{source}: file is for family {data['family']!r}, not {family!r}")
    out = {}
    for split, spec in data["splits"].items():
        drawn = isinstance(spec, dict) and ("draw" in spec or "sample" in spec)
        tasks = (_drawn_split if drawn else _fixed_split)(family, split, spec, features)
        out[split] = TaskSet(family, split, tasks)
    return out


def fix_samples(data: Any, features: dict[str, ContextFeature]) -> Any:
    """The document with every ``sample`` split replaced by the tasks it draws (what a run saves in its
    ``tasks.yaml``), the original specs kept under ``drawn``."""
    data = carl_contexts(data)
    if not isinstance(data, dict) or not isinstance(data.get("splits"), dict):
        return data
    splits, drawn = dict(data["splits"]), dict(data.get("drawn") or {})
    for split, spec in data["splits"].items():
        if isinstance(spec, dict) and "sample" in spec:
            contexts = _sample(data.get("family", ""), split, spec, features)
            splits[split] = {"tasks": [{n: [plain(v)] for n, v in c.items()} for c in contexts]}
            drawn[split] = spec
    return {**data, "splits": splits, **({"drawn": drawn} if drawn else {})}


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
    return {split: _split_size(family, split, spec) for split, spec in data["splits"].items()}


def _split_size(family: str, split: str, spec: Any) -> int:
    """Tasks of a split, read without the family's features."""
    if isinstance(spec, dict) and "sample" in spec:
        return int(spec["sample"])
    if isinstance(spec, dict) and isinstance(spec.get("draw"), dict):
        return int(np.prod([_bins_of(d, spec.get("bins", 2)) for d in spec["draw"].values()]))
    return len(_split_tasks(family, split, spec, {}))


def _bins_of(dist: Any, bins: int) -> int:
    if isinstance(dist, dict):
        return len(dist["choice"]) if "choice" in dist else bins
    return len(dist) if isinstance(dist, list) else 1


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
