"""The ratios and tables of tools/bench/bench_throughput.py: rows against each other and against the targets.

Rows are merged into ``results/bench/throughput.json`` (a re-measured row replaces the row of the same
system, schedule, method, envs, threads and precision; the others stay, unless they were measured on
another machine: no ratio may be formed across machines, so those are dropped), then every ratio is
recomputed and ``throughput.md`` rewritten.
"""

from __future__ import annotations

import json
from pathlib import Path

from sami_ray.config import PRECISIONS
from tools.common import machine_line, markdown_table, write_results

# What the reference code reached on 2 such cores (updates/s, env steps/s), and our targets.
PAPER_MANIPULATION = {"satesac": (0.32, 10.0), "tesac": (0.78, 23.0)}
TARGETS = [  # (name, numerator row, denominator row, field, target ratio)
    ("sami-ray-sac / sb3-sac, utd1", ("sami-ray-sac", "utd1"), ("sb3-sac", "utd1"), "env_steps_per_s", 1.15),
    (
        "sami-ray-sac / sb3-sac, reference",
        ("sami-ray-sac", "reference"),
        ("sb3-sac", "reference"),
        "env_steps_per_s",
        1.4,
    ),
    ("sami-ray-sac / rllib-sac, utd1", ("sami-ray-sac", "utd1"), ("rllib-sac", "utd1"), "env_steps_per_s", 3.0),
    (
        "sami-ray-sac / rllib-sac, reference",
        ("sami-ray-sac", "reference"),
        ("rllib-sac", "reference"),
        "env_steps_per_s",
        3.0,
    ),
    (
        "learner-actor / bare-update, sac",
        ("learner-actor", "-", "sac"),
        ("bare-update", "-", "sac"),
        "updates_per_s",
        0.9,
    ),
    # 4 envs is the default worker, so it is held to more than the wider ones
    (
        "rollout-worker (4 envs) / bare-env",
        ("rollout-worker", "-", "satesac", 4),
        ("bare-env", "-"),
        "env_steps_per_s",
        0.6,
    ),
    (
        "rollout-worker (8 envs) / bare-env",
        ("rollout-worker", "-", "satesac", 8),
        ("bare-env", "-"),
        "env_steps_per_s",
        0.5,
    ),
    (
        "rollout-worker (16 envs) / bare-env",
        ("rollout-worker", "-", "satesac", 16),
        ("bare-env", "-"),
        "env_steps_per_s",
        0.5,
    ),
    *[
        (
            f"evaluation (16 wide) / bare-vector-env (16 envs), {family}",
            ("evaluation", family, "satesac", 16),
            ("bare-vector-env", family, "", 16),
            "env_steps_per_s",
            0.5,
        )
        for family in ("HalfCheetah", "Hopper")
    ],
]


def _threads(r: dict):
    return r.get("threads", r.get("learner_threads", ""))


def _precision(r: dict) -> str:
    return r.get("precision", "fp32")


def _key(r: dict) -> tuple:
    return (r["system"], r["schedule"], r.get("method", ""), r.get("envs", ""), _threads(r), _precision(r))


def _find(rows: list[dict], key: tuple, field: str | None = None, precision: str = "fp32") -> dict | None:
    """The row of ``precision`` matching ``key`` (a prefix of ``_key`` without the precision); of several
    (thread counts), the fastest in ``field``."""
    found = [r for r in rows if _key(r)[: len(key)] == key and _precision(r) == precision]
    if field is not None:
        found = [r for r in found if r.get(field)] or found
        found.sort(key=lambda r: -(r.get(field) or 0))
    return found[0] if found else None


def add_ratios(rows: list[dict]) -> None:
    """Ratio fields vs each peer (same schedule), vs the machine limits, vs the reference code."""
    for r in rows:
        if r["system"].startswith("sami-ray-") and r["schedule"] in ("utd1", "reference"):
            for peer in ("sb3-sac", "rllib-sac"):
                p = _find(rows, (peer, r["schedule"]), "env_steps_per_s")
                if p and p["env_steps_per_s"]:
                    r[f"ratio_vs_{peer.replace('-', '_')}"] = round(r["env_steps_per_s"] / p["env_steps_per_s"], 3)
        if r["system"].endswith("-bounded"):  # what runtime.max_policy_lag costs, beside the unbounded row
            p = _find(rows, (r["system"].removesuffix("-bounded"), r["schedule"]), "env_steps_per_s")
            if p and p["env_steps_per_s"]:
                r["ratio_vs_unbounded"] = round(r["env_steps_per_s"] / p["env_steps_per_s"], 3)
        if r["system"] == "learner-actor":
            p = _find(
                rows, ("bare-update", r["schedule"], r.get("method", ""), "", _threads(r)), precision=_precision(r)
            )
            if p and p["updates_per_s"]:
                r["ratio_vs_bare_update"] = round(r["updates_per_s"] / p["updates_per_s"], 3)
        if r["system"] == "rollout-worker":
            p = _find(rows, ("bare-env", "-"))
            if p:
                r["ratio_vs_bare_env"] = round(r["env_steps_per_s"] / p["env_steps_per_s"], 3)
        method = r.get("method") or r["system"].removeprefix("sami-ray-")
        if r["schedule"] == "reference-manipulation" and method in PAPER_MANIPULATION:
            upd, env = PAPER_MANIPULATION[method]
            r["ratio_vs_paper_updates"] = round(r["updates_per_s"] / upd, 3)
            if r["env_steps_per_s"] is not None:
                r["ratio_vs_paper_env_steps"] = round(r["env_steps_per_s"] / env, 3)


