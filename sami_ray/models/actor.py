"""Tanh-squashed Gaussian policy (SAC)."""

from __future__ import annotations

import math

import torch
from torch import nn

from sami_ray.models.mlp import mlp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class TanhGaussianActor(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        action_low: torch.Tensor | None = None,
        action_high: torch.Tensor | None = None,
    ):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 2 * act_dim)
        low = torch.full((act_dim,), -1.0) if action_low is None else torch.as_tensor(action_low).float()
        high = torch.full((act_dim,), 1.0) if action_high is None else torch.as_tensor(action_high).float()
        self.register_buffer("action_scale", (high - low) / 2)
        self.register_buffer("action_bias", (high + low) / 2)

    def forward(
        self, obs: torch.Tensor, deterministic: bool = False, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """obs [N, O] -> (action [N, A] in the env's bounds, log pi [N] of the tanh output in [-1, 1]);
        ``noise`` [N, A]: the standard-normal draw to use (default: a fresh one)."""
        # the distribution maths in fp32 even when the MLP ran under bf16 autocast
        mean, log_std = self.net(obs).float().chunk(2, dim=-1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        u = mean if deterministic else mean + std * (torch.randn_like(mean) if noise is None else noise)
        a = torch.tanh(u)
        # log N(u; mean, std) minus the tanh Jacobian, in the numerically stable softplus form.
        gauss = -0.5 * ((u - mean) / std).pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        log_det = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))
        # log pi of the tanh output in [-1, 1] (as SB3 and the reference): no action-scale term, so the
        # -dim(A) entropy target means the same on every family whatever its action bounds
        log_prob = (gauss - log_det).sum(-1)
        return a * self.action_scale + self.action_bias, log_prob
