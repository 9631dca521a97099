"""Derives the component specs (learner, replay, environments) from the one run config."""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import gymnasium as gym

from sami_ray.algo.learner import LearnerSpec
from sami_ray.config import (Config, contrast_sampler, contrast_weight_rule, terminate_when_unhealthy,
                             uses_encoder)
from sami_ray.replay.buffer import ReplaySpec
from sami_ray.tasks import make_task_env
from sami_ray.tasks.faults import CrashingEnv


@dataclass(frozen=True)
class EnvSpec:
    obs_dim: int
    act_dim: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    num_tasks: int
    max_episode_steps: int


def make_env(cfg: Config, split: str | None = None, worker_id: int | None = None, index: int = 0,
             tasks: dict | None = None) -> gym.Env:
    """The task env of a split; every env of a split is built alike (seeds differ at reset).

    ``tasks``: the run's task-set document (sent by the driver); None reads the task file here."""
    env = make_task_env(cfg.env.family, split or cfg.env.train_split,
                        max_episode_steps=cfg.env.max_episode_steps or None,
                        expose_context=cfg.env.expose_context, task_sets=tasks,
                        terminate_when_unhealthy=terminate_when_unhealthy(cfg))
    crashes = cfg.env.crash_probability > 0 and worker_id is not None and (
        not cfg.env.crash_workers or worker_id in cfg.env.crash_workers)
    return CrashingEnv(env, cfg.env.crash_probability) if crashes else env


def env_factory(cfg: Config, split: str | None = None, worker_id: int | None = None,
                tasks: dict | None = None):
    """index -> env; fault injection applies only to rollout workers (``worker_id`` given)."""
    return partial(make_env, cfg, split, worker_id, tasks=tasks)


def probe_env(cfg: Config, tasks: dict | None = None) -> EnvSpec:
    env = make_env(cfg, tasks=tasks)
    try:
        obs_space, act_space = env.observation_space, env.action_space
        if not isinstance(act_space, gym.spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"env.family={cfg.env.family}: SAC needs a flat Box observation and action space")
        return EnvSpec(obs_dim=int(obs_space.shape[0]), act_dim=int(act_space.shape[0]),
                       action_low=tuple(float(x) for x in act_space.low),
                       action_high=tuple(float(x) for x in act_space.high),
                       num_tasks=int(env.get_wrapper_attr("num_tasks")),
                       max_episode_steps=int(env.get_wrapper_attr("_max_episode_steps")))
    finally:
        env.close()


def target_entropy(cfg: Config, env: EnvSpec) -> float:
    return -cfg.sac.target_entropy_scale * env.act_dim


def learner_spec(cfg: Config, env: EnvSpec) -> LearnerSpec:
    enc = uses_encoder(cfg)
    return LearnerSpec(
        obs_dim=env.obs_dim, act_dim=env.act_dim, action_low=env.action_low, action_high=env.action_high,
        hidden=cfg.sac.hidden, gamma=cfg.sac.gamma, tau=cfg.sac.tau, lr=cfg.sac.lr,
        init_alpha=cfg.sac.init_alpha, target_entropy=target_entropy(cfg, env),
        encoder_hidden=cfg.encoder.hidden if enc else 0, context_dim=cfg.encoder.context_dim,
        encoder_tau=cfg.encoder.momentum_tau, encoder_lr=cfg.encoder.lr,
        key_projection=cfg.encoder.key_projection, contrast_form=cfg.contrast.form,
        contrast_temperature=cfg.contrast.temperature, contrast_weight_rule=contrast_weight_rule(cfg),
        contrast_weight_coef=cfg.contrast.weight_coef, seed=cfg.algo.seed,
        precision=cfg.runtime.learner_precision)


def replay_spec(cfg: Config, env: EnvSpec) -> ReplaySpec:
    r, c = cfg.replay, cfg.contrast
    return ReplaySpec(
        num_tasks=env.num_tasks, max_len=env.max_episode_steps, obs_dim=env.obs_dim, act_dim=env.act_dim,
        hidden=cfg.encoder.hidden if uses_encoder(cfg) else 0, capacity_per_task=r.capacity_per_task,
        capacity_bytes=r.capacity_bytes, batch_mode=r.batch_mode, batch_trajectories=r.batch_trajectories,
        window=r.window, burn_in=r.burn_in, state_stride=r.state_stride,
        contrast_sampler=contrast_sampler(cfg), contrast_k=c.k,
        contrast_negatives=round(c.k * c.negative_ratio), contrast_window=c.window, seed=cfg.algo.seed + 1)
