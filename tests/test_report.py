"""`sami-ray report`: statistics checked against scipy and rliable on fixed numbers, figures that are real
PNGs of the expected size with something drawn on them, and the Markdown report over real runs."""

import json
import shutil

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml
from PIL import Image

from sami_ray.eval import plots, report, stats
from sami_ray.eval.figures import heatmap_grid
from sami_ray.eval.runs import EvalError


def fixed_episodes() -> pd.DataFrame:
    """2 methods x 3 seeds x 4 tasks x 2 episodes of fixed returns (SaTESAC better by a task-dependent gap)."""
    rows = []
    for m, method in enumerate(("tesac", "satesac")):
        for seed in range(3):
            for task in range(4):
                for ep in range(2):
                    ret = -100.0 * (task + 1) + 40.0 * m * (task % 3) + 7.0 * seed * (ep - 0.5) + 3.0 * seed
                    rows.append(
                        {
                            "method": method,
                            "run": f"{method}-{seed}",
                            "split": "train",
                            "task_id": task,
                            "return": ret,
                            "success": None,
                        }
                    )
    return pd.DataFrame(rows)


def png(path) -> Image.Image:
    img = Image.open(path)
    assert img.format == "PNG"
    assert np.asarray(img.convert("L")).std() > 10, f"{path} looks blank"
    return img


def test_table_and_tests_match_numpy_and_scipy_on_fixed_numbers():
    from scipy.stats import ttest_ind, ttest_rel

    df = fixed_episodes()
    per_task = report.per_task_scores(df, "return")
    seed_scores = {
        m: [df[(df.method == m) & (df.run == f"{m}-{s}")].groupby("task_id")["return"].mean().mean() for s in range(3)]
        for m in ("tesac", "satesac")
    }
    table = report.split_table(per_task, ["train"])
    for m in ("tesac", "satesac"):
        assert table[m]["train"].mean == pytest.approx(np.mean(seed_scores[m]))
        assert table[m]["train"].std == pytest.approx(np.std(seed_scores[m], ddof=1))
    seeds = {f"{m}-{s}": s for m in ("tesac", "satesac") for s in range(3)}
    (row,) = report.pair_tests(per_task, ["train"], seeds)
    expected = ttest_ind(seed_scores["satesac"], seed_scores["tesac"], equal_var=False)
    assert row["pair"] == "SaTESAC vs TESAC" and row["n"] == [3, 3]
    assert row["t"] == pytest.approx(expected.statistic) and row["p"] == pytest.approx(expected.pvalue)
    pairs = ttest_rel(seed_scores["satesac"], seed_scores["tesac"])  # seed s against seed s
    assert row["paired"]["t"] == pytest.approx(pairs.statistic) and row["paired"]["n"] == 3
    assert row["difference"] == pytest.approx(np.mean(seed_scores["satesac"]) - np.mean(seed_scores["tesac"]))
    assert row["detectable"] > 0 and row["paired"]["detectable"] >= 0
    assert str(stats.mean_std([1.0, 2.0, 3.0, 4.0])) == "2.50 ± 1.29"
    assert np.isnan(stats.welch([1.0], [2.0, 3.0]).t)
    # from the table's summaries (mean, sample std, seeds): the same test
    summary = stats.welch_from_summaries(table["satesac"]["train"], table["tesac"]["train"])
    assert summary.t == pytest.approx(expected.statistic) and summary.p == pytest.approx(expected.pvalue)
    assert np.isnan(stats.welch_from_summaries(stats.mean_std([1.0]), stats.mean_std([2.0, 3.0])).p)


def test_the_paired_test_pairs_by_seed_and_needs_two_common_seeds():
    from scipy.stats import ttest_rel

    a, b = {100: 5.0, 101: 7.0, 102: 4.0, 103: 9.0}, {102: 3.0, 100: 4.5, 101: 5.0, 104: 1.0}
    expected = ttest_rel([5.0, 7.0, 4.0], [4.5, 5.0, 3.0])  # seeds 100-102, in seed order
    got = stats.paired(a, b)
    assert (got.t, got.p, got.n) == (pytest.approx(expected.statistic), pytest.approx(expected.pvalue), 3)
    assert np.isnan(stats.paired({100: 1.0, 101: 2.0}, {101: 0.0}).t) and stats.paired({100: 1.0}, {101: 0.0}).n == 0
    assert stats.paired({1: 2.0, 2: 3.5}, {1: 1.0, 2: 2.5}).t == np.inf  # the same gain on every seed
    assert str(stats.paired({100: 1.0}, {100: 0.0})) == "n/a (needs 2 common seeds)"
    unchanged = stats.paired({1: 0.5, 2: 0.25}, {1: 0.5, 2: 0.25})  # each seed's two runs score alike
    assert np.isnan(unchanged.t) and str(unchanged) == "n/a (no difference on any common seed)"


