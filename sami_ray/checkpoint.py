"""Checkpoints: one directory per checkpoint, written atomically, loaded as tensors only.

    <run>/checkpoints/ckpt-000000012800/
        learner.pt       # networks, targets, optimisers, alpha, counters, RNG (torch.save of a dict)
        counters.json    # driver counters: env steps, episodes, updates
        config.yaml      # the resolved run config
        metadata.json    # format version, time

A checkpoint is first written to a hidden temporary directory and then renamed into place, so a crash
leaves either the previous checkpoint or the new one, never half of one.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

FORMAT_VERSION = 1
PREFIX = "ckpt-"


class CheckpointError(RuntimeError):
    """A checkpoint is missing or unreadable. One line."""


def checkpoint_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "checkpoints"


def list_checkpoints(run_dir: Path) -> list[Path]:
    root = checkpoint_dir(run_dir)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith(PREFIX))


def save_checkpoint(run_dir: Path, env_steps: int, learner_state: dict, counters: dict,
                    config_yaml: str, keep: int) -> Path:
    root = checkpoint_dir(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"{PREFIX}{env_steps:012d}"
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=root))
    try:
        torch.save(learner_state, tmp / "learner.pt")
        (tmp / "counters.json").write_text(json.dumps(counters, indent=1))
        (tmp / "config.yaml").write_text(config_yaml)
        (tmp / "metadata.json").write_text(json.dumps({"format_version": FORMAT_VERSION,
                                                       "time": time.time(), "env_steps": env_steps}))
        for f in tmp.iterdir():
            with open(f, "rb") as fh:
                os.fsync(fh.fileno())
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for old in list_checkpoints(run_dir)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(path: Path) -> tuple[dict, dict, str]:
    """(learner state, counters, config yaml) of a checkpoint dir, or of a run dir's newest one."""
    path = Path(path)
    if not (path / "learner.pt").is_file():
        found = list_checkpoints(path)
        if not found:
            raise CheckpointError(f"no checkpoint at {path}: expected a {PREFIX}* directory or a run "
                                  f"directory with checkpoints/{PREFIX}*")
        path = found[-1]
    try:
        state: dict[str, Any] = torch.load(path / "learner.pt", weights_only=True, map_location="cpu")
        counters = json.loads((path / "counters.json").read_text())
        config_yaml = (path / "config.yaml").read_text()
    except (OSError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"checkpoint {path} is unreadable: {str(err).splitlines()[0]}") from None
    return state, counters, config_yaml
