"""`sami-ray`: train, sweep, tune, list task families, describe config fields. Parsing only; no logic."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sami_ray.checkpoint import CheckpointError
from sami_ray.config import ConfigError, field_help, load_config, to_yaml
from sami_ray.tasks import FAMILIES, TaskError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sami-ray", description="Skill-aware mutual information RL on Ray")
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train an agent")
    t.add_argument("--config", type=Path, help="YAML config (configs/*.yaml); defaults if omitted")
    t.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override one config field (repeatable), e.g. --set algo.seed=3")
    t.add_argument("--dry-run", action="store_true", help="validate and print the resolved config, then exit")
    t.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue a run from its newest checkpoint")
    t.add_argument("--address", help="Ray address to join (same as --set runtime.address=...)")
    t.add_argument("--eval-episodes", type=int, default=1, help="episodes per task in the final evaluation")
    for name, flag, what in (("sweep", "--grid", "a grid of runs (configs/sweeps/*.yaml)"),
                             ("tune", "--search", "a hyper-parameter search (configs/search/*.yaml)")):
        e = sub.add_parser(name, help=f"{what}, scheduled by Ray Tune")
        e.add_argument("--config", type=Path, help="base YAML config every trial starts from")
        e.add_argument(flag, dest="experiment", type=Path, required=True, help=what)
        e.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                       help="override one base config field (repeatable)")
        e.add_argument("--name", default="", help="experiment directory under log.root; default: the file's "
                                                  "name. The same name again continues the experiment")
        e.add_argument("--address", help="Ray address to join, e.g. auto (same as --set runtime.address=...)")
    sub.add_parser("envs", help="list the task families and their features")
    sub.add_parser("fields", help="list every config field with its help")
    return p


def _train(args: argparse.Namespace) -> int:
    overrides = list(args.overrides) + ([f"runtime.address={args.address}"] if args.address else [])
    if args.resume:
        from sami_ray.rundir import RunDir
        cfg = RunDir.load_config(args.resume, overrides)
    else:
        cfg = load_config(args.config, overrides)
    if args.dry_run:
        print(to_yaml(cfg), end="")
        return 0
    from sami_ray.runtime.driver import run  # imports Ray only when training
    summary = run(cfg, resume=args.resume, eval_episodes=args.eval_episodes)
    print(json.dumps({k: summary[k] for k in ("run_dir", "status", "checkpoint", "counters", "steady", "eval")
                      if k in summary}, indent=1, default=str))
    if summary["status"].startswith("stopped"):
        print(f"sami-ray: error: {summary['status']} (checkpoint {summary['checkpoint']})", file=sys.stderr)
        return 3
    return 130 if summary["interrupted"] else 0


def _experiment(args: argparse.Namespace) -> int:
    from sami_ray.runtime import sweep  # imports Ray and Tune only for these commands
    run = sweep.sweep if args.command == "sweep" else sweep.search
    return run(args.config, args.experiment, args.overrides, args.name, args.address)


def _envs() -> int:
    for name, fam in sorted(FAMILIES.items()):
        feats = ", ".join(f"{n} (default {f.default})" for n, f in fam.features().items())
        print(f"sami/{name}-v0  [{fam.base_env_id}, {fam.max_episode_steps} steps]  features: {feats}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "train":
            return _train(args)
        if args.command in ("sweep", "tune"):
            return _experiment(args)
        if args.command == "envs":
            return _envs()
        for name, text in field_help():
            print(f"{name:34s} {text}")
        return 0
    except (ConfigError, TaskError, CheckpointError) as err:
        print(f"sami-ray: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
