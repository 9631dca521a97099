"""`sami-ray report` and `sami-ray render`: argument parsing and the commands (no Ray in either).

The heavy libraries (pandas, matplotlib, rliable, scikit-learn, umap-learn, imageio-ffmpeg: the
``report`` extra) are imported only when a command runs.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from sami_ray.eval.runs import EvalError


def add_report_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "paths",
        nargs="+",
        type=Path,
        metavar="RUN_DIR_OR_SWEEP",
        help="run directories, sweep folders (index.parquet) or folders of runs",
    )
    p.add_argument("--out", type=Path, default=Path("report"), help="output folder (default ./report)")
    p.add_argument("--bootstrap", type=int, default=2000, help="bootstrap replications of the CIs")
    p.add_argument("--note", default="", help="a paragraph put under the title (e.g. the budget)")
    p.add_argument(
        "--group-by",
        default="",
        metavar="SECTION.FIELD",
        help="split each method's runs by a config field, e.g. contrast.k (SaTESAC (k=8), ...)",
    )
    _add_comparison_arguments(p)
    p.add_argument(
        "--no-embeddings",
        dest="embeddings",
        action="store_false",
        help="leave out the context-embedding figures (UMAP, t-SNE, PCA); UMAP's first fit in a "
        "process compiles for ~10-20 s",
    )


def _add_comparison_arguments(p: argparse.ArgumentParser) -> None:
    """Which pairs are tested, and the paper's gaps to give each test's power against."""
    p.add_argument(
        "--pair",
        action="append",
        default=[],
        metavar="METHOD:BASE",
        help="a pair to test, e.g. satesac:ccm (repeatable; default each Sa-method against its "
        "base, PEARL and RNN-SAC: satesac:tesac, saccm:ccm, satesac:pearl, ...; with "
        "--group-by, within each value)",
    )
    p.add_argument(
        "--paper-gap",
        action="append",
        default=[],
        metavar="SPLIT=DIFFERENCE",
        help="the paper's Sa-method minus base gap on a split, e.g. extreme=817 (repeatable): the report gives "
        "each test's power against it",
    )


def _pairs(specs: list[str]) -> tuple:
    from sami_ray.eval.stats import LABELS, PAIRS

    pairs = []
    for spec in specs:
        sa, _, base = spec.partition(":")
        if sa not in LABELS or base not in LABELS:
            raise EvalError(f"--pair {spec!r}: expected METHOD:BASE with methods from {', '.join(LABELS)}")
        pairs.append((sa, base))
    return tuple(pairs) or PAIRS


def _gaps(specs: list[str]) -> dict[str, float]:
    gaps = {}
    for spec in specs:
        split, _, value = spec.partition("=")
        try:
            gaps[split] = float(value)
        except ValueError:
            raise EvalError(f"--paper-gap {spec!r}: expected SPLIT=DIFFERENCE, e.g. extreme=817") from None
        if not split or not math.isfinite(gaps[split]):
            raise EvalError(f"--paper-gap {spec!r}: expected SPLIT=DIFFERENCE with a finite difference")
    return gaps


def report_command(args: argparse.Namespace) -> int:
    from sami_ray.eval.report import build_report

    if args.bootstrap < 100:
        raise EvalError(f"--bootstrap={args.bootstrap} is out of range: allowed 100 <= x")
    path = build_report(
        args.paths,
        args.out,
        args.bootstrap,
        args.note,
        args.group_by,
        _pairs(args.pair),
        args.embeddings,
        _gaps(args.paper_gap),
    )
    print(f"report -> {path}")
    return 0


def add_render_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    p.add_argument("--split", default="train", help="the split whose tasks are shown (default train)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--task", type=int, default=0, help="task id within the split (default 0)")
    which.add_argument("--tasks", help="comma-separated task ids, e.g. 0,3,7 (with --grid: side by side)")
    p.add_argument("--grid", action="store_true", help="show the --tasks side by side (default: one after another)")
    p.add_argument("--checkpoint", default="latest", help="latest, or the env steps of a checkpoint")
    p.add_argument("--steps", type=int, default=0, help="steps recorded per episode; 0 = the whole episode")
    p.add_argument("--size", default="480x480", help="video frame size WIDTHxHEIGHT (default 480x480)")
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--out", type=Path, default=Path("video.mp4"))


def _task_ids(args: argparse.Namespace, num_tasks: int, split: str) -> list[int]:
    try:
        ids = [int(t) for t in args.tasks.split(",")] if args.tasks else [args.task]
    except ValueError:
        raise EvalError(f"--tasks {args.tasks!r}: expected comma-separated task ids, e.g. 0,3,7") from None
    bad = [t for t in ids if not 0 <= t < num_tasks]
    if bad:
        raise EvalError(f"--task {bad[0]} out of range: split {split} has tasks 0..{num_tasks - 1}")
    return ids


def render_command(args: argparse.Namespace) -> int:
    from sami_ray.eval.render import parse_size, render_tasks
    from sami_ray.eval.runs import open_run, resolve_checkpoint
    from sami_ray.eval.targets import run_splits

    run = open_run(args.run_dir)
    ckpt = resolve_checkpoint(run, args.checkpoint)
    task_set = run_splits(run.cfg, [args.split], run.path)[args.split]
    ids, size = _task_ids(args, len(task_set), args.split), parse_size(args.size)
    if args.steps < 0 or args.fps < 1:
        raise EvalError("--steps must be >= 0 and --fps >= 1")
    out = render_tasks(run, ckpt, task_set, ids, size, args.steps, args.fps, args.out, args.grid)
    print(f"video -> {out}")
    return 0
