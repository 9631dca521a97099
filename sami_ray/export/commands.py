"""``sami-ray export RUN --format onnx`` and ``sami-ray dataset RUN --format minari``: every input is
checked first (one-line errors, exit 2, nothing written), then the file or dataset is written whole
through a temporary path renamed into place."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sami_ray.config import ConfigError, load_config
from sami_ray.export import ExportError

EXPORT_FORMATS = ("onnx",)
DATASET_FORMATS = ("minari",)


def add_export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, metavar="RUN", help="a run directory or one of its checkpoint directories")
    p.add_argument("--format", default="onnx", help="onnx (the only format)")
    p.add_argument("--checkpoint", default="latest", help="latest, or the env steps of a checkpoint")
    p.add_argument("--out", type=Path, help="the file to write (default: <run>/export/<checkpoint>.onnx)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")


def add_dataset_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, metavar="RUN", help="a run directory")
    p.add_argument("--format", default="minari", help="minari (the only format)")
    p.add_argument(
        "--out",
        type=Path,
        help="the dataset's directory (default: Minari's datasets root, MINARI_DATASETS_PATH or "
        "~/.minari/datasets, then the dataset id sami/<run name>-v0)",
    )
    p.add_argument("--force", action="store_true", help="replace an existing dataset directory")
    p.add_argument(
        "--allow-torn",
        action="store_true",
        help="write the intact records of a replay log that has torn or damaged ones (a warning names how many)",
    )


def _check_format(value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ExportError(f"--format {value!r}: allowed formats are {', '.join(allowed)}")


def _check_out(out: Path, force: bool) -> None:
    if out.exists() and not force:
        raise ExportError(f"--out {out}: already exists (--force replaces it)")


def export_command(args: argparse.Namespace) -> int:
    from sami_ray.agent import load_agent

    _check_format(args.format, EXPORT_FORMATS)
    agent = load_agent(args.run, args.checkpoint)
    base = agent.run_dir if agent.run_dir is not None else agent.checkpoint.parent
    out = args.out or base / "export" / f"{agent.checkpoint.name}.onnx"
    _check_out(out, args.force)
    from sami_ray.export.onnx_file import OPSET, export_onnx

    out.parent.mkdir(parents=True, exist_ok=True)
    export_onnx(agent, out)
    print(f"sami-ray export: {agent.method} on {agent.env_id}, {agent.checkpoint.name} -> {out} (ONNX opset {OPSET})")
    return 0


def dataset_command(args: argparse.Namespace) -> int:
    from sami_ray.export.minari_dataset import dataset_id, read_replay, write_dataset

    _check_format(args.format, DATASET_FORMATS)
    if not (args.run / "config.yaml").is_file():
        raise ConfigError(f"{args.run}: not a run directory (no config.yaml)")
    cfg = load_config(args.run / "config.yaml")
    if args.out is None:
        from minari.storage import get_dataset_path

        out = Path(get_dataset_path(dataset_id(args.run)))
    else:
        out = args.out
    _check_out(out, args.force)
    found, damage = read_replay(args.run, args.allow_torn)
    if damage:
        print(f"sami-ray dataset: warning: skipped {damage}; writing the intact records", file=sys.stderr)
    name = write_dataset(cfg, args.run, found, out, args.force)
    print(f"sami-ray dataset: {len(found.records)} episodes of {args.run} -> {out} (Minari dataset {name})")
    return 0
