"""The actor and critic on (s_t, context): built alike by the learner and by every rollout worker."""

from __future__ import annotations

import torch

from sami_ray.config import Config, context_dim
from sami_ray.models import TanhGaussianActor, TwinQ
from sami_ray.types import EnvSpec


def make_actor(cfg: Config, env: EnvSpec) -> TanhGaussianActor:
    """The policy on (s_t, c_t)."""
    return TanhGaussianActor(
        env.obs_dim + context_dim(cfg),
        env.act_dim,
        cfg.sac.hidden,
        torch.tensor(env.action_low),
        torch.tensor(env.action_high),
    )


def make_critic(cfg: Config, env: EnvSpec) -> TwinQ:
    """The twin Q on (s_t, c_t, a_t)."""
    return TwinQ(env.obs_dim + context_dim(cfg), env.act_dim, cfg.sac.hidden)
