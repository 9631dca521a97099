"""Contexts drawn from distributions: a split's ``draw`` gives each feature a distribution instead of a list.

Per feature: ``{uniform: [low, high]}``, ``{log_uniform: [low, high]}``, ``{normal: [mean, std]}`` (truncated
to the feature's range, or ``[mean, std, low, high]`` within it), ``{choice: [v1, v2, ...]}``, or a plain
value or list as in a ``tasks`` entry (a list is a uniform choice). A training split draws a context at
every episode, from the environment's generator, which its reset seed sets: a seed replays its contexts.

*Tasks* of a drawn split are bins: each continuous feature's distribution is cut into ``bins``
equal-probability intervals (quantiles), each choice value is its own bin, and every combination is one
task. An episode picks a task uniformly, then draws inside its bin from the distribution restricted to
it; since the bins are equally probable, the episode's context follows the stated distribution exactly.
The replay keeps a ring per task, so SaNCE's positives and negatives, drawn from one task, come from
one bin: contexts close to each other, as the trajectories of one grid task are.

A split ``{sample: N, seed: S, draw: ...}`` is a fixed set of N tasks drawn once with seed S; the run
saves the drawn tasks in its ``tasks.yaml``, so evaluation splits stay fixed sets.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import ndtr, ndtri

from sami_ray.tasks.features import ContextFeature, TaskError

KINDS = ("uniform", "log_uniform", "normal", "choice")


@dataclass(frozen=True)
class Distribution:
    """One feature's distribution; ``ppf(u)`` maps a quantile in [0, 1) to a value (continuous kinds)."""

    kind: str
    params: tuple
    low: float = 0.0
    high: float = 0.0
    low_open: bool = False

    def ppf(self, u: float) -> float:
        if self.kind == "uniform":
            x = self.params[0] + u * (self.params[1] - self.params[0])
        elif self.kind == "log_uniform":
            x = math.exp(math.log(self.params[0]) + u * (math.log(self.params[1]) - math.log(self.params[0])))
        else:
            mean, std = self.params[:2]
            a, b = ndtr((self.low - mean) / std), ndtr((self.high - mean) / std)
            x = mean + std * float(ndtri(a + u * (b - a)))
        x = min(max(x, self.low), self.high)
        return float(np.nextafter(self.low, math.inf)) if self.low_open and x <= self.low else x


def _numbers(where: str, raw: Any, count: tuple[int, ...]) -> tuple[float, ...]:
    ok = isinstance(raw, list) and len(raw) in count
    ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in raw)
    if not ok:
        raise TaskError(f"{where}: expected a list of {' or '.join(map(str, count))} finite numbers, got {raw!r}")
    return tuple(float(v) for v in raw)


def parse_distribution(where: str, raw: Any, feature: ContextFeature) -> Distribution | tuple:
    """A Distribution, or a tuple of choice values (a plain value or list, or ``{choice: [...]}``)."""
    if not isinstance(raw, dict):
        values = raw if isinstance(raw, list) else [raw]
        return _choices(where, values, feature)
    if len(raw) != 1 or next(iter(raw)) not in KINDS:
        raise TaskError(f"{where}: expected one of {', '.join(KINDS)} (e.g. {{uniform: [0.5, 2.0]}}), got {raw!r}")
    kind, params = next(iter(raw.items()))
    if kind == "choice":
        return _choices(where, params, feature)
    if feature.low is None:
        raise TaskError(f"{where}: feature {feature.name} has no numeric range: give it a choice")
    params = _numbers(f"{where}.{kind}", params, (2, 4) if kind == "normal" else (2,))
    return _continuous(where, kind, params, feature)


def _choices(where: str, values: Any, feature: ContextFeature) -> tuple:
    if not isinstance(values, list) or not values:
        raise TaskError(f"{where}: choice needs a non-empty list of values")
    values = tuple(tuple(v) if isinstance(v, list) else v for v in values)
    for v in values:
        _check(where, feature, v)
    return values


def _check(where: str, feature: ContextFeature, value: Any) -> None:
    try:
        feature.check_value(value)
    except TaskError as err:
        raise TaskError(f"{where}: {err}") from None


def _continuous(where: str, kind: str, params: tuple, feature: ContextFeature) -> Distribution:
    if kind == "normal":
        mean, std = params[:2]
        low, high = params[2:] if len(params) == 4 else (feature.low, feature.high)
        if std <= 0 or high <= low:
            raise TaskError(f"{where}.normal={list(params)}: needs std > 0 and low < high")
    else:
        low, high = params
        if high <= low:
            raise TaskError(f"{where}.{kind}={list(params)}: needs low < high")
    for v in (low, high) if kind != "normal" or len(params) == 4 else ():
        _check(f"{where}.{kind}", feature, v)
    if kind == "log_uniform" and low <= 0:
        raise TaskError(f"{where}.log_uniform={list(params)}: needs low > 0")
    open_low = feature.low_open and low == feature.low
    return Distribution(kind, params, float(low), float(high), open_low)


@dataclass(frozen=True)
class Bin:
    """One feature's part of a task: quantiles [lo, hi) of a distribution, or one choice value."""

    dist: Distribution | None
    lo: float = 0.0
    hi: float = 1.0
    value: Any = None

    def draw(self, rng: np.random.Generator) -> Any:
        if self.dist is None:
            return self.value
        return self.dist.ppf(self.lo + (self.hi - self.lo) * float(rng.random()))

    def edges(self) -> tuple:
        """The bin's bounds as values (what a task's candidate values list shows of it)."""
        if self.dist is None:
            return (self.value,)
        return (self.dist.ppf(self.lo), self.dist.ppf(min(self.hi, 1.0 - 1e-12)))


def feature_bins(dist: Distribution | tuple, bins: int) -> list[Bin]:
    if isinstance(dist, tuple):
        return [Bin(None, value=v) for v in dist]
    return [Bin(dist, k / bins, (k + 1) / bins) for k in range(bins)]


def task_bins(draws: dict[str, Distribution | tuple], bins: int) -> list[dict[str, Bin]]:
    """Every combination of the features' bins: one dict per task, in a stated order."""
    names = list(draws)
    per_feature = [feature_bins(draws[n], bins) for n in names]
    return [dict(zip(names, combo)) for combo in itertools.product(*per_feature)]


def draw_context(task_bins_: dict[str, Bin], rng: np.random.Generator) -> dict[str, Any]:
    return {name: b.draw(rng) for name, b in task_bins_.items()}


def plain(value: Any) -> Any:
    """A drawn value as YAML writes it (choice tuples as lists, numpy numbers as floats)."""
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    return float(value) if isinstance(value, (float, np.floating)) else value
