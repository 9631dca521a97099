"""Statistics over seeds, as the paper reports them, computed by the libraries that define them.

- mean ± sample std (ddof 1) over seeds of each run's split score (the mean over the split's tasks of
  the per-task mean return, or success rate where the family reports success);
- Welch's two-sample t-test between each Sa-method and its base (``scipy.stats.ttest_ind``,
  ``equal_var=False``), and beside it the paired t-test over the seeds both ran
  (``scipy.stats.ttest_rel``, the test the paper's authors ran);
- for each test, the smallest true difference it detects with 80% power at p < 0.05 given the measured
  spread (from the noncentral t distribution), so that "no significant gap" says whether the seeds
  could have shown one;
- the interquartile mean over runs x tasks with stratified-bootstrap confidence intervals, and the
  probability of improvement, both by ``rliable``'s bootstrap (the probability itself computed here,
  checked against ``rliable.metrics.probability_of_improvement`` in the tests).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

# Each Sa-method against the method it adds SaNCE to, then against the other baselines of the paper's tables
# and its reviewers (PEARL, a recurrent SAC); a report tests the pairs whose two methods it has runs of.
PAIRS = (
    ("satesac", "tesac"),
    ("saccm", "ccm"),
    ("satesac", "pearl"),
    ("saccm", "pearl"),
    ("satesac", "rnn_sac"),
    ("saccm", "rnn_sac"),
)
LABELS = {
    "sac": "SAC",
    "tesac": "TESAC",
    "ccm": "CCM",
    "satesac": "SaTESAC",
    "saccm": "SaCCM",
    "pearl": "PEARL",
    "rnn_sac": "RNN-SAC",
}
METHOD_ORDER = ("sac", "rnn_sac", "pearl", "tesac", "ccm", "satesac", "saccm")


def label(method: str) -> str:
    """``satesac`` -> SaTESAC; a variant ``satesac k=8`` (a report grouped by a field) -> SaTESAC (k=8)."""
    base, _, variant = method.partition(" ")
    return LABELS.get(base, base) + (f" ({variant})" if variant else "")


def _number_or_text(value: str) -> tuple:
    try:
        return (0, float(value), "")
    except ValueError:
        return (1, 0.0, value)


def method_key(method: str) -> tuple:
    """The paper's method order, then a variant's value in numeric order (k=8 before k=64)."""
    base, _, variant = method.partition(" ")
    return (
        METHOD_ORDER.index(base) if base in METHOD_ORDER else len(METHOD_ORDER),
        base,
        _number_or_text(variant.partition("=")[2]),
    )


def variant_pairs(methods, pairs=PAIRS) -> list[tuple[str, str]]:
    """The (Sa-method, base) pairs present among ``methods``; with variants, the pairs of equal variant."""
    present = set(methods)
    found = []
    for sa, base in pairs:
        for method in sorted(present, key=method_key):
            name, _, variant = method.partition(" ")
            other = f"{base} {variant}".strip()
            if name == sa and other in present:
                found.append((method, other))
    return found


@dataclass(frozen=True)
class MeanStd:
    mean: float
    std: float
    n: int

    def __str__(self) -> str:
        return f"{self.mean:.2f} ± {self.std:.2f}" if self.n > 1 else f"{self.mean:.2f}"


def mean_std(values) -> MeanStd:
    v = np.asarray(list(values), float)
    return MeanStd(float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else float("nan"), len(v))


@dataclass(frozen=True)
class Welch:
    t: float
    p: float
    n_a: int
    n_b: int

    def __str__(self) -> str:
        if math.isnan(self.t):
            return "n/a (needs 2 seeds each)"
        return f"t = {self.t:.2f}, p = {self.p:.3f}"


def welch(a, b) -> Welch:
    """Welch's t-test of a against b; NaN when either side has fewer than 2 values."""
    from scipy.stats import ttest_ind

    a, b = np.asarray(list(a), float), np.asarray(list(b), float)
    if len(a) < 2 or len(b) < 2:
        return Welch(float("nan"), float("nan"), len(a), len(b))
    res = ttest_ind(a, b, equal_var=False)
    return Welch(float(res.statistic), float(res.pvalue), len(a), len(b))


