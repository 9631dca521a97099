"""Each claim's verdict, read from `sami-ray report`'s results.json: reproduced, partly, not reproduced
or not run, with the numbers that decided it."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

SIGNIFICANT = 0.05
MIN_SEEDS = 2  # Welch's test needs two seeds a side: below that a partial report has no verdict yet
SKILL_SHARE, SKILLS_NEEDED = 0.1, 2  # the skills rule: this many skills, each in this share of episodes


def _mean(table: dict, method: str, split: str) -> float:
    return table.get(method, {}).get(split, {}).get("mean", float("nan"))


def _welch(welch: list[dict], sa: str, base: str, split: str) -> dict:
    """Welch's test of the pair on the split: its p and detectable difference, NaN where it did not run,
    and (where the report has the paper's gap) its power against that gap."""
    test = next((r for r in welch if r["methods"] == [sa, base] and r["split"] == split), {})
    out = {key: float("nan") if test.get(key) is None else test[key] for key in ("p", "detectable")}
    if "reference" in test:
        out["paper_gap"], out["power"] = test["reference"]["gap"], test["reference"]["welch_power"]
    return out


def _gains(numbers: dict, pairs: list[tuple[str, str]]) -> list[dict]:
    """Per pair and split: the Sa-method's mean minus its base's, Welch's p and the smallest difference
    that test could detect."""
    from sami_ray.eval.stats import label

    digits = 3 if numbers.get("score") == "success" else 1  # a success rate lies in [0, 1]
    return [
        {
            "pair": f"{label(sa)} vs {label(base)}",
            "split": split,
            **_welch(numbers["welch"], sa, base, split),
            "gain": _mean(numbers["table"], sa, split) - _mean(numbers["table"], base, split),
            "digits": digits,
        }
        for sa, base in pairs
        for split in numbers["splits"]
    ]


def too_few_seeds(numbers: dict, pairs: list[tuple[str, str]]) -> str:
    """Why no verdict can be drawn yet (no compared pair evaluated, or a compared method with fewer than
    MIN_SEEDS seeds on a split), else ''."""
    if not pairs:
        return "no pair of compared methods is evaluated yet"
    table = numbers["table"]
    thin = sorted({m for pair in pairs for m in pair if min(v["n"] for v in table[m].values()) < MIN_SEEDS})
    return f"fewer than {MIN_SEEDS} evaluated seeds of {', '.join(thin)}" if thin else ""


def _fmt(row: dict, detectable: bool = False) -> str:
    digits = row["digits"]  # every row comes from _gains
    extra = f", detectable {row['detectable']:.{digits}f}" if detectable else ""
    if "power" in row:
        extra += f", power {row['power']:.2f} against the paper's {row['paper_gap']:+.{digits}f}"
    return f"{row['pair']} on {row['split']}: {row['gain']:+.{digits}f} (p = {row['p']:.3f}{extra})"


def verdict_generalisation(numbers: dict, pairs: list) -> tuple[str, str]:
    rows = [r for r in _gains(numbers, pairs) if r["split"] in ("moderate", "extreme")]
    if not rows:
        return "not run", "no test split was evaluated"
    significant = [r for r in rows if r["gain"] > 0 and r["p"] < SIGNIFICANT]
    extreme = [r for r in rows if r["split"] == "extreme"]
    why = "; ".join(map(_fmt, rows))
    if all(r["gain"] > 0 for r in rows) and all(r["p"] < SIGNIFICANT for r in extreme):
        return "reproduced", why
    return ("partly" if significant else "not reproduced"), why + _would_have_shown(rows)


def _would_have_shown(rows: list[dict]) -> str:
    """Whether the paper's effect, had it been there, would likely have shown with these seeds."""
    powered = [r for r in rows if "power" in r and r["power"] == r["power"]]
    if not powered:
        return ""
    likely = [r["split"] for r in powered if r["power"] >= 0.8]
    return (
        ". Had the paper's gap been there, Welch's test would have shown it with probability "
        + ", ".join(f"{r['power']:.2f} on {r['split']}" for r in powered)
        + (f" (80% or more on {', '.join(likely)})" if likely else " (under 80% on every test split)")
    )


def verdict_one_skill(numbers: dict, pairs: list) -> tuple[str, str]:
    rows = _gains(numbers, pairs)
    losses = [r for r in rows if r["gain"] < 0 and r["p"] < SIGNIFICANT]
    if losses:
        return "not reproduced", "; ".join(map(_fmt, losses))
    # no loss seen is evidence of none only as far as the seeds could have shown one
    return "reproduced", "; ".join(_fmt(r, detectable=True) for r in rows) + (
        ". A loss smaller than a split's detectable difference (80% power at p < 0.05) could go unseen"
    )


def _drop(table: dict, method: str, hi: int, lo: int, split: str) -> dict:
    """The change of ``method``'s score from K=hi to K=lo on ``split``, and Welch's p (from the table's
    mean, sample std and seeds)."""
    from sami_ray.eval.stats import MeanStd, welch_from_summaries

    a, b = table.get(f"{method} k={lo}", {}).get(split), table.get(f"{method} k={hi}", {}).get(split)
    if not a or not b:
        return {"change": float("nan"), "p": float("nan")}
    return {"change": a["mean"] - b["mean"], "p": welch_from_summaries(MeanStd(**a), MeanStd(**b)).p}


def verdict_small_k(numbers: dict, pairs: list) -> tuple[str, str]:
    """SaTESAC ahead of CCM at the smallest K, and CCM (not SaTESAC) losing from the largest K to it."""
    table, splits = numbers["table"], numbers["splits"]
    ks = sorted({int(m.split("k=")[1]) for m in table if "k=" in m})
    if len(ks) < 2:
        return "not run", "fewer than two values of K were evaluated"
    lo, hi = ks[0], ks[-1]
    at_lo = _gains(numbers, [(f"satesac k={lo}", f"ccm k={lo}")])
    ahead = all(r["gain"] > 0 for r in at_lo) and any(r["p"] < SIGNIFICANT for r in at_lo)
    drops = {m: {s: _drop(table, m, hi, lo, s) for s in splits} for m in ("satesac", "ccm")}

    def loses(method: str) -> bool:
        return any(d["change"] < 0 and d["p"] < SIGNIFICANT for d in drops[method].values())

    robust = loses("ccm") and not loses("satesac")
    change = "; ".join(
        f"{m} from K={hi} to K={lo} on {s}: {d['change']:+.1f} (p = {d['p']:.3f})"
        for m, per in drops.items()
        for s, d in per.items()
    )
    why = f"at K={lo}: " + "; ".join(map(_fmt, at_lo)) + f". {change}"
    word = "reproduced" if ahead and robust else "partly" if ahead or robust else "not reproduced"
    return word, why


def verdict_skills(numbers: dict, pairs: list, skills: pd.DataFrame) -> tuple[str, str]:
    """As generalisation, and the Sa-method's skills (a frame of ``skill_rates``) counted against the rule."""
    word, why = verdict_generalisation(numbers, pairs)
    sa = skills[skills["method"] == pairs[0][0]]
    used = sorted(c for c in sa.columns if c not in ("method", "cell") and sa[c].mean() >= SKILL_SHARE)
    why += (
        f"; {pairs[0][0]} uses {len(used)} skill{'' if len(used) == 1 else 's'} in at least "
        f"{SKILL_SHARE:.0%} of its episodes ({', '.join(used) or 'none'}; the rule asks for {SKILLS_NEEDED})"
    )
    if word == "reproduced" and len(used) < SKILLS_NEEDED:
        word = "partly"
    return word, why


VERDICTS = {"generalisation": verdict_generalisation, "one-skill": verdict_one_skill, "small-k": verdict_small_k}


def skill_rates(frame: pd.DataFrame) -> pd.DataFrame:
    """Per method and feature cell (a frame of episodes): the fraction of episodes of each skill."""
    features = [c for c in frame.columns if c.startswith("feature.")]
    cells = frame[features].astype(str).agg(", ".join, axis=1) if features else frame["task_id"].astype(str)
    counts = frame.assign(cell=cells).groupby(["method", "cell"])["skill"].value_counts(normalize=True)
    return counts.unstack("skill", fill_value=0.0).reset_index()


VERDICT_RULES = {
    "generalisation": "reproduced when every Sa-method is ahead of its base on moderate and extreme and "
    "significantly on extreme; partly when it is significantly ahead on one test split; "
    "otherwise not reproduced",
    "one-skill": "reproduced when no Sa-method is significantly behind its base on any split; the "
    "detectable difference says how large a loss these seeds could have shown",
    "small-k": "reproduced when SaTESAC is ahead of CCM at the smallest K on every split (significantly on "
    "one), and CCM's score falls significantly on some split from the largest K to the smallest "
    "while SaTESAC's does not; partly when one of the two holds",
    "skills": "as generalisation on the success rate, and SaCCM uses at least two skills in 10% of its "
    "episodes or more",
}


def rule_text(claim: str) -> str:
    """The line under a verdict that states its rule."""
    return (
        f'Rule: {VERDICT_RULES[claim]} (significance: Welch\'s p < {SIGNIFICANT}; "not run" while a '
        f"compared method has fewer than {MIN_SEEDS} evaluated seeds)."
    )
