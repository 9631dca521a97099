"""Context embeddings in 2-D: UMAP, t-SNE and PCA side by side, each with its silhouette score.

One point per episode: the encoder's context after the whole episode. Rows are coloured by task and,
where the family labels skills (Fetch), by skill. The silhouette score (scikit-learn, on the 2-D
projection) measures how well those labels separate: near 1 compact separate clusters, near 0 mixed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from sami_ray.eval.plots import _pyplot, _save


def project(contexts: np.ndarray, seed: int = 0) -> dict[str, np.ndarray]:
    """name -> [n, 2] projections of ``contexts`` [n, D] by UMAP, t-SNE and PCA."""
    import umap
    from sklearn.decomposition import PCA
    from sklearn.manifold import TSNE

    n = len(contexts)
    x = np.asarray(contexts, np.float64)
    return {
        "UMAP": umap.UMAP(n_neighbors=max(2, min(15, n - 1)), random_state=seed, n_jobs=1).fit_transform(x),
        "t-SNE": TSNE(perplexity=float(max(1.0, min(30.0, (n - 1) / 3))), random_state=seed,
                      init="pca").fit_transform(x),
        "PCA": PCA(n_components=2, random_state=seed).fit_transform(x),
    }


def silhouette(points: np.ndarray, labels: np.ndarray) -> float:
    """The silhouette score, NaN where it is undefined (one label, or a label per point)."""
    from sklearn.metrics import silhouette_score

    k = len(set(labels.tolist()))
    return float(silhouette_score(points, labels)) if 2 <= k < len(labels) else float("nan")


def embedding_figure(contexts: np.ndarray, colourings: dict[str, np.ndarray], out: Path, title: str,
                     seed: int = 0) -> tuple[Path, dict[str, dict[str, float]]]:
    """A row of (UMAP, t-SNE, PCA) panels per colouring (e.g. task, skill); returns the figure and the
    silhouette score of every (colouring, projection)."""
    plt = _pyplot()
    projections = project(contexts, seed)
    fig, axes = plt.subplots(len(colourings), 3, figsize=(12, 3.8 * len(colourings)), squeeze=False,
                             layout="constrained")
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
        axes[row, -1].legend(title=by, fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5),
                             ncol=1 + len(names) // 20)
    fig.suptitle(title)
    return _save(fig, out), scores
