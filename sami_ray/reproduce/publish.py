"""The output folder of a reproduction, rewritten after each finished run: report.md (with the gap's
trend and the claim's verdict), index.parquet, configs/, verdict.json and, for the skills claim,
skill_rates.csv."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from sami_ray.reproduce.children import cli, run_child
from sami_ray.reproduce.claims import BOOTSTRAP, CLAIMS, ROOT, TREND_STEPS, source_sweep
from sami_ray.reproduce.sitting import Reproduction
from sami_ray.reproduce.verdicts import VERDICTS, rule_text, skill_rates, too_few_seeds, verdict_skills

if TYPE_CHECKING:
    import pandas as pd


def episodes_text(rep: Reproduction) -> str:
    final, trend = CLAIMS[rep.claim].evaluation_episodes(rep.budget)
    steps = TREND_STEPS.get(rep.budget, ())
    at = f" at the final checkpoint, {trend} at {', '.join(f'{s:,}' for s in steps)} env steps" if steps else ""
    return f"{final} deterministic episodes per task{at}"


def publish(rep: Reproduction, total: int) -> str:
    """report.md, index.parquet and configs/ for the runs evaluated so far; returns the verdict."""
    runs = sorted(rep.keep(run) for run in rep.evaluated)
    run_child(cli(*report_args(rep, runs, total)), check=True)
    if TREND_STEPS.get(rep.budget):
        publish_trend(rep, runs)
    index_frame(runs).to_parquet(rep.out / "index.parquet", index=False)
    for run in runs:
        shutil.copy(run / "config.yaml", rep.out / "configs" / f"{run.name}.yaml")
    word, why = verdict(rep, runs)
    append_verdict(rep, word, why, len(runs), total)
    return word


def report_args(rep: Reproduction, runs: list[Path], total: int) -> list[str]:
    """``sami-ray report``'s arguments over the kept runs, with the claim, paper and budget as its note."""
    claim = CLAIMS[rep.claim]
    note = (
        f"**Claim.** {claim.statement}\n\n**Paper.** {claim.paper}\n\n**Budget.** `{rep.budget}`: "
        f"`{source_sweep(rep.claim, rep.budget).relative_to(ROOT)}` ({len(runs)} of {total} runs finished and evaluated, "
        f"{episodes_text(rep)})."
    )
    args = ["report", *map(str, runs), "--out", str(rep.out), "--note", note, "--bootstrap", str(BOOTSTRAP[rep.budget])]
    args += ["--no-embeddings"] if rep.budget == "smoke" else []  # UMAP's compile would be most of it
    args += ["--group-by", claim.group_by] if claim.group_by else []
    args += [a for split, gap in claim.paper_gaps.items() for a in ("--paper-gap", f"{split}={gap:g}")]
    return args + [a for sa, base in claim.pairs for a in ("--pair", f"{sa}:{base}")]


def publish_trend(rep: Reproduction, runs: list[Path]) -> None:
    """trend.json, trend.png and the report's headline section: the gap at every evaluated budget."""
    from sami_ray.eval import collect, plots, store, trend

    claim = CLAIMS[rep.claim]
    rows = trend.trend(trend.run_scores(collect.find_runs(runs, claim.group_by)), claim.pairs, BOOTSTRAP[rep.budget])
    (rep.out / "trend.json").write_text(store.dumps(rows))
    if not rows:
        return
    # the large budget's checkpoints double from 100k to 1.6M: even steps on a log axis
    figure = plots.gap_trend(rows, rep.out / "trend.png", log_steps=rep.budget == "large")
    report = rep.out / "report.md"
    head, sep, body = report.read_text().partition("\n## ")  # before the first family's section
    section = "\n".join(trend.trend_markdown(rows, figure.name))
    report.write_text(head + "\n" + section + sep + body)


def index_frame(runs: list[Path]) -> pd.DataFrame:
    """One row per run: its method, family, seed, K, counters and zero-shot scores per split."""
    import pandas as pd

    from sami_ray.config import load_config
    from sami_ray.eval.store import latest_eval_dir, loads
    from sami_ray.rundir import read_summary

    rows = []
    for run in runs:
        cfg = load_config(run / "config.yaml")
        summary = read_summary(run)
        per_split = loads((latest_eval_dir(run) / "per_split.json").read_text())
        row = {
            "run": run.name,
            "method": cfg.algo.method,
            "family": cfg.env.family,
            "seed": cfg.algo.seed,
            "k": cfg.contrast.k,
            "env_steps": summary["counters"]["env_steps"],
            "updates": summary["counters"]["updates"],
            # the code its last sitting trained on (older runs' summaries name none)
            "commit": summary.get("code", {}).get("commit"),
        }
        row.update({f"eval_{s}": v["mean"] for s, v in per_split.items()})
        row.update({f"success_{s}": v["success_rate"] for s, v in per_split.items() if "success_rate" in v})
        rows.append(row)
    return pd.DataFrame(rows)


def verdict(rep: Reproduction, runs: list[Path]) -> tuple[str, str]:
    """The claim's verdict over the report's results.json (and, for skills, the runs' episodes)."""
    from sami_ray.eval.stats import variant_pairs
    from sami_ray.eval.store import loads

    claim = CLAIMS[rep.claim]
    numbers = loads((rep.out / "results.json").read_text()).get(claim.family)
    if numbers is None:
        return "not run", f"no {claim.family} run was evaluated"
    pairs = variant_pairs(numbers["table"], claim.pairs)
    thin = too_few_seeds(numbers, pairs)
    if thin:
        return "not run", thin
    if rep.claim != "skills":
        return VERDICTS[rep.claim](numbers, pairs)
    from sami_ray.eval import collect

    episodes, _ = collect.episodes_frame(collect.find_runs(runs))
    rates = skill_rates(episodes)
    rates.to_csv(rep.out / "skill_rates.csv", index=False)
    return verdict_skills(numbers, pairs, rates)


def append_verdict(rep: Reproduction, word: str, why: str, done: int, total: int) -> None:
    """The verdict's section at the end of report.md, and verdict.json."""
    report = rep.out / "report.md"
    state = "" if done == total else f" (partial: {done} of {total} runs)"
    lines = ["", f"## Verdict{state}: {word}", "", why + ".", "", rule_text(rep.claim), ""]
    report.write_text(report.read_text() + "\n".join(lines))
    (rep.out / "verdict.json").write_text(
        json.dumps(
            {"claim": rep.claim, "budget": rep.budget, "verdict": word, "why": why, "runs": done, "of": total}, indent=1
        )
    )
