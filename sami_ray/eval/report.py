"""`sami-ray report`: the paper's tables, tests and figures from evaluated runs, as one Markdown file.

Per family: a table of mean ± sample std over seeds per method and split, Welch's and the paired
t-test of each Sa-method against its base with the difference each could detect, rliable's IQM with stratified-bootstrap CIs and probability of
improvement, and the figures (learning curves, feature-grid heatmaps, context embeddings,
generalisation curves of feature sweeps). ``results.json`` holds every number of the report.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sami_ray.eval import collect, figures, stats, store
from sami_ray.eval.runs import Run
from sami_ray.eval.stats import PAIRS, label, method_key, variant_pairs


def score_column(df) -> str:
    """Success rate where the family reports success (Fetch), the return otherwise."""
    return "success" if df["success"].notna().any() else "return"


def per_task_scores(df, score: str):
    """(method, run, split, task) -> mean score over that task's episodes."""
    d = df.assign(score=df[score].astype(float))
    return d.groupby(["method", "run", "split", "task_id"])["score"].mean()


def split_table(per_task, splits: list[str]) -> dict[str, dict[str, stats.MeanStd]]:
    """method -> split -> mean ± std over runs of the run's mean over the split's tasks."""
    per_run = per_task.groupby(["method", "run", "split"]).mean()
    out: dict[str, dict[str, stats.MeanStd]] = {}
    for method in sorted(per_run.index.get_level_values("method").unique(), key=method_key):
        for split in splits:
            vals = per_run.xs((method, split), level=("method", "split"), drop_level=True)
            if len(vals):
                out.setdefault(method, {})[split] = stats.mean_std(vals.values)
    return out


def pair_tests(per_task, splits: list[str], seeds: dict[str, int], pairs=PAIRS, gaps: dict | None = None) -> list[dict]:
    """Each (Sa-method, base) pair per split: Welch's test over their runs, the paired test over the seeds
    both ran (``seeds``: run -> seed), and the difference each could detect (80% power, p < 0.05); where
    ``gaps`` gives a split a reference gap (the paper's), each test's power against it."""
    per_run = per_task.groupby(["method", "run", "split"]).mean()
    rows = []
    for sa, base in variant_pairs(per_run.index.get_level_values("method"), pairs):
        for split in splits:
            a, b = (per_run.xs((m, split), level=("method", "split")) for m in (sa, base))
            by_seed_a, by_seed_b = ({seeds[run]: float(v) for run, v in x.items()} for x in (a, b))
            w, pt = stats.welch(a.values, b.values), stats.paired(by_seed_a, by_seed_b)
            rows.append(
                {
                    "pair": f"{label(sa)} vs {label(base)}",
                    "methods": [sa, base],
                    "split": split,
                    "t": w.t,
                    "p": w.p,
                    "n": [w.n_a, w.n_b],
                    "text": str(w),
                    "difference": float(a.mean() - b.mean()),
                    "detectable": stats.welch_detectable(a.values, b.values),
                    "paired": {
                        "t": pt.t,
                        "p": pt.p,
                        "n": pt.n,
                        "text": str(pt),
                        "detectable": stats.paired_detectable(by_seed_a, by_seed_b),
                    },
                    **_power_at_gap((gaps or {}).get(split), a.values, b.values, by_seed_a, by_seed_b),
                }
            )
    return rows


def _power_at_gap(gap: float | None, a, b, by_seed_a: dict, by_seed_b: dict) -> dict:
    """``{"reference": {gap, welch_power, paired_power}}`` for a split with a reference gap, else {}."""
    if gap is None:
        return {}
    welch, paired = stats.welch_power(a, b, gap), stats.paired_power(by_seed_a, by_seed_b, gap)
    return {"reference": {"gap": float(gap), "welch_power": welch, "paired_power": paired}}