@pytest.mark.parametrize("n, sd", [(5, 1.0), (5, 300.0), (10, 2.5), (3, 1.0)])
def test_the_detectable_difference_is_found_with_80_percent_power(n, sd):
    """A simulation, independent of the noncentral t: two-sided tests at p < 0.05 on normal samples whose
    true difference is the detectable one reject in ~80% of 20,000 draws."""
    from scipy.stats import ttest_ind, ttest_rel

    rng = np.random.default_rng(n)
    draws = (20_000, n)
    two_sample = stats.detectable_difference(sd * np.sqrt(2 / n), 2 * n - 2)  # equal spreads and sizes
    rejected = ttest_ind(rng.normal(two_sample, sd, draws), rng.normal(0, sd, draws), axis=1).pvalue < 0.05
    assert rejected.mean() == pytest.approx(0.8, abs=0.015)
    base = rng.normal(0, sd, draws)
    paired_delta = stats.detectable_difference(sd / np.sqrt(n), n - 1)  # per-seed differences of spread sd
    rejected = ttest_rel(base + rng.normal(paired_delta, sd, draws), base, axis=1).pvalue < 0.05
    assert rejected.mean() == pytest.approx(0.8, abs=0.015)
    # Welch's from samples: equal sample spreads and sizes give Welch's degrees of freedom 2n - 2
    sample = rng.normal(0, sd, n)
    assert stats.welch_detectable(sample, sample + 10) == pytest.approx(
        stats.detectable_difference(sample.std(ddof=1) * np.sqrt(2 / n), 2 * n - 2)
    )
    paired_spread = {s: v for s, v in enumerate(sample)}
    assert stats.paired_detectable(paired_spread, {s: 0.0 for s in range(n)}) == pytest.approx(
        stats.detectable_difference(sample.std(ddof=1) / np.sqrt(n), n - 1)
    )
    # large samples: the normal approximation (z_0.975 + z_0.8) x se
    assert stats.detectable_difference(1.0, 1e6) == pytest.approx(1.959964 + 0.841621, rel=1e-4)
    assert stats.detectable_difference(0.0, 4) == 0.0 and np.isnan(stats.detectable_difference(1.0, float("nan")))
    assert np.isnan(stats.welch_detectable([1.0], [2.0, 3.0])) and np.isnan(stats.paired_detectable({1: 1.0}, {1: 0.0}))


def test_iqm_and_improvement_match_rliable_on_fixed_numbers():
    from rliable import metrics

    df = fixed_episodes()
    per_task = report.per_task_scores(df, "return")
    iqm, improvement = report.rliable_estimates(per_task, ["train"], reps=500)
    x, y = report.run_task_matrix(per_task, "satesac", "train"), report.run_task_matrix(per_task, "tesac", "train")
    assert x.shape == (3, 4)
    point, low, high = iqm["train"]["satesac"]
    assert point == pytest.approx(metrics.aggregate_iqm(x)) and low <= point <= high
    ((p, p_low, p_high),) = improvement.values()
    assert p == pytest.approx(metrics.probability_of_improvement(x, y)) and p_low <= p <= p_high


def test_bootstrap_intervals_are_seeded_and_leave_the_global_generator_alone():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(3, 4)), rng.normal(size=(3, 4))
    np.random.seed(7)
    expected = np.random.random()
    np.random.seed(7)
    assert stats.improvement_probability(x, y, 300) == stats.improvement_probability(x, y, 300)
    assert stats.iqm_intervals({"a": x}, 300) == stats.iqm_intervals({"a": x}, 300)
    assert stats.iqm_intervals({"a": x}, 300, seed=1) != stats.iqm_intervals({"a": x}, 300, seed=2)
    assert np.random.random() == expected


