"""`sami-ray sweep` and `sami-ray tune`: a grid or a search of whole runs, scheduled by Ray Tune.

Every trial's config is validated before Ray starts. The experiment lives in ``<log.root>/<name>/``:
Tune's state, ``trials/<family>-<method>-s<seed>-<trial id>/`` (one run directory per trial, the same
layout as `sami-ray train`) and ``index.parquet``. With ``log.storage`` Tune keeps its state and the
checkpoints in ``<log.storage>/<name>/`` instead, beside a copy of the index and of each trial's result
files (:mod:`sami_ray.runtime.result_storage`). Submitting the same name again continues the
experiment (``Tuner.restore``): finished trials are kept, unfinished and errored ones resume from their
newest checkpoint.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
from pathlib import Path
from typing import TextIO

import ray
from ray import tune

from sami_ray import stopping
from sami_ray.config import (
    Config,
    ConfigError,
    config_from_dict,
    merge_overrides,
    preset_values,
    read_config_data,
    read_yaml,
)
from sami_ray.rundir import read_summary
from sami_ray.runtime.continuation import check_continuation, experiment_record, write_record
from sami_ray.runtime.driver import init_ray, shutdown_ray
from sami_ray.runtime.experiment import (
    ExperimentFile,
    TrialSetupError,
    axis_bases,
    check_all,
    grid_combinations,
    read_search_file,
    read_sweep_file,
    resources_of,
    search_combinations,
)
from sami_ray.runtime.index import IndexCallback, print_ending
from sami_ray.runtime.result_storage import (
    RESULTS_LINE,
    experiment_uri,
    filesystem,
    in_ray_job,
    job_log_root,
    job_submission_id,
    write_bytes,
)
from sami_ray.runtime.shared_storage import check_shared_storage
from sami_ray.runtime.trial import BASE_AXIS, train_trial

log = logging.getLogger("sami_ray")
TRIALS_DIR = "trials"


def not_the_result_files_warning(record: logging.LogRecord) -> bool:
    """A log filter: drops Tune's warning that no trial has a result.json or progress.csv (their
    loggers are off)."""
    return not record.getMessage().startswith("Failed to fetch metrics")


def _axis_base(exp: ExperimentFile, axis: str, value: str) -> dict:
    if axis == BASE_AXIS:
        return read_yaml(Path(value))
    try:
        return preset_values(value)
    except ConfigError as err:
        raise ConfigError(f"{exp.path}: {err}") from None


def load_bases(
    config: Path | None, overrides: list[str], exp: ExperimentFile, address: str | None, preset: str | None = None
) -> dict:
    """Every base config as data: ``""`` for ``--config`` and ``--preset`` (else the file's ``preset``),
    and one per file of a ``base`` axis or per name of a ``preset`` axis, each with the file's ``set``
    fields, the command line's ``--set`` and the Ray address applied: ``--address``, else
    ``$RAY_ADDRESS``, else none (Ray starts in-process)."""
    address = address or os.environ.get("RAY_ADDRESS")  # set for the entrypoint of a Ray job
    extra = (
        [f"{k}={json.dumps(v)}" for k, v in exp.fixed.items()]
        + list(overrides)
        + ([f"runtime.address={address}"] if address else [])
    )
    bases = {"": read_config_data(config, preset or exp.preset or None)}
    bases.update({value: _axis_base(exp, axis, value) for axis, value in axis_bases(exp)})
    for key in bases:
        bases[key] = merge_overrides(bases[key], extra)
        config_from_dict(bases[key])  # the base alone, for errors that name no trial
    root = job_log_root(config_from_dict(bases[""]).log.root)  # where the experiment lives
    bases[""] = merge_overrides(bases[""], [f"log.root={json.dumps(root)}"])
    return bases


def _domain(spec: dict):
    kind, args = next(iter(spec.items()))
    if kind == "choice":
        return tune.choice(list(args))
    return {"loguniform": tune.loguniform, "uniform": tune.uniform, "randint": tune.randint}[kind](*args)


def _scheduler(exp: ExperimentFile):
    s = {k: v for k, v in exp.scheduler.items() if k != "type"}
    if exp.scheduler["type"] == "asha":
        return tune.schedulers.ASHAScheduler(
            time_attr="training_iteration",
            max_t=s.get("max_t", 100),
            grace_period=s.get("grace_period", 1),
            reduction_factor=s.get("reduction_factor", 2),
        )
    if exp.scheduler["type"] == "pbt":
        return tune.schedulers.PopulationBasedTraining(
            time_attr="training_iteration",
            perturbation_interval=s.get("perturbation_interval", 1),
            hyperparam_mutations={k: _domain(v) for k, v in s.get("mutations", {}).items()},
            quantile_fraction=s.get("quantile_fraction", 0.5),
            resample_probability=s.get("resample_probability", 0.25),
            synch=True,
        )
    return None


def _searcher(exp: ExperimentFile):
    if exp.searcher != "optuna":
        return None
    try:
        import optuna  # noqa: F401
        from ray.tune.search.optuna import OptunaSearch
    except ImportError:
        raise ConfigError(f"{exp.path}: searcher=optuna needs the tune extra: pip install '.[tune]'") from None
    return OptunaSearch()


def _trainable(bases: dict, exp: ExperimentFile, directory: Path, stored: str, reuse: Path | None = None):
    fn = tune.with_parameters(
        train_trial,
        bases=bases,
        runs_root=str(directory / TRIALS_DIR),
        eval_episodes=exp.eval_episodes,
        results_uri=f"{stored}/{TRIALS_DIR}" if stored else "",
        reuse_root=str(reuse.resolve()) if reuse else "",
    )
    # a trial's bundles follow its own config (runtime.num_workers may be one of the swept fields); the
    # request reads no file: the trial's config was validated before the experiment started
    return tune.with_resources(fn, lambda config: resources_of(bases, exp, config))


def _stored(storage: str, directory: Path) -> str:
    """The experiment's URI on ``log.storage``, or "" (Tune keeps it in ``directory``); printed with the
    run directories' place, first thing in a job's logs."""
    stored = experiment_uri(storage, directory.name) if storage else ""
    print(
        f"{RESULTS_LINE}{stored or directory}\nsami-ray: run directories: {directory / TRIALS_DIR}"
        + (f" (job {job_submission_id()})" if in_ray_job() else ""),
        flush=True,
    )
    return stored


def _tuner(
    bases: dict, exp: ExperimentFile, directory: Path, param_space: dict, search: bool, reuse: Path | None = None
) -> tune.Tuner:
    storage = config_from_dict(bases[""]).log.storage
    stored = _stored(storage, directory)
    experiment = stored or str(directory)  # where Tune keeps the experiment
    trainable = _trainable(bases, exp, directory, stored, reuse)
    if tune.Tuner.can_restore(experiment):
        log.info("continuing %s", experiment)
        forget_pending_decisions(experiment)
        return tune.Tuner.restore(experiment, trainable, resume_errored=True)
    tune_config = tune.TuneConfig(
        metric=exp.metric if search else None,
        mode=exp.mode if search else None,
        num_samples=exp.num_samples if search else 1,
        scheduler=_scheduler(exp) if search else None,
        search_alg=_searcher(exp) if search else None,
        max_concurrent_trials=exp.max_concurrent_trials or None,
    )
    run_config = tune.RunConfig(
        name=directory.name,
        storage_path=storage or str(directory.parent),
        callbacks=[IndexCallback(directory, bases, stored)],
        verbose=1,
        checkpoint_config=tune.CheckpointConfig(num_to_keep=4 if exp.scheduler["type"] == "pbt" else 2),
    )
    return tune.Tuner(trainable, param_space=param_space, tune_config=tune_config, run_config=run_config)


# Tune's experiment state: what its controller remembers to do with a trial once its checkpoint is saved
STATE_FILES, PENDING_DECISIONS = "experiment_state-*.json", ("_cached_trial_decisions", "_queued_trial_decisions")


def forget_pending_decisions(experiment: str) -> list[str]:
    """Clears, in every saved experiment state of ``experiment`` (a path or a URI), the decisions Tune
    keeps for trials whose checkpoint save was in flight; returns the trials that had one.

    A trial lost between a result and Tune's save of its checkpoint (its node died) leaves a STOP
    there, and Tune restores it: the resumed trial was then stopped right after its first checkpoint
    and counted as finished, its run never completed (Ray 2.61). A restarted experiment has no save in
    flight, so no such decision can still be meant."""
    import fnmatch

    import pyarrow.fs

    fs, path = filesystem(experiment)
    forgotten = []
    for info in fs.get_file_info(pyarrow.fs.FileSelector(path)):
        if info.type != pyarrow.fs.FileType.File or not fnmatch.fnmatch(info.base_name, STATE_FILES):
            continue
        with fs.open_input_stream(info.path) as f:
            state = json.loads(f.readall())
        runner = state.get("runner_data", {})
        pending = sorted({t for key in PENDING_DECISIONS for t in runner.get(key) or {}})
        if not pending:
            continue
        forgotten += pending
        for key in PENDING_DECISIONS:
            runner[key] = {}
        write_bytes(fs, info.path, json.dumps(state).encode())  # in one step: Tune never reads half a state
    if forgotten:
        log.info(
            "forgot Tune's pending decisions for %s (their checkpoint saves ended with the last run)",
            ", ".join(sorted(set(forgotten))),
        )
    return forgotten


def _stop_tune() -> None:
    """A stop signal during the experiment: Tune's own graceful stop (it saves the experiment's state
    one last time), which it also takes from SIGUSR1; before Tune listens, the usual interrupt."""
    if not callable(signal.getsignal(signal.SIGUSR1)):
        raise KeyboardInterrupt
    os.kill(os.getpid(), signal.SIGUSR1)


def unfinished_trials(results, early_stopping: bool) -> list[str]:
    """The trials Tune holds as ended without an error whose run did not complete: its last report was
    not the final one with status ``completed``, or its run directory, where this machine can see it,
    has no completed summary.json. A scheduler that stops trials early (ASHA) ends runs on purpose."""
    unfinished = []
    for result in results:
        if result.error is not None or early_stopping:
            continue
        metrics = result.metrics or {}
        status = metrics.get("status") if metrics.get("final") else None
        run_dir = Path(metrics["run_dir"]) if metrics.get("run_dir") else None
        if run_dir is not None and run_dir.is_dir():
            status = (read_summary(run_dir) or {}).get("status")
        if status != "completed":
            unfinished.append(f"{run_dir or Path(result.path).name}: {status or 'no final summary'}")
    return unfinished


def _run(
    bases: dict,
    exp: ExperimentFile,
    name: str,
    param_space: dict,
    search: bool,
    json_out: TextIO | None = None,
    reuse: Path | None = None,
) -> int:
    cfg: Config = config_from_dict(bases[""])  # where the experiment lives, which Ray it joins
    directory = (Path(cfg.log.root) / name).resolve()
    _continuation(bases, exp, directory, search)
    _quiet_tune()
    started_ray = not ray.is_initialized()
    init_ray(cfg)
    _check_storage(cfg, directory, started_ray)
    results, setup_error = None, None
    try:
        with stopping.deferred_to(_stop_tune):
            results = _tuner(bases, exp, directory, param_space, search, reuse).fit()
    except TrialSetupError as err:  # raised in Tune's controller, while it created a trial
        setup_error = err
    finally:
        counts = None if results is None else (len(results), sum(1 for r in results if r.error is not None))
        print_ending(directory, json_out, counts)
    if started_ray:
        shutdown_ray(after_a_stop=stopping.requested())
    if setup_error is not None:
        print(f"sami-ray: error: {setup_error}", file=sys.stderr)
        return setup_error.exit_code
    if stopping.requested():
        print(
            f"sami-ray: stopped; Tune saved the experiment: the same command continues it ({directory})",
            file=sys.stderr,
        )
        return stopping.EXIT_CODE
    return _exit_code(results, directory, search and exp.scheduler["type"] == "asha")


def _check_storage(cfg: Config, directory: Path, started_ray: bool) -> None:
    """On several nodes: the experiment's place must be one every node sees (before any trial starts)."""
    where = experiment_uri(cfg.log.storage, directory.name) if cfg.log.storage else str(directory)
    try:
        check_shared_storage(where, cfg.log.storage)
    except ConfigError:
        if started_ray:
            shutdown_ray(after_a_stop=False)
        raise


