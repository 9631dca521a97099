"""One training session on any backend (Ray actors or in-process parts): run directory, counters, the
dispatch loop, checkpoints, the final summary. No Ray here.

How a session ends (``status`` in summary.json; the CLI's exit code in brackets):
``completed`` [0]; ``interrupted`` by Ctrl-C [130]; ``stopped: ...`` when the run cannot go on (NaN/Inf
updates, every worker lost) [3]; ``failed: ...`` on any other error (a full disk, an env that cannot
be rebuilt) [4]. Every ending writes a final checkpoint of the last good weights when the learner can
still give them.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict
from functools import partial
from pathlib import Path

from sami_ray.algo.task_envs import EnvSpec, probe_env
from sami_ray.checkpoint import load_checkpoint, save_checkpoint
from sami_ray.config import Config, task_document, to_yaml
from sami_ray.eval.protocol import EvalIncomplete, evaluate_final
from sami_ray.provenance import code_version
from sami_ray.rundir import RunDir
from sami_ray.runtime.dispatch import Counters, Dispatcher, TrainingStopped
from sami_ray.runtime.reporter import Reporter
from sami_ray.runtime.schedule import Schedule, chunk_for_lag, worker_chunk
from sami_ray.tasks.tasksets import freeze_task_sets

log = logging.getLogger("sami_ray")


def one_line(err: BaseException) -> str:
    """``Type: first line`` of an error, unwrapping a remote call's error to its cause."""
    cause = getattr(err, "cause", None) or err
    text = (str(cause).strip().splitlines() or [""])[0]
    return f"{type(cause).__name__}: {text}"[:300]


def _counters(run_dir: RunDir, resume: Path | None) -> tuple[Counters, int | None]:
    """The checkpoint's counters and the replay position it covers (None: fresh, or an older format)."""
    if not resume:
        return Counters(), None
    saved = load_checkpoint(run_dir.path)[1]
    counters = Counters(**{k: v for k, v in saved.items() if k in Counters.__dataclass_fields__})
    position = saved.get("replay_position", -1)
    return counters, position if position >= 0 else None


# Called with each checkpoint's path and {"counters", "return_recent"}; after the last one with the
# summary too. A Tune trial reports its checkpoints to Tune this way.
OnCheckpoint = Callable[[Path, dict], None]


def run_session(
    cfg: Config,
    resume: Path | None,
    eval_episodes: int | None,
    make_backend: Callable[[Config, EnvSpec, RunDir, dict], object],
    on_checkpoint: OnCheckpoint | None = None,
) -> dict:
    """Trains until ``total_env_steps``, then evaluates ``eval_episodes`` per task (None: ``eval.episodes``).
    Returns the run summary (also written to summary.json). ``cfg`` has passed
    :func:`sami_ray.preflight.check_runnable` (with ``resume``, on that run directory): the CLI or the
    Tune trial that starts the run calls it once, before this.

    The run's task sets are read once here and saved in the run directory (a resume reads that copy);
    the backend gets them as data, so no process elsewhere reads task files."""
    eval_episodes = cfg.eval.episodes if eval_episodes is None else eval_episodes
    run_dir = RunDir.resume(resume) if resume else RunDir.create(cfg)  # locks the run directory
    try:
        counters, replay_position = _counters(run_dir, resume)
        tasks = freeze_task_sets(cfg.env.family, run_dir.path, partial(task_document, cfg))
        env = probe_env(cfg, tasks)
        backend = make_backend(cfg, env, run_dir, tasks)
        try:
            return _train(
                cfg,
                run_dir,
                env,
                backend,
                counters,
                replay_position,
                eval_episodes,
                on_checkpoint or (lambda path, info: None),
            )
        finally:
            backend.shutdown()
    finally:
        run_dir.close()  # releases the run directory's lock


