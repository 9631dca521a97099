"""`sami-ray eval RUN_DIR...`: checks every input first (one-line errors, nothing written), then
evaluates each run's checkpoint on Ray and, for a feature sweep, plots the generalisation curves."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from sami_ray.command_output import eval_ending, json_text, stdout_for_json
from sami_ray.config import EVAL_WIDTH_MAX as WIDTH_MAX
from sami_ray.config import task_family
from sami_ray.eval.runs import EvalError, Run, open_run, resolve_checkpoint
from sami_ray.eval.targets import SWEEP_PREFIX, feature_target, parse_sweep, run_splits, sweep_target, task_file_target
from sami_ray.tasks.tasksets import TaskSet


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR", help="run directories to evaluate")
    p.add_argument("--split", help="comma-separated splits (default: the run's env.eval_splits)")
    p.add_argument("--episodes", type=int, default=100, help="episodes per task (default 100, the paper's)")
    p.add_argument("--checkpoint", default="latest", help="latest, or the env steps of a checkpoint")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--features", help="off-grid feature values, e.g. 'mass=0.37,damping=1.9'")
    where.add_argument("--task-file", type=Path, help="a task-set YAML (configs/tasks format)")
    where.add_argument(
        "--sweep-feature",
        metavar="NAME=LOW:HIGH:COUNT",
        help="evaluate along one feature axis and plot return against it, e.g. mass=0.1:4:25",
    )
    p.add_argument(
        "--plot",
        type=Path,
        help="the sweep's figure (default: <run>/eval/<ckpt>/sweep-<feature>.png "
        "for one run, sweep-<feature>.png here for several)",
    )
    p.add_argument("--workers", type=int, default=0, help="evaluation actors; 0 = one per CPU")
    p.add_argument(
        "--width", type=int, default=0, help="episodes per worker in lockstep (speed only); 0 = the run's eval.width"
    )
    p.add_argument("--address", default="", help="Ray address to join; empty = start Ray in-process")
    p.add_argument(
        "--backend",
        choices=("ray", "inprocess"),
        default="ray",
        help="ray = evaluation actors; inprocess = every episode in this process, no Ray (beside "
        "a running experiment on a small machine; the results are the same)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--json", action="store_true", help="print every run's per-split results as JSON (stdout: JSON only)"
    )


def _targets(run: Run, args: argparse.Namespace) -> dict[str, TaskSet]:
    if args.features is not None:
        return feature_target(task_family(run.cfg), args.features)
    if args.task_file is not None:
        return task_file_target(task_family(run.cfg), args.task_file)
    if args.sweep_feature is not None:
        return sweep_target(task_family(run.cfg), args.sweep_feature)
    names = [s.strip() for s in args.split.split(",") if s.strip()] if args.split else None
    return run_splits(run.cfg, names, run.path)


def _with_width(run: Run, width: int) -> Run:
    """The run with its config's ``eval.width`` replaced by ``--width`` (0 keeps it)."""
    if not width:
        return run
    return dataclasses.replace(
        run, cfg=dataclasses.replace(run.cfg, eval=dataclasses.replace(run.cfg.eval, width=width))
    )


def _init_ray(run: Run, address: str) -> None:
    from sami_ray.runtime.driver import init_ray

    init_ray(dataclasses.replace(run.cfg, runtime=dataclasses.replace(run.cfg.runtime, address=address, num_cpus=0)))


def eval_command(args: argparse.Namespace) -> int:
    if args.episodes < 1 or args.workers < 0 or not 0 <= args.width <= WIDTH_MAX:
        raise EvalError(
            f"--episodes={args.episodes} --workers={args.workers} --width={args.width}: allowed "
            f"episodes >= 1, workers >= 0, 0 <= width <= {WIDTH_MAX}"
        )
    if args.backend == "inprocess" and args.address:
        raise EvalError(f"--backend inprocess --address {args.address}: the in-process backend joins no cluster")
    runs = [_with_width(open_run(p), args.width) for p in args.run_dirs]
    plan = [(run, resolve_checkpoint(run, args.checkpoint), _targets(run, args)) for run in runs]
    with stdout_for_json(args.json) as out:
        evaluated = _evaluate(plan, runs[0], args)
        plot = _plot_sweep(plan, args) if args.sweep_feature is not None else None
    print(
        json_text({"runs": evaluated, **({"curve": str(plot)} if plot else {})})
        if args.json
        else eval_ending(evaluated, plot),
        file=out,
    )
    return 0


def _evaluate(plan: list, first: Run, args: argparse.Namespace) -> list[dict]:
    """Per run: its directory, the checkpoint, where the results went and the per-split results."""
    from sami_ray.eval.protocol import evaluate_checkpoint, run_in_process
    from sami_ray.runtime.evaluation import ray_runner

    if args.backend == "ray":
        _init_ray(first, args.address)
    runner = ray_runner(args.workers) if args.backend == "ray" else run_in_process
    return [
        {
            "run_dir": str(run.path),
            "checkpoint": str(ckpt),
            "eval_dir": str(run.path / "eval" / ckpt.name),
            "per_split": evaluate_checkpoint(run, ckpt, targets, args.episodes, runner, progress=not args.no_progress),
        }
        for run, ckpt, targets in plan
    ]


def _plot_sweep(plan: list, args: argparse.Namespace) -> Path:
    from sami_ray.eval import plots, store
    from sami_ray.eval.targets import train_range

    run0, ckpt0, _ = plan[0]
    feature, _ = parse_sweep(task_family(run0.cfg), args.sweep_feature)
    rows = [
        r
        for run, ckpt, _ in plan
        for r in store.read_episodes(run.path / "eval" / ckpt.name)
        if r["split"] == SWEEP_PREFIX + feature
    ]
    default = (run0.path / "eval" / ckpt0.name if len(plan) == 1 else Path(".")) / f"sweep-{feature}.png"
    out = args.plot or default
    plots.generalisation_curve(rows, feature, train_range(run0.cfg, feature), out)
    return out
