"""The one place that wires every component on Ray: the cluster, the actors, and the backend the
dispatcher talks to.

``run(cfg)`` starts Ray in-process (or joins ``runtime.address``), builds the replay, learner and
rollout-worker actors and runs a session (:mod:`sami_ray.runtime.session`) on them until
``total_env_steps``. ``run(cfg, resume=RUN_DIR)`` continues a stopped or crashed run: the learner
reloads its newest checkpoint and the replay its Arrow log, cut back to what that checkpoint covers.
With ``runtime.backend=inprocess`` the same session runs without Ray (:mod:`sami_ray.runtime.local`).
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import ray
from ray._private import ray_constants
from ray._private import utils as ray_utils
from ray.exceptions import (
    ActorUnavailableError,
    GetTimeoutError,
    NodeDiedError,
    ObjectLostError,
    RayActorError,
    WorkerCrashedError,
)
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from sami_ray import stopping
from sami_ray.algo.task_envs import EnvSpec
from sami_ray.config import Config, learner_resources
from sami_ray.rundir import RunDir
from sami_ray.runtime.actors import LearnerActor, ReplayActor, RolloutWorker
from sami_ray.runtime.dispatch import TrainingStopped
from sami_ray.runtime.session import OnCheckpoint, run_session

log = logging.getLogger("sami_ray")

# Where each actor goes, for a caller that runs the driver inside something else (a Tune trial):
# (role, index) -> Ray actor options, e.g. a placement-group bundle.
Placement = Callable[[str, int], dict]
# a worker call also fails this way when the worker's node dies (e.g. its result was on that node)
WORKER_ERRORS = (RayActorError, ObjectLostError, NodeDiedError, WorkerCrashedError)
RESTART_TIMEOUT_S = 180.0  # how long to wait for a restarting actor
# how long the end of a run waits for the replay to close its files (behind the inserts still queued)
REPLAY_CLOSE_TIMEOUT_S = 60.0
# each worker of a local Ray runs it first (Ray imports it by its dotted path)
WORKER_SETUP_HOOK = f"{stopping.__name__}.{stopping.guard_swallowed_stops.__name__}"


@dataclass
class Actors:
    replay: ray.actor.ActorHandle
    learner: ray.actor.ActorHandle
    workers: list


def init_ray(cfg: Config) -> None:
    """Joins ``runtime.address``, else starts a new in-process Ray on the loopback address: the one start
    of Ray for train, sweep, tune and eval."""
    if ray.is_initialized():
        return
    if cfg.runtime.address:
        _ray_init(address=cfg.runtime.address, log_to_driver=True)
        return
    # local mode: a new in-process Ray, never a cluster found here (README: what listens).
    # torch's CPU allocator in the actors (which inherit this environment) uses huge pages for
    # large tensors: ~20% on big learner batches (docs/performance.md)
    os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")
    # ray.init turns a node address of 127.0.0.1 into this machine's network address unless Ray is in
    # its single-machine mode (the flag it reads at that moment; on Linux only `ray start` reads it
    # otherwise): a local run has no other node to reach it
    cluster_mode, ray_constants.ENABLE_RAY_CLUSTER = ray_constants.ENABLE_RAY_CLUSTER, False
    try:
        # every worker guards against a stop's SIGTERM from its start, not only once our code runs in it:
        # a trial still importing when a stop came printed Ray's SystemExit as "Exception ignored ..."
        _ray_init(
            address="local",
            num_cpus=cfg.runtime.num_cpus or None,
            include_dashboard=False,
            dashboard_host="127.0.0.1",
            _node_ip_address="127.0.0.1",
            log_to_driver=True,
            runtime_env={"worker_process_setup_hook": WORKER_SETUP_HOOK},
        )
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = cluster_mode
    # this process owns the local Ray: at its exit after a stop, its workers go first (``shutdown_ray``);
    # registered once however often the process starts one
    atexit.unregister(_end_local_ray)
    atexit.register(_end_local_ray)


def _end_local_ray() -> None:
    if ray.is_initialized():
        shutdown_ray(after_a_stop=stopping.requested())


def shutdown_ray(after_a_stop: bool) -> None:
    """Ends the Ray this process started. After a stop signal its worker processes are killed first:
    Ray's own shutdown ends them with SIGTERM, whose handler in a Ray worker raises ``SystemExit``
    wherever that worker is, and one still importing its code (a trial Tune had just started) printed
    "Exception ignored ... Traceback" into the command's output. Whatever they hold is already saved
    (checkpoints, the replay's log, Tune's experiment state), as after ``kill -9``."""
    if after_a_stop:
        import psutil

        for proc in psutil.Process().children(recursive=True):
            with contextlib.suppress(psutil.Error):
                title = " ".join(proc.cmdline())
                if title.startswith("ray::") or "default_worker.py" in title:
                    proc.kill()
    ray.shutdown()


def _ray_init(**kwargs) -> None:
    """``ray.init``, keeping the CLI's stop handlers: Ray's Python side would set a SIGTERM handler that
    exits at once with code 1, before a final checkpoint (kept out here: it is set through this one
    function), and its C++ core one that aborts the process (replaced again after the start)."""
    if not stopping.installed():
        ray.init(**kwargs)
        return
    own = ray_utils.set_sigterm_handler
    ray_utils.set_sigterm_handler = lambda handler: None
    try:
        ray.init(**kwargs)
    finally:
        ray_utils.set_sigterm_handler = own
        stopping.install()


def _on_this_node() -> NodeAffinitySchedulingStrategy:
    """Replay and learner write the run directory: keep them on the driver's node."""
    return NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=False)