def test_bootstrap_intervals_do_not_depend_on_where_the_runs_lie():
    """A run kept in another folder (a committed copy beside runs still training) resamples the same."""
    df = fixed_episodes()
    here = df.assign(run="/runs/" + df["run"])
    moved = here.assign(run=here["run"].where(here["run"] != "/runs/satesac-2", "/committed/satesac-2"))
    first, second = (
        report.rliable_estimates(report.per_task_scores(d, "return"), ["train"], reps=300) for d in (here, moved)
    )
    assert first == second
    per_task = report.per_task_scores(moved, "return")
    assert report.run_task_matrix(per_task, "satesac", "train")[-1].tolist() == (
        report.run_task_matrix(report.per_task_scores(here, "return"), "satesac", "train")[-1].tolist()
    )


@pytest.mark.parametrize("runs_x, runs_y, tasks, levels", [(3, 3, 4, 0), (5, 2, 7, 3), (1, 4, 1, 2), (6, 6, 3, 0)])
def test_probability_of_improvement_is_rliables_number(runs_x, runs_y, tasks, levels):
    """Continuous scores, ties (few levels), unequal run counts and a task whose columns are equal."""
    from rliable import metrics

    rng = np.random.default_rng(runs_x * 100 + tasks)
    draw = (
        (lambda n: rng.integers(0, levels, (n, tasks)).astype(float))
        if levels
        else (lambda n: rng.normal(size=(n, tasks)))
    )
    x, y = draw(runs_x), draw(runs_y)
    if runs_x == runs_y:
        y[:, 0] = x[:, 0]  # rliable's special case: equal columns are 0.5
    assert stats.probability_of_improvement(x, y) == pytest.approx(
        metrics.probability_of_improvement(x, y), rel=1e-12, abs=1e-12
    )
    x[0, 0] = np.nan
    assert np.isnan(stats.probability_of_improvement(x, y)) and np.isnan(metrics.probability_of_improvement(x, y))


def test_fetch_heatmap_counts_success_and_skills_per_cell(tmp_path):
    cells = [
        (0.1, 1.0, True, "push"),
        (0.1, 1.0, False, "push"),
        (0.1, 1.0, True, "pick&place"),
        (30.0, 30.0, False, "roll"),
        (1.0, 30.0, True, "pick&place"),
    ]
    df = pd.DataFrame(
        [
            {"feature.friction": f, "feature.mass": m, "success": s, "skill": k, "return": -float(i)}
            for i, (f, m, s, k) in enumerate(cells)
        ]
    )
    grid, xs, ys = heatmap_grid(df, "feature.friction", "feature.mass", "success")
    assert xs == [0.1, 1.0, 30.0] and ys == [1.0, 30.0]
    assert set(grid) == {"return", "success rate", "pick&place rate", "push rate", "roll rate"}
    assert grid["success rate"][0, 0] == pytest.approx(2 / 3) and grid["push rate"][0, 0] == pytest.approx(2 / 3)
    assert grid["roll rate"][1, 2] == 1.0 and np.isnan(grid["return"][0, 2])  # (30, 1): no task there
    img = png(plots.heatmaps(grid, xs, ys, "friction", "mass", tmp_path / "h.png", "Fetch"))
    assert img.size == (int((3.6 * 5 + 0.6) * plots.DPI), int(3.4 * plots.DPI))


def test_embedding_panels_score_separated_clusters(tmp_path):
    rng = np.random.default_rng(0)
    centres = rng.normal(scale=10.0, size=(3, 6))
    contexts = np.concatenate([c + rng.normal(scale=0.3, size=(12, 6)) for c in centres])
    tasks = np.repeat(["a", "b", "c"], 12)
    colourings = {"task": tasks, "skill": np.tile(["x", "y"], 18)}
    path, scores = plots.embedding_figure(contexts, colourings, tmp_path / "e.png", "clusters")
    assert set(scores["task"]) == {"UMAP", "t-SNE", "PCA"}
    assert min(scores["task"].values()) > 0.5  # the three clusters separate in every projection
    assert max(scores["skill"].values()) < 0.2  # a label unrelated to the clusters does not
    assert png(path).size == (1200, 760)