def target_table(rows: list[dict]) -> list[str]:
    lines = ["| comparison | ratio | target | passed |", "|---|---:|---:|---|"]

    def line(name, num, den, field, target):
        if num is None or den is None or not num.get(field) or not den.get(field):
            lines.append(f"| {name} | not measured | >= {target:g} | |")
            return
        ratio = num[field] / den[field]
        th = f" ({_threads(num)} thread{'s' if _threads(num) != 1 else ''})" if _threads(num) != "" else ""
        lines.append(f"| {name}{th} | {ratio:.2f} | >= {target:g} | {'yes' if ratio >= target else 'NO'} |")

    for name, num, den, field, target in TARGETS:
        line(name, _find(rows, num, field), _find(rows, den, field), field, target)
    for precision in PRECISIONS:
        tag = "" if precision == "fp32" else f", learner in {precision}"
        for method, (upd, env) in PAPER_MANIPULATION.items():
            for field, ref in (("updates_per_s", upd), ("env_steps_per_s", env)):
                r = _find(rows, (f"sami-ray-{method}", "reference-manipulation"), field, precision)
                label = "updates/s" if field == "updates_per_s" else "env steps/s"
                line(
                    f"sami-ray-{method} / reference code ({ref:g} {label}), reference-manipulation{tag}",
                    r,
                    {field: ref},
                    field,
                    2.0,
                )
            b = _find(rows, ("bare-update", "reference-manipulation", method), "updates_per_s", precision)
            line(
                f"bare-update {method} / reference code ({upd:g} updates/s), manipulation batch{tag}",
                b,
                {"updates_per_s": upd},
                "updates_per_s",
                2.0,
            )
    return lines


def bound_lines(rows: list[dict]) -> list[str]:
    """The cost of ``runtime.max_policy_lag``: each bounded row against the unbounded one beside it."""
    lines = []
    for r in rows:
        if "ratio_vs_unbounded" in r:
            lag = r.get("policy_lag") or {}
            lines.append(
                f"- {r['system']}, {r['schedule']} (runtime.max_policy_lag {r['max_policy_lag']}): "
                f"{r['ratio_vs_unbounded']:.2f} of the unbounded env steps/s; policy lag per env step "
                f"mean {lag.get('mean', 'n/a')}, max {lag.get('max', 'n/a')} updates"
            )
    return ["", "## What bounding the policy lag costs", "", *lines] if lines else []


INTRO = (
    "Generated by `tools/bench/bench_throughput.py` on one machine, the one in the heading. Rows can come "
    "from several invocations on it (the file keeps rows it did not re-measure, and drops every row "
    "of another machine when it measures a new one); every ratio below is between rows measured side by "
    "side in one invocation (sb3-sac and sami-ray-sac interleaved sb3, ours, ours, sb3; bare-update and "
    "learner-actor interleaved), or against the reference code's published rates. Thread counts are "
    "those of the learners (ours and the peers'); where several were measured the table takes the "
    "faster row."
)


def _fmt(v) -> str:
    return "" if v is None else (f"{v:,.1f}" if v >= 10 else f"{v:.3g}")


def same_machine(a: dict, b: dict) -> bool:
    """Rates of two rows can be compared: the same CPU model, core count and GPU."""
    return all(a["machine"].get(k) == b["machine"].get(k) for k in ("cpu", "cores", "gpu"))


def merge(old: list[dict], rows: list[dict]) -> list[dict]:
    """``old`` rows not re-measured and measured on the machine of ``rows``, then ``rows``."""
    fresh = {_key(r) for r in rows}
    return [r for r in old if _key(r) not in fresh and (not rows or same_machine(r, rows[-1]))] + rows


def write(rows: list[dict], out: Path) -> None:
    merged = merge(json.loads(out.read_text()) if out.exists() else [], rows)
    if not merged:  # nothing measured yet (a phase with none of its systems asked for)
        return
    add_ratios(merged)
    m = merged[-1]["machine"]
    table = markdown_table(
        [
            "system",
            "schedule",
            "method",
            "envs",
            "env steps/s",
            "updates/s",
            "threads",
            "precision",
            "load (1 min)",
            "date",
        ],
        "lllrrrrlrl",
        [
            [
                r["system"],
                r["schedule"],
                r.get("method", ""),
                r.get("envs", ""),
                _fmt(r["env_steps_per_s"]),
                _fmt(r["updates_per_s"]),
                _threads(r),
                _precision(r),
                r.get("loadavg1", ""),
                r["date"],
            ]
            for r in merged
        ],
    )
    lines = (
        [f"# Throughput ({machine_line(m)}, torch {m['torch']})", "", INTRO, "", "## Ratios against the targets", ""]
        + target_table(merged)
        + bound_lines(merged)
        + ["", "## Rows", ""]
        + table
        + ["", "Notes per row are in `throughput.json`."]
    )
    write_results(out, merged, lines)