def _train(
    cfg: Config,
    run_dir: RunDir,
    env: EnvSpec,
    backend,
    counters: Counters,
    replay_position: int | None,
    eval_episodes: int | None,
    on_checkpoint: OnCheckpoint,
) -> dict:
    code = code_version()
    log.info(
        "run directory %s; code: commit %s%s", run_dir.path, code["commit"], " (modified)" if code["dirty"] else ""
    )
    dropped = _align_replay(backend, counters, replay_position)
    reporter = Reporter(cfg, run_dir.path, counters.env_steps, counters.updates)
    d = _dispatcher(cfg, env, backend, counters, reporter)

    def save() -> None:
        on_checkpoint(_checkpoint(cfg, run_dir, d), _progress_info(d, reporter))

    status = _drive(cfg, d, save)
    summary = {**_summary(cfg, run_dir, d, backend, reporter, status, dropped), "code": code}
    if status == "completed" and eval_episodes > 0:
        weights = backend.get(backend.weights())
        try:
            summary["eval"] = evaluate(
                cfg, backend, weights, reporter, counters.env_steps, eval_episodes, Path(summary["checkpoint"])
            )
        except EvalIncomplete as err:  # the run is complete and its checkpoint written: only the evaluation waits
            summary["eval_missing"] = eval_missing(err, run_dir.path, eval_episodes)
            log.warning(
                "final evaluation not finished: %s; finish it with: %s", err, summary["eval_missing"]["command"]
            )
    summary["wall_s"] = reporter.elapsed()  # this session's, the final evaluation included
    reporter.close()
    run_dir.write_summary(summary)
    if summary["checkpoint"]:
        on_checkpoint(Path(summary["checkpoint"]), {**summary, **_progress_info(d, reporter)})
    return summary


def _align_replay(backend, counters: Counters, replay_position: int | None) -> int:
    """The replay cut back to exactly what the checkpoint covers; returns how many trajectories went."""
    # what was acknowledged after the checkpoint (before a hard crash) is dropped, and its env steps are
    # collected again from the checkpoint's counters
    dropped = backend.truncate_replay(replay_position) if replay_position is not None else 0
    if counters.acknowledged and not backend.replay_stats()["trajectories"]:
        # a replay directory from before checkpoints pinned their files, or damaged beyond its snapshots:
        # learning must wait for new episodes, not for trajectories that are gone
        log.warning(
            "the replay holds none of the %d trajectories the checkpoint covers: learning resumes "
            "once new episodes arrive",
            counters.acknowledged,
        )
        counters.acknowledged = 0
    return dropped


def _dispatcher(cfg: Config, env: EnvSpec, backend, counters: Counters, reporter: Reporter) -> Dispatcher:
    rt = cfg.runtime
    steps = chunk_for_lag(rt.chunk_steps, rt.max_policy_lag, cfg.algo, rt.num_workers)
    if steps < rt.chunk_steps:
        log.info(
            "runtime.max_policy_lag=%d: %d env steps per worker call (not %d)", rt.max_policy_lag, steps, rt.chunk_steps
        )
    schedule = Schedule(cfg.algo, worker_chunk(steps, rt.envs_per_worker), rt.num_workers, rt.max_policy_lag)
    uid_limit = env.num_tasks * cfg.replay.capacity_per_task
    return Dispatcher(schedule, backend, counters, reporter, rt.max_consecutive_skips, uid_limit=uid_limit)


def _summary(
    cfg: Config, run_dir: RunDir, d: Dispatcher, backend, reporter: Reporter, status: str, dropped: int
) -> dict:
    """``summary.json`` before the final evaluation, with the final checkpoint written."""
    c = d.c
    rates = reporter.rates(c.env_steps, c.updates, c.skipped_updates)
    steady = reporter.steady()  # of the training, not of the final save
    checkpoint = _final_checkpoint(cfg, run_dir, d)
    return {
        "run_dir": str(run_dir.path),
        "status": status,
        "interrupted": status == "interrupted",
        "checkpoint": checkpoint,
        "counters": asdict(c),
        "rates": rates,
        "steady": steady,
        "policy_lag": {**reporter.policy_lag(), "bound": cfg.runtime.max_policy_lag or None},
        "replay": _or_none(backend.replay_stats),
        "delivery": _or_none(d.delivery_report),
        "learner": d.last_learner_metrics,
        "resume": {"replay_dropped_after_checkpoint": dropped},
    }