def _copy_run(src, dst, method: str, seed: int, shift: float, k: int | None = None):
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("replay"))
    cfg = yaml.safe_load((dst / "config.yaml").read_text())
    cfg["algo"].update(method=method, seed=seed)
    if k is not None:
        cfg["contrast"]["k"] = k
    (dst / "config.yaml").write_text(yaml.safe_dump(cfg))
    for parquet in dst.glob("eval/*/episodes.parquet"):
        t = pq.read_table(parquet).to_pandas()
        t["return"] += shift
        pq.write_table(pa.Table.from_pandas(t, preserve_index=False), parquet)


def test_report_over_a_sweep_index_writes_markdown_and_figures(pendulum_run, tmp_path):
    run_dir, _ = pendulum_run
    sweep = tmp_path / "sweep"
    trials = [("tesac", 0, 0.0), ("tesac", 1, -20.0), ("satesac", 0, 30.0), ("satesac", 1, 45.0)]
    for i, (method, seed, shift) in enumerate(trials):
        _copy_run(run_dir, sweep / "trials" / f"t{i}", method, seed, shift)
    pq.write_table(
        pa.Table.from_pylist(
            [
                {"trial_id": i, "method": m, "family": "Pendulum", "seed": s, "run_dir": f"trials/t{i}"}
                for i, (m, s, _) in enumerate(trials)
            ]
        ),
        sweep / "index.parquet",
    )
    out = report.build_report([sweep], tmp_path / "report", reps=200, note="Budget: tiny test runs.")
    text = out.read_text()
    assert "| TESAC (2 seeds) |" in text and "| SaTESAC (2 seeds) |" in text and "Budget: tiny test runs." in text
    assert "SaTESAC vs TESAC" in text and "Probability of improvement" in text
    figures = sorted((tmp_path / "report").glob("*.png"))
    names = {p.name for p in figures}
    assert {
        "learning_Pendulum.png",
        "iqm_Pendulum.png",
        "poi_Pendulum.png",
        "heatmap_Pendulum_satesac.png",
        "embeddings_Pendulum_tesac.png",
    } <= names
    for p in figures:
        png(p)
        assert f"]({p.name})" in text  # every figure is embedded in the Markdown
    assert png(tmp_path / "report" / "learning_Pendulum.png").size == (640, 420)


def test_report_grouped_by_a_field_tests_each_pair_within_its_value(pendulum_run, tmp_path):
    run_dir, _ = pendulum_run
    runs = tmp_path / "runs"
    trials = [("ccm", 8, -40.0), ("satesac", 8, 10.0), ("ccm", 64, 0.0), ("satesac", 64, 5.0)]
    for i, (method, k, shift) in enumerate(trials):
        for seed in (0, 1):
            _copy_run(run_dir, runs / f"t{i}-{seed}", method, seed, shift + 7.0 * seed, k=k)
    out = report.build_report(
        [runs], tmp_path / "report", reps=200, group_by="contrast.k", pairs=(("satesac", "ccm"),), embeddings=False
    )
    text = out.read_text()
    rows = [line for line in text.splitlines() if line.startswith("| CCM (k=") or line.startswith("| SaTESAC (k=")]
    # variants in the paper's method order, then numerically by k (8 before 64)
    assert [r.split(" (2 seeds)")[0] for r in rows[:4]] == [
        "| CCM (k=8)",
        "| CCM (k=64)",
        "| SaTESAC (k=8)",
        "| SaTESAC (k=64)",
    ]
    assert "| SaTESAC (k=8) vs CCM (k=8) |" in text and "| SaTESAC (k=64) vs CCM (k=64) |" in text
    assert "SaTESAC (k=8) vs CCM (k=64)" not in text and "vs TESAC" not in text
    numbers = json.loads((tmp_path / "report" / "results.json").read_text())["Pendulum"]
    gap = numbers["table"]["satesac k=8"]["train"]["mean"] - numbers["table"]["ccm k=8"]["train"]["mean"]
    assert abs(gap - 50.0) < 1e-6  # the shifts given to the copies' returns
    assert (tmp_path / "report" / "heatmap_Pendulum_satesac_k8.png").is_file()
    assert not list((tmp_path / "report").glob("embeddings_*")) and "final-step contexts" not in text


