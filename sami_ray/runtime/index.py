"""The results index of a sweep or search: ``<dir>/index.parquet``, one row per trial, and a summary.

Columns: ``trial_id``, ``method``, ``family``, ``seed``, every swept or searched field (by its dotted
name), ``status`` (Tune's: TERMINATED, ERROR, RUNNING, PENDING, PAUSED; STOPPED for a trial that was
running when the experiment was stopped, which Tune then holds as TERMINATED, though the same command
resumes it), ``run_status`` (the run's own:
completed, stopped: ...), ``env_steps``, ``updates``, ``wall_s``, ``eval_<split>`` (the final
zero-shot mean return per split), ``run_dir``, ``error`` and ``error_file``. It is rewritten (atomically)
whenever a trial finishes or errors, and reads with ``pandas.read_parquet`` or DuckDB
(``SELECT * FROM 'index.parquet'``).

``error`` and ``error_file`` say why a trial did not end well: for a trial Tune holds as ERROR, the last
line of the exception and Tune's ``error.txt`` for it (``<experiment>/<Tune's trial dir>/error.txt``,
beside its checkpoints, where Tune keeps the experiment: ``log.storage`` if set); for a run that ended
``failed: ...`` or ``stopped: ...`` on its own (Tune holds it as TERMINATED), that status and the run's
``train.log``, whose traceback or error line it wrote; empty strings otherwise.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import TextIO

import pandas as pd
from ray import tune

from sami_ray.command_output import empty_sweep_ending, finite_values, json_text, sweep_ending
from sami_ray.config import family_label
from sami_ray.rundir import read_summary
from sami_ray.runtime.result_storage import upload_file
from sami_ray.runtime.trial import trial_config

INDEX_FILE = "index.parquet"
EVAL_PREFIX = "eval/"
TUNE_ERROR_FILE = "error.txt"  # Tune's, in its trial directory: each failure's traceback, appended
RUN_LOG = "train.log"
STOPPED = "STOPPED"  # the index's status of a trial that was running when the experiment was stopped
RUN_FAILED = ("failed:", "stopped:")  # a run's own endings with an error (see sami_ray.runtime.session)


def last_line(path: str | None) -> str:
    """The last non-blank line of a text file (a traceback's exception), or "" where it cannot be read."""
    try:
        lines = [x.strip() for x in Path(path).read_text(errors="replace").splitlines() if x.strip()]
    except (OSError, TypeError):
        return ""
    return lines[-1][:500] if lines else ""


def run_failure(result: dict, ended: bool) -> tuple[str, str]:
    """(status, train.log) of a run that ended failed or stopped, from its last report, else, once its
    trial has ``ended``, from its summary.json where this machine sees the run directory (a run whose
    final checkpoint could not be written made no final report); ("", "") otherwise."""
    run_dir = result.get("run_dir", "")
    status = result.get("status", "")
    if not status and ended and run_dir and Path(run_dir).is_dir():  # a running trial's is its last session's
        status = (read_summary(Path(run_dir)) or {}).get("status", "")
    if run_dir and status.startswith(RUN_FAILED):
        return status, str(Path(run_dir) / RUN_LOG)
    return "", ""


def trial_row(
    trial_id: str, fields: dict, status: str, result: dict, bases: dict, error: tuple[str, str] = ("", "")
) -> dict:
    """One trial's row; ``error``: (the exception's last line, Tune's error.txt) of a trial Tune holds
    as errored; a run's own failure is read from ``result``."""
    cfg = trial_config(bases, fields, Path("."), trial_id)
    row = {"trial_id": trial_id, "method": cfg.algo.method, "family": family_label(cfg), "seed": cfg.algo.seed}
    row.update(fields)
    row.update(
        status=status,
        run_status=result.get("status", ""),
        env_steps=result.get("env_steps", 0),
        updates=result.get("updates", 0),
        wall_s=float(result.get("time_total_s", 0.0)),
    )
    for split in cfg.env.eval_splits:
        row[f"eval_{split}"] = result.get(f"{EVAL_PREFIX}{split}/return_mean", math.nan)
    row["run_dir"] = result.get("run_dir", "")
    row["error"], row["error_file"] = error if any(error) else run_failure(result, status == "TERMINATED")
    return row


def write_index(directory: Path, rows: list[dict]) -> Path:
    frame = pd.DataFrame(rows)
    target = Path(directory) / INDEX_FILE
    # with log.storage no trial may have run on this node, so nothing created the experiment here yet
    target.parent.mkdir(parents=True, exist_ok=True)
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


def print_ending(directory: Path, json_out: TextIO | None = None, outcome: tuple[int, int] | None = None) -> None:
    """The end of a sweep or search: the summary table, the errored trials' errors and what to do next,
    or with ``json_out`` the index's rows as JSON there (nothing where no index was written yet).
    ``outcome``: (trials, errored) as Tune ended them, None where Tune ended before it gave them; with it
    an index without rows says why it has none."""
    index = Path(directory) / INDEX_FILE
    frame = pd.read_parquet(index) if index.is_file() else None
    if frame is not None and json_out is not None:
        print(json_text(finite_values(frame.to_dict("records"))), file=json_out)
    if frame is None or not len(frame):
        if frame is not None or outcome is not None:  # with --json, stdout holds the JSON alone
            print(
                f"\n{empty_sweep_ending(directory, index if frame is not None else None, outcome)}",
                file=sys.stdout if json_out is None else sys.stderr,
            )
        return
    if json_out is None:
        print(f"\n{summary_table(frame)}\n\n{sweep_ending(directory, index, frame.to_dict('records'))}")


class IndexCallback(tune.Callback):
    """Rewrites the index from Tune's trial list each time a trial finishes or errors, and at the end;
    with ``stored`` (the experiment's URI on ``log.storage``) copies it there too."""

    def __init__(self, directory: Path, bases: dict, stored: str = ""):
        self.directory, self.bases, self.stored = Path(directory), bases, stored
        self.trials: list = []
        # trials that ran in this session, and those of them that Tune ended (done, stopped by a
        # scheduler, or errored): one that ran and was not ended was stopped with the experiment
        self.ran: set[str] = set()
        self.ended: set[str] = set()

    def __getstate__(self) -> dict:
        return {"directory": self.directory, "bases": self.bases, "stored": self.stored}

    def __setstate__(self, state: dict) -> None:
        # Tune pickles the callback into the experiment (tuner.pkl) and a continuing command unpickles it:
        # rebuilt from its arguments alone, one pickled by an older sami-ray gets this version's fields
        self.__init__(state["directory"], state["bases"], state.get("stored", ""))

    def rows(self, finished=None, status: str = "") -> list[dict]:
        rows = []
        for t in self.trials:
            now = status if t is finished else t.status
            if now == "TERMINATED" and t.trial_id in self.ran - self.ended and t is not finished:
                now = STOPPED  # Tune ends a running trial so when the experiment stops: not finished
            rows.append(
                trial_row(
                    t.trial_id,
                    dict(t.config),
                    now,
                    t.last_result or {},
                    self.bases,
                    self.tune_error(t) if now == "ERROR" else ("", ""),
                )
            )
        return rows

    def tune_error(self, trial) -> tuple[str, str]:
        """(last line, path) of Tune's error.txt of an errored trial. Tune writes it on this machine first
        (``trial.error_file``, in a session's temporary directory) and copies it into the experiment,
        where it stays: that copy's path is the one given."""
        kept = f"{self.stored or self.directory}/{os.path.basename(trial.path)}/{TUNE_ERROR_FILE}"
        text = last_line(trial.error_file) or (last_line(kept) if "://" not in kept else "")
        return text or "errored (no error text from Tune)", kept

    def _write(self, trials: list, finished=None, status: str = "") -> None:
        self.trials = trials
        index = write_index(self.directory, self.rows(finished, status))
        if self.stored:
            upload_file(index, f"{self.stored}/{INDEX_FILE}")

    def on_trial_start(self, iteration, trials, trial, **info):
        self.ran.add(trial.trial_id)

    def on_trial_complete(self, iteration, trials, trial, **info):
        self.ended.add(trial.trial_id)
        self._write(trials, trial, "TERMINATED")  # called before Tune sets the trial's status

    def on_trial_error(self, iteration, trials, trial, **info):
        self.ended.add(trial.trial_id)
        self._write(trials, trial, "ERROR")

    def on_experiment_end(self, trials, **info):
        self._write(trials)
