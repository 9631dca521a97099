"""Tanh-squashed Gaussian policy (SAC)."""
from __future__ import annotations

import math

import torch
from torch import nn

from sami_ray.models.mlp import mlp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class TanhGaussianActor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...],
                 action_low: torch.Tensor | None = None, action_high: torch.Tensor | None = None):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 2 * act_dim)
        low = torch.full((act_dim,), -1.0) if action_low is None else torch.as_tensor(action_low).float()
        high = torch.full((act_dim,), 1.0) if action_high is None else torch.as_tensor(action_high).float()
        self.register_buffer("action_scale", (high - low) / 2)
        self.register_buffer("action_bias", (high + low) / 2)
        self._linears = [m for m in self.net if isinstance(m, nn.Linear)]

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """obs [N, O] -> (action [N, A] in the env's bounds, log pi [N] of the tanh output in [-1, 1])."""
        # the distribution maths in fp32 even when the MLP ran under bf16 autocast
        mean, log_std = self.net(obs).float().chunk(2, dim=-1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        u = mean if deterministic else mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        # log N(u; mean, std) minus the tanh Jacobian, in the numerically stable softplus form.
        gauss = -0.5 * ((u - mean) / std).pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        log_det = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))
        # log pi of the tanh output in [-1, 1] (as SB3 and the reference): no action-scale term, so the
        # -dim(A) entropy target means the same on every family whatever its action bounds
        log_prob = (gauss - log_det).sum(-1)
        return a * self.action_scale + self.action_bias, log_prob

    def acting_operands(self) -> tuple:
        """((bias, weight^T) per layer, action scale, action bias): the operands of ``act``, views of the
        parameters. Take them again after every change of the weights (as the encoder's cell weight, a
        copy) or move of the module (``.to``)."""
        layers = tuple((m.bias.detach(), m.weight.detach().t()) for m in self._linears)
        return layers, self.action_scale, self.action_bias

    def act(self, obs: torch.Tensor, deterministic: bool = False, operands: tuple | None = None) -> torch.Tensor:
        """The action of ``forward`` without its log-probability, as fused ops (``addmm`` per layer, in-place
        activations): acting calls it once per env step, where each operator's dispatch costs as much as
        its maths, so a caller that acts often passes ``acting_operands()`` taken once per weight change.
        Verified equal to ``forward`` in the tests."""
        (*hidden, (b_out, w_out_t)), scale, bias = operands or self.acting_operands()
        x = obs
        for b, w_t in hidden:
            x = torch.addmm(b, x, w_t).relu_()
        mean, log_std = torch.addmm(b_out, x, w_out_t).chunk(2, dim=-1)
        u = mean if deterministic else torch.addcmul(
            mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp_(), torch.randn_like(mean))
        return torch.addcmul(bias, u.tanh_(), scale)
