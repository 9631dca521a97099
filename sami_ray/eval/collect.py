"""The report's inputs: run directories (given, found under a folder, or listed by a sweep's
``index.parquet``), their newest evaluation's episodes, and their TensorBoard learning curves."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sami_ray.eval import store
from sami_ray.eval.runs import EvalError, Run, open_run
from sami_ray.metrics import RETURN_MEAN

# the scalars a kept run's TensorBoard copy holds: the episode returns, the mean (which the report's
# learning curves read) and per task; the losses and charts stay in the run's own directory
CURVE_PREFIX = "return/"
CURVES_FILE = "events.out.tfevents.curves"
INDEX = "index.parquet"
# what a sweep index may call the run directory column
RUN_DIR_COLUMNS = ("run_dir", "run_directory", "rundir", "path", "logdir", "trial_dir")
STANDARD_SPLITS = ("train", "moderate", "extreme")


def _from_index(folder: Path) -> list[Path]:
    import pyarrow.parquet as pq

    table = pq.read_table(folder / INDEX)
    col = next((c for c in RUN_DIR_COLUMNS if c in table.column_names), None)
    if col is None:
        raise EvalError(f"{folder / INDEX}: no run directory column (expected one of {', '.join(RUN_DIR_COLUMNS)})")
    paths = [Path(p) for p in table.column(col).to_pylist() if p]
    return [p if p.is_absolute() else folder / p for p in paths]


def find_runs(paths: list[Path], group_by: str = "") -> list[Run]:
    """Run directories, sweep folders with an ``index.parquet``, or folders holding run directories;
    ``group_by`` (``section.field``) splits each method's runs by that field's value."""
    found: list[Path] = []
    for p in map(Path, paths):
        if (p / "config.yaml").is_file():
            found.append(p)
        elif (p / INDEX).is_file():
            found += _from_index(p)
        elif p.is_dir():
            found += sorted(c.parent for c in p.glob("**/config.yaml") if c.parent.parent.name != "checkpoints")
        else:
            raise EvalError(f"{p}: not a run directory, a sweep folder or a folder of runs")
    if not found:
        raise EvalError(f"no run directories under {', '.join(map(str, paths))}")
    return [open_run(p, group_by) for p in dict.fromkeys(found)]


def episodes_frame(runs: list[Run]):
    """(all runs' newest evaluation rows as one pandas DataFrame with a ``run`` column, runs with none)."""
    import pandas as pd

    frames, missing = [], []
    for run in runs:
        eval_dir = store.latest_eval_dir(run.path)
        if eval_dir is None:
            missing.append(run)
            continue
        df = pd.DataFrame(store.read_episodes(eval_dir))
        df["run"], df["method"], df["family"], df["run_seed"] = str(run.path), run.key, run.family, run.seed
        frames.append(df)
    if not frames:
        raise EvalError("none of the runs has an evaluation yet: run `sami-ray eval RUN_DIR` first")
    return pd.concat(frames, ignore_index=True), missing


def split_order(splits) -> list[str]:
    """The paper's splits first, then other named splits; custom values and sweeps are not splits."""
    splits = [s for s in dict.fromkeys(splits) if ":" not in s]
    return [s for s in STANDARD_SPLITS if s in splits] + sorted(s for s in splits if s not in STANDARD_SPLITS)


def learning_curve(run: Run) -> tuple[np.ndarray, np.ndarray] | None:
    """(env steps, episode return) of every training episode, from the run's TensorBoard events."""
    from tensorboard.backend.event_processing import event_accumulator

    tb = run.path / "tb"
    if not tb.is_dir():
        return None
    acc = event_accumulator.EventAccumulator(str(tb), size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    if RETURN_MEAN not in acc.Tags().get("scalars", []):
        return None
    events = acc.Scalars(RETURN_MEAN)
    return np.array([e.step for e in events], float), np.array([e.value for e in events], float)


def copy_curves(source: Path, dest: Path) -> Path:
    """Writes ``dest/events.out.tfevents.curves``: the episode-return scalars of the TensorBoard events
    under ``source``, each with its step, wall time and value as recorded, and nothing else (of a
    400k-step run's events, ~800 KB on HalfCheetah and ~3 MB on Fetch, with its thousands of short
    episodes, the returns are ~40 KB and ~0.9 MB). The bytes depend on the source alone,
    so copying a copy gives the same file; other events files in ``dest`` are removed."""
    from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
    from tensorboard.compat.proto import event_pb2
    from tensorboard.summary.writer.record_writer import RecordWriter

    dest.mkdir(parents=True, exist_ok=True)
    target = dest / CURVES_FILE
    partial = dest / ".curves.partial"  # without "tfevents" in its name, which readers take for events
    with partial.open("wb") as f:
        writer, versioned = RecordWriter(f), False
        for events_file in sorted(source.glob("*tfevents*")):
            for record in RawEventFileLoader(str(events_file)).Load():
                event = event_pb2.Event.FromString(record)
                if event.HasField("file_version"):
                    if not versioned:  # one header, from the first file
                        writer.write(record)
                        versioned = True
                    continue
                kept = [v for v in event.summary.value if v.tag.startswith(CURVE_PREFIX)]
                if not kept:
                    continue
                event.summary.ClearField("value")
                event.summary.value.extend(kept)
                writer.write(event.SerializeToString(deterministic=True))
    partial.replace(target)  # whole or not at all
    for other in dest.glob("*tfevents*"):
        if other != target:
            other.unlink()
    return target