def test_report_refuses_an_unknown_group_field_and_pair(pendulum_run, tmp_path):
    run_dir, _ = pendulum_run
    with pytest.raises(EvalError, match="--group-by 'contrast.kk'"):
        report.build_report([run_dir], tmp_path / "r", reps=200, group_by="contrast.kk")
    from sami_ray.eval.report_cli import _pairs

    with pytest.raises(EvalError, match="--pair 'satesac-ccm'"):
        _pairs(["satesac-ccm"])


def _strict_json(text: str):
    """JSON as strict readers (jq, JavaScript) take it: NaN and Infinity are refused."""
    return json.loads(text, parse_constant=lambda word: pytest.fail(f"{word} is not strict JSON"))


def test_numbers_files_are_strict_json_with_null_where_a_number_is_undefined():
    from sami_ray.eval import store

    data = {
        "std": float("nan"),
        "p": np.float32("nan"),
        "mean": np.float64(2.5),
        "t": float("inf"),
        "n": 1,
        "rows": [1, (2.0, float("nan"))],
        "text": "t(1) = n/a",
    }
    text = store.dumps(data)
    assert _strict_json(text) == {
        "std": None,
        "p": None,
        "mean": 2.5,
        "t": None,
        "n": 1,
        "rows": [1, [2.0, None]],
        "text": "t(1) = n/a",
    }
    back = store.loads(text)  # read back, an undefined number is NaN again, so sums and comparisons stay NaN
    assert np.isnan(back["std"]) and np.isnan(back["p"]) and np.isnan(back["rows"][1][1])
    assert back["mean"] == 2.5 and back["n"] == 1 and back["text"] == "t(1) = n/a"


def test_report_with_a_single_seed_writes_null_for_its_spread_and_test(pendulum_run, tmp_path):
    run_dir, _ = pendulum_run
    runs = tmp_path / "runs"
    for i, (method, seed, shift) in enumerate([("tesac", 0, 0.0), ("satesac", 0, 30.0), ("satesac", 1, 45.0)]):
        _copy_run(run_dir, runs / f"t{i}", method, seed, shift)
    report.build_report([runs], tmp_path / "report", reps=200, embeddings=False)
    numbers = _strict_json((tmp_path / "report" / "results.json").read_text())["Pendulum"]
    assert numbers["table"]["tesac"]["train"]["std"] is None and numbers["table"]["tesac"]["train"]["n"] == 1
    assert numbers["table"]["satesac"]["train"]["std"] > 0  # two seeds 15 apart
    welch = next(r for r in numbers["welch"] if r["split"] == "train")
    assert welch["p"] is None and abs(welch["difference"] - 37.5) < 1e-6


def test_a_kept_copy_of_the_events_holds_the_returns_alone_and_copies_to_the_same_bytes(tmp_path):
    """The report's learning curve reads the same from the copy as from the run; the losses are gone,
    and copying the copy (a run reused in a later sitting) leaves its bytes as they were."""
    from types import SimpleNamespace

    from sami_ray import metrics
    from sami_ray.eval import collect

    run = tmp_path / "run"
    log = metrics.ScalarLog(run)
    for step in range(0, 20_000, 200):  # a loss every update window, a return every episode
        log.learner_metrics({"critic": 1.0 / (step + 1), "actor": -step / 1e3, "q": 2.0, "entropy": 0.5}, step)
        if step % 1000 == 0:
            log.scalars(
                {
                    metrics.RETURN_MEAN: step / 7.0,
                    metrics.RETURN_TASK.format(task=step % 3): step / 7.0,
                    metrics.EPISODE_LENGTH: 1000,
                },
                step,
            )
    log.close()

    kept = collect.copy_curves(run / "tb", tmp_path / "kept" / "tb")
    steps, returns = collect.learning_curve(SimpleNamespace(path=run))
    kept_steps, kept_returns = collect.learning_curve(SimpleNamespace(path=tmp_path / "kept"))
    assert len(steps) == 20 and np.array_equal(steps, kept_steps) and np.array_equal(returns, kept_returns)
    assert [p.name for p in kept.parent.iterdir()] == [collect.CURVES_FILE]
    source_bytes = sum(p.stat().st_size for p in (run / "tb").iterdir())
    assert kept.stat().st_size * 5 < source_bytes

    from tensorboard.backend.event_processing import event_accumulator

    acc = event_accumulator.EventAccumulator(str(kept.parent))
    acc.Reload()
    assert sorted(acc.Tags()["scalars"]) == sorted(
        {metrics.RETURN_MEAN} | {metrics.RETURN_TASK.format(task=t) for t in range(3)}
    )

    first = kept.read_bytes()
    again = collect.copy_curves(kept.parent, tmp_path / "again" / "tb")
    assert again.read_bytes() == first
    (kept.parent / "events.out.tfevents.1.old-full-copy").write_bytes(b"")  # a full copy kept before
    assert collect.copy_curves(run / "tb", kept.parent).read_bytes() == first
    assert [p.name for p in kept.parent.iterdir()] == [collect.CURVES_FILE]


