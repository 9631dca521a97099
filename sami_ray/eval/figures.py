"""The report's figures for one task family, from the evaluation rows and the runs' TensorBoard logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from sami_ray.eval import collect, plots
from sami_ray.eval.runs import Run
from sami_ray.eval.stats import label, method_key
from sami_ray.eval.store import FEATURE_PREFIX
from sami_ray.eval.targets import SWEEP_PREFIX, train_range

MAX_EMBEDDING_POINTS = 2000  # t-SNE and UMAP cost grows with n^2 / n log n: subsample above this


def _file_part(method: str) -> str:
    """``satesac k=8`` -> ``satesac_k8``: a method or variant as part of a file name."""
    return method.replace(" ", "_").replace("=", "")


def _numeric_features(df) -> list[str]:
    cols = [c for c in df.columns if c.startswith(FEATURE_PREFIX)]
    return [c for c in cols if df[c].dropna().map(lambda v: isinstance(v, (int, float))).all()]


def heatmap_grid(df, x_col: str, y_col: str, score: str) -> tuple[dict[str, np.ndarray], list, list]:
    """Metric name -> [ys, xs] cell means over every episode with those two feature values."""
    xs, ys = sorted(df[x_col].unique()), sorted(df[y_col].unique())
    cells = df.groupby([y_col, x_col])
    metrics = {"return": cells["return"].mean()}
    if score == "success":
        metrics["success rate"] = cells["success"].mean()
    if df["skill"].notna().any():
        for skill in sorted(df["skill"].dropna().unique()):
            metrics[f"{skill} rate"] = cells["skill"].apply(lambda s, k=skill: float((s == k).mean()))
    grid = {}
    for name, series in metrics.items():
        values = np.full((len(ys), len(xs)), np.nan)
        for (y, x), v in series.items():
            values[ys.index(y), xs.index(x)] = float(v)
        grid[name] = values
    return grid, xs, ys


def _embedding(df, method: str, out: Path, family: str) -> tuple[str, Path] | None:
    runs = df[(df["method"] == method) & df["context"].map(len).gt(0)]
    if runs.empty:
        return None
    first = runs[runs["run_seed"] == runs["run_seed"].min()]
    if len(first) > MAX_EMBEDDING_POINTS:
        first = first.sample(MAX_EMBEDDING_POINTS, random_state=0)
    if len(first) < 5:
        return None
    colourings = {"task": (first["split"] + "/" + first["task_id"].astype(str)).to_numpy()}
    if first["skill"].notna().any():
        colourings["skill"] = first["skill"].fillna("none").to_numpy()
    title = f"{family} {label(method)} (seed {first['run_seed'].iloc[0]}): final-step contexts"
    path, _ = plots.embedding_figure(
        np.stack(first["context"].map(np.asarray)),
        colourings,
        out / f"embeddings_{family}_{_file_part(method)}.png",
        title,
    )
    return f"Context embeddings, {label(method)}", path


def _sweeps(df, runs: list[Run], out: Path, family: str) -> dict[str, Path]:
    figs = {}
    for split in sorted(s for s in df["split"].unique() if s.startswith(SWEEP_PREFIX)):
        feature = split[len(SWEEP_PREFIX) :]
        rows = df[df["split"] == split].to_dict("records")
        figs[f"Generalisation along {feature}"] = plots.generalisation_curve(
            rows, feature, train_range(runs[0].cfg, feature), out / f"sweep_{family}_{feature}.png"
        )
    return figs


def _learning(runs: list[Run], out: Path, family: str) -> dict[str, Path]:
    curves: dict[str, list] = {}
    for run in runs:
        curve = collect.learning_curve(run)
        if curve is not None:
            curves.setdefault(run.key, []).append(curve)
    if not curves:
        return {}
    path = plots.learning_curves(curves, out / f"learning_{family}.png", f"{family}: training episode return")
    return {"Learning curves (mean ± std over seeds)": path}


def _heatmaps(std, out: Path, family: str, score: str) -> dict[str, Path]:
    """One heatmap per method over the first two numeric features' grid (none with fewer features)."""
    features = _numeric_features(std)
    if len(features) < 2 or not len(std):
        return {}
    figs = {}
    x_col, y_col = features[:2]
    x_name, y_name = x_col[len(FEATURE_PREFIX) :], y_col[len(FEATURE_PREFIX) :]
    for method in sorted(std["method"].unique(), key=method_key):
        grid, xs, ys = heatmap_grid(std[std["method"] == method], x_col, y_col, score)
        path = out / f"heatmap_{family}_{_file_part(method)}.png"
        title = f"{family} {label(method)}\nall splits' tasks, mean over seeds and episodes"
        figs[f"{label(method)} over the {x_name} x {y_name} grid"] = plots.heatmaps(
            grid, xs, ys, x_name, y_name, path, title
        )
    return figs


def family_figures(
    df,
    runs: list[Run],
    out: Path,
    family: str,
    score: str,
    splits: list[str],
    iqm: dict,
    improvement: dict,
    embeddings: bool = True,
) -> dict[str, Path]:
    """Title -> PNG of every figure for one family (``embeddings`` False: without the context embeddings)."""
    figs = _learning(runs, out, family)
    std = df[df["split"].isin(splits)]
    if iqm:
        figs[f"IQM of the zero-shot {score} (rliable)"] = plots.interval_plot(iqm, out / f"iqm_{family}.png", score)
    if improvement:
        figs["Probability of improvement (rliable)"] = plots.improvement_plot(improvement, out / f"poi_{family}.png")
    figs.update(_heatmaps(std, out, family, score))
    if embeddings:
        for method in tqdm(sorted(std["method"].unique(), key=method_key), desc=f"{family} embeddings", unit="method"):
            emb = _embedding(std, method, out, family)
            if emb:
                figs[emb[0]] = emb[1]
    figs.update(_sweeps(df, runs, out, family))
    return figs
