"""Checkpoints: one directory per checkpoint, written atomically, loaded as tensors only.

    <run>/checkpoints/ckpt-000000012800/
        learner.pt       # networks, targets, optimisers, alpha, counters, RNG (torch.save of a dict)
        counters.json    # driver counters: env steps, episodes, updates
        config.yaml      # the resolved run config
        metadata.json    # format version, time, network shapes

A checkpoint is first written to a hidden temporary directory, fsynced, renamed into place and the
directory fsynced; older checkpoints are deleted only after that, so a crash leaves the previous
checkpoint or the new one, never half of one and never none. A checkpoint replaced under the same name
is first moved aside (``.old-ckpt-*``) and moved back at the next start if the crash came in between;
``.tmp-*`` leftovers are removed then (:func:`clean_leftovers`). Loading a run directory takes its newest
*readable* checkpoint: an empty or corrupt newest one is skipped with a warning.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

FORMAT_VERSION = 1
PREFIX = "ckpt-"
TMP_PREFIX, OLD_PREFIX = ".tmp-", ".old-"
log = logging.getLogger("sami_ray")


class CheckpointError(RuntimeError):
    """A checkpoint is missing or unreadable. One line."""


def checkpoint_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "checkpoints"


def list_checkpoints(run_dir: Path) -> list[Path]:
    root = checkpoint_dir(run_dir)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith(PREFIX))


def network_shapes(learner_state: dict) -> dict[str, dict[str, list[int]]]:
    """Parameter shapes of every network in a learner state (the entries that map names to tensors)."""
    return {
        k: {n: list(t.shape) for n, t in v.items()}
        for k, v in learner_state.items()
        if isinstance(v, dict) and v and all(isinstance(t, torch.Tensor) for t in v.values())
    }


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_files(tmp: Path, env_steps: int, learner_state: dict, counters: dict, config_yaml: str) -> None:
    torch.save(learner_state, tmp / "learner.pt")
    (tmp / "counters.json").write_text(json.dumps(counters, indent=1))
    (tmp / "config.yaml").write_text(config_yaml)
    (tmp / "metadata.json").write_text(
        json.dumps(
            {
                "format_version": FORMAT_VERSION,
                "time": time.time(),
                "env_steps": env_steps,
                "shapes": network_shapes(learner_state),
            }
        )
    )
    for f in tmp.iterdir():
        with open(f, "rb") as fh:
            os.fsync(fh.fileno())
    _fsync_dir(tmp)


def save_checkpoint(
    run_dir: Path, env_steps: int, learner_state: dict, counters: dict, config_yaml: str, keep: int
) -> Path:
    root = checkpoint_dir(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"{PREFIX}{env_steps:012d}"
    tmp = Path(tempfile.mkdtemp(prefix=TMP_PREFIX, dir=root))
    old = root / f"{OLD_PREFIX}{final.name}"
    try:
        _write_files(tmp, env_steps, learner_state, counters, config_yaml)
        if final.exists():  # same step saved again: keep the old one until the new one is in place
            os.replace(final, old)
        os.replace(tmp, final)
        _fsync_dir(root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)
    for stale in list_checkpoints(run_dir)[:-keep]:
        shutil.rmtree(stale, ignore_errors=True)
    _fsync_dir(root)
    return final


def clean_leftovers(run_dir: Path) -> None:
    """After a crash: removes half-written ``.tmp-*`` checkpoints and moves back a checkpoint that was
    moved aside for a same-named one that never arrived. Call only while holding the run's lock."""
    root = checkpoint_dir(run_dir)
    if not root.is_dir():
        return
    for p in root.iterdir():
        if p.name.startswith(TMP_PREFIX):
            shutil.rmtree(p, ignore_errors=True)
        elif p.name.startswith(OLD_PREFIX):
            kept = root / p.name[len(OLD_PREFIX) :]
            if kept.exists():
                shutil.rmtree(p, ignore_errors=True)
            else:
                os.replace(p, kept)
    _fsync_dir(root)


def _read(path: Path) -> tuple[dict, dict, str]:
    try:
        state: dict[str, Any] = torch.load(path / "learner.pt", weights_only=True, map_location="cpu")
        counters = json.loads((path / "counters.json").read_text())
        config_yaml = (path / "config.yaml").read_text()
    except (OSError, ValueError, RuntimeError, EOFError, KeyError) as err:
        first_line = (str(err).splitlines() or [type(err).__name__])[0]
        raise CheckpointError(f"checkpoint {path} is unreadable: {first_line}") from None
    if not isinstance(state, dict) or not isinstance(counters, dict):
        raise CheckpointError(f"checkpoint {path} is unreadable: not a learner state and counters")
    return state, counters, config_yaml


def newest_readable(run_dir: Path) -> tuple[Path, tuple[dict, dict, str]] | None:
    """The newest checkpoint that loads and its (learner state, counters, config yaml); None when there
    is none. Unreadable newer ones are skipped with a warning naming their error."""
    for path in reversed(list_checkpoints(run_dir)):
        try:
            return path, _read(path)
        except CheckpointError as err:
            log.warning("%s: trying the next older checkpoint", err)
    return None


def set_aside_unreadable(run_dir: Path) -> list[Path]:
    """Renames unreadable checkpoints newer than the newest readable one to ``unreadable-ckpt-*`` (kept
    for inspection, no longer listed), so that every reader of the run resumes from the same one."""
    moved = []
    for path in reversed(list_checkpoints(run_dir)):
        try:
            _read(path)
            break
        except CheckpointError as err:
            aside = path.with_name(f"unreadable-{path.name}")
            log.warning("%s: set aside as %s; resuming from the next older checkpoint", err, aside.name)
            os.replace(path, aside)
            moved.append(aside)
    return moved


def check_format_version(path: Path) -> None:
    """Refuses a checkpoint directory written in another format than the one this code reads."""
    try:
        version = json.loads((Path(path) / "metadata.json").read_text()).get("format_version")
    except (OSError, ValueError, AttributeError) as err:
        raise CheckpointError(f"checkpoint {path}: metadata.json is unreadable ({type(err).__name__})") from None
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {version!r}: this sami-ray reads format version {FORMAT_VERSION}"
        )


def load_checkpoint(path: Path) -> tuple[dict, dict, str]:
    """(learner state, counters, config yaml) of a checkpoint dir, or of a run dir's newest readable one."""
    path = Path(path)
    if (path / "learner.pt").is_file():
        return _read(path)
    found = list_checkpoints(path)
    if not found:
        raise CheckpointError(
            f"no checkpoint at {path}: expected a {PREFIX}* directory or a run directory with checkpoints/{PREFIX}*"
        )
    readable = newest_readable(path)
    if readable is None:
        raise CheckpointError(f"no readable checkpoint in {path}: all {len(found)} are unreadable (see the warnings)")
    return readable[1]