def welch_from_summaries(a: MeanStd, b: MeanStd) -> Welch:
    """``welch`` from each side's mean, sample std and count (what a report's table keeps)."""
    from scipy.stats import ttest_ind_from_stats

    if a.n < 2 or b.n < 2:
        return Welch(float("nan"), float("nan"), a.n, b.n)
    res = ttest_ind_from_stats(a.mean, a.std, a.n, b.mean, b.std, b.n, equal_var=False)
    return Welch(float(res.statistic), float(res.pvalue), a.n, b.n)


@dataclass(frozen=True)
class Paired:
    t: float
    p: float
    n: int  # seeds both sides ran

    def __str__(self) -> str:
        if math.isnan(self.t):
            # with 2 pairs or more, scipy's t is 0/0 only where every pair scores the same
            return "n/a (needs 2 common seeds)" if self.n < 2 else "n/a (no difference on any common seed)"
        return f"t = {self.t:.2f}, p = {self.p:.3f}"


def paired(a: dict[int, float], b: dict[int, float]) -> Paired:
    """The paired t-test of a against b over the seeds both have (seed -> score); NaN below 2 pairs and
    where every pair scores the same (scipy's 0/0); an equal non-zero difference on every seed gives an
    infinite t."""
    from scipy.stats import ttest_rel

    seeds = sorted(set(a) & set(b))
    if len(seeds) < 2:
        return Paired(float("nan"), float("nan"), len(seeds))
    with warnings.catch_warnings():  # scipy's notice that nearly equal differences lose precision
        warnings.simplefilter("ignore", RuntimeWarning)
        res = ttest_rel([a[s] for s in seeds], [b[s] for s in seeds])
    return Paired(float(res.statistic), float(res.pvalue), len(seeds))


def t_test_power(delta: float, se: float, df: float, alpha: float = 0.05) -> float:
    """The probability that a two-sided t-test at level ``alpha`` rejects when the true difference is
    ``delta``, for a statistic (difference / ``se``) with ``df`` degrees of freedom (the noncentral t).
    NaN where the spread or the degrees of freedom are unknown."""
    from scipy.stats import nct, t

    if not (np.isfinite(se) and np.isfinite(df) and se >= 0 and df > 0):
        return float("nan")
    if se == 0:
        return 1.0 if delta != 0 else alpha
    critical = t.ppf(1 - alpha / 2, df)
    # scipy's noncentral t gives NaN far in a tail: there the upper tail is 1 and the lower one 0
    upper, lower = nct.sf(critical, df, delta / se), nct.cdf(-critical, df, delta / se)
    return float(np.nan_to_num(upper, nan=1.0) + np.nan_to_num(lower, nan=0.0))


def detectable_difference(se: float, df: float, alpha: float = 0.05, power: float = 0.8) -> float:
    """The smallest true difference that a two-sided t-test at level ``alpha`` detects with ``power``,
    for a test whose statistic is (difference / ``se``) with ``df`` degrees of freedom: the root of the
    power function on the noncentral t. NaN where the spread or the degrees of freedom are unknown."""
    from scipy.optimize import brentq
    from scipy.stats import t

    if not (np.isfinite(se) and np.isfinite(df) and se >= 0 and df > 0):
        return float("nan")
    if se == 0:
        return 0.0

    def power_at(delta: float) -> float:
        return t_test_power(delta, se, df, alpha)

    high = se * (t.ppf(1 - alpha / 2, df) + t.ppf(power, df) + 1)
    while power_at(high) < power:
        high *= 2
    return float(brentq(lambda d: power_at(d) - power, 0.0, high, xtol=se * 1e-9))


