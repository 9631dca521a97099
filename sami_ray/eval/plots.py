"""Figures that read without the text: one PNG each, titled, axes labelled, legends naming methods.

Learning curves with seed bands, generalisation curves along one feature (training range shaded), the
gap between a Sa-method and its base over training,
feature-grid heatmaps (Fetch's mass x friction), rliable's interval plots, and context embeddings.
Needs the ``report`` extra (matplotlib, rliable, scikit-learn, umap-learn).

Context embeddings: one point per episode, the encoder's context after the whole episode, projected by
UMAP, t-SNE and PCA side by side and coloured by task and, where the family labels skills (Fetch), by
skill. The silhouette score (scikit-learn, on the 2-D projection) measures how well those labels
separate: near 1 compact separate clusters, near 0 mixed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sami_ray.eval.stats import label, method_key

DPI = 100
CURVE_SIZE = (6.4, 4.2)  # inches: learning and generalisation curves are 640 x 420 pixels


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # headless: files only
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path, tight: bool = False) -> Path:
    """PNG at ``DPI``: figsize x DPI pixels, except ``tight`` (rliable's own figures) crops to the content."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, bbox_inches="tight" if tight else None)
    _pyplot().close(fig)
    return out


def _band(ax, x, ys: np.ndarray, name: str) -> None:
    """Mean line with a ±1 sample-std band over the rows of ``ys`` (seeds)."""
    mean = ys.mean(0)
    (line,) = ax.plot(x, mean, label=f"{name} (n={len(ys)})")
    if len(ys) > 1:
        std = ys.std(0, ddof=1)
        ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)


def learning_curves(
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]], out: Path, title: str, smooth: int = 10, points: int = 60
) -> Path:
    """method -> [(env steps, episode returns) per seed]: running mean over ``smooth`` episodes,
    resampled on a common step grid, mean ± std over seeds."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=CURVE_SIZE, layout="constrained")
    for method in sorted(curves, key=method_key):
        runs = [
            (s, np.convolve(v, np.ones(min(smooth, len(v))) / min(smooth, len(v)), "valid"), min(smooth, len(v)))
            for s, v in curves[method]
            if len(v)
        ]
        if not runs:
            continue
        lo, hi = max(s[k - 1] for s, _, k in runs), min(s[-1] for s, _, _ in runs)
        grid = np.linspace(lo, hi, points) if hi > lo else np.array([hi])
        _band(ax, grid, np.stack([np.interp(grid, s[k - 1 :], v) for s, v, k in runs]), label(method))
    ax.set(xlabel="environment steps", ylabel=f"episode return (running mean of {smooth})", title=title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out)


def generalisation_curve(
    rows: list[dict], feature: str, train_range: tuple[float, float], out: Path, metric: str = "return"
) -> Path:
    """Score against one feature's value, one line per method (mean ± std over its runs)."""
    plt = _pyplot()
    col = "feature." + feature
    fig, ax = plt.subplots(figsize=CURVE_SIZE, layout="constrained")
    ax.axvspan(*train_range, color="0.85", label="training range")
    by_method: dict[str, dict[int, dict[float, list[float]]]] = {}
    for r in rows:
        runs = by_method.setdefault(r["method"], {})
        runs.setdefault(r["run_seed"], {}).setdefault(float(r[col]), []).append(float(r[metric]))
    for method in sorted(by_method, key=method_key):
        runs = by_method[method]
        x = np.array(sorted(next(iter(runs.values()))))
        ys = np.stack([[np.mean(per_value[v]) for v in x] for per_value in runs.values()])
        _band(ax, x, ys, label(method))
    ax.set(xlabel=feature, ylabel=f"mean {metric} per episode", title=f"Zero-shot {metric} along {feature}")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out)


def heatmaps(grid: dict[str, np.ndarray], xs: list, ys: list, x_name: str, y_name: str, out: Path, title: str) -> Path:
    """One panel per metric (name -> [len(ys), len(xs)] array, NaN where no task), values annotated."""
    plt = _pyplot()
    fig, axes = plt.subplots(
        1, len(grid), figsize=(max(3.6 * len(grid) + 0.6, 5.0), 3.4), squeeze=False, layout="constrained"
    )
    for ax, (name, values) in zip(axes[0], grid.items()):
        rate = name.endswith("rate")  # rates share one 0..1 scale across panels and figures
        im = ax.imshow(
            values, origin="lower", cmap="viridis", aspect="auto", vmin=0 if rate else None, vmax=1 if rate else None
        )
        for (i, j), v in np.ndenumerate(values):
            if np.isfinite(v):
                ax.text(
                    j, i, f"{v:.0f}" if abs(v) >= 10 else f"{v:.2f}", ha="center", va="center", color="w", fontsize=8
                )
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
        ax.set(xlabel=x_name, ylabel=y_name, title=name)
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(title)
    return _save(fig, out)