def run_task_matrix(per_task, method: str, split: str) -> np.ndarray:
    """(runs x tasks) scores of one method on one split: rliable's input."""
    m = per_task.xs((method, split), level=("method", "split")).unstack("task_id")
    # rows by run name, not path: the bootstrap's resamples (so its CIs) stay the same when runs move
    m = m.sort_index(key=lambda paths: paths.map(lambda p: Path(p).name))
    return m.dropna(axis=1).to_numpy(float)


def rliable_estimates(per_task, splits: list[str], reps: int, pairs=PAIRS) -> tuple[dict, dict]:
    """(split -> method -> IQM interval, 'X,Y' of split -> probability of improvement interval)."""
    methods = sorted(set(per_task.index.get_level_values("method")), key=method_key)
    iqm, improvement = {}, {}
    for split in splits:
        scores = {m: run_task_matrix(per_task, m, split) for m in methods}
        scores = {m: s for m, s in scores.items() if s.size}
        if scores:
            iqm[split] = stats.iqm_intervals(scores, reps)
        for sa, base in variant_pairs(scores, pairs):
            if scores[sa].shape[1] == scores[base].shape[1]:
                key = f"{label(sa)} ({split}),{label(base)} ({split})"
                improvement[key] = stats.improvement_probability(scores[sa], scores[base], reps)
    return iqm, improvement


def _table_md(table: dict, splits: list[str], score: str) -> list[str]:
    lines = ["| method | " + " | ".join(splits) + " |", "|---|" + "---|" * len(splits)]
    for method, cells in table.items():
        seeds = max(c.n for c in cells.values())
        lines.append(
            f"| {label(method)} ({seeds} seed{'s' if seeds > 1 else ''}) | "
            + " | ".join(str(cells.get(s, "")) for s in splits)
            + " |"
        )
    return [
        f"Zero-shot {score} (per run: the mean over a split's tasks of the per-task mean; then mean ± "
        f"sample std over seeds):",
        "",
        *lines,
        "",
    ]


def _num(x: float, digits: int) -> str:
    return "n/a" if np.isnan(x) else f"{x:.{digits}f}"


def _stats_md(welch_rows: list[dict], iqm: dict, improvement: dict) -> list[str]:
    lines = []
    if welch_rows:
        lines += [
            "Tests over seeds: Welch's (scipy.stats.ttest_ind, equal_var=False) and the paired t-test over "
            "the seeds both ran (scipy.stats.ttest_rel); *detectable*: the smallest true difference each "
            "test finds with 80% power at p < 0.05, given the measured spread.",
            "",
            "| pair | split | difference | Welch t | p | detectable | paired t | p | detectable | seeds |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['pair']} | {r['split']} | {_num(r['difference'], 2)} | {_num(r['t'], 2)} | {_num(r['p'], 3)} | "
            f"{_num(r['detectable'], 2)} | {_num(r['paired']['t'], 2)} | {_num(r['paired']['p'], 3)} | "
            f"{_num(r['paired']['detectable'], 2)} | {r['n'][0]} vs {r['n'][1]} ({r['paired']['n']} paired) |"
            for r in welch_rows
        ]
        lines.append("")
        lines += _power_md(welch_rows)
    if iqm:
        lines += [
            "Interquartile mean over runs x tasks, 95% stratified-bootstrap CI (rliable):",
            "",
            "| split | " + " | ".join(label(m) for m in next(iter(iqm.values()))) + " |",
            "|---|" + "---|" * len(next(iter(iqm.values()))),
        ]
        for split, est in iqm.items():
            cells = (f"{v[0]:.2f} [{v[1]:.2f}, {v[2]:.2f}]" for v in est.values())
            lines.append(f"| {split} | " + " | ".join(cells) + " |")
        lines.append("")
    if improvement:
        lines += ["Probability of improvement P(X > Y) with 95% CI (rliable):", ""]
        lines += [f"- {k.replace(',', ' over ')}: {v[0]:.2f} [{v[1]:.2f}, {v[2]:.2f}]" for k, v in improvement.items()]
        lines.append("")
    return lines