def _welch_se_df(a, b) -> tuple[float, float]:
    """Welch's standard error and Welch-Satterthwaite degrees of freedom (NaN below 2 a side)."""
    a, b = np.asarray(list(a), float), np.asarray(list(b), float)
    if len(a) < 2 or len(b) < 2:
        return float("nan"), float("nan")
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    if va + vb == 0:
        return 0.0, float(len(a) + len(b) - 2)
    return math.sqrt(va + vb), (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))


def _paired_se_df(a: dict[int, float], b: dict[int, float]) -> tuple[float, float]:
    seeds = sorted(set(a) & set(b))
    if len(seeds) < 2:
        return float("nan"), float("nan")
    diffs = np.array([a[s] - b[s] for s in seeds], float)
    return diffs.std(ddof=1) / math.sqrt(len(seeds)), float(len(seeds) - 1)


def welch_power(a, b, delta: float, alpha: float = 0.05) -> float:
    """The power of Welch's test, with samples spread like a and b, against a true difference ``delta``."""
    return t_test_power(delta, *_welch_se_df(a, b), alpha)


def paired_power(a: dict[int, float], b: dict[int, float], delta: float, alpha: float = 0.05) -> float:
    """The power of the paired test over the seeds both have against a true difference ``delta``."""
    return t_test_power(delta, *_paired_se_df(a, b), alpha)


def welch_detectable(a, b, alpha: float = 0.05, power: float = 0.8) -> float:
    """:func:`detectable_difference` of Welch's test between samples shaped like a and b (their sample
    variances and sizes; Welch-Satterthwaite degrees of freedom)."""
    return detectable_difference(*_welch_se_df(a, b), alpha, power)


def paired_detectable(a: dict[int, float], b: dict[int, float], alpha: float = 0.05, power: float = 0.8) -> float:
    """:func:`detectable_difference` of the paired test over the seeds both have."""
    return detectable_difference(*_paired_se_df(a, b), alpha, power)


def _bootstrap(score_dict: dict, func, reps: int, seed: int) -> tuple[dict, dict]:
    """rliable's stratified bootstrap, seeded; arch's notice about its future RNG default is silenced.
    rliable draws its resamples from NumPy's global generator whatever ``random_state`` it is given, so
    that generator is seeded for the call and given back its state after."""
    from rliable import library

    outside = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            return library.get_interval_estimates(score_dict, func, reps=reps, random_state=np.random.RandomState(seed))
    finally:
        np.random.set_state(outside)


def iqm_intervals(
    scores: dict[str, np.ndarray], reps: int = 2000, seed: int = 0
) -> dict[str, tuple[float, float, float]]:
    """method -> (IQM, CI low, CI high) over a (runs x tasks) score matrix, stratified bootstrap."""
    from rliable import metrics

    point, interval = _bootstrap(scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps, seed)
    return {k: (float(point[k][0]), float(interval[k][0, 0]), float(interval[k][1, 0])) for k in scores}


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's probability of improvement, the same number in one array operation: per task, the
    Mann-Whitney U of x's runs over y's divided by their product (P(X > Y) + P(X = Y) / 2), averaged
    over tasks. rliable makes one scipy call per task, which inside a bootstrap of 2000 replications
    made most of a report's time; a NaN anywhere gives NaN, as there."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if np.isnan(x).any() or np.isnan(y).any():
        return float("nan")
    pairs_x, pairs_y = x[:, None, :], y[None, :, :]
    per_task = (pairs_x > pairs_y).mean(axis=(0, 1)) + 0.5 * (pairs_x == pairs_y).mean(axis=(0, 1))
    return float(per_task.mean())


def improvement_probability(
    x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """P(X > Y) (rliable's probability of improvement) with its bootstrap CI; x, y are (runs x tasks)."""
    point, interval = _bootstrap({"x,y": (x, y)}, lambda a, b: np.array([probability_of_improvement(a, b)]), reps, seed)
    return float(point["x,y"][0]), float(interval["x,y"][0, 0]), float(interval["x,y"][1, 0])
