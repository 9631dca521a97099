"""SaTESAC against TESAC over whole runs: the learner's rate as the replay fills.

    python -m tools.bench.bench_learner_run                  # both methods, 100k env steps each (~15 min, 2 cores)
    python -m tools.bench.bench_learner_run --steps 40000    # shorter runs

Runs the small budget's trial (``configs/reproduction/generalisation-small.yaml``: the Crippled
HalfCheetah ``-cpu`` preset, 16 updates every 128 env steps, one learner thread) for TESAC and then
SaTESAC, one at a time, same seed, on the local Ray runtime, as ``sami-ray train`` runs it. From each
run's TensorBoard log, in ten bins of env steps: updates per second of wall time (``perf/updates``
against each event's wall time), the share of the learner's reports that carried a contrastive loss
(SaTESAC skips the term while no task holds two trajectories), and the replay's size. Writes
``results/bench/learner_run.json`` and ``.md`` with SaTESAC/TESAC per bin and over the whole run.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import yaml

from sami_ray import metrics as M
from sami_ray.config import load_config
from sami_ray.runtime.driver import run
from tools.common import RESULTS, ROOT, machine, machine_line, markdown_table, today, write_results

SMALL = ROOT / "configs" / "reproduction" / "generalisation-small.yaml"
BINS = 10


def small_budget_config(method: str, steps: int, root: Path):
    exp = yaml.safe_load(SMALL.read_text())
    (preset,) = exp["grid"]["preset"]
    fixed = {
        **exp["set"],
        "algo.total_env_steps": steps,
        "algo.method": method,
        "algo.seed": 100,
        "log.root": str(root),
        "log.name": method,
        "log.progress": False,
        "env.eval_splits": [],
    }
    return load_config(None, [f"{k}={json.dumps(v)}" for k, v in fixed.items()], preset=preset)


def _scalars(tb: Path, tag: str) -> list:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tb), size_guidance={"scalars": 0})
    events.Reload()
    return events.Scalars(tag) if tag in events.Tags()["scalars"] else []


def bins(run_dir: Path, steps: int) -> list[dict]:
    """Per bin of env steps: updates/s of wall time, the contrastive share of learner reports, replay size."""
    tb = run_dir / "tb"
    updates, critic, contrast = (
        _scalars(tb, t) for t in (M.UPDATES, M.LOSS.format(name="critic"), M.LOSS.format(name="contrastive"))
    )
    replay = _scalars(tb, M.REPLAY_SIZE)
    out = []
    for b in range(BINS):
        low, high = b * steps / BINS, (b + 1) * steps / BINS
        inside = [e for e in updates if low <= e.step < high]
        rate = None
        if len(inside) >= 2 and inside[-1].wall_time > inside[0].wall_time:
            rate = (inside[-1].value - inside[0].value) / (inside[-1].wall_time - inside[0].wall_time)
        reports = sum(low <= e.step < high for e in critic)
        with_contrast = sum(low <= e.step < high for e in contrast)
        sizes = [e.value for e in replay if low <= e.step < high]
        out.append(
            {
                "from_env_steps": int(low),
                "to_env_steps": int(high),
                "updates_per_s": rate,
                "learner_reports": reports,
                "contrastive_share": with_contrast / reports if reports else None,
                "replay_trajectories": sizes[-1] if sizes else None,
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=100_000, help="env steps per run (default 100000, the small budget)")
    p.add_argument("--out", type=Path, default=RESULTS / "learner_run.json")
    args = p.parse_args(argv)
    if args.steps < 10_000:
        p.error(f"--steps={args.steps}: allowed >= 10000 (learning starts at 5000 env steps)")
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for method in ("tesac", "satesac"):
            summary = run(small_budget_config(method, args.steps, Path(tmp)), eval_episodes=0)
            runs[method] = {
                "summary_rates": summary["rates"],
                "steady": summary.get("steady"),
                "wall_s": summary.get("wall_s"),
                "bins": bins(Path(tmp) / method, args.steps),
            }
            print(json.dumps({method: runs[method]["steady"]}), flush=True)
    rows = []
    for tesac, satesac in zip(runs["tesac"]["bins"], runs["satesac"]["bins"]):
        ratio = (
            satesac["updates_per_s"] / tesac["updates_per_s"]
            if satesac["updates_per_s"] and tesac["updates_per_s"]
            else None
        )
        rows.append(
            [
                f"{tesac['from_env_steps']:,}-{tesac['to_env_steps']:,}",
                _fmt(tesac["updates_per_s"]),
                _fmt(satesac["updates_per_s"]),
                _fmt(ratio, 3),
                _fmt(satesac["contrastive_share"], 2),
                _fmt(satesac["replay_trajectories"], 0),
            ]
        )
    steady = {m: (runs[m]["steady"] or {}).get("updates_per_s") for m in runs}
    whole = steady["satesac"] / steady["tesac"] if steady["satesac"] and steady["tesac"] else None
    m = machine()
    lines = [
        f"# SaTESAC against TESAC over whole runs ({machine_line(m)}, torch {m['torch']}, {today()})",
        "",
        f"`python -m tools.bench.bench_learner_run --steps {args.steps}`: the small budget's trial config "
        "(Crippled HalfCheetah, `-cpu` preset, 16 updates every 128 env steps, one learner thread), TESAC "
        "then SaTESAC, seed 100, one at a time on the local Ray runtime. Updates per second of wall time "
        "per bin of env steps, from each run's TensorBoard log.",
        "",
        f"Steady state over the whole run: TESAC {_fmt(steady['tesac'])}, SaTESAC {_fmt(steady['satesac'])} "
        f"updates/s, ratio **{_fmt(whole, 3)}**.",
        "",
    ] + markdown_table(
        [
            "env steps",
            "TESAC updates/s",
            "SaTESAC updates/s",
            "SaTESAC / TESAC",
            "SaTESAC reports with NCE",
            "replay trajectories",
        ],
        "lrrrrr",
        rows,
    )
    write_results(args.out, {"machine": m, "date": today(), "steps": args.steps, "runs": runs, "ratio": whole}, lines)
    print(f"wrote {args.out} and {args.out.with_suffix('.md')}")
    return 0


def _fmt(v, digits: int = 1) -> str:
    return "" if v is None else f"{v:,.{digits}f}"


if __name__ == "__main__":
    raise SystemExit(main())
