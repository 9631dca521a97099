"""Run directories: one per run, the same layout for local runs, cluster jobs and Tune trials.

    <root>/<name>/
        config.yaml     # the resolved config, written before anything else
        train.log       # the run's log
        tb/             # TensorBoard scalars
        checkpoints/    # see sami_ray.checkpoint
        summary.json    # counters, rates and evaluation at the end of the run
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from sami_ray.config import Config, ConfigError, load_config, to_yaml


class RunDir:
    def __init__(self, path: Path):
        self.path = Path(path)
        self._attach_log()

    @classmethod
    def create(cls, cfg: Config) -> "RunDir":
        name = cfg.log.name or f"{cfg.env.family.lower()}-{cfg.algo.method}-{time.strftime('%Y%m%d-%H%M%S')}"
        path = Path(cfg.log.root) / name
        if (path / "checkpoints").exists():
            raise ConfigError(f"log.name={name}: {path} already holds a run; resume it with --resume {path} "
                              f"or choose another log.name")
        path.mkdir(parents=True, exist_ok=True)
        (path / "config.yaml").write_text(to_yaml(cfg))
        return cls(path)

    @staticmethod
    def _check(path: Path) -> None:
        if not (Path(path) / "config.yaml").is_file():
            raise ConfigError(f"--resume {path}: not a run directory (no config.yaml)")

    @classmethod
    def resume(cls, path: Path) -> "RunDir":
        cls._check(path)
        return cls(path)

    @classmethod
    def load_config(cls, path: Path, overrides: list[str] | None = None) -> Config:
        """The run's saved config (the one it was started with), plus overrides."""
        cls._check(path)
        return load_config(Path(path) / "config.yaml", overrides)

    def _attach_log(self) -> None:
        logger = logging.getLogger("sami_ray")
        logger.setLevel(logging.INFO)
        target = str((self.path / "train.log").resolve())
        if not any(getattr(h, "baseFilename", None) == target for h in logger.handlers):
            handler = logging.FileHandler(target)
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
            logger.addHandler(handler)

    def write_summary(self, summary: dict) -> None:
        tmp = self.path / ".summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=1, default=str))
        tmp.replace(self.path / "summary.json")
