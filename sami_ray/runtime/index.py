"""The results index of a sweep or search: ``<dir>/index.parquet``, one row per trial, and a summary.

Columns: ``trial_id``, ``method``, ``family``, ``seed``, every swept or searched field (by its dotted
name), ``status`` (Tune's: TERMINATED, ERROR, RUNNING, PENDING, PAUSED), ``run_status`` (the run's own:
completed, stopped: ...), ``env_steps``, ``updates``, ``wall_s``, ``eval_<split>`` (the final
zero-shot mean return per split) and ``run_dir``. It is rewritten (atomically) whenever a trial
finishes or errors, and reads with ``pandas.read_parquet`` or DuckDB
(``SELECT * FROM 'index.parquet'``).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import TextIO

import pandas as pd
from ray import tune

from sami_ray.command_output import finite_values, json_text, sweep_ending
from sami_ray.runtime.result_storage import upload_file
from sami_ray.runtime.trial import trial_config

INDEX_FILE = "index.parquet"
EVAL_PREFIX = "eval/"


def trial_row(trial_id: str, fields: dict, status: str, result: dict, bases: dict) -> dict:
    cfg = trial_config(bases, fields, Path("."), trial_id)
    row = {"trial_id": trial_id, "method": cfg.algo.method, "family": cfg.env.family, "seed": cfg.algo.seed}
    row.update(fields)
    row.update(status=status, run_status=result.get("status", ""), env_steps=result.get("env_steps", 0),
               updates=result.get("updates", 0), wall_s=float(result.get("time_total_s", 0.0)))
    for split in cfg.env.eval_splits:
        row[f"eval_{split}"] = result.get(f"{EVAL_PREFIX}{split}/return_mean", math.nan)
    row["run_dir"] = result.get("run_dir", "")
    return row


def write_index(directory: Path, rows: list[dict]) -> Path:
    frame = pd.DataFrame(rows)
    target = Path(directory) / INDEX_FILE
    tmp = target.with_name(f".{INDEX_FILE}.tmp")
    frame.to_parquet(tmp, index=False)
    tmp.replace(target)
    return target


def summary_table(frame: pd.DataFrame) -> str:
    """One screen: per method x family, mean ± sample std over seeds of each split's final evaluation (as
    in the reports; a single seed has no std: shown as -)."""
    evals = [c for c in frame.columns if c.startswith("eval_")]
    lines = [f"{'method':10s} {'family':22s} {'trials':>6s} " + " ".join(f"{c[5:]:>18s}" for c in evals)]
    for (method, family), group in frame.groupby(["method", "family"], sort=True):
        done = group[group["status"] == "TERMINATED"]
        cells = []
        for c in evals:
            vals = done[c].dropna()
            std = f"{vals.std(ddof=1):6.1f}" if len(vals) > 1 else f"{'-':>6s}"
            cells.append(f"{vals.mean():9.1f} ± {std}" if len(vals) else f"{'-':>18s}")
        lines.append(f"{method:10s} {family:22s} {len(done):>3d}/{len(group):<2d} " + " ".join(cells))
    return "\n".join(lines)


def print_ending(directory: Path, json_out: TextIO | None = None) -> None:
    """The end of a sweep or search: the summary table and what to do next, or with ``json_out`` the
    index's rows as JSON there (nothing where no trial has been indexed yet)."""
    index = Path(directory) / INDEX_FILE
    if not index.is_file():
        return
    frame = pd.read_parquet(index)
    if json_out is not None:
        print(json_text(finite_values(frame.to_dict("records"))), file=json_out)
        return
    print(f"\n{summary_table(frame)}\n\n{sweep_ending(directory, index, frame.to_dict('records'))}")


class IndexCallback(tune.Callback):
    """Rewrites the index from Tune's trial list each time a trial finishes or errors, and at the end;
    with ``stored`` (the experiment's URI on ``log.storage``) copies it there too."""

    def __init__(self, directory: Path, bases: dict, stored: str = ""):
        self.directory, self.bases, self.stored = Path(directory), bases, stored
        self.trials: list = []

    def rows(self, finished=None, status: str = "") -> list[dict]:
        return [trial_row(t.trial_id, dict(t.config), status if t is finished else t.status,
                          t.last_result or {}, self.bases) for t in self.trials]

    def _write(self, trials: list, finished=None, status: str = "") -> None:
        self.trials = trials
        index = write_index(self.directory, self.rows(finished, status))
        if self.stored:
            upload_file(index, f"{self.stored}/{INDEX_FILE}")

    def on_trial_complete(self, iteration, trials, trial, **info):
        self._write(trials, trial, "TERMINATED")  # called before Tune sets the trial's status

    def on_trial_error(self, iteration, trials, trial, **info):
        self._write(trials, trial, "ERROR")

    def on_experiment_end(self, trials, **info):
        self._write(trials)
