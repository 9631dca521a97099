"""What a command prints when it ends: a few aligned lines a person reads (what happened, the numbers,
where the files are, what to run next), or with ``--json`` the full data for scripts. Pure text from
the dicts the commands already produce (a run's summary, an evaluation's per-split results, a sweep's
index rows, a reproduction's verdict); no Ray."""

from __future__ import annotations

import contextlib
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import numpy as np

Lines = list[str]


# ---- numbers ----


def sig(x: float | None, digits: int = 3) -> str:
    """``x`` to ``digits`` significant figures, with thousands separators: 5871.2 -> 5,870; 0.01234 -> 0.0123."""
    if x is None or not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    v = float(f"{x:.{digits}g}")
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(v))))
    return f"{v:,.{decimals}f}"


def count(n: int) -> str:
    return f"{int(n):,}"


def duration(seconds: float | None) -> str:
    """4.2 s, 3 min 07 s, 2 h 05 min."""
    if seconds is None or not math.isfinite(seconds):
        return "-"
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, s = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes} min {s:02d} s"
    return f"{minutes // 60} h {minutes % 60:02d} min"


# ---- blocks ----


def key_values(rows: list[tuple[str, str | Lines]], indent: int = 2) -> Lines:
    """Keys padded to one column; a value given as lines continues under the first, in the value column."""
    width = max((len(k) for k, _ in rows), default=0)
    out = []
    for key, value in rows:
        values = value if isinstance(value, list) else [value]
        for i, line in enumerate(values or [""]):
            out.append(f"{' ' * indent}{(key if i == 0 else ''):{width}s}  {line}".rstrip())
    return out


def split_table(per_split: dict) -> Lines:
    """Per split: tasks, episodes per task, and the mean ± std over its tasks of the per-task means:
    the success rate where the episodes report success (Fetch), the return otherwise."""
    success = bool(per_split) and all("success_rate" in r for r in per_split.values())
    metric = "success rate" if success else "return"
    means = {s: f"{r['success_rate']:.2f}" if success else f"{r['mean']:.1f}" for s, r in per_split.items()}
    width, mean_width = max([len(s) for s in per_split] + [5]), max(map(len, means.values()), default=0)
    lines = [f"{'split':{width}s}  tasks  episodes/task  {metric} (mean ± std over tasks)"]
    for split, r in per_split.items():
        tasks = r.get("tasks", 0)
        std = r.get("success_task_std") if success else r.get("task_std")
        std_text = _or_dash(std if tasks > 1 else None, ".2f" if success else ".1f")  # one task: no std
        lines.append(
            f"{split:{width}s}  {tasks:>5d}  {r['episodes'] / max(tasks, 1):>13g}  "
            f"{means[split]:>{mean_width}s} ± {std_text}"
        )
    return lines


