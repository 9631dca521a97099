"""`sami-ray submit` and `sami-ray fetch`: a command run on a Ray cluster as a Ray job, and a finished
sweep's results copied back.

    sami-ray submit -- sami-ray sweep --grid configs/sweeps/smoke.yaml --config configs/quickstart.yaml
    sami-ray submit --address http://127.0.0.1:8265 --no-requirements -- sami-ray tune ...

The same as `ray job submit --address ... --working-dir . -- <command>`, through
``ray.job_submission.JobSubmissionClient``: the working directory is uploaded, the runtime lock
(requirements/lock.txt, every package at an exact version with its hashes) is installed for the job
unless ``--no-requirements`` (the cluster's image already has it), and the entrypoint's own resources
are reserved. Prints the submission id, follows the job's logs and exits with its status:
0 SUCCEEDED, 1 FAILED, 3 STOPPED, 2 bad arguments.

    sami-ray fetch raysubmit_... --to results/smoke        # where the job's logs say
    sami-ray fetch s3://bucket/sami/smoke --to results/smoke

copies a finished sweep's ``index.parquet`` and each trial's result files (``trials/<run>/``:
summary.json, eval/, config.yaml, ...) from its ``log.storage`` (or a path this machine can read) to
``--to``. Exit code 0, or 2 with a one-line error.

Ray's job client is imported only when a command talks to the cluster, so that parsing stays light.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

from sami_ray import stopping

# Ray's JobStatus values (a str enum, so they key this table too)
EXIT_CODES = {"SUCCEEDED": 0, "FAILED": 1, "STOPPED": 3}
DASHBOARD = "http://127.0.0.1:8265"
LOCK = Path("requirements") / "lock.txt"
# Ray's Jobs API refuses a request body over 100 MiB (its dashboard's `client_max_size`): the upload,
# counted here before compression, is refused above it before anything is sent
UPLOAD_LIMIT = 100 * 1024**2
ALWAYS_EXCLUDED = ["/runs/", "**/__pycache__/", ".git"]  # .git: a folder, or a worktree's file


class UploadError(ValueError):
    """The working directory is too large to upload as a job's working directory."""


def locked_requirements(lock: Path) -> list[str]:
    """One entry per locked package, its `--hash` options on the same line.

    Ray keys its cached job environments by a hash of this list and drops repeated lines from it, so
    the list carries no comments (a regenerated lock's `# via` notes leave the key as it was) and no
    continuation lines for that de-duplication to split.
    """
    joined = re.sub(r"\\\n", " ", lock.read_text())
    lines = (line.split(" #")[0].strip() for line in joined.splitlines())
    return [" ".join(line.split()) for line in lines if line and not line.startswith("#")]


def torch_pin(pyproject: Path) -> str:
    (pin,) = [r for r in tomllib.loads(pyproject.read_text())["project"]["dependencies"] if re.match(r"torch\b", r)]
    return pin


def pip_requirements(working_dir: Path) -> list[str]:
    # torch stays out of the hashed lock so that each node keeps the build it has (CPU or CUDA): in
    # hash-checking mode pip accepts this unhashed pin only as already installed, and refuses it otherwise
    return locked_requirements(working_dir / LOCK) + [torch_pin(working_dir / "pyproject.toml")]


def _venvs(working_dir: Path) -> list[str]:
    """Every directory under ``working_dir`` that holds a virtual environment (its ``pyvenv.cfg``)."""
    found = []
    for top, dirs, files in os.walk(working_dir):
        if "pyvenv.cfg" in files:
            found.append(Path(top))
            dirs.clear()
        dirs[:] = [d for d in dirs if d not in (".git", "__pycache__")]
    return [f"/{p.relative_to(working_dir).as_posix()}/" for p in found if p != working_dir]


