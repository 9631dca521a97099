"""Where an experiment's results go, so that they outlive the Ray job, node or cluster that made them.

Inside a Ray job the entrypoint's working directory is Ray's temporary copy of the uploaded directory
(``<temp dir>/session_*/runtime_resources/working_dir_files/_ray_pkg_*``), deleted with the cluster or
its temp dir: a relative ``log.root`` there is taken under ``$SAMI_RAY_RESULTS`` instead (default
``~/sami-ray-results``, on the node that runs the entrypoint; like Tune's own ``~/ray_results``).

``log.storage`` (an absolute shared path or a pyarrow filesystem URI such as ``s3://bucket/dir``) is
where Tune keeps the experiment (``tune.RunConfig(storage_path=...)``): its state and each trial's
checkpoints, plus ``index.parquet`` and ``trials/<run>/`` with each run's small result files
(:data:`RESULT_FILES`), copied there when the trial's run ends. Replay and TensorBoard data stay in the
run directories under ``log.root``.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from sami_ray.fieldspec import ConfigError

RESULTS_ENV = "SAMI_RAY_RESULTS"
DEFAULT_RESULTS = "~/sami-ray-results"
# set by Ray's job supervisor for a job's entrypoint only (not for its tasks and actors)
JOB_CONFIG_ENV = "RAY_JOB_CONFIG_JSON_ENV_VAR"
WORKING_DIR_COPY = ("runtime_resources", "working_dir_files")
RESULT_FILES = ("config.yaml", "tasks.yaml", "summary.json", "train.log", "exploits.jsonl", "eval")
# the line a sweep prints first; `sami-ray fetch <job id>` reads it from the job's logs
RESULTS_LINE = "sami-ray: experiment results: "


class ResultsError(ConfigError):
    """A one-line reason why results cannot be put or found where they were asked for."""


def in_ray_job(env: dict | None = None, cwd: Path | None = None) -> bool:
    """True for a Ray job's entrypoint: Ray's job config variable is set, or the working directory is
    Ray's copy of an uploaded one."""
    env = os.environ if env is None else env
    parts = Path(cwd or os.getcwd()).resolve().parts
    in_copy = any(parts[i : i + 2] == WORKING_DIR_COPY for i in range(len(parts) - 1))
    return JOB_CONFIG_ENV in env or in_copy


def job_submission_id(env: dict | None = None) -> str:
    env = os.environ if env is None else env
    try:
        return json.loads(env.get(JOB_CONFIG_ENV, "{}")).get("metadata", {}).get("job_submission_id", "")
    except (ValueError, AttributeError):
        return ""


def job_log_root(root: str, env: dict | None = None, cwd: Path | None = None) -> str:
    """``log.root`` as a Ray job's entrypoint must use it: absolute, and not inside Ray's temporary
    copy of the working directory. Outside a job it is returned as given. Raises ResultsError."""
    env = os.environ if env is None else env
    if not in_ray_job(env, cwd):
        return root
    base = env.get(RESULTS_ENV) or os.path.expanduser(DEFAULT_RESULTS)
    if not os.path.isabs(base):
        raise ResultsError(
            f"log.root={root!r}: inside a Ray job a relative log.root goes under ${RESULTS_ENV}, "
            f"which must be an absolute path, got {base!r}"
        )
    resolved = os.path.normpath(os.path.join(base, os.path.expanduser(root)))
    if in_ray_job({}, Path(resolved)):
        raise ResultsError(
            f"log.root={resolved!r} is inside Ray's temporary copy of the job's working "
            f"directory, deleted with the cluster: give an absolute log.root outside it"
        )
    return resolved


def experiment_uri(storage: str, name: str) -> str:
    return f"{storage.rstrip('/')}/{name}"


def filesystem(uri: str):
    """(pyarrow filesystem, path) of a URI or a local path; a one-line error naming ``log.storage``."""
    import pyarrow.fs

    try:
        return pyarrow.fs.FileSystem.from_uri(uri if "://" in uri else str(Path(uri).resolve()))
    except (pyarrow.ArrowInvalid, pyarrow.ArrowNotImplementedError, OSError) as err:
        raise ResultsError(f"log.storage={uri!r}: {str(err).splitlines()[0]}") from None


def _beside(path: str) -> str:
    """The temporary name a file is written under before it replaces ``path`` in one step."""
    return f"{os.path.dirname(path)}/.{os.path.basename(path)}.tmp"


def write_bytes(fs, path: str, data: bytes) -> None:
    """Replaces the file at ``path`` on ``fs`` in one step (a reader never sees half)."""
    with fs.open_output_stream(_beside(path)) as f:
        f.write(data)
    fs.move(_beside(path), path)


def upload_file(local: Path, uri: str) -> None:
    """Copies one file to ``uri``, replacing what is there in one step (a reader never sees half)."""
    import pyarrow.fs

    fs, path = filesystem(uri)
    fs.create_dir(os.path.dirname(path), recursive=True)
    pyarrow.fs.copy_files(
        str(local), _beside(path), source_filesystem=pyarrow.fs.LocalFileSystem(), destination_filesystem=fs
    )
    fs.move(_beside(path), path)


def upload_run_results(run_dir: Path, uri: str) -> None:
    """A run directory's small result files (:data:`RESULT_FILES`) to ``uri``."""
    import pyarrow.fs

    fs, path = filesystem(uri)
    fs.create_dir(path, recursive=True)
    for name in RESULT_FILES:
        if (run_dir / name).exists():
            pyarrow.fs.copy_files(
                str(run_dir / name),
                f"{path}/{name}",
                source_filesystem=pyarrow.fs.LocalFileSystem(),
                destination_filesystem=fs,
            )


def download_results(uri: str, target: Path) -> list[str]:
    """An experiment's ``index.parquet`` and each trial's result files, from ``uri`` (a path or URI) to
    ``target``; returns the files copied. Tune's checkpoints and the runs' replay stay where they are."""
    import pyarrow.fs

    fs, path = filesystem(uri)
    if fs.get_file_info(f"{path}/index.parquet").type != pyarrow.fs.FileType.File:
        raise ResultsError(
            f"{uri}: no index.parquet there (is it the experiment's directory, and reachable from this machine?)"
        )
    sources = [f"{path}/index.parquet"]
    for trial in fs.get_file_info(pyarrow.fs.FileSelector(f"{path}/trials", allow_not_found=True)):
        sources += [
            f"{trial.path}/{n}"
            for n in RESULT_FILES
            if fs.get_file_info(f"{trial.path}/{n}").type != pyarrow.fs.FileType.NotFound
        ]
    copied = []
    for source in sources:
        dest = target / os.path.relpath(source, path)
        dest.parent.mkdir(parents=True, exist_ok=True)
        pyarrow.fs.copy_files(
            source, str(dest), source_filesystem=fs, destination_filesystem=pyarrow.fs.LocalFileSystem()
        )
        copied.append(str(dest))
    return copied


def results_from_logs(logs: str) -> str:
    """The experiment's results location, as the sweep printed it in its job's logs."""
    found = re.findall(rf"^{re.escape(RESULTS_LINE)}(\S+)", logs, flags=re.M)
    if not found:
        raise ResultsError(f"the job's logs have no line '{RESULTS_LINE}...' (is it a sweep or a search?)")
    return found[-1]
