"""Batched acting with explicit recurrent state: act(obs, prev_action, state, episode_start)."""
from __future__ import annotations

import numpy as np
import torch

from sami_ray.algo.learner import Learner, LearnerSpec
from sami_ray.models import ContextEncoder, TanhGaussianActor
from sami_ray.models.actor import LOG_STD_MAX, LOG_STD_MIN


class Policy:
    """The actor and (optionally) the online context encoder, for N environments at once.

    The encoder reads (a_{t-1}, s_t) with a_{-1} = 0 and a zero state at every episode start, the same
    stream the learner replays, so the context used online equals the one computed in training.
    """

    def __init__(self, spec: LearnerSpec):
        ctx = spec.context_dim if spec.encoder_hidden else 0
        self.actor = TanhGaussianActor(spec.obs_dim + ctx, spec.act_dim, spec.hidden,
                                       torch.tensor(spec.action_low), torch.tensor(spec.action_high))
        self.encoder = (ContextEncoder(spec.act_dim + spec.obs_dim, spec.encoder_hidden, ctx,
                                       spec.key_projection) if spec.encoder_hidden else None)
        self.act_dim, self.hidden = spec.act_dim, spec.encoder_hidden
        self.version = 0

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

    def _lstm_step(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor):
        """One step of the bias-free LSTM, x [n, in], h/c [n, H]: nn.LSTM's maths (gates i, f, g, o)
        without its per-call setup, which costs ~10x the arithmetic at n = a few environments."""
        lstm = self.encoder.lstm
        gates = torch.addmm(torch.mm(h, lstm.weight_hh_l0.T), x, lstm.weight_ih_l0.T)  # [n, 4H]
        i, f, g, o = gates.chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c

    def _action(self, x: torch.Tensor, deterministic: bool) -> torch.Tensor:
        """The actor's action without its log-probability (not needed for acting)."""
        mean, log_std = self.actor.net(x).chunk(2, dim=-1)
        u = mean if deterministic else mean + log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp() * torch.randn_like(mean)
        return torch.tanh(u) * self.actor.action_scale + self.actor.action_bias

    @torch.inference_mode()  # cheaper dispatch than no_grad: no autograd or version-counter bookkeeping
    def act(self, obs: np.ndarray, prev_action: np.ndarray, state: np.ndarray,
            episode_start: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """obs [n, O], prev_action [n, A], state [n, 2, H], episode_start [n] -> (action [n, A], state)."""
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        if self.encoder is None:
            return self._action(obs_t, deterministic).numpy(), state
        keep = torch.as_tensor(~episode_start, dtype=torch.float32)[:, None]       # [n, 1]
        prev = torch.as_tensor(prev_action, dtype=torch.float32) * keep            # a_{t-1}, 0 at a reset
        st = torch.as_tensor(state) * keep[:, :, None]                             # [n, 2, H], 0 at a reset
        h, c = self._lstm_step(torch.cat([prev, obs_t], -1), st[:, 0], st[:, 1])
        ctx = self.encoder.head(torch.relu(h))                                     # [n, D]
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
