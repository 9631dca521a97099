"""Batched acting with explicit recurrent state: act(obs, prev_action, state, episode_start)."""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from sami_ray.algo.learner import Learner, LearnerSpec, make_actor, make_encoder
from sami_ray.models.actor import LOG_STD_MAX, LOG_STD_MIN


def _float_tensor(x: np.ndarray) -> torch.Tensor:
    """Zero-copy for the env loop's own float32 arrays (cheaper than ``as_tensor``'s conversion path)."""
    if x.dtype == np.float32 and x.flags.writeable:
        return torch.from_numpy(x)
    return torch.as_tensor(x, dtype=torch.float32)


class Policy:
    """The actor and (optionally) the online context encoder, for N environments at once.

    The encoder reads (a_{t-1}, s_t) with a_{-1} = 0 and a zero state at every episode start, the same
    stream the learner replays, so the context used online equals the one computed in training.
    """

    def __init__(self, spec: LearnerSpec):
        self.actor, self.encoder = make_actor(spec), make_encoder(spec)
        self.act_dim, self.hidden = spec.act_dim, spec.encoder_hidden
        self.version = 0
        # Direct references for the hot path; ``load_state_dict`` copies in place, so they stay valid.
        # (bias, weight^T) per layer for ``addmm``: what ``nn.Linear`` computes, in one dispatch instead of three
        self._actor_layers = [(m.bias, m.weight.t()) for m in self.actor.net if isinstance(m, nn.Linear)]
        self._action_scale, self._action_bias = self.actor.action_scale, self.actor.action_bias
        if self.encoder is not None:
            lstm, head = self.encoder.lstm, self.encoder.head
            self._encoder_weights = (lstm.weight_ih_l0, lstm.weight_hh_l0, head.bias, head.weight.t())

    @classmethod
    def from_learner(cls, learner: Learner) -> "Policy":
        policy = cls(learner.spec)
        policy.load_weights(learner.version, learner.acting_weights())
        return policy

    def load_weights(self, version: int, weights: dict[str, dict[str, np.ndarray]]) -> None:
        self.actor.load_state_dict({k: torch.tensor(v) for k, v in weights["actor"].items()})
        if self.encoder is not None:
            self.encoder.load_state_dict({k: torch.tensor(v) for k, v in weights["encoder"].items()})
        self.version = int(version)

    def initial_state(self, n: int) -> np.ndarray:
        """[n, 2, H]: the (h, c) rows per environment."""
        return np.zeros((n, 2, self.hidden), np.float32)

    def _action(self, x: torch.Tensor, deterministic: bool) -> torch.Tensor:
        """The actor's action without its log-probability (not needed for acting)."""
        *hidden, (b_out, w_out_t) = self._actor_layers
        for b, w_t in hidden:
            x = torch.addmm(b, x, w_t).relu_()
        mean, log_std = torch.addmm(b_out, x, w_out_t).chunk(2, dim=-1)
        u = mean if deterministic else torch.addcmul(
            mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp_(), torch.randn_like(mean))
        return torch.addcmul(self._action_bias, u.tanh_(), self._action_scale)

    # A policy call at a few environments is ~20 operator launches of a few microseconds each, about the
    # cost of one env step per row; the modules' forward methods would add their Python dispatch to each,
    # so acting calls the same maths as fused functional ops (verified equal to the modules in the tests).
    @torch.inference_mode()  # cheaper dispatch than no_grad: no autograd or version-counter bookkeeping
    def act(self, obs: np.ndarray, prev_action: np.ndarray, state: np.ndarray,
            episode_start: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """obs [n, O], prev_action [n, A], state [n, 2, H], episode_start [n] -> (action [n, A], state)."""
        obs_t = _float_tensor(obs)
        if self.encoder is None:
            return self._action(obs_t, deterministic).numpy(), state
        prev, st = _float_tensor(prev_action), _float_tensor(state)
        if episode_start.any():  # a_{-1} = 0 and a zero state at an episode start
            keep = torch.as_tensor(~episode_start, dtype=torch.float32)[:, None]   # [n, 1]
            prev, st = prev * keep, st * keep[:, :, None]
        w_ih, w_hh, b_head, w_head_t = self._encoder_weights
        # the fused cell nn.LSTMCell runs, with nn.LSTM's bias-free weights (gates i, f, g, o)
        h, c = torch.lstm_cell(torch.cat([prev, obs_t], -1), st.unbind(1), w_ih, w_hh)
        ctx = torch.addmm(b_head, h.relu(), w_head_t)                                  # [n, D]
        action = self._action(torch.cat([obs_t, ctx], -1), deterministic)
        return action.numpy(), torch.stack([h, c], 1).numpy()

    @torch.no_grad()
    def context(self, obs: np.ndarray, prev_action: np.ndarray, state: np.ndarray) -> np.ndarray:
        """The context c_t for plots and evaluation: [n, D]."""
        if self.encoder is None:
            return np.zeros((len(obs), 0), np.float32)
        h = torch.as_tensor(state[:, 0])[None].contiguous()
        c = torch.as_tensor(state[:, 1])[None].contiguous()
        x = torch.cat([torch.as_tensor(prev_action), torch.as_tensor(obs, dtype=torch.float32)], -1)
        ctx, _ = self.encoder(x[:, None], (h, c))
        return ctx[:, 0].numpy()