def _placed(placement: Placement | None, role: str, index: int, **default) -> dict:
    return {**default, **placement(role, index)} if placement else default


def actor_cpus(free: float, learner_threads: int, num_workers: int) -> tuple[float, float]:
    """CPUs the learner and each rollout worker ask for, out of the ``free`` CPUs the cluster has when
    the run starts (not its total: a job's entrypoint, or another run, may hold some), so that they all
    fit: a request that cannot fit would leave its actor pending, and the run waiting, for ever. With
    under half a CPU free they ask for none and share what there is (a warning says so)."""
    if free < 0.5:
        log.warning("only %.2f CPUs are free on the cluster: the run's actors reserve none and share them", free)
        return 0.0, 0.0
    learner = min(learner_threads, max(free - 1, free / 2))
    return learner, min(1.0, (free - learner) / num_workers)


def _sized_from_free_cpus(rt) -> tuple[float, float]:
    return actor_cpus(ray.available_resources().get("CPU", 0.0), rt.learner_threads, rt.num_workers)


def build_actors(
    cfg: Config, env: EnvSpec, run: RunDir, placement: Placement | None = None, tasks: dict | None = None
) -> Actors:
    """The replay, learner and rollout-worker actors; ``placement`` overrides where each goes (a Tune
    trial's placement-group bundles), ``tasks`` is the run's task-set document sent to the workers."""
    rt = cfg.runtime
    # a placement's bundles say what each actor holds; else they ask for what is free now
    learner_cpus, worker_cpus = (0.0, 0.0) if placement else _sized_from_free_cpus(rt)
    restarts = rt.max_actor_restarts
    name = f"sami-ray/{run.path.name}/"  # named actors: visible in `ray list actors`, found by tests
    replay_log = str(run.path / "replay") if cfg.replay.durable else None
    replay_name = name + "replay"
    replay = ReplayActor.options(
        name=replay_name,
        max_restarts=restarts,
        max_task_retries=-1,
        **_placed(placement, "replay", 0, num_cpus=0, scheduling_strategy=_on_this_node()),
    ).remote(cfg, env, replay_log, cfg.replay.fsync, cfg.replay.snapshot_every)
    extra = learner_resources(cfg)
    gpus = extra.pop("GPU", 1 if rt.device == "cuda" else 0)
    # with resources of its own the learner goes where they are (the run directory must then be on storage
    # every node shares, as for Tune trials over several nodes); else beside the driver, like the replay
    where = "DEFAULT" if extra else _on_this_node()
    learner = LearnerActor.options(
        name=name + "learner",
        max_restarts=restarts,
        **_placed(
            placement, "learner", 0, num_cpus=learner_cpus, num_gpus=gpus, resources=extra, scheduling_strategy=where
        ),
    ).remote(cfg, env, replay_name, rt.learner_threads, rt.device, str(run.path), rt.max_consecutive_skips)
    workers = [
        RolloutWorker.options(
            name=f"{name}worker-{i}",
            max_restarts=restarts,
            **_placed(placement, "worker", i, num_cpus=worker_cpus, scheduling_strategy="SPREAD"),
        ).remote(cfg, env, i, replay_name, tasks)
        for i in range(rt.num_workers)
    ]
    return Actors(replay, learner, workers)


