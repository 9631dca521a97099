"""The run's task environments from the one config: how each is built, and their shapes (``EnvSpec``).
The learner, policy and replay take the config's sections themselves, plus these shapes."""

from __future__ import annotations

from functools import partial

import gymnasium as gym

from sami_ray.config import Config, task_document, task_family, terminate_when_unhealthy
from sami_ray.tasks import make_task_env
from sami_ray.tasks.faults import CrashingEnv
from sami_ray.types import EnvSpec

__all__ = ["EnvSpec", "env_factory", "make_env", "probe_env"]


def make_env(
    cfg: Config, split: str | None = None, worker_id: int | None = None, index: int = 0, tasks: dict | None = None
) -> gym.Env:
    """The task env of a split; every env of a split is built alike (seeds differ at reset).

    ``tasks``: the run's task-set document (sent by the driver); None reads the task file here."""
    env = make_task_env(
        task_family(cfg),
        split or cfg.env.train_split,
        max_episode_steps=cfg.env.max_episode_steps or None,
        expose_context=cfg.env.expose_context,
        task_sets=tasks if tasks is not None else task_document(cfg),
        terminate_when_unhealthy=terminate_when_unhealthy(cfg),
    )
    crashes = (
        cfg.env.crash_probability > 0
        and worker_id is not None
        and (not cfg.env.crash_workers or worker_id in cfg.env.crash_workers)
    )
    return CrashingEnv(env, cfg.env.crash_probability) if crashes else env


def env_factory(cfg: Config, split: str | None = None, worker_id: int | None = None, tasks: dict | None = None):
    """index -> env; fault injection applies only to rollout workers (``worker_id`` given)."""
    return partial(make_env, cfg, split, worker_id, tasks=tasks)


def probe_env(cfg: Config, tasks: dict | None = None) -> EnvSpec:
    env = make_env(cfg, tasks=tasks)
    try:
        obs_space, act_space = env.observation_space, env.action_space
        if not isinstance(act_space, gym.spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"env.family={cfg.env.family}: SAC needs a flat Box observation and action space")
        return EnvSpec(
            obs_dim=int(obs_space.shape[0]),
            act_dim=int(act_space.shape[0]),
            action_low=tuple(float(x) for x in act_space.low),
            action_high=tuple(float(x) for x in act_space.high),
            num_tasks=int(env.get_wrapper_attr("num_tasks")),
            max_episode_steps=int(env.get_wrapper_attr("_max_episode_steps")),
        )
    finally:
        env.close()