def test_report_gives_each_tests_power_against_the_papers_gap(pendulum_run, tmp_path):
    """``--paper-gap split=value``: results.json and report.md give Welch's and the paired test's power
    against that gap, from the same per-run scores the tests read."""
    run_dir, _ = pendulum_run
    runs = tmp_path / "runs"
    shifts = {"tesac": (0.0, -30.0, 10.0), "satesac": (25.0, 60.0, 5.0)}
    for method, per_seed in shifts.items():
        for seed, shift in enumerate(per_seed):
            _copy_run(run_dir, runs / f"{method}-{seed}", method, seed, shift)
    out = report.build_report(
        [runs], tmp_path / "r", reps=200, pairs=(("satesac", "tesac"),), embeddings=False, gaps={"extreme": 40.0}
    )
    rows = json.loads((tmp_path / "r" / "results.json").read_text())["Pendulum"]["welch"]
    extreme = next(r for r in rows if r["split"] == "extreme")
    assert "reference" not in next(r for r in rows if r["split"] == "train")  # only where a gap is given
    # every task's return moved by its run's shift: the difference of the means is that of the shifts
    assert extreme["difference"] == pytest.approx(np.mean(shifts["satesac"]) - np.mean(shifts["tesac"]), abs=1e-6)
    ref = extreme["reference"]
    assert ref["gap"] == 40.0 and 0.0 < ref["welch_power"] < 1.0 and 0.0 < ref["paired_power"] <= 1.0
    assert "Power against the paper's gap" in out.read_text()
    assert f"| SaTESAC vs TESAC | extreme | +40 | {ref['welch_power']:.2f} |" in out.read_text()
    from sami_ray.eval.report_cli import _gaps

    with pytest.raises(EvalError, match="--paper-gap 'extreme'"):
        _gaps(["extreme"])
    assert _gaps(["moderate=1392", "extreme=817"]) == {"moderate": 1392.0, "extreme": 817.0}


@pytest.mark.parametrize("n, sd", [(5, 1.0), (5, 300.0)])
def test_the_power_against_a_gap_is_the_share_of_draws_that_reject(n, sd):
    """A simulation: two-sided tests at p < 0.05 on normal samples whose true difference is ``gap``
    reject in the share of draws that the power says; at the detectable difference that is 80%."""
    from scipy.stats import ttest_ind

    rng = np.random.default_rng(n)
    se, df = sd * np.sqrt(2 / n), 2 * n - 2
    gap = 1.2 * se
    rejected = ttest_ind(rng.normal(gap, sd, (20_000, n)), rng.normal(0, sd, (20_000, n)), axis=1).pvalue < 0.05
    assert rejected.mean() == pytest.approx(stats.t_test_power(gap, se, df), abs=0.015)
    assert stats.t_test_power(stats.detectable_difference(se, df), se, df) == pytest.approx(0.8, abs=1e-6)
    assert stats.t_test_power(0.0, se, df) == pytest.approx(0.05, abs=1e-9)
    sample = rng.normal(0, sd, n)
    assert stats.welch_power(sample, sample + 1.0, gap) == pytest.approx(
        stats.t_test_power(gap, sample.std(ddof=1) * np.sqrt(2 / n), df)
    )
    assert np.isnan(stats.welch_power([1.0], [2.0, 3.0], gap))
