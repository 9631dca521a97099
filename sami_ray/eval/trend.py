"""The gap's trend over training: for each (Sa-method, base) pair and split, the difference of their
mean zero-shot scores over seeds at each evaluated checkpoint, with a 95% bootstrap CI over seeds.

A run's score at a checkpoint is its ``eval/<checkpoint>/per_split.json`` mean (the success rate where
the family reports one, as the report scores it). Checkpoints are compared by env steps, so runs of one
sweep line up; a checkpoint evaluated for only some runs counts the seeds it has.
"""

from __future__ import annotations

import numpy as np

from sami_ray.checkpoint import PREFIX
from sami_ray.eval import collect, store
from sami_ray.eval.runs import Run
from sami_ray.eval.stats import PAIRS, label, variant_pairs

CI = 0.95


def run_scores(runs: list[Run]) -> list[dict]:
    """One row per run, evaluated checkpoint and split: method (or variant), seed, env steps, score."""
    rows = []
    for run in runs:
        for per_split in sorted((run.path / "eval").glob(f"{PREFIX}*/per_split.json")):
            steps = int(per_split.parent.name[len(PREFIX) :])
            for split, result in store.loads(per_split.read_text()).items():
                score = result.get("success_rate", result["mean"])
                rows.append(
                    {"method": run.key, "seed": run.seed, "env_steps": steps, "split": split, "score": float(score)}
                )
    return rows


def difference_ci(a, b, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """mean(a) - mean(b) with a percentile bootstrap CI, each side's seeds resampled on their own;
    the CI is NaN where a side has fewer than 2 seeds."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    point = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2:
        return point, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    draws = rng.choice(a, (reps, len(a))).mean(axis=1) - rng.choice(b, (reps, len(b))).mean(axis=1)
    low, high = np.quantile(draws, [(1 - CI) / 2, (1 + CI) / 2])
    return point, float(low), float(high)


def trend(rows: list[dict], pairs=PAIRS, reps: int = 2000) -> list[dict]:
    """Per pair, split and env steps where both sides were evaluated: the difference and its CI."""
    methods = {r["method"] for r in rows}
    out = []
    for sa, base in variant_pairs(methods, pairs):
        mine = {(r["split"], r["env_steps"]) for r in rows if r["method"] in (sa, base)}
        order = collect.split_order(split for split, _ in mine)  # train, moderate, extreme, as every table
        cells = sorted(mine, key=lambda c: (order.index(c[0]) if c[0] in order else len(order), c))
        for split, steps in cells:
            scores = {
                m: [r["score"] for r in rows if (r["method"], r["split"], r["env_steps"]) == (m, split, steps)]
                for m in (sa, base)
            }
            if scores[sa] and scores[base]:
                diff, low, high = difference_ci(scores[sa], scores[base], reps)
                out.append(
                    {
                        "pair": f"{label(sa)} - {label(base)}",
                        "methods": [sa, base],
                        "split": split,
                        "env_steps": steps,
                        "difference": diff,
                        "low": low,
                        "high": high,
                        "n": [len(scores[sa]), len(scores[base])],
                    }
                )
    return out


def _num(x: float) -> str:
    return "n/a" if np.isnan(x) else f"{x:+.2f}"


def trend_markdown(rows: list[dict], figure: str = "") -> list[str]:
    """A table per pair: splits as columns, env steps as rows, each cell difference [95% CI] (seeds)."""
    lines = [
        "## The gap over training",
        "",
        f"Sa-method minus base, mean zero-shot score over seeds at each evaluated checkpoint, with a "
        f"{CI:.0%} bootstrap CI over seeds (seeds per side in brackets).",
        "",
    ]
    for pair in dict.fromkeys(r["pair"] for r in rows):
        mine = [r for r in rows if r["pair"] == pair]
        splits = list(dict.fromkeys(r["split"] for r in mine))
        lines += [f"**{pair}**", "", "| env steps | " + " | ".join(splits) + " |", "|---|" + "---|" * len(splits)]
        for steps in sorted({r["env_steps"] for r in mine}):
            cells = {r["split"]: r for r in mine if r["env_steps"] == steps}
            lines.append(
                f"| {steps:,} | "
                + " | ".join(
                    f"{_num(c['difference'])} [{_num(c['low'])}, {_num(c['high'])}] ({c['n'][0]} vs {c['n'][1]})"
                    if (c := cells.get(s))
                    else ""
                    for s in splits
                )
                + " |"
            )
        lines.append("")
    if figure:
        lines += [f"![The gap over training]({figure})", ""]
    return lines
