"""SAC learning parity with Stable-Baselines3 at one update per env step, side by side.

Both train plain HalfCheetah-v5 (sami-ray through the ``mujoco`` family with no features: one task) at
SB3's own settings: MLP 256x256, batch 256, Adam 3e-4, tau 0.005, gamma 0.99, one update per env step
after 1000 random steps, automatic entropy coefficient from 1.0, one torch thread. Each seed runs
SB3, then sami-ray at every ``--bounds`` value of ``runtime.max_policy_lag`` (0 = none), one run at a
time, so that the systems share the machine's load alike. The score of a run is its final policy's
mean return over ``--eval-episodes`` deterministic episodes.

``--sb3-whole-episodes`` adds, per seed, SB3 with a replay that serves a transition only once its
episode has ended, as sami-ray's replay does (workers send whole trajectories): the same learner with
sami-ray's data delay, which tells that delay's effect apart from the acting policy's lag.

Every finished run is appended to ``<out>.json`` at once; a second call with the same ``--out`` skips
the runs found there (a sitting that stops loses only the run in progress). ``<out>.md`` is rewritten
after each run: per system mean +- std, worst seed, Welch's p against SB3, wall time, lag.

    pip install -e ".[bench]"          # stable-baselines3
    python -m tools.bench.bench_sac_parity --steps 100000 --seeds 0 1 2 3 4 --bounds 0 16
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ENV_ID = "HalfCheetah-v5"
LEARNING_STARTS = 1000
ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = ROOT / "results" / "bench" / "sac_parity"


def sami_overrides(steps: int, seed: int, bound: int, eval_episodes: int, root: Path) -> list[str]:
    """sami-ray's config at SB3's settings (its replay keeps every trajectory, as SB3's 1M buffer does)."""
    return [
        "env.family=mujoco",
        f"env.id={ENV_ID}",
        "env.eval_splits=[train]",
        "algo.method=sac",
        f"algo.seed={seed}",
        f"algo.total_env_steps={steps}",
        f"algo.learning_starts={LEARNING_STARTS}",
        "algo.train_every=1",
        "algo.gradient_steps=1",
        "sac.hidden=[256,256]",
        "sac.lr=0.0003",
        "sac.tau=0.005",
        "sac.gamma=0.99",
        "sac.init_alpha=1.0",
        "replay.batch_trajectories=256",
        "replay.window=1",
        "replay.burn_in=0",
        f"replay.capacity_per_task={steps // 1000 + 2}",
        "runtime.num_workers=1",
        "runtime.envs_per_worker=1",
        "runtime.learner_threads=1",
        f"runtime.max_policy_lag={bound}",
        f"eval.episodes={eval_episodes}",
        "log.progress=false",
        f"log.root={root}",
        f"log.name=sac-s{seed}-lag{bound}",
    ]


def run_sami(steps: int, seed: int, bound: int, eval_episodes: int, work: Path) -> dict:
    args = [sys.executable, "-m", "sami_ray.cli", "train", "--json", "--set", "runtime.num_cpus=2"]
    args += [a for item in sami_overrides(steps, seed, bound, eval_episodes, work) for a in ("--set", item)]
    t0 = time.monotonic()
    done = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"})
    if done.returncode != 0:
        raise RuntimeError(f"sami-ray run (seed {seed}, bound {bound}) failed: {done.stderr[-2000:]}")
    summary = json.loads(done.stdout)
    shutil.rmtree(summary["run_dir"], ignore_errors=True)  # checkpoints and replay: not results
    return {
        "system": f"sami-ray lag<={bound}" if bound else "sami-ray",
        "seed": seed,
        "bound": bound,
        "score": summary["eval"]["train"]["mean"],
        "wall_s": time.monotonic() - t0,
        "policy_lag": summary["policy_lag"],
        "updates": summary["counters"]["updates"],
    }


SB3_CHILD = """
import json, sys, time
import gymnasium as gym, torch
from stable_baselines3 import SAC, __version__
from stable_baselines3.common.evaluation import evaluate_policy
steps, seed, episodes, whole_episodes = map(int, sys.argv[1:5])
replay = None
if whole_episodes:  # plain SB3 runs exactly as shipped
    from tools.bench.sb3_replay import WholeEpisodeReplay as replay
torch.set_num_threads(1)
t0 = time.monotonic()
model = SAC("MlpPolicy", gym.make("{env}"), learning_rate=3e-4, buffer_size=1_000_000, learning_starts={starts},
            batch_size=256, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1, ent_coef="auto",
            policy_kwargs={{"net_arch": [256, 256]}}, device="cpu", seed=seed, verbose=0,
            replay_buffer_class=replay)
model.learn(total_timesteps=steps, progress_bar=False)
mean, _ = evaluate_policy(model, gym.make("{env}"), n_eval_episodes=episodes, deterministic=True)
print(json.dumps({{"score": float(mean), "wall_s": time.monotonic() - t0, "updates": int(model._n_updates),
                  "version": __version__}}))
"""


WHOLE_EPISODES = " whole-episode replay"  # the suffix of SB3's system name with sami-ray's data delay


def is_baseline(system: str) -> bool:
    """Plain SB3: what every other system is compared with."""
    return system.startswith("sb3") and not system.endswith(WHOLE_EPISODES)


def run_sb3(steps: int, seed: int, eval_episodes: int, whole_episodes: bool = False) -> dict:
    code = SB3_CHILD.format(env=ENV_ID, starts=LEARNING_STARTS)
    done = subprocess.run(
        [sys.executable, "-c", code, str(steps), str(seed), str(eval_episodes), str(int(whole_episodes))],
        capture_output=True,
        cwd=ROOT,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    if done.returncode != 0:
        raise RuntimeError(f"SB3 run (seed {seed}) failed: {done.stderr[-2000:]}")
    row = json.loads(done.stdout.strip().splitlines()[-1])
    system = f"sb3 {row.pop('version')}{WHOLE_EPISODES if whole_episodes else ''}"
    return {"system": system, "seed": seed, "bound": None, **row}


def summarise(rows: list[dict]) -> list[dict]:
    """Per system: mean +- std of the scores, the worst seed, Welch's p against SB3, the wall time."""
    from sami_ray.eval.stats import mean_std, welch

    systems = sorted({r["system"] for r in rows}, key=lambda s: (not is_baseline(s), not s.startswith("sb3"), s))
    sb3 = [r["score"] for r in rows if is_baseline(r["system"])]
    table = []
    for system in systems:
        mine = [r for r in rows if r["system"] == system]
        scores = [r["score"] for r in mine]
        ms = mean_std(scores)
        p = welch(scores, sb3).p if len(scores) > 1 and len(sb3) > 1 and not is_baseline(system) else None
        lags = [r["policy_lag"]["max"] for r in mine if r.get("policy_lag")]
        table.append(
            {
                "system": system,
                "seeds": len(mine),
                "mean": ms.mean,
                "std": ms.std,
                "worst": min(scores),
                "welch_p_vs_sb3": p,
                "wall_s_mean": sum(r["wall_s"] for r in mine) / len(mine),
                "max_policy_lag": max(lags) if lags else None,
            }
        )
    return table


def _target(row: dict, sb3_mean: float) -> str:
    worse = row["mean"] < sb3_mean and row["welch_p_vs_sb3"] is not None and row["welch_p_vs_sb3"] < 0.05
    if worse:
        return "missed: worse at p < 0.05"
    if row["worst"] < sb3_mean / 2:
        return f"missed: a seed below {sb3_mean / 2:.0f}"
    return "met"


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def write_markdown(path: Path, rows: list[dict], steps: int) -> None:
    table = summarise(rows)
    sb3 = next((t["mean"] for t in table if is_baseline(t["system"])), None)
    lines = [
        f"# SAC parity with Stable-Baselines3: HalfCheetah-v5, {steps:,} env steps, one update per step",
        "",
        "Score: the final policy's mean return over deterministic episodes. p: Welch's t-test against SB3.",
        "",
        "Target: not worse than SB3 at p < 0.05 (lower mean with p < 0.05 fails), and no seed below half of",
        "SB3's mean.",
        "",
        "| system | seeds | mean +- std | worst seed | p vs SB3 | target | wall (min) | max lag per step |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in table:
        p = "" if t["welch_p_vs_sb3"] is None else f"{t['welch_p_vs_sb3']:.3f}"
        low = "" if sb3 is None or is_baseline(t["system"]) else _target(t, sb3)
        lag = "" if t["max_policy_lag"] is None else str(t["max_policy_lag"])
        spread = f"{t['mean']:.0f} +- {t['std']:.0f}" if t["seeds"] > 1 else f"{t['mean']:.0f} (one seed)"
        lines.append(
            f"| {t['system']} | {t['seeds']} | {spread} | {t['worst']:.0f} | {p} | {low} "
            f"| {t['wall_s_mean'] / 60:.1f} | {lag} |"
        )
    lines += ["", "Runs (in the order they ran):", ""]
    lines += [f"- {r['system']}, seed {r['seed']}: {r['score']:.0f} ({r['wall_s'] / 60:.1f} min)" for r in rows]
    _write_atomic(path, "\n".join(lines) + "\n")


def plan(seeds: list[int], bounds: list[int], whole_episodes: bool = False) -> list[tuple[str, int, int | None]]:
    """Interleaved: each seed's SB3 run (and SB3 with whole-episode replay), then its sami-ray runs,
    before the next seed."""
    sb3 = ["sb3", "sb3-whole-episodes"] if whole_episodes else ["sb3"]
    return [item for seed in seeds for item in [(k, seed, None) for k in sb3] + [("sami", seed, b) for b in bounds]]


def run_key(row: dict) -> tuple[str, int, int | None]:
    """A finished run's place in the plan."""
    if row["system"].startswith("sb3"):
        return ("sb3" if is_baseline(row["system"]) else "sb3-whole-episodes", row["seed"], None)
    return ("sami", row["seed"], row["bound"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--bounds", type=int, nargs="+", default=[0, 16], help="runtime.max_policy_lag values")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument(
        "--sb3-whole-episodes", action="store_true", help="also SB3 with a replay of ended episodes only, per seed"
    )
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="writes OUT.json and OUT.md")
    args = p.parse_args(argv)
    out_json, out_md = args.out.with_suffix(".json"), args.out.with_suffix(".md")
    saved = json.loads(out_json.read_text()) if out_json.is_file() else {"steps": args.steps, "runs": []}
    if saved["steps"] != args.steps:
        raise SystemExit(f"--steps {args.steps}: {out_json} holds runs of {saved['steps']} steps; use another --out")
    done = {run_key(r) for r in saved["runs"]}
    work = Path(tempfile.mkdtemp(prefix="sac-parity-"))
    for kind, seed, bound in plan(args.seeds, args.bounds, args.sb3_whole_episodes):
        if (kind, seed, bound) in done:
            continue
        print(f"{kind} seed {seed}{'' if bound is None else f' bound {bound}'} ...", flush=True)
        row = (
            run_sami(args.steps, seed, bound, args.eval_episodes, work)
            if kind == "sami"
            else run_sb3(args.steps, seed, args.eval_episodes, whole_episodes=kind == "sb3-whole-episodes")
        )
        saved["runs"].append(row)
        _write_atomic(out_json, json.dumps(saved, indent=1))
        write_markdown(out_md, saved["runs"], args.steps)
        print(f"  score {row['score']:.0f}, {row['wall_s'] / 60:.1f} min", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
