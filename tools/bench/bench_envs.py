"""Steps/s of every task env (sami/<Family>-v0) against its bare gymnasium env, in one run.

Both stacks are built with gym.make (OrderEnforcing + TimeLimit at the family's episode length) and
driven by the same pre-drawn uniform random actions, resetting with the same seeds on episode end. To
be fair on a shared, noisy machine they are timed in alternating chunks, by this process's CPU time
(time.process_time: time spent descheduled while other jobs run does not count; everything here is
single-threaded). Each rate is the best chunk (the least-disturbed measurement). The overhead is paired:
chunk c of every system covers the same step indices (same actions, same states for bare and task),
so overhead_pct = 100 * (1 - median_c(bare_time_c / task_time_c)), which cancels slow load drifts.

- ``task_steps_per_s`` / ``overhead_pct``: the task env on a one-task split at the features' default
  values, so the physics, the trajectories and the resets equal the bare env's and the difference is
  the wrapper's cost alone (it still applies the features from pristine at every reset):
  overhead_pct as above.
- ``train_steps_per_s``: the task env on its train split (other masses, crippled joints, ...). That rate
  also moves with the physics (contacts, how often a walker falls and resets), so it is no overhead.

    python -m tools.bench.bench_envs [--steps 5000] [--chunks 5] [--families HalfCheetah,Fetch]

Writes results/bench/envs.json (list of rows) and results/bench/envs.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import sami_ray.tasks as T
from sami_ray.tasks.registry import env_id
from tools.common import RESULTS, machine, machine_line, markdown_table, write_results


def bare_env(fam) -> gym.Env:
    if fam.base_env_id.startswith("Fetch"):
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    return gym.make(
        fam.base_env_id, max_episode_steps=fam.max_episode_steps, disable_env_checker=True, **fam.env_kwargs
    )


class Runner:
    """Steps an env through a fixed action sequence, resetting with a fixed seed sequence."""

    def __init__(self, env: gym.Env, actions: np.ndarray, seed: int):
        self.env, self.actions, self.seed, self.i, self.episodes = env, actions, seed, 0, 0
        env.reset(seed=seed)

    def run(self, n: int) -> float:
        env, acts = self.env, self.actions
        step, reset = env.step, env.reset
        t0 = time.process_time()
        for k in range(self.i, self.i + n):
            _, _, term, trunc, _ = step(acts[k])
            if term or trunc:
                self.episodes += 1
                reset(seed=self.seed + self.episodes)
        self.i += n
        return time.process_time() - t0


def bench_family(name: str, steps: int, chunks: int, seed: int, default_file: Path) -> dict:
    fam = T.get_family(name)
    default_file.write_text(f"family: {name}\nsplits:\n  default:\n    tasks: [{{}}]\n")
    envs = {
        "bare": bare_env(fam),
        "task": gym.make(env_id(name), split="default", task_file=str(default_file)),
        "train": gym.make(env_id(name), split="train"),
    }
    rng = np.random.default_rng(seed)
    space = envs["task"].action_space
    actions = rng.uniform(space.low, space.high, size=(steps, space.shape[0])).astype(space.dtype)
    for env in envs.values():  # warm-up (caches, first-episode allocations), not timed
        Runner(env, actions, seed).run(min(200, steps))
    runners = {k: Runner(env, actions, seed) for k, env in envs.items()}
    per = steps // chunks
    times = {k: [] for k in envs}
    keys = list(envs)
    for c in range(chunks):
        for k in keys if c % 2 == 0 else keys[::-1]:
            times[k].append(runners[k].run(per))
    for env in envs.values():
        env.close()
    rate = {k: per / min(v) for k, v in times.items()}
    mean = {k: per * chunks / sum(v) for k, v in times.items()}
    paired = float(np.median(np.asarray(times["bare"]) / np.asarray(times["task"])))
    return {
        "system": "sami-ray",
        "env": env_id(name),
        "bare_env": fam.base_env_id,
        "steps": per * chunks,
        "bare_steps_per_s": round(rate["bare"], 1),
        "task_steps_per_s": round(rate["task"], 1),
        "overhead_pct": round(100.0 * (1.0 - paired), 2),
        "train_steps_per_s": round(rate["train"], 1),
        "bare_mean_steps_per_s": round(mean["bare"], 1),
        "task_mean_steps_per_s": round(mean["task"], 1),
        "train_mean_steps_per_s": round(mean["train"], 1),
    }


def report(rows: list[dict], args: argparse.Namespace) -> list[str]:
    m, date = rows[0]["machine"], rows[0]["date"]
    table = markdown_table(
        ["env", "bare env", "bare steps/s", "task steps/s", "overhead %", "train split steps/s"],
        "llllll",
        [
            [
                r["env"],
                r["bare_env"],
                f"{r['bare_steps_per_s']:.0f} ({r['bare_mean_steps_per_s']:.0f})",
                f"{r['task_steps_per_s']:.0f} ({r['task_mean_steps_per_s']:.0f})",
                f"{r['overhead_pct']:.1f}",
                f"{r['train_steps_per_s']:.0f} ({r['train_mean_steps_per_s']:.0f})",
            ]
            for r in rows
        ],
    )
    return [
        f"# Task env step rate vs bare gymnasium env ({date})",
        "",
        f"Machine: {machine_line(m)}; Python {m['python']}, gymnasium {m['gymnasium']}, mujoco {m['mujoco']}.",
        f"{args.steps} random-action steps per env and system (seed {args.seed}), timed in "
        f"{args.chunks} alternating chunks of process CPU time; rates are the best chunk, means in "
        f"brackets; overhead = 1 - median of the paired per-chunk time ratios.",
        "task = the task env at default feature values (same physics as bare: overhead is the "
        "wrapper's cost); train = the task env on its train split (physics differ: not an overhead).",
        "",
    ] + table


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--chunks", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--families", default=",".join(T.FAMILIES))
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)
    import mujoco

    info = {**machine(), "gymnasium": gym.__version__, "mujoco": mujoco.__version__}
    date = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    rows = []
    tmp = Path(tempfile.mkdtemp()) / "default.yaml"
    for name in args.families.split(","):
        row = bench_family(name, args.steps, args.chunks, args.seed, tmp)
        row.update(machine=info, date=date)
        rows.append(row)
        print(
            f"{row['env']:32s} bare {row['bare_steps_per_s']:9.1f}/s  task {row['task_steps_per_s']:9.1f}/s"
            f"  overhead {row['overhead_pct']:6.2f}%  train split {row['train_steps_per_s']:9.1f}/s",
            flush=True,
        )
    write_results(Path(args.out) / "envs.json", rows, report(rows, args))
    return rows


if __name__ == "__main__":
    main()
