"""The in-process twin of the Ray runtime: the same session, schedule and parts in one process.

For a plain debugger, for fast end-to-end tests, and as the reference the Ray runtime is checked
against (same config and seed: the same env steps, episodes and updates). Calls run at once when
submitted, in submission order; there are no actor faults to recover from (an error ends the session
as ``failed``). No Ray here.
"""

from __future__ import annotations

from pathlib import Path

import torch

from sami_ray.algo.task_envs import EnvSpec
from sami_ray.config import Config
from sami_ray.replay.buffer import TrajectoryReplay
from sami_ray.replay.durable_replay import DurableReplay
from sami_ray.replay.replay_files import TrajectoryLog
from sami_ray.rundir import RunDir
from sami_ray.runtime.actor_logic import LearnerPart, RolloutPart
from sami_ray.runtime.session import OnCheckpoint, run_session


class Done:
    """A finished call's result."""

    def __init__(self, value):
        self.value = value


class InProcessBackend:
    worker_errors: tuple = ()
    learner_errors: tuple = ()

    def __init__(self, cfg: Config, env: EnvSpec, run_dir: RunDir, tasks: dict | None = None):
        torch.set_num_threads(cfg.runtime.learner_threads)  # as the learner actor: no oversubscription
        r = cfg.replay
        log = TrajectoryLog(run_dir.path / "replay", r.fsync) if r.durable else None
        self.replay = DurableReplay(TrajectoryReplay(cfg, env), log, r.snapshot_every)
        self.cfg, self.env, self.run_path, self.tasks = cfg, env, run_dir.path, tasks
        self.learner = self.make_learner()
        self.workers = [self.make_worker(i) for i in range(cfg.runtime.num_workers)]
        self.num_workers = len(self.workers)
        # the replay's own methods serve as the backend's (the Ray backend's are remote calls)
        self.replay_stats, self.replay_uids = self.replay.stats, self.replay.uids
        self.truncate_replay, self.pin_replay = self.replay.truncate, self.replay.pin

    def make_learner(self) -> LearnerPart:
        """The learner as its actor builds it: from the newest checkpoint of the run directory, if any."""
        rt = self.cfg.runtime
        return LearnerPart(self.cfg, self.env, rt.device, str(self.run_path), rt.max_consecutive_skips)

    def make_worker(self, i: int) -> RolloutPart:
        return RolloutPart(self.cfg, self.env, i, self.tasks)

    def sample(self, i: int, chunk: int, random_actions: bool, weights: Done | None) -> Done:
        trajs, report = self.workers[i].collect(chunk, random_actions, weights.value if weights else None)
        report["acked"] = [t.uid for t in trajs if self.replay.add(t)]
        return Done(report)

    def _next_batch(self):
        batch = self.replay.replay.sample()
        if batch is None:
            raise RuntimeError("the learner asked for a batch before any episode was stored")
        return batch

    def train(self, num_updates: int) -> Done:
        return Done(self.learner.train(num_updates, self._next_batch))

    def weights(self) -> Done:
        return Done(self.learner.weights())

    def wait(self, calls: list) -> Done:
        return calls[0]

    def ready(self, call: Done) -> bool:
        return True

    def get(self, call: Done):
        return call.value

    def flush(self, i: int) -> list[int]:
        return []  # inserts were acknowledged within the sample call

    def learner_counters(self) -> dict:
        return self.learner.counters()

    def learner_state(self) -> dict:
        return self.learner.state_dict()

    def replay_stats_call(self) -> Done:
        return Done(self.replay.stats())

    def shutdown(self) -> None:
        self.replay.close()


def run(
    cfg: Config, resume: Path | None = None, eval_episodes: int | None = None, on_checkpoint: OnCheckpoint | None = None
) -> dict:
    """The same as :func:`sami_ray.runtime.driver.run`, in this process and without Ray."""
    return run_session(cfg, resume, eval_episodes, InProcessBackend, on_checkpoint)