def _continuation(bases: dict, exp: ExperimentFile, directory: Path, search: bool) -> None:
    """Before Ray starts: a saved experiment is continued only where it is the one asked for (else a
    one-line error); a new one records what it runs, for the next continuation's check."""
    storage = config_from_dict(bases[""]).log.storage
    experiment = experiment_uri(storage, directory.name) if storage else str(directory)
    swept = [*exp.axes, *exp.scheduler.get("mutations", {})]
    record = experiment_record(bases, swept, None if search else grid_combinations(exp))
    check_continuation(experiment, record, experiment)
    if not tune.Tuner.can_restore(experiment):
        write_record(experiment, record)


def _quiet_tune() -> None:
    # Tune's own per-trial result loggers (result.json, progress.csv, TensorBoard) would duplicate each
    # run's own TensorBoard log and the index, at a cost on every report
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    # SIGINT and SIGTERM reach Tune as its SIGUSR1 (see _stop_tune), so both stop an experiment alike
    os.environ["TUNE_DISABLE_SIGINT_HANDLER"] = "1"
    logging.getLogger("ray.tune.analysis.experiment_analysis").addFilter(not_the_result_files_warning)


def _exit_code(results, directory: Path, asha: bool) -> int:
    """1 (with a line each) where trials failed or ended without a completed run, else 0."""
    errors = sum(1 for r in results if r.error is not None)
    unfinished = unfinished_trials(results, asha)
    if errors:
        print(f"sami-ray: error: {errors} of {len(results)} trials failed (see {directory})")
    for trial in unfinished:
        print(f"sami-ray: error: trial ended without a completed run: {trial}")
    return 1 if errors or unfinished else 0