def _progress_info(d: Dispatcher, reporter: Reporter) -> dict:
    return {"counters": asdict(d.c), "return_recent": reporter.recent_return()}


def _drive(cfg: Config, d: Dispatcher, save: Callable[[], None]) -> str:
    """The loop until the schedule is done; returns how it ended."""
    try:
        _loop(cfg, d, save)
        d.drain()  # the last inserts' acknowledgements
        return "completed"
    except KeyboardInterrupt:
        log.warning("interrupted: writing a checkpoint and shutting down")
        d.drain()
        return "interrupted"
    except TrainingStopped as err:
        log.error("%s", err)
        return f"stopped: {err}"
    except Exception as err:  # noqa: BLE001 - any other fault ends the run with the last good weights
        log.exception("unexpected error: %s", one_line(err))
        return f"failed: {one_line(err)}"


def _loop(cfg: Config, d: Dispatcher, save: Callable[[], None]) -> None:
    c, every = d.c, cfg.log.checkpoint_every
    next_ckpt = (c.env_steps // every + 1) * every if every else None
    while not d.finished():
        before = c.env_steps
        d.step()
        if c.env_steps == before:
            continue
        d.report.progress(c.env_steps - before, c.env_steps, c.updates, c.skipped_updates)
        if next_ckpt and c.env_steps >= next_ckpt:
            d.drain()
            save()
            next_ckpt += every


def _checkpoint(cfg: Config, run_dir: RunDir, d: Dispatcher) -> Path:
    try:
        d.c.replay_position = d.b.replay_stats()["inserted_total"]
    except Exception as err:  # noqa: BLE001 - after a replay fault: a resume then keeps its whole log
        log.error("replay position unknown (%s): a resume keeps the whole replay log", one_line(err))
        d.c.replay_position = -1
    path = save_checkpoint(
        run_dir.path, d.c.env_steps, d.b.learner_state(), asdict(d.c), to_yaml(cfg), cfg.log.keep_checkpoints
    )
    log.info("checkpoint %s", path)
    if d.c.replay_position >= 0:
        # after the save: a crash before the pin leaves the previous one, which keeps more, not less
        try:
            d.b.pin_replay(d.c.replay_position)
        except Exception as err:  # noqa: BLE001 - the checkpoint stands; a resume may then keep less
            log.error(
                "replay pin failed (%s): a resume from this checkpoint may find fewer trajectories", one_line(err)
            )
    return path


def _final_checkpoint(cfg: Config, run_dir: RunDir, d: Dispatcher) -> str | None:
    try:
        return str(_checkpoint(cfg, run_dir, d))
    except Exception as err:  # noqa: BLE001 - e.g. the disk is full: the previous checkpoint stands
        log.error("final checkpoint failed: %s", one_line(err))
        return None


def _or_none(call: Callable[[], dict]) -> dict | None:
    try:
        return call()
    except Exception as err:  # noqa: BLE001 - a failed run's replay may be gone; the summary still lands
        log.error("summary: %s", one_line(err))
        return None


def eval_missing(err: EvalIncomplete, run_dir: Path, episodes: int) -> dict:
    """What summary.json says of a final evaluation that could not finish, and the command that does it."""
    return {
        "episodes": err.missing,
        "of": err.total,
        "reason": err.reason,
        "command": f"sami-ray eval {run_dir} --episodes {episodes}",
    }


def evaluate(
    cfg: Config, backend, weights: tuple[int, dict], reporter: Reporter, env_steps: int, episodes: int, checkpoint: Path
) -> dict:
    """The evaluation protocol of ``sami-ray eval`` on the final checkpoint, on the backend's runner."""
    runner = backend.eval_runner(cfg.eval.workers) if hasattr(backend, "eval_runner") else None
    results = evaluate_final(cfg, checkpoint, weights, episodes, runner)
    for split, r in results.items():
        reporter.evaluation(split, r["mean"], env_steps)
    return results