def _when_available(call, timeout: float = RESTART_TIMEOUT_S):
    """Retries ``call`` while its actor is restarting (calls to it fail fast meanwhile)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return call()
        except ActorUnavailableError:
            if time.monotonic() > deadline:
                raise TrainingStopped(f"an actor did not come back within {timeout:.0f} s") from None
            time.sleep(0.5)


class RayBackend:
    """The dispatcher's calls as actor method calls; handles are object references."""

    worker_errors = WORKER_ERRORS
    learner_errors = (RayActorError,)

    def __init__(self, actors: Actors):
        self.actors, self.num_workers = actors, len(actors.workers)

    def sample(self, i: int, chunk: int, random_actions: bool, weights):
        return self.actors.workers[i].sample.remote(chunk, random_actions, weights)

    def train(self, num_updates: int):
        return self.actors.learner.train.remote(num_updates)

    def weights(self):
        return self.actors.learner.weights.remote()

    def wait(self, calls: list):
        return ray.wait(calls, num_returns=1)[0][0]

    def ready(self, call) -> bool:
        return bool(ray.wait([call], timeout=0)[0])

    def get(self, call):
        return ray.get(call)

    def flush(self, i: int) -> list[int]:
        return ray.get(self.actors.workers[i].flush.remote())

    def learner_counters(self) -> dict:
        return _when_available(lambda: ray.get(self.actors.learner.counters.remote()))

    def learner_state(self) -> dict:
        return ray.get(self.actors.learner.state_dict.remote())

    def replay_stats_call(self):
        return self.actors.replay.stats.remote()

    def replay_stats(self) -> dict:
        return ray.get(self.actors.replay.stats.remote())

    def replay_uids(self) -> list[int]:
        return ray.get(self.actors.replay.uids.remote())

    def truncate_replay(self, keep_below: int) -> int:
        return ray.get(self.actors.replay.truncate.remote(keep_below))

    def pin_replay(self, position: int) -> None:
        ray.get(self.actors.replay.pin.remote(position))

    def eval_runner(self, workers: int):
        """The final evaluation on evaluation actors; the training actors, idle by then, keep their CPUs."""
        from sami_ray.runtime.evaluation import ray_runner

        return ray_runner(workers, cpus_per_worker=0)

    def shutdown(self) -> None:
        try:  # a clean end of the replay's files first; a replay that is gone or stuck is killed as it is
            ray.get(self.actors.replay.close.remote(), timeout=REPLAY_CLOSE_TIMEOUT_S)
        except (RayActorError, ActorUnavailableError, GetTimeoutError, NodeDiedError, ObjectLostError):
            pass
        for actor in [self.actors.learner, self.actors.replay, *self.actors.workers]:
            ray.kill(actor, no_restart=True)


def run(
    cfg: Config,
    resume: Path | None = None,
    eval_episodes: int | None = None,
    placement: Placement | None = None,
    on_checkpoint: OnCheckpoint | None = None,
) -> dict:
    """Trains until ``total_env_steps``. Returns the run summary (also written to summary.json).
    ``cfg`` has passed :func:`sami_ray.preflight.check_runnable`, as ``run_session`` needs.

    ``placement`` and ``on_checkpoint`` are for a caller that runs the driver inside something else (a
    Tune trial): where each actor goes, and what to do with each checkpoint (see ``run_session``)."""
    if cfg.runtime.backend == "inprocess":
        from sami_ray.runtime.local import run as run_inprocess

        return run_inprocess(cfg, resume=resume, eval_episodes=eval_episodes, on_checkpoint=on_checkpoint)

    def ray_backend(cfg: Config, env: EnvSpec, run_dir: RunDir, tasks: dict) -> RayBackend:
        init_ray(cfg)
        return RayBackend(build_actors(cfg, env, run_dir, placement, tasks))

    return run_session(cfg, resume, eval_episodes, ray_backend, on_checkpoint)