def sweep(
    config: Path | None,
    grid: Path,
    overrides: list[str],
    name: str = "",
    address: str | None = None,
    json_out: TextIO | None = None,
    reuse: Path | None = None,
    preset: str | None = None,
) -> int:
    """A grid of runs; with ``reuse`` (a folder of completed run directories, as ``sami-ray reproduce``
    keeps them), a trial whose run is there is copied in, not trained."""
    if reuse is not None and not reuse.is_dir():
        raise ConfigError(f"--reuse {reuse}: not a folder (of completed run directories)")
    exp = read_sweep_file(grid)
    bases = load_bases(config, overrides, exp, address, preset)
    configs = check_all(bases, exp, grid_combinations(exp))
    log.info("%d trials validated", len(configs))
    axes = {k: tune.grid_search(list(v)) for k, v in exp.axes.items()}
    return _run(bases, exp, name or grid.stem, axes, False, json_out, reuse)


def search(
    config: Path | None,
    space: Path,
    overrides: list[str],
    name: str = "",
    address: str | None = None,
    json_out: TextIO | None = None,
    preset: str | None = None,
) -> int:
    exp = read_search_file(space)
    bases = load_bases(config, overrides, exp, address, preset)
    check_all(bases, exp, search_combinations(exp))
    return _run(bases, exp, name or space.stem, {k: _domain(v) for k, v in exp.axes.items()}, True, json_out)