def _or_dash(x: float | None, spec: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def _eval_dir(checkpoint: str | Path) -> Path:
    ckpt = Path(checkpoint)
    return ckpt.parent.parent / "eval" / ckpt.name


# ---- commands ----


def train_ending(summary: dict) -> str:
    """The end of ``sami-ray train``: status, counters, wall time and rates, the zero-shot table, paths
    and the next commands (a run that did not complete: how to resume it)."""
    run, c = summary["run_dir"], summary.get("counters", {})
    rows: list[tuple[str, str | Lines]] = [
        ("run directory", run),
        ("checkpoint", summary.get("checkpoint") or "none written at the end (the newest earlier one stands)"),
        ("env steps", count(c.get("env_steps", 0))),
        ("updates", count(c.get("updates", 0))),
        ("wall time", duration(summary.get("wall_s"))),
    ]
    rows.append(_rates(summary))
    completed = summary["status"] == "completed"
    if completed:
        rows += _zero_shot(summary)
        rows.append(
            (
                "next",
                [
                    f"tensorboard --logdir {run}/tb --host 127.0.0.1",
                    f"sami-ray eval {run}",
                    f"sami-ray report {run} --out report/",
                ],
            )
        )
    else:
        rows.append(("next", [f"sami-ray train --resume {run}", f"tensorboard --logdir {run}/tb --host 127.0.0.1"]))
    return "\n".join([f"sami-ray train: {summary['status']}", *key_values(rows)])


def _rates(summary: dict) -> tuple[str, str]:
    steady, whole = summary.get("steady") or {}, summary.get("rates") or {}
    if steady:  # a run too short to reach the steady regime has none
        return "steady rates", f"{sig(steady['env_steps_per_s'])} env steps/s, {sig(steady['updates_per_s'])} updates/s"
    return (
        "rates (whole run)",
        f"{sig(whole.get('perf/env_steps_per_s'))} env steps/s, {sig(whole.get('perf/updates_per_s'))} updates/s",
    )


def _zero_shot(summary: dict) -> list[tuple[str, str | Lines]]:
    results, missing = summary.get("eval"), summary.get("eval_missing")
    if missing:
        return [
            (
                "zero-shot",
                f"not finished ({missing['episodes']} of {missing['of']} episodes missing: {missing['reason']}); finish it: {missing['command']}",
            )
        ]
    if not results:
        return [("zero-shot", "not run (0 episodes per task)")]
    return [
        ("zero-shot", split_table(results)),
        ("evaluation", f"{_eval_dir(summary['checkpoint'])}/ (per_split.json, episodes.parquet)"),
    ]


def eval_ending(evaluated: list[dict], plot: str | None = None) -> str:
    """The end of ``sami-ray eval``: per run and checkpoint the per-split table and where it was written.
    ``evaluated``: ``{"run_dir", "checkpoint", "eval_dir", "per_split"}`` per run."""
    lines = []
    for e in evaluated:
        lines.append(f"sami-ray eval: {e['run_dir']}  {Path(e['checkpoint']).name}")
        lines += key_values(
            [
                ("zero-shot", split_table(e["per_split"])),
                ("written", f"{e['eval_dir']}/ (per_split.json, episodes.parquet)"),
            ]
        )
    if plot:
        lines += key_values([("curve", str(plot))], indent=0)
    runs = " ".join(dict.fromkeys(str(e["run_dir"]) for e in evaluated))
    lines += key_values([("next", f"sami-ray report {runs} --out report/")], indent=0)
    return "\n".join(lines)


def sweep_ending(directory: Path, index: Path, rows: list[dict]) -> str:
    """The lines after a sweep's or search's summary table: trials by outcome, each error and where its
    traceback is, where things are, next commands."""
    status = [r.get("status") for r in rows]
    finished, errored = status.count("TERMINATED"), status.count("ERROR")
    other = len(rows) - finished - errored
    trials = (
        f"{finished} finished, {errored} errored" + (f", {other} not finished" if other else "") + f" (of {len(rows)})"
    )
    failures = _failures(rows)
    return "\n".join(
        key_values(
            [
                ("trials", trials),
                *([("errors", failures)] if failures else []),
                ("experiment", str(directory)),
                ("index", str(index)),
                (
                    "next",
                    [
                        f"sami-ray report {directory} --out report/",
                        f"sami-ray eval {directory}/trials/*",
                        f"tensorboard --logdir {directory}/trials --host 127.0.0.1",
                    ],
                ),
            ],
            indent=0,
        )
    )


def _failures(rows: list[dict]) -> Lines:
    """Per trial that erred (an index row with an ``error``): its id and error, then the file with the
    whole story (Tune's error.txt or the run's train.log)."""
    lines = []
    for r in rows:
        if r.get("error"):
            lines += [f"{r.get('trial_id', '?')}: {r['error']}", f"  {r.get('error_file') or 'no error file'}"]
    return lines


def empty_sweep_ending(directory: Path, index: Path | None, outcome: tuple[int, int] | None) -> str:
    """The end of a sweep or search whose index lists no trial (``index``: None where none was written):
    why (``outcome``: Tune's (trials, errored), None where Tune ended before it gave them), where the
    experiment is."""
    trials, errored = outcome or (0, 0)
    if trials and errored == trials:
        why = f"every trial errored ({errored} of {trials}): see error.txt in each of Tune's trial directories"
    elif trials:
        why = f"{trials} trials ended ({errored} errored) before the index listed them"
    else:
        why = "no trial started"
    return "\n".join(
        key_values(
            [
                ("trials", f"none in the index: {why}"),
                ("experiment", str(directory)),
                ("index", str(index) if index else "none written"),
            ],
            indent=0,
        )
    )


def reproduce_ending(verdict: dict | None, report: Path) -> str:
    """The end of ``sami-ray reproduce``: the claim, runs evaluated of total, the verdict and the report."""
    if verdict is None:
        return "\n".join(key_values([("verdict", "none yet: no run was evaluated"), ("report", str(report))], indent=0))
    return "\n".join(
        key_values(
            [
                ("claim", f"{verdict['claim']} ({verdict['budget']} budget)"),
                ("runs", f"{verdict['runs']} of {verdict['of']} evaluated"),
                ("verdict", f"{verdict['verdict']}: {verdict['why']}"),
                ("report", str(report)),
            ],
            indent=0,
        )
    )


# ---- --json ----


def json_text(data) -> str:
    """JSON as summary.json holds it (NaN stays NaN; paths and other objects as text)."""
    return json.dumps(data, indent=1, default=str)


def finite_values(value):
    """``value`` (nested dicts, lists and tuples) as strict JSON takes it: a number that is not finite (a
    split not evaluated, the std of one seed) becomes None, written null, since NaN is Python's extension
    and strict readers (jq, JavaScript) reject it; NumPy floats become Python floats."""
    if isinstance(value, dict):
        return {k: finite_values(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_values(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


@contextlib.contextmanager
def stdout_for_json(enabled: bool) -> Iterator[TextIO]:
    """Yields the stream the command's JSON goes to. With ``--json`` stdout must carry the JSON alone
    (``... --json | python -m json.tool``), so what the command prints meanwhile (Tune's progress table,
    Ray's forwarded worker output) goes to stderr."""
    real = sys.stdout
    if not enabled:
        yield real
        return
    with contextlib.redirect_stdout(sys.stderr):
        yield real
