"""Writes configs/suite/: a reference-scale and a CPU-sized config for every task family and method.

    configs/suite/<family>.yaml               reference hyper-parameters for the family
    configs/suite/<family>-cpu.yaml           the same, sized for a 2-core machine
    configs/suite/<family>-<method>.yaml      base: <family>.yaml + algo.method
    configs/suite/<family>-<method>-cpu.yaml  base: <family>-cpu.yaml + algo.method

Reference schedule (the reference code counts per task; our fields count over all tasks):
learning starts after 2000 steps per task, 16 gradient steps every 128 steps per task, 500k steps per
task. Run `python tools/make_suite_configs.py` after changing a task set.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import yaml

from sami_ray.config import METHODS
from sami_ray.tasks import FAMILIES, load_task_sets

ROOT = Path(__file__).resolve().parents[1]

OUT = ROOT / "configs" / "suite"
MANIPULATION = {"Fetch", "PandaPushOrPick"}
KEY_PROJECTION = {"Ant", "CrippledAnt"}  # the reference's "bilinear" keys are on in its Ant config


def reference(family: str, n_tasks: int, splits: list[str]) -> dict:
    env = {"family": family, "eval_splits": splits}  # the family's own splits (Crippled Hopper has no moderate)
    if family in MANIPULATION:
        return {
            "env": env,
            "algo": {"total_env_steps": 4_000_000, "learning_starts": 2000 * n_tasks,
                     "train_every": 512, "gradient_steps": 16},
            "contrast": {"k": 256, "weight_coef": 0.01, "window": 0},
            "replay": {"capacity_per_task": 1000, "batch_mode": "full", "batch_trajectories": 256},
            "runtime": {"num_workers": 4, "envs_per_worker": 4, "device": "auto"},
            "log": {"checkpoint_every": 100_000},
        }
    return {
        "env": env,
        "algo": {"total_env_steps": 500_000 * n_tasks, "learning_starts": 2000 * n_tasks,
                 "train_every": 128 * n_tasks, "gradient_steps": 16},
        "encoder": {"key_projection": family in KEY_PROJECTION},
        "contrast": {"k": 16, "weight_coef": 0.1, "window": 0},
        "replay": {"capacity_per_task": 100, "batch_mode": "full", "batch_trajectories": 16},
        "runtime": {"num_workers": 4, "envs_per_worker": 4, "device": "auto"},
        "log": {"checkpoint_every": 100_000},
    }


def cpu(family: str) -> dict:
    manip = family in MANIPULATION
    return {
        "base": f"{family.lower()}.yaml",
        "algo": {"total_env_steps": 100_000 if manip else 200_000, "learning_starts": 5000,
                 "train_every": 64 if manip else 128, "gradient_steps": 16},
        "sac": {"hidden": [256, 256]},
        "encoder": {"hidden": 64},
        "contrast": {"k": 16, "window": 0 if manip else 32},
        "replay": {"batch_mode": "window", "batch_trajectories": 16, "window": 16, "burn_in": 16,
                   "capacity_per_task": 100},
        "runtime": {"num_workers": 1, "envs_per_worker": 4, "chunk_steps": 400, "device": "cpu"},
        "log": {"checkpoint_every": 20_000},
    }


def budget_note(family: str, n_tasks: int, data: dict, base: dict | None = None) -> str:
    """How this config's total_env_steps relates to the reference code's and the paper's budgets."""
    algo = {**(base or {}).get("algo", {}), **data.get("algo", {})}
    total, every = algo["total_env_steps"], algo["train_every"]
    per_task = total // n_tasks
    ref = "" if family in MANIPULATION else (
        f" The reference code trains 500k steps per task (x {n_tasks} = {500_000 * n_tasks:,}).")
    return (f"total_env_steps {total:,} over all {n_tasks} training tasks = {per_task:,} per task.{ref}"
            f" The paper reports 1.6M steps per environment (algo.total_env_steps=1600000)."
            f" Updates: {algo['gradient_steps']} every {every:,} env steps"
            f" (= every {every / n_tasks:.4g} steps per task).")


def dump(path: Path, header: str, data: dict) -> None:
    header = "\n# ".join(textwrap.wrap(header.replace("\n# ", " "), 100))
    path.write_text(f"# {header}\n# Written by tools/make_suite_configs.py.\n" + yaml.safe_dump(data, sort_keys=False))


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for family, fam in sorted(FAMILIES.items()):
        if family == "Pendulum":
            continue  # the cheap test family has configs/quickstart.yaml
        sets = load_task_sets(family, fam.features())
        n_tasks = len(sets["train"])
        stem = family.lower()
        ref, small = reference(family, n_tasks, list(sets)), cpu(family)
        dump(OUT / f"{stem}.yaml", f"{family}: reference scale ({n_tasks} training tasks).\n# "
             + budget_note(family, n_tasks, ref), ref)
        dump(OUT / f"{stem}-cpu.yaml", f"{family}: sized for a 2-core machine.\n# "
             + budget_note(family, n_tasks, small, ref), small)
        for method in METHODS:
            dump(OUT / f"{stem}-{method}.yaml", f"{family}, {method}, reference scale",
                 {"base": f"{stem}.yaml", "algo": {"method": method}})
            dump(OUT / f"{stem}-{method}-cpu.yaml", f"{family}, {method}, 2-core machine",
                 {"base": f"{stem}-cpu.yaml", "algo": {"method": method}})
    print(f"wrote {len(list(OUT.glob('*.yaml')))} configs to {OUT}")


if __name__ == "__main__":
    main()
