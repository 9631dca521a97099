"""The gap's trend over training: per-checkpoint scores of real run directories' evaluation files,
the difference of means with its bootstrap CI, the table and the figure."""

import json

import numpy as np
import pytest
from PIL import Image

from sami_ray.config import load_config
from sami_ray.eval import plots, trend
from sami_ray.eval.runs import Run


def _run(root, method: str, seed: int, scores: dict[int, dict[str, float]], variant: str = "") -> Run:
    """A run directory holding only what the trend reads: eval/<checkpoint>/per_split.json."""
    path = root / f"{method}-{variant}-{seed}"
    for steps, per_split in scores.items():
        d = path / "eval" / f"ckpt-{steps:012d}"
        d.mkdir(parents=True)
        (d / "per_split.json").write_text(
            json.dumps({s: {"tasks": 3, "episodes": 3, "mean": v, "task_std": 1.0} for s, v in per_split.items()})
        )
    return Run(path, load_config(None, [f"algo.method={method}", f"algo.seed={seed}"]), variant)


def test_the_difference_and_its_ci_over_seeds():
    a, b = [3.0, 5.0, 7.0], [1.0, 2.0, 3.0, 6.0]
    point, low, high = trend.difference_ci(a, b)
    assert point == pytest.approx(5.0 - 3.0) and low < point < high
    assert trend.difference_ci(a, b) == (point, low, high)  # seeded: the same CI every time
    assert trend.difference_ci([4.0, 4.0], [1.0, 1.0]) == (3.0, 3.0, 3.0)  # no spread: no width
    one = trend.difference_ci([4.0], [1.0, 2.0])
    assert one[0] == 2.5 and np.isnan(one[1]) and np.isnan(one[2])
    wide = trend.difference_ci([0.0, 10.0, 20.0], [0.0, 10.0, 20.0])
    assert wide[2] - wide[1] > high - low  # more spread, a wider interval


def test_the_trend_pairs_each_method_with_its_base_at_each_checkpoint(tmp_path):
    runs = [
        _run(
            tmp_path,
            "satesac",
            s,
            {100: {"train": 10.0 + s, "extreme": 1.0 + s}, 400: {"train": 30.0 + s, "extreme": 9.0 + s}},
        )
        for s in (100, 101, 102)
    ]
    runs += [
        _run(
            tmp_path,
            "tesac",
            s,
            {
                100: {"train": 10.0 + s, "extreme": 1.0 + s},
                **({400: {"train": 20.0 + s, "extreme": 2.0 + s}} if s != 102 else {}),
            },
        )
        for s in (100, 101, 102)
    ]
    rows = trend.trend(trend.run_scores(runs), reps=500)
    cell = {(r["split"], r["env_steps"]): r for r in rows}
    assert {r["pair"] for r in rows} == {"SaTESAC - TESAC"} and len(cell) == 4
    assert cell[("train", 100)]["difference"] == pytest.approx(0.0) and cell[("train", 100)]["n"] == [3, 3]
    assert cell[("extreme", 400)]["difference"] == pytest.approx((9 + 101) - (2 + 100.5))  # seed 102: not yet
    assert cell[("extreme", 400)]["n"] == [3, 2]
    lines = trend.trend_markdown(rows, "trend.png")
    assert lines[lines.index("**SaTESAC - TESAC**") + 2] == "| env steps | train | extreme |"  # the paper's order
    assert (
        "| 400 | " in "\n".join(lines)
        and "(3 vs 2)" in "\n".join(lines)
        and lines[-2] == "![The gap over training](trend.png)"
    )
    figure = plots.gap_trend(rows, tmp_path / "trend.png")
    assert np.asarray(Image.open(figure).convert("L")).std() > 10


def test_variants_are_paired_within_their_value(tmp_path):
    runs = [
        _run(tmp_path, m, s, {600: {"train": v + s}}, f"k={k}")
        for m, v in (("satesac", 5.0), ("ccm", 1.0))
        for k in (4, 8)
        for s in (100, 101)
    ]
    rows = trend.trend(trend.run_scores(runs), pairs=(("satesac", "ccm"),), reps=200)
    assert sorted(r["pair"] for r in rows) == ["SaTESAC (k=4) - CCM (k=4)", "SaTESAC (k=8) - CCM (k=8)"]
    assert all(r["difference"] == pytest.approx(4.0) for r in rows)
