"""A run's replay log as a Minari dataset (Arrow storage): the episodes the replay acknowledged.

Each episode of the log is one Minari episode: ``observations`` [T + 1, O] (s_0..s_T), ``actions``,
``rewards``, ``terminations`` and ``truncations`` [T] (the last step terminated, or was cut by the time
limit). ``infos`` [T + 1] carry ``task_id``, ``split`` (training's, the only split a replay holds) and
``feature.<name>`` per feature, the task's values from the run's ``tasks.yaml`` by task id (a number where the
task has one candidate value, else its candidates as text), and ``context``, the numbers the episode itself
ran with as the replay recorded them (its task's, or those drawn for it from a distribution; the family's
feature vector, so a crippling is its mask), where the log has them.
The metadata's ``env_spec`` is ``sami/<Family>-v0`` with the run's task sets and env settings as its
keyword arguments, so ``dataset.recover_environment()`` builds the run's training env.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sami_ray.agent import run_env_kwargs, run_task_sets
from sami_ray.config import Config, registered_env_id, task_document, task_family
from sami_ray.export import ExportError
from sami_ray.replay.replay_files import LogRead, read_log
from sami_ray.tasks.tasksets import Task, parse_task_sets
from sami_ray.types import Trajectory


def dataset_id(run_dir: Path) -> str:
    """``sami/<run directory name>-v0``, the name made of the characters Minari allows."""
    return f"sami/{re.sub(r'[^-_A-Za-z0-9]', '_', run_dir.name)}-v0"


def damage_line(found: LogRead) -> str:
    """What the reader skipped, in words ("" when nothing was)."""
    parts = [
        f"{n} {what}"
        for n, what in (
            (found.torn, "torn record(s) at a segment's end (cut short by a crash)"),
            (found.undecodable, "record(s) whose bytes do not match their header"),
            (found.unreadable_snapshots, "unreadable snapshot(s)"),
        )
        if n
    ]
    return ", ".join(parts)


def _feature_value(values: tuple) -> Any:
    if len(values) == 1 and isinstance(values[0], (int, float)) and not isinstance(values[0], bool):
        return float(values[0])
    return str(values[0]) if len(values) == 1 else "one of " + ", ".join(map(str, values))


def episode_buffer(k: int, traj: Trajectory, task: Task, split: str):
    """Minari's EpisodeBuffer of one logged episode."""
    from minari.data_collector import EpisodeBuffer

    T, steps = traj.length, traj.length + 1
    ends = np.zeros(T, bool)
    ends[-1] = True
    context = {"context": np.tile(np.float32(traj.context), (steps, 1))} if traj.context else {}
    return EpisodeBuffer(
        id=k,
        observations=traj.obs,
        actions=traj.actions,
        rewards=traj.rewards,
        terminations=ends & traj.terminated,
        truncations=ends & (not traj.terminated),
        infos={
            "task_id": [int(traj.task_id)] * steps,
            "split": [split] * steps,
            # flat keys: Minari 0.5.4 reads a nested info dict back as an array of dicts
            **{f"feature.{n}": [_feature_value(v)] * steps for n, v in task.values.items()},
            **context,
        },
    )


def env_spec(cfg: Config, task_sets: dict | None) -> gym.envs.registration.EnvSpec:
    spec = gym.spec(registered_env_id(cfg))
    return dataclasses.replace(spec, kwargs={**spec.kwargs, **run_env_kwargs(cfg, task_sets, cfg.env.train_split)})


def _description(run_dir: Path, found: LogRead, from_tasks_file: bool) -> str:
    source = "the run's tasks.yaml" if from_tasks_file else "the family's task file (the run has no tasks.yaml)"
    return (
        f"sami-ray run {run_dir.name}: the {len(found.records)} episodes its replay log still holds (acknowledged "
        f"inserts; those the rings evicted before the older kept snapshot are gone). Feature values derived from "
        f"{source} by task id; each episode's own values (drawn ones too) in its infos' context. Checkpoints are "
        f"not included."
    )


def write_dataset(cfg: Config, run_dir: Path, found: LogRead, out: Path, force: bool) -> str:
    """Writes the dataset at ``out`` (its ``data/`` Minari's storage) through a temporary directory
    beside it, renamed into place when complete; returns its id."""
    from minari import MinariDataset
    from minari.dataset.minari_storage import MinariStorage

    out = out.absolute()  # Minari's Arrow storage resolves a relative data path twice
    task_sets = run_task_sets(cfg, run_dir)
    fam = task_family(cfg)
    split = cfg.env.train_split
    tasks = parse_task_sets(fam.name, task_sets, fam.features(), "tasks.yaml")[split] if task_sets else None
    if tasks is None:
        tasks = parse_task_sets(fam.name, task_document(cfg), fam.features(), fam.name)[split]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        storage = MinariStorage.new(tmp / "data", env_spec=env_spec(cfg, task_sets), data_format="arrow")
        meta = {"dataset_id": dataset_id(run_dir), "algorithm_name": cfg.algo.method}
        meta.update(description=_description(run_dir, found, task_sets is not None), minari_version=_minari())
        storage.update_metadata(meta)
        storage.update_episodes(
            episode_buffer(k, t, tasks.tasks[t.task_id], split) for k, (_, t) in enumerate(found.records)
        )
        MinariDataset(tmp / "data")  # reads back before it takes the place of anything
        if force and out.exists():
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return meta["dataset_id"]


def _minari() -> str:
    import minari

    return minari.__version__


def read_replay(run_dir: Path, allow_torn: bool) -> tuple[LogRead, str]:
    """The run's replay log and the line naming what was skipped; a torn or damaged log is an error
    unless ``allow_torn``."""
    root = run_dir / "replay"
    if not root.is_dir():
        raise ExportError(
            f"{run_dir}: no replay log (no replay/ directory; a run with replay.durable=false keeps none)"
        )
    found = read_log(root)
    damage = damage_line(found)
    if damage and not allow_torn:
        raise ExportError(
            f"replay log {root}: skipped {damage}; nothing written (--allow-torn writes the intact records)"
        )
    if not found.records:
        raise ExportError(f"replay log {root}: holds no episodes; nothing written")
    return found, damage
