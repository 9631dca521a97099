"""`sami-ray`: train, sweep, tune, evaluate, report, render, reproduce a claim of the paper, submit a
command to a cluster and fetch its results, export an agent or a dataset, list task families, describe
config fields.
Parsing only; no logic: each command's module is imported when it runs."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from sami_ray import stopping
from sami_ray.checkpoint import CheckpointError
from sami_ray.command_output import json_text, stdout_for_json, train_ending
from sami_ray.config import Config, ConfigError, field_help, load_config, to_yaml
from sami_ray.eval.runs import EvalError
from sami_ray.export import ExportError
from sami_ray.preflight import check_runnable
from sami_ray.rundir import RunDir, resolve_run_path
from sami_ray.runtime.result_storage import job_log_root
from sami_ray.tasks import FAMILIES, TaskError

PRESET_HELP = (
    "a family's preset as the base config: <family>[-<method>][-cpu], e.g. halfcheetah-satesac-cpu "
    "(with --config, in place of the file's own preset key)"
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sami-ray", description="Skill-aware mutual information RL on Ray")
    sub = p.add_subparsers(dest="command", required=True)
    _train_parser(sub.add_parser("train", help="train an agent"))
    for name, flag, what in (
        ("sweep", "--grid", "a grid of runs (configs/sweeps/*.yaml)"),
        ("tune", "--search", "a hyper-parameter search (configs/search/*.yaml)"),
    ):
        _experiment_parser(sub.add_parser(name, help=f"{what}, scheduled by Ray Tune"), name, flag, what)
    _eval_parsers(sub)
    _product_parsers(sub)
    sub.add_parser("envs", help="list the task families and their features")
    sub.add_parser("fields", help="list every config field with its help")
    return p


def _add_overrides(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE", help=help)


def _train_parser(t: argparse.ArgumentParser) -> None:
    t.add_argument("--config", type=Path, help="YAML config (configs/*.yaml); defaults if omitted")
    t.add_argument("--preset", metavar="NAME", help=PRESET_HELP)
    _add_overrides(t, "override one config field (repeatable), e.g. --set algo.seed=3")
    t.add_argument("--dry-run", action="store_true", help="validate and print the resolved config, then exit")
    t.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue a run from its newest checkpoint")
    t.add_argument("--address", help="Ray address to join (same as --set runtime.address=...)")
    t.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        help="episodes per task in the final evaluation (default: eval.episodes, 100)",
    )
    t.add_argument("--json", action="store_true", help="print the full run summary as JSON (stdout: JSON only)")


def _experiment_parser(e: argparse.ArgumentParser, name: str, flag: str, what: str) -> None:
    e.add_argument("--config", type=Path, help="base YAML config every trial starts from")
    e.add_argument("--preset", metavar="NAME", help=PRESET_HELP)
    e.add_argument(flag, dest="experiment", type=Path, required=True, help=what)
    _add_overrides(e, "override one base config field (repeatable)")
    e.add_argument(
        "--name",
        default="",
        help="experiment directory under log.root; default: the file's name. The same name again continues "
        "the experiment",
    )
    e.add_argument("--address", help="Ray address to join, e.g. auto (same as --set runtime.address=...)")
    e.add_argument("--json", action="store_true", help="print the index's rows as JSON (stdout: JSON only)")
    if name == "sweep":
        e.add_argument(
            "--reuse",
            type=Path,
            help="a folder of completed run directories: a trial whose config matches one (but for log and "
            "runtime) copies it instead of training",
        )


def _eval_parsers(sub: argparse._SubParsersAction) -> None:
    from sami_ray.eval.report_cli import add_render_arguments, add_report_arguments
    from sami_ray.runtime.eval_cli import add_arguments as add_eval_arguments  # imports no Ray

    add_eval_arguments(sub.add_parser("eval", help="zero-shot evaluation of runs' checkpoints (Ray)"))
    add_report_arguments(sub.add_parser("report", help="tables, statistics and figures over runs and seeds"))
    add_render_arguments(sub.add_parser("render", help="a video of the deterministic policy on tasks"))


def _product_parsers(sub: argparse._SubParsersAction) -> None:
    from sami_ray.reproduce.command import add_arguments as add_reproduce_arguments  # imports no pandas
    from sami_ray.runtime.jobs import add_fetch_arguments, add_submit_arguments  # imports no Ray

    add_reproduce_arguments(
        sub.add_parser(
            "reproduce", help="test one of the paper's claims: its sweep, evaluation, report and verdict (resumable)"
        )
    )
    add_submit_arguments(sub.add_parser("submit", help="run a command on a Ray cluster as a Ray job"))
    add_fetch_arguments(sub.add_parser("fetch", help="copy a finished sweep's index and results here"))
    _takeaway_parsers(sub)


def _takeaway_parsers(sub: argparse._SubParsersAction) -> None:
    from sami_ray.export.commands import add_dataset_arguments, add_export_arguments  # imports no torch exporter

    add_export_arguments(sub.add_parser("export", help="a trained agent's acting step as an ONNX file"))
    add_dataset_arguments(sub.add_parser("dataset", help="a run's replay log as a Minari dataset"))


def _export(args: argparse.Namespace) -> int:
    from sami_ray.export.commands import export_command

    return export_command(args)


def _dataset(args: argparse.Namespace) -> int:
    from sami_ray.export.commands import dataset_command

    return dataset_command(args)


def _reproduce(args: argparse.Namespace) -> int:
    from sami_ray.reproduce.command import reproduce_command

    return reproduce_command(args)


def _submit(args: argparse.Namespace) -> int:
    from sami_ray.runtime.jobs import submit_command

    return submit_command(args)


def _fetch(args: argparse.Namespace) -> int:
    from sami_ray.runtime.jobs import fetch_command

    return fetch_command(args)


def _eval(args: argparse.Namespace) -> int:
    from sami_ray.runtime.eval_cli import eval_command

    return eval_command(args)


def _report(args: argparse.Namespace) -> int:
    from sami_ray.eval.report_cli import report_command

    return report_command(args)


def _render(args: argparse.Namespace) -> int:
    from sami_ray.eval.report_cli import render_command

    return render_command(args)


def _train(args: argparse.Namespace) -> int:
    """Everything that can be checked is checked here, before Ray starts (so --dry-run checks it too)."""
    overrides = list(args.overrides) + ([f"runtime.address={args.address}"] if args.address else [])
    run_path = resolve_run_path(args.resume) if args.resume else None
    if run_path:
        cfg = RunDir.load_config(run_path, overrides)
    else:
        cfg = load_config(args.config, overrides, args.preset)
        cfg = replace(cfg, log=replace(cfg.log, root=job_log_root(cfg.log.root)))  # inside a Ray job
    check_runnable(cfg, resume=run_path)
    if args.dry_run:
        print(to_yaml(cfg), end="")
        return 0
    return _start_run(cfg, run_path, args.eval_episodes, args.json)


def _start_run(cfg: Config, run_path: Path | None, eval_episodes: int, as_json: bool) -> int:
    from sami_ray.runtime.driver import run  # imports Ray only when training

    with stdout_for_json(as_json) as out:
        summary = run(cfg, resume=run_path, eval_episodes=eval_episodes)
    print(json_text(summary) if as_json else train_ending(summary), file=out)
    if summary["status"].startswith(("stopped", "failed")):
        print(f"sami-ray: error: {summary['status']} (checkpoint {summary['checkpoint']})", file=sys.stderr)
        return 3 if summary["status"].startswith("stopped") else 4
    return 130 if summary["interrupted"] else 0


def _experiment(args: argparse.Namespace) -> int:
    from sami_ray.runtime import sweep  # imports Ray and Tune only for these commands

    reuse = {"reuse": args.reuse} if args.command == "sweep" else {}
    run = sweep.sweep if args.command == "sweep" else sweep.search
    with stdout_for_json(args.json) as out:
        return run(
            args.config,
            args.experiment,
            args.overrides,
            args.name,
            args.address,
            json_out=out if args.json else None,
            preset=args.preset,
            **reuse,
        )


def _envs() -> int:
    for name, fam in sorted(FAMILIES.items()):
        feats = ", ".join(f"{n} (default {f.default})" for n, f in fam.features().items())
        print(f"sami/{name}-v0  [{fam.base_env_id}, {fam.max_episode_steps} steps]  features: {feats}")
    print("mujoco  [any gymnasium MuJoCo id: env.id]  features: env.features (mass, damping, friction, cripple)")
    print("package.module:factory, or a sami_ray.families entry point: a family of your own (docs/extending.md)")
    return 0


HANDLERS = {
    "eval": _eval,
    "report": _report,
    "render": _render,
    "reproduce": _reproduce,
    "submit": _submit,
    "fetch": _fetch,
    "export": _export,
    "dataset": _dataset,
}


def main(argv: list[str] | None = None) -> int:
    """Runs one command; SIGTERM and Ctrl-C stop it cleanly with exit code 130. Called with ``argv`` (by
    tests and other programs), it puts the caller's signal handlers back afterwards; without, it is the
    console script, whose exit code no late signal can then turn into a kill."""
    args = _parser().parse_args(argv)
    if argv is not None:
        with stopping.handled():
            return _command(args)
    stopping.install()
    code = _command(args)
    stopping.quiet_exit()
    return code


def _command(args: argparse.Namespace) -> int:
    try:
        if args.command == "train":
            return _train(args)
        if args.command in ("sweep", "tune"):
            return _experiment(args)
        if args.command == "envs":
            return _envs()
        if args.command in HANDLERS:
            return HANDLERS[args.command](args)
        for name, text in field_help():
            print(f"{name:34s} {text}")
        return 0
    except (ConfigError, TaskError, CheckpointError, EvalError, ExportError) as err:
        print(f"sami-ray: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"sami-ray: stopped ({args.command}); what was written stands: checkpoints are written "
            f"atomically, and the same command continues a run, sweep or search",
            file=sys.stderr,
        )
        return stopping.EXIT_CODE


if __name__ == "__main__":
    sys.exit(main())