def interval_plot(estimates: dict[str, dict[str, tuple[float, float, float]]], out: Path, xlabel: str) -> Path:
    """split -> method -> (IQM, low, high): rliable's interval plot, one panel per split."""
    from rliable import plot_utils

    _pyplot()
    splits = list(estimates)
    methods = sorted({m for e in estimates.values() for m in e}, key=method_key)
    methods = [m for m in methods if all(m in estimates[s] for s in splits)]
    point = {label(m): np.array([estimates[s][m][0] for s in splits]) for m in methods}
    interval = {
        label(m): np.array([[estimates[s][m][1] for s in splits], [estimates[s][m][2] for s in splits]])
        for m in methods
    }
    # the unit goes into each panel's title: rliable's shared x label collides with the tick labels
    fig, _ = plot_utils.plot_interval_estimates(
        point,
        interval,
        metric_names=[f"IQM {xlabel}, {s}" for s in splits],
        algorithms=[label(m) for m in methods],
        xlabel="",
    )
    return _save(fig, out, tight=True)


def improvement_plot(probabilities: dict[str, tuple[float, float, float]], out: Path) -> Path:
    """'X,Y' -> (P(X > Y), low, high): rliable's probability-of-improvement plot."""
    from rliable import plot_utils

    plt = _pyplot()
    point = {k: np.array([v[0]]) for k, v in probabilities.items()}
    interval = {k: np.array([[v[1]], [v[2]]]) for k, v in probabilities.items()}
    fig, ax = plt.subplots(figsize=(5.5, 0.8 + 0.5 * len(point)))
    plot_utils.plot_probability_of_improvement(point, interval, ax=ax)
    ax.set_title("Probability of improvement (per split)")
    return _save(fig, out, tight=True)


def gap_trend(rows: list[dict], out: Path, log_steps: bool = False) -> Path:
    """The gap's trend (``trend.trend`` rows), one panel per pair: the difference against env steps, a line and CI band per split."""
    plt = _pyplot()
    pairs = list(dict.fromkeys(r["pair"] for r in rows))
    fig, axes = plt.subplots(1, len(pairs), figsize=(6.4 * len(pairs), 4.2), squeeze=False)
    for ax, pair in zip(axes[0], pairs):
        mine = [r for r in rows if r["pair"] == pair]
        for split in dict.fromkeys(r["split"] for r in mine):
            points = sorted((r["env_steps"], r["difference"], r["low"], r["high"]) for r in mine if r["split"] == split)
            x, y, low, high = map(np.array, zip(*points))
            ax.plot(x, y, marker="o", label=split)
            ax.fill_between(x, low, high, alpha=0.2)
        ax.axhline(0.0, color="grey", linewidth=0.8)
        ax.set(title=pair, xlabel="env steps", ylabel="difference of mean zero-shot score")
        if log_steps:
            ax.set_xscale("log")
        ax.legend(title="split")
    return _save(fig, out)


# ---- context embeddings ---------------------------------------------------------------------------
def project(contexts: np.ndarray, seed: int = 0) -> dict[str, np.ndarray]:
    """name -> [n, 2] projections of ``contexts`` [n, D] by UMAP, t-SNE and PCA."""
    import umap
    from sklearn.decomposition import PCA
    from sklearn.manifold import TSNE

    n = len(contexts)
    x = np.asarray(contexts, np.float64)
    return {
        "UMAP": umap.UMAP(n_neighbors=max(2, min(15, n - 1)), random_state=seed, n_jobs=1).fit_transform(x),
        "t-SNE": TSNE(perplexity=float(max(1.0, min(30.0, (n - 1) / 3))), random_state=seed, init="pca").fit_transform(
            x
        ),
        "PCA": PCA(n_components=2, random_state=seed).fit_transform(x),
    }


def silhouette(points: np.ndarray, labels: np.ndarray) -> float:
    """The silhouette score, NaN where it is undefined (one label, or a label per point)."""
    from sklearn.metrics import silhouette_score

    k = len(set(labels.tolist()))
    return float(silhouette_score(points, labels)) if 2 <= k < len(labels) else float("nan")


def embedding_figure(
    contexts: np.ndarray, colourings: dict[str, np.ndarray], out: Path, title: str, seed: int = 0
) -> tuple[Path, dict[str, dict[str, float]]]:
    """A row of (UMAP, t-SNE, PCA) panels per colouring (e.g. task, skill); returns the figure and the
    silhouette score of every (colouring, projection)."""
    plt = _pyplot()
    projections = project(contexts, seed)
    fig, axes = plt.subplots(
        len(colourings), 3, figsize=(12, 3.8 * len(colourings)), squeeze=False, layout="constrained"
    )
    scores: dict[str, dict[str, float]] = {}
    for row, (by, labels) in enumerate(colourings.items()):
        labels = np.asarray(labels)
        names = sorted(set(labels.tolist()), key=str)
        for col, (method, pts) in enumerate(projections.items()):
            ax = axes[row, col]
            score = silhouette(pts, labels)
            scores.setdefault(by, {})[method] = score
            for i, name in enumerate(names):
                sel = labels == name
                ax.scatter(pts[sel, 0], pts[sel, 1], s=12, color=plt.cm.tab20(i % 20), label=str(name))
            ax.set_title(f"{method}, by {by}: silhouette {score:.2f}")
            ax.set_xticks([])
            ax.set_yticks([])
        axes[row, -1].legend(
            title=by, fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), ncol=1 + len(names) // 20
        )
    fig.suptitle(title)
    return _save(fig, out), scores
