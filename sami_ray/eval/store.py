"""Evaluation results on disk: ``<run>/eval/<checkpoint>/`` holds

    episodes.parquet   one row per episode: split, task_id, episode, seed, feature.<name>..., return,
                       length, success, skill, context (the final-step context embedding), and the run's
                       method, family and seed
    per_task.json      mean / std / min / max return (and success and skill rates) per split and task
    per_split.json     per split: the mean and sample std over its tasks of the per-task means
                       (mean, task_std; success_rate, success_task_std for Fetch), and counts

Evaluating a split again replaces that split's rows and keeps the others, so the standard splits,
off-grid features and sweeps of one checkpoint live side by side. Every file is written atomically.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sami_ray.command_output import finite_values
from sami_ray.eval.evaluate import EpisodeResult

EPISODES = "episodes.parquet"
FEATURE_PREFIX = "feature."


def dumps(data: Any) -> str:
    """Strict JSON: a number that is not finite (a std of one seed, a test with too few) is written as
    null (``finite_values``)."""
    return json.dumps(finite_values(data), indent=1, allow_nan=False, default=float)


def _nan_for_null(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _nan_for_null(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_for_null(v) for v in value]
    return float("nan") if value is None else value


def loads(text: str) -> Any:
    """What ``dumps`` wrote, with each null read back as NaN so that the arithmetic on it stays NaN."""
    return _nan_for_null(json.loads(text))


def _plain(value: Any) -> Any:
    """Feature values as parquet scalars: numbers stay numbers, tuples (crippled joints) become text."""
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


def to_rows(results: Iterable[EpisodeResult], meta: dict[str, Any]) -> list[dict]:
    rows = []
    for r in results:
        row = {
            "split": r.split,
            "task_id": r.task_id,
            "episode": r.episode,
            "seed": r.seed,
            "return": r.episode_return,
            "length": r.length,
            "success": r.success,
            "skill": r.skill,
            "context": r.context,
            **meta,
        }
        row.update({FEATURE_PREFIX + k: _plain(v) for k, v in r.features.items()})
        rows.append(row)
    return rows


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    tmp.replace(path)


def write_episodes(out_dir: Path, rows: list[dict]) -> pa.Table:
    """Merges ``rows`` into ``out_dir/episodes.parquet``, replacing earlier rows of the same splits."""
    out_dir.mkdir(parents=True, exist_ok=True)
    new = pa.Table.from_pylist(rows)
    path = out_dir / EPISODES
    if path.is_file():
        old = pq.read_table(path)
        keep = [r for r in old.to_pylist() if r["split"] not in set(new.column("split").to_pylist())]
        new = pa.Table.from_pylist(keep + rows) if keep else new
    _atomic_write(path, lambda tmp: pq.write_table(new, tmp))
    return new


def _task_stats(rows: list[dict]) -> dict:
    returns = np.asarray([r["return"] for r in rows], float)
    out = {
        "episodes": len(rows),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std(ddof=1)) if len(rows) > 1 else 0.0,
        "return_min": float(returns.min()),
        "return_max": float(returns.max()),
        "length_mean": float(np.mean([r["length"] for r in rows])),
        "features": {k[len(FEATURE_PREFIX) :]: v for k, v in rows[0].items() if k.startswith(FEATURE_PREFIX)},
    }
    if rows[0]["success"] is not None:
        out["success_rate"] = float(np.mean([bool(r["success"]) for r in rows]))
    if rows[0]["skill"] is not None:
        counts = Counter(r["skill"] for r in rows)
        out["skill_rates"] = {k: v / len(rows) for k, v in sorted(counts.items())}
    return out


def summarize(rows: list[dict]) -> tuple[dict, dict]:
    """(per split -> per task -> stats, per split -> stats over its tasks)."""
    grouped: dict[str, dict[int, list[dict]]] = {}
    for r in rows:
        grouped.setdefault(r["split"], {}).setdefault(int(r["task_id"]), []).append(r)
    per_task = {s: {t: _task_stats(rs) for t, rs in sorted(tasks.items())} for s, tasks in grouped.items()}
    per_split = {}
    for split, tasks in per_task.items():
        means = [t["return_mean"] for t in tasks.values()]
        entry = {
            "tasks": len(tasks),
            "episodes": sum(t["episodes"] for t in tasks.values()),
            "mean": float(np.mean(means)),
            "task_std": float(np.std(means, ddof=1)) if len(means) > 1 else 0.0,
        }
        rates = [t["success_rate"] for t in tasks.values() if "success_rate" in t]
        if rates:
            entry["success_rate"] = float(np.mean(rates))
            entry["success_task_std"] = float(np.std(rates, ddof=1)) if len(rates) > 1 else 0.0
        per_split[split] = entry
    return per_task, per_split


def write_summaries(out_dir: Path, table: pa.Table) -> dict:
    per_task, per_split = summarize(table.to_pylist())
    for name, data in (("per_task.json", per_task), ("per_split.json", per_split)):
        _atomic_write(out_dir / name, lambda tmp, d=data: tmp.write_text(dumps(d)))
    return per_split


def read_episodes(eval_dir: Path) -> list[dict]:
    return pq.read_table(Path(eval_dir) / EPISODES).to_pylist()


def latest_eval_dir(run_dir: Path) -> Path | None:
    """The newest ``eval/<checkpoint>/`` of a run that holds episodes, if any."""
    found = sorted(p.parent for p in (Path(run_dir) / "eval").glob(f"*/{EPISODES}"))
    return found[-1] if found else None
