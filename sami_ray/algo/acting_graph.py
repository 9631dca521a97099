"""The deterministic acting step as one torch graph, for export (ONNX): the same maths as the numpy step
of :mod:`sami_ray.algo.acting` and the context kinds, written with plain operators so that an exporter
traces it whole.

A step reads the observation, what the method's encoder reads (``sami_ray.inputs``: the previous action,
and for some methods the previous reward, observation and whether a transition exists yet) and the
recurrent state [n, 2, H]; it returns the actor's mean action, tanh-squashed into the env's bounds, and
the new state. At an episode's first step the caller feeds zeros for the previous values and the state
(and ``has_transition`` = 0), as the numpy policy does itself.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from sami_ray.inputs import uses_previous_obs, uses_previous_reward


def step_reads(kind: str | None) -> tuple[str, ...]:
    """The names of what an encoder of input ``kind`` reads beside the observation (None: no encoder)."""
    if kind is None:
        return ()
    reads = ("prev_action",) + (("prev_reward",) if uses_previous_reward(kind) else ())
    return reads + (("prev_obs", "has_transition") if uses_previous_obs(kind) else ())


def encoder_rows(kind: str, obs: torch.Tensor, reads: dict[str, torch.Tensor]) -> torch.Tensor:
    """``sami_ray.inputs.encoder_inputs`` in torch: the encoder's rows [n, input_dim]."""
    if kind == "action_obs":
        parts = [reads["prev_action"], obs]
    elif kind == "action_reward_obs":
        parts = [reads["prev_action"], reads["prev_reward"][:, None], obs]
    else:
        has = reads["has_transition"][:, None]
        parts = [reads["prev_obs"], reads["prev_action"], reads["prev_reward"][:, None], obs, has]
    return torch.cat(parts, 1)


class ActorMean(nn.Module):
    """The tanh-Gaussian actor's deterministic action: tanh(mean) in the env's bounds."""

    def __init__(self, actor: nn.Module):
        super().__init__()
        self.net = copy.deepcopy(actor.net)
        self.register_buffer("scale", actor.action_scale.detach().clone())
        self.register_buffer("bias", actor.action_bias.detach().clone())
        self.act_dim = int(actor.action_scale.shape[0])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(x)[:, : self.act_dim]) * self.scale + self.bias


class LSTMCellStep(nn.Module):
    """One step of a bias-free LSTM context encoder from its nn.LSTM weights: (rows, (h, c)) -> c_t and
    the new (h, c)."""

    def __init__(self, encoder: nn.Module):
        super().__init__()
        self.register_buffer("w_ih", encoder.lstm.weight_ih_l0.detach().clone())
        self.register_buffer("w_hh", encoder.lstm.weight_hh_l0.detach().clone())
        self.head = copy.deepcopy(encoder.head)

    def forward(self, rows: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state[:, 0], state[:, 1]
        i, f, g, o = (rows @ self.w_ih.T + h @ self.w_hh.T).chunk(4, 1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return self.head(torch.relu(h)), torch.stack([h, c], 1)


class PosteriorSumsStep(nn.Module):
    """PEARL's step: the newest transition's Gaussian factor joins the running sums (precisions,
    precision-weighted means); z is the posterior's mean."""

    def __init__(self, encoder: nn.Module):
        super().__init__()
        self.encoder = copy.deepcopy(encoder)

    def forward(self, rows: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        precision, weighted = self.encoder.factors(rows)
        sums = state + torch.stack([precision, weighted], 1)
        return sums[:, 1] / (1.0 + sums[:, 0]), sums


class ActingStep(nn.Module):
    """(obs, *reads, state) -> (action, state_out); without an encoder, obs -> action."""

    def __init__(self, actor: nn.Module, kind: str | None = None, recurrent: nn.Module | None = None):
        super().__init__()
        self.actor_mean = ActorMean(actor).eval()
        self.kind, self.recurrent, self.reads = kind, recurrent, step_reads(kind if recurrent else None)

    @property
    def input_names(self) -> tuple[str, ...]:
        return ("obs", *self.reads) + (("state",) if self.recurrent is not None else ())

    @property
    def output_names(self) -> tuple[str, ...]:
        return ("action",) + (("state_out",) if self.recurrent is not None else ())

    def forward(self, obs: torch.Tensor, *rest: torch.Tensor):
        if self.recurrent is None:
            return self.actor_mean(obs)
        *reads, state = rest
        context, state = self.recurrent(encoder_rows(self.kind, obs, dict(zip(self.reads, reads))), state)
        return self.actor_mean(torch.cat([obs, context], 1)), state
