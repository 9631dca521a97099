"""Run directories: one per run, the same layout for local runs, cluster jobs and Tune trials.

    <root>/<name>/
        .lock           # flock-ed by the one process running it, for the run's whole lifetime
        config.yaml     # the resolved config, written before anything else
        train.log       # the run's log
        tb/             # TensorBoard scalars
        checkpoints/    # see sami_ray.checkpoint
        summary.json    # counters, rates and evaluation at the end of the run

A run directory belongs to one process at a time: a second run (or resume) of it is refused with a
one-line error while the first holds the lock, and a default name never repeats (time plus a random
suffix). A new run never reuses a directory that already holds a run's files.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import secrets
import time
from pathlib import Path

from sami_ray.checkpoint import PREFIX, clean_leftovers, set_aside_unreadable
from sami_ray.config import Config, ConfigError, family_label, load_config, to_yaml

LOCK = ".lock"
SUMMARY = "summary.json"


def read_summary(run: Path) -> dict | None:
    """A run directory's summary.json as data; None while the run has not ended (none written yet)."""
    path = Path(run) / SUMMARY
    return json.loads(path.read_text()) if path.is_file() else None


def is_completed(run: Path) -> bool:
    """Whether the run ended by reaching its budget (``status: completed``), not stopped or failed."""
    return (read_summary(run) or {}).get("status") == "completed"


def default_name(cfg: Config) -> str:
    return f"{family_label(cfg).lower()}-{cfg.algo.method}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"


def resolve_run_path(path: Path) -> Path:
    """A ``--resume`` argument as a run directory; a checkpoint directory is refused with its run named."""
    path = Path(path)
    if path.name.startswith(PREFIX) and path.parent.name == "checkpoints":
        raise ConfigError(
            f"--resume {path}: this is a checkpoint, not a run directory; resume the run with "
            f"--resume {path.parent.parent} (it continues from its newest readable checkpoint)"
        )
    if not (path / "config.yaml").is_file():
        raise ConfigError(f"--resume {path}: not a run directory (no config.yaml)")
    return path


def _holds_files(path: Path) -> bool:
    """Whether any file (but the lock) lies under ``path``, following links (a ``replay`` link to a disk)."""
    return any(f != LOCK or root != str(path) for root, _, files in os.walk(path, followlinks=True) for f in files)


def refuse_if_used(path: Path, name: str) -> None:
    """A new run never takes a directory that holds another run's files (a crashed run's replay log).
    Empty directories are fine: e.g. ``<run>/replay`` made beforehand as a link to another disk."""
    if path.is_dir() and _holds_files(path):
        raise ConfigError(
            f"log.name={name}: {path} already holds a run; resume it with --resume {path} or choose another log.name"
        )


def refuse_if_in_use(path: Path, what: str) -> None:
    """The one-line error of a run directory another process holds; writes nothing (probe and let go)."""
    if (Path(path) / LOCK).is_file():
        os.close(RunDir._lock(Path(path), what, create=False))


class RunDir:
    def __init__(self, path: Path, lock_fd: int | None = None):
        self.path = Path(path)
        self._lock_fd = lock_fd
        self._attach_log()

    @staticmethod
    def _lock(path: Path, what: str, create: bool = True) -> int:
        fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT, 0o644) if create else os.open(path / LOCK, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise ConfigError(
                f"{what}: {path} is in use by another run (pid {holder}); wait for it to end or choose another log.name"
            ) from None
        if create:
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
        return fd

    @classmethod
    def create(cls, cfg: Config) -> RunDir:
        """Makes and locks a new run directory and writes its config; ``cfg`` has passed
        :func:`~sami_ray.preflight.check_runnable` (the caller that starts the run calls it)."""
        name = cfg.log.name or default_name(cfg)
        path = Path(cfg.log.root) / name
        refuse_if_used(path, name)
        path.mkdir(parents=True, exist_ok=True)
        fd = cls._lock(path, f"log.name={name}")
        try:
            refuse_if_used(path, name)  # another process may have started it meanwhile
        except ConfigError:
            os.close(fd)
            raise
        (path / "config.yaml").write_text(to_yaml(cfg))
        return cls(path, fd)

    @classmethod
    def resume(cls, path: Path) -> RunDir:
        """Takes over a stopped or crashed run: its lock, then crash leftovers cleaned and unreadable newest
        checkpoints set aside. That the config can run on it is :func:`~sami_ray.preflight.check_runnable`'s
        check with ``resume``, made by the caller before."""
        path = resolve_run_path(path)
        fd = cls._lock(path, f"--resume {path}")
        clean_leftovers(path)
        set_aside_unreadable(path)
        (path / f".{SUMMARY}.tmp").unlink(missing_ok=True)
        return cls(path, fd)

    @classmethod
    def load_config(cls, path: Path, overrides: list[str] | None = None) -> Config:
        """The run's saved config (the one it was started with), plus overrides."""
        return load_config(resolve_run_path(path) / "config.yaml", overrides)

    def close(self) -> None:
        """Releases the run's lock (also released when the process ends, however it ends)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def _attach_log(self) -> None:
        logger = logging.getLogger("sami_ray")
        logger.setLevel(logging.INFO)
        target = str((self.path / "train.log").resolve())
        if not any(getattr(h, "baseFilename", None) == target for h in logger.handlers):
            handler = logging.FileHandler(target)
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
            logger.addHandler(handler)

    def write_summary(self, summary: dict) -> None:
        tmp = self.path / f".{SUMMARY}.tmp"
        tmp.write_text(json.dumps(summary, indent=1, default=str))
        tmp.replace(self.path / SUMMARY)
