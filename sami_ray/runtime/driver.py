"""The one place that wires every component: Ray actors, the training schedule, logs, checkpoints.

The driver owns the schedule. Workers sample in chunks and stream finished trajectories straight to
the replay actor; the learner trains in rounds whose size keeps ``updates ~= gradient_steps per
train_every env steps`` after ``learning_starts``. Sampling may run at most one round of chunks ahead
of learning, so sampling overlaps learning without changing the update-to-data ratio.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import ray
from tqdm import tqdm

from sami_ray import metrics as M
from sami_ray.algo.policy import Policy
from sami_ray.algo.specs import EnvSpec, env_factory, learner_spec, probe_env, replay_spec
from sami_ray.checkpoint import load_checkpoint, save_checkpoint
from sami_ray.config import Config, to_yaml
from sami_ray.eval.evaluate import evaluate_split
from sami_ray.runtime.actors import LearnerActor, ReplayActor, RolloutWorker
from sami_ray.rundir import RunDir

log = logging.getLogger("sami_ray")
MAX_UPDATES_PER_CALL = 64  # the learner reports back (metrics, new weights) at least this often


@dataclass
class Counters:
    env_steps: int = 0
    episodes: int = 0
    updates: int = 0
    version: int = 0
    skipped_updates: int = 0
    worker_versions: list = field(default_factory=list)  # newest weight version each worker acts with
    last_return: float = float("nan")
    returns_by_task: dict = field(default_factory=dict)


@dataclass
class Actors:
    replay: ray.actor.ActorHandle
    learner: ray.actor.ActorHandle
    workers: list


def required_updates(cfg: Config, env_steps: int) -> int:
    """Gradient steps due after ``env_steps``: gradient_steps per completed train_every round."""
    a = cfg.algo
    if env_steps < a.learning_starts:
        return 0
    return ((env_steps - a.learning_starts) // a.train_every + 1) * a.gradient_steps


def init_ray(cfg: Config) -> None:
    if ray.is_initialized():
        return
    if cfg.runtime.address:
        ray.init(address=cfg.runtime.address, log_to_driver=True)
    else:  # local mode: nothing listens beyond loopback
        ray.init(num_cpus=cfg.runtime.num_cpus or None, include_dashboard=False,
                 dashboard_host="127.0.0.1", log_to_driver=True)


def build_actors(cfg: Config, env: EnvSpec) -> Actors:
    lspec, rspec = learner_spec(cfg, env), replay_spec(cfg, env)
    cpus = ray.cluster_resources().get("CPU", 2)
    learner_cpus = min(cfg.runtime.learner_threads, max(cpus - 1, 1))
    worker_cpus = min(1.0, max(cpus - learner_cpus, 0.5) / cfg.runtime.num_workers)
    use_gpu = cfg.runtime.device == "cuda"
    replay = ReplayActor.options(num_cpus=0).remote(rspec)
    learner = LearnerActor.options(num_cpus=learner_cpus, num_gpus=1 if use_gpu else 0).remote(
        lspec, replay, cfg.runtime.learner_threads, cfg.runtime.device)
    workers = [RolloutWorker.options(num_cpus=worker_cpus).remote(cfg, lspec, i, replay)
               for i in range(cfg.runtime.num_workers)]
    return Actors(replay, learner, workers)


class Trainer:
    """The driver loop's state: in-flight calls, counters, weights, logs."""

    def __init__(self, cfg: Config, run: RunDir, actors: Actors, counters: Counters):
        self.cfg, self.run, self.actors, self.c = cfg, run, actors, counters
        self.submitted_steps = counters.env_steps
        self.worker_calls: dict = {}          # ref -> worker index
        self.train_call = None                # (ref, n_updates)
        self.weights_ref = actors.learner.weights.remote()
        self.weights_version = counters.version
        self.sent_version = [-1] * len(actors.workers)
        self.worker_steps = [0] * len(actors.workers)
        counters.worker_versions = [0] * len(actors.workers)
        self.tb = M.ScalarLog(run.path)
        m = cfg.runtime.envs_per_worker  # a worker steps all its envs together: chunks are multiples of M
        self.chunk = -(-cfg.runtime.chunk_steps // m) * m
        self.t0, self.steps0, self.updates0 = time.monotonic(), counters.env_steps, counters.updates

    # ---- scheduling ------------------------------------------------------------------------------
    def _lag_limit(self) -> int:
        cfg = self.cfg
        ahead = self.chunk * len(self.actors.workers)
        # one round of chunks ahead, plus the round that learning_starts itself makes due
        return (math.ceil(ahead / cfg.algo.train_every) + 1) * cfg.algo.gradient_steps

    def _submit_samples(self) -> None:
        cfg, busy = self.cfg, set(self.worker_calls.values())
        for i, worker in enumerate(self.actors.workers):
            if i in busy or self.submitted_steps >= cfg.algo.total_env_steps:
                continue
            chunk = min(self.chunk, cfg.algo.total_env_steps - self.submitted_steps)
            if required_updates(cfg, self.submitted_steps + chunk) - self.c.updates > self._lag_limit():
                continue  # learning is behind: wait instead of sampling further ahead
            weights = None
            if self.sent_version[i] < self.weights_version:
                weights, self.sent_version[i] = self.weights_ref, self.weights_version
            random_actions = self.submitted_steps < cfg.algo.learning_starts
            self.worker_calls[worker.sample.remote(chunk, random_actions, weights)] = i
            self.submitted_steps += chunk

    def _submit_training(self) -> None:
        if self.train_call is not None:
            return
        due = required_updates(self.cfg, self.c.env_steps) - self.c.updates
        if due > 0:
            n = min(due, MAX_UPDATES_PER_CALL)
            self.train_call = (self.actors.learner.train.remote(n), n)

    # ---- results ---------------------------------------------------------------------------------
    def _on_sample(self, i: int, result: dict) -> None:
        self.c.env_steps += result["env_steps"] - self.worker_steps[i]
        self.worker_steps[i] = result["env_steps"]
        self.c.worker_versions[i] = result["version"]
        for task_id, ret, length, version in result["episodes"]:
            self.c.episodes += 1
            self.c.last_return = ret
            self.c.returns_by_task[str(task_id)] = ret
            self.tb.scalars({M.RETURN_TASK.format(task=task_id): ret, M.RETURN_MEAN: ret,
                             M.EPISODE_LENGTH: length,
                             M.POLICY_LAG: self.weights_version - version}, self.c.env_steps)

    def _on_train(self, result: dict) -> None:
        self.c.updates, self.c.version = result["updates"], result["version"]
        self.c.skipped_updates = result["skipped_updates"]
        self.weights_ref = self.actors.learner.weights.remote()  # queued before the next train call
        self.weights_version = self.c.version
        self.tb.learner_metrics(result, self.c.env_steps)

    def _log_rates(self) -> dict:
        dt = max(time.monotonic() - self.t0, 1e-9)
        rates = {M.ENV_STEPS_PER_S: (self.c.env_steps - self.steps0) / dt,
                 M.UPDATES_PER_S: (self.c.updates - self.updates0) / dt,
                 M.UPDATES: self.c.updates, M.SKIPPED_UPDATES: self.c.skipped_updates}
        self.tb.scalars(rates, self.c.env_steps)
        return rates

    def step(self) -> None:
        """Submits what may run, waits for one result, and books it."""
        self._submit_training()
        self._submit_samples()
        pending = list(self.worker_calls) + ([self.train_call[0]] if self.train_call else [])
        if not pending:
            return
        done, _ = ray.wait(pending, num_returns=1)
        ref = done[0]
        if self.train_call and ref == self.train_call[0]:
            self.train_call = None
            self._on_train(ray.get(ref))
        else:
            self._on_sample(self.worker_calls.pop(ref), ray.get(ref))
        self.tb.flush_every(self.cfg.log.log_every_s)

    def finished(self) -> bool:
        return (self.c.env_steps >= self.cfg.algo.total_env_steps and not self.worker_calls
                and self.train_call is None and self.c.updates >= required_updates(self.cfg, self.c.env_steps))

    def drain(self) -> None:
        """Waits for in-flight calls so that counters and replay agree before a checkpoint."""
        for ref, i in list(self.worker_calls.items()):
            self._on_sample(i, ray.get(ref))
        self.worker_calls.clear()
        if self.train_call:
            self._on_train(ray.get(self.train_call[0]))
            self.train_call = None
        ray.get([w.flush.remote() for w in self.actors.workers])

    def checkpoint(self) -> Path:
        state = ray.get(self.actors.learner.state_dict.remote())
        counters = {k: v for k, v in asdict(self.c).items()}
        path = save_checkpoint(self.run.path, self.c.env_steps, state, counters, to_yaml(self.cfg),
                               self.cfg.log.keep_checkpoints)
        log.info("checkpoint %s", path)
        return path


def _progress(cfg: Config, c: Counters) -> tqdm:
    return tqdm(total=cfg.algo.total_env_steps, initial=c.env_steps, unit="step", dynamic_ncols=True,
                disable=not cfg.log.progress, desc=f"{cfg.env.family}/{cfg.algo.method}")


def _evaluate(cfg: Config, actors: Actors, env: EnvSpec, trainer: Trainer, episodes: int) -> dict:
    policy = Policy(learner_spec(cfg, env))
    policy.load_weights(*ray.get(actors.learner.weights.remote()))
    results = {}
    for split in cfg.env.eval_splits:
        per_task = evaluate_split(policy, env_factory(cfg, split), episodes, seed=100 + cfg.algo.seed)
        results[split] = {"mean": sum(per_task.values()) / len(per_task), "per_task": per_task}
        trainer.tb.scalars({M.EVAL_RETURN.format(split=split): results[split]["mean"]}, trainer.c.env_steps)
    return results


def run(cfg: Config, resume: Path | None = None, eval_episodes: int = 1) -> dict:
    """Trains until ``total_env_steps``; on Ctrl-C writes a checkpoint and shuts the actors down."""
    run = RunDir.resume(resume) if resume else RunDir.create(cfg)
    env = probe_env(cfg)
    init_ray(cfg)
    actors = build_actors(cfg, env)
    counters = Counters()
    if resume:
        state, saved, _ = load_checkpoint(run.path)
        counters = Counters(**saved)
        ray.get(actors.learner.load_state_dict.remote(state))
    trainer = Trainer(cfg, run, actors, counters)
    bar = _progress(cfg, counters)
    interrupted = False
    log.info("run directory %s", run.path)
    try:
        next_ckpt = cfg.log.checkpoint_every and (counters.env_steps // cfg.log.checkpoint_every + 1) * cfg.log.checkpoint_every
        while not trainer.finished():
            before = counters.env_steps
            trainer.step()
            bar.update(counters.env_steps - before)
            rates = trainer._log_rates() if counters.env_steps != before else None
            if rates:
                bar.set_postfix(sps=f"{rates[M.ENV_STEPS_PER_S]:.0f}", ret=f"{counters.last_return:.1f}",
                                upd=counters.updates, refresh=False)
            if next_ckpt and counters.env_steps >= next_ckpt:
                trainer.drain()
                trainer.checkpoint()
                next_ckpt += cfg.log.checkpoint_every
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted: writing a checkpoint and shutting down")
        trainer.drain()
    finally:
        bar.close()
    path = trainer.checkpoint()
    summary = {"run_dir": str(run.path), "checkpoint": str(path), "interrupted": interrupted,
               "counters": asdict(counters), "rates": trainer._log_rates(),
               "replay": ray.get(actors.replay.stats.remote())}
    if not interrupted and eval_episodes > 0:
        summary["eval"] = _evaluate(cfg, actors, env, trainer, eval_episodes)
    trainer.tb.close()
    run.write_summary(summary)
    for a in [actors.learner, actors.replay, *actors.workers]:
        ray.kill(a)
    return summary