def _git_ignored(working_dir: Path) -> list[str]:
    """What git ignores in ``working_dir`` (none outside a git checkout), as anchored patterns."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "--others", "--ignored", "--exclude-standard", "--directory", "-z"],
            cwd=working_dir,
            capture_output=True,
            text=True,
            timeout=60,
        )
    except (OSError, subprocess.TimeoutExpired):
        return []
    return [f"/{p}" for p in out.stdout.split("\0") if p] if out.returncode == 0 else []


def upload_excludes(working_dir: Path) -> list[str]:
    """What a job's upload leaves out: ``runs/``, caches, ``.git/``, every virtual environment
    (whatever its name) and whatever git ignores; patterns relative to ``working_dir``."""
    return sorted(set(ALWAYS_EXCLUDED + _venvs(working_dir) + _git_ignored(working_dir)))


def upload_sizes(working_dir: Path, excludes: list[str]) -> dict[str, int]:
    """Bytes that Ray would upload, per top-level entry of ``working_dir`` (Ray's own walk and
    matching of the excludes and of ``.gitignore`` files)."""
    from ray._private.runtime_env.packaging import _dir_travel, _get_excludes

    sizes: dict[str, int] = {}

    def add(path: Path) -> None:
        if path.is_file() and not path.is_symlink():
            key = path.relative_to(working_dir).parts[0]
            sizes[key] = sizes.get(key, 0) + path.stat().st_size

    quiet = logging.getLogger("sami_ray.upload")  # Ray's walk names every .gitignore it reads
    quiet.setLevel(logging.WARNING)
    _dir_travel(working_dir, [_get_excludes(working_dir, excludes)], add, include_gitignore=True, logger=quiet)
    return sizes


def check_upload(working_dir: Path, excludes: list[str], limit: int = UPLOAD_LIMIT) -> None:
    """Refuses an upload over Ray's limit with one line naming its largest folders."""
    sizes = upload_sizes(working_dir, excludes)
    total = sum(sizes.values())
    if total > limit:
        largest = sorted(sizes.items(), key=lambda kv: -kv[1])[:3]
        shown = ", ".join(f"{k} ({v / 2**20:.0f} MiB)" for k, v in largest)
        raise UploadError(
            f"--working-dir {working_dir}: {total / 2**20:.0f} MiB to upload, over Ray's {limit / 2**20:.0f} MiB: "
            f"largest {shown}; leave them out (.gitignore) or move them out of the directory"
        )


def runtime_env(working_dir: Path, requirements: bool) -> dict:
    excludes = upload_excludes(working_dir)
    check_upload(working_dir, excludes)
    env: dict = {"working_dir": str(working_dir), "excludes": excludes}
    if requirements:
        env["pip"] = pip_requirements(working_dir)
    return env


def add_submit_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--address", default=DASHBOARD, help="the head's dashboard (Jobs API)")
    p.add_argument("--working-dir", type=Path, default=Path("."), help="uploaded as the job's working directory")
    p.add_argument("--no-requirements", action="store_true", help="do not install the runtime lock")
    p.add_argument(
        "--entrypoint-num-cpus",
        type=float,
        default=1.0,
        help="CPUs reserved for the command itself (the sweep's Tune driver)",
    )
    p.add_argument("--submission-id", help="a name for the job (default: Ray's raysubmit_...)")
    p.add_argument("--no-wait", action="store_true", help="print the submission id and return")
    p.add_argument("entrypoint", nargs=argparse.REMAINDER, help="-- the command to run")


def add_fetch_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", help="a job's submission id, or the experiment's path or URI (log.storage/<name>)")
    p.add_argument("--to", type=Path, required=True, help="the directory to copy into")
    p.add_argument("--address", default=DASHBOARD, help="the head's dashboard, for a job id")


async def _follow(client, job_id: str) -> None:
    async for lines in client.tail_job_logs(job_id):
        print(lines, end="", flush=True)


def submit_command(args: argparse.Namespace) -> int:
    """Submits the entrypoint, then (unless --no-wait) follows its logs; exit code from its status."""
    from ray.job_submission import JobSubmissionClient

    command = args.entrypoint[1:] if args.entrypoint[:1] == ["--"] else args.entrypoint
    if not command:
        print("sami-ray submit: error: give the command after --, e.g. -- sami-ray sweep ...", file=sys.stderr)
        return 2
    try:
        env = runtime_env(args.working_dir.resolve(), not args.no_requirements)
    except UploadError as err:
        print(f"sami-ray submit: error: {err}", file=sys.stderr)
        return 2
    client = JobSubmissionClient(args.address)
    job_id = client.submit_job(
        entrypoint=shlex.join(command),
        submission_id=args.submission_id,
        runtime_env=env,
        entrypoint_num_cpus=args.entrypoint_num_cpus,
    )
    print(f"submission id: {job_id}", flush=True)
    if args.no_wait:
        return 0
    try:
        asyncio.run(_follow(client, job_id))
    except KeyboardInterrupt:  # the job itself goes on: only following it stops
        print(
            f"sami-ray submit: stopped following job {job_id}; it goes on (`ray job stop {job_id}` stops it)",
            file=sys.stderr,
        )
        return stopping.EXIT_CODE
    status = client.get_job_status(job_id)
    print(f"job {job_id}: {status}")
    return EXIT_CODES.get(status, 1)


def fetch_command(args: argparse.Namespace) -> int:
    """Copies the results of a job (by its submission id) or of an experiment's path or URI to --to."""
    from sami_ray.runtime.result_storage import ResultsError, download_results, results_from_logs

    try:
        source = args.source
        if "://" not in source and not Path(source).exists():  # then a submission id
            from ray.job_submission import JobSubmissionClient

            source = results_from_logs(JobSubmissionClient(args.address).get_job_logs(source))
        copied = download_results(source, args.to)
    except (ResultsError, OSError, RuntimeError) as err:
        print(f"sami-ray fetch: error: {str(err).splitlines()[0] if str(err) else type(err).__name__}", file=sys.stderr)
        return 2
    print(f"{len(copied)} files from {source} to {args.to}")
    return 0