def _power_md(welch_rows: list[dict]) -> list[str]:
    """What each test, with the measured spread, detects of the reference (paper's) gap of a split."""
    rows = [r for r in welch_rows if "reference" in r]
    if not rows:
        return []
    lines = [
        "Power against the paper's gap: the probability that each test above (p < 0.05, two-sided), with the "
        "measured spread and these seeds, detects a true difference as large as the paper reports.",
        "",
        "| pair | split | paper's gap | Welch power | paired power |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['pair']} | {r['split']} | {r['reference']['gap']:+.0f} | {_num(r['reference']['welch_power'], 2)} | "
        f"{_num(r['reference']['paired_power'], 2)} |"
        for r in rows
    ]
    return lines + [""]


def family_section(
    df, runs: list[Run], out: Path, reps: int, pairs=PAIRS, embeddings: bool = True, gaps: dict | None = None
) -> tuple[list[str], dict]:
    family = df["family"].iloc[0]
    score = score_column(df)
    splits = collect.split_order(df["split"])
    table, welch_rows, iqm, improvement = {}, [], {}, {}
    lines = [f"## {family}", ""]
    if splits:  # evaluations of whole splits, not only of custom values or sweeps
        per_task = per_task_scores(df[df["split"].isin(splits)], score)
        seeds = dict(zip(df["run"], df["run_seed"].astype(int)))
        table, welch_rows = split_table(per_task, splits), pair_tests(per_task, splits, seeds, pairs, gaps)
        iqm, improvement = rliable_estimates(per_task, splits, reps, pairs)
        lines += [*_table_md(table, splits, score), *_stats_md(welch_rows, iqm, improvement)]
    figs = figures.family_figures(df, runs, out, family, score, splits, iqm, improvement, embeddings)
    lines += [f"### {title}\n\n![{title}]({path.name})\n" for title, path in figs.items()]
    numbers = {
        "score": score,
        "splits": splits,
        "welch": welch_rows,
        "iqm": iqm,
        "improvement": improvement,
        "table": {m: {s: vars(c) for s, c in cells.items()} for m, cells in table.items()},
        "figures": {t: p.name for t, p in figs.items()},
    }
    return lines, numbers


def _protocol_line(df) -> str:
    """How many runs and deterministic episodes per task of the splits (not of sweeps or custom values)."""
    splits = df[df["split"].isin(collect.split_order(df["split"]))]
    eps = (splits if len(splits) else df).groupby(["run", "split", "task_id"]).size()
    per_task = f"{eps.min()}" if eps.min() == eps.max() else f"{eps.min()}-{eps.max()}"
    return (
        f"{df['run'].nunique()} evaluated runs; {per_task} deterministic episodes per task of each split, the "
        f"context encoder updated online (checkpoints {', '.join(sorted(df['checkpoint'].unique()))})."
    )


def build_report(
    paths: list[Path],
    out: Path,
    reps: int = 2000,
    note: str = "",
    group_by: str = "",
    pairs=PAIRS,
    embeddings: bool = True,
    gaps: dict | None = None,
) -> Path:
    """The report of the runs under ``paths``; ``group_by`` splits methods by a config field (e.g.
    ``contrast.k``), ``pairs`` are the (method, base) pairs tested, within each variant; ``embeddings``
    False leaves out the context-embedding figures; ``gaps`` (split -> the paper's gap) adds each
    test's power against that gap."""
    runs = collect.find_runs(paths, group_by)
    df, missing = collect.episodes_frame(runs)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# Zero-shot evaluation report", ""]
    if note:
        lines += [note, ""]
    lines += [_protocol_line(df)]
    lines += [f"Not evaluated (no eval/ yet): {', '.join(str(r.path) for r in missing)}." if missing else "", ""]
    numbers = {}
    for family, fdf in df.groupby("family"):
        section, numbers[family] = family_section(
            fdf, [r for r in runs if r.family == family], out, reps, pairs, embeddings, gaps
        )
        lines += section
    (out / "results.json").write_text(store.dumps(numbers))
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
