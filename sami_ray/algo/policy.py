"""Batched acting with explicit recurrent state: act(obs, prev_action, state, episode_start, ...)."""
from __future__ import annotations

import numpy as np
import torch

from sami_ray.algo.learner import Learner, make_actor, make_encoder
from sami_ray.config import Config, encoder_hidden, method_parts
from sami_ray.inputs import encoder_inputs, uses_previous_obs, uses_previous_reward
from sami_ray.losses.latent import sample_latent
from sami_ray.models import product_of_gaussians
from sami_ray.types import EnvSpec


def _float_tensor(x: np.ndarray) -> torch.Tensor:
    """Zero-copy for the env loop's own float32 arrays (cheaper than ``as_tensor``'s conversion path)."""
    if x.dtype == np.float32 and x.flags.writeable:
        return torch.from_numpy(x)
    return torch.as_tensor(x, dtype=torch.float32)


def _fold_context_head(first_layer: tuple[torch.Tensor, torch.Tensor], head: torch.nn.Linear, obs_dim: int
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """The actor's first layer (bias, W1^T) on (s_t, relu(h_t)) instead of (s_t, c_t): the context
    c_t = W_head relu(h_t) + b_head is linear in relu(h_t), so W1 [s; c] + b1 =
    W1_s s + (W1_c W_head) relu(h) + (b1 + W1_c b_head), one matmul fewer per acting step."""
    b1, w1_t = first_layer                                    # W1^T [O + D, H1]
    w1_ctx_t = w1_t[obs_dim:]                                 # W1_c^T [D, H1]
    w_t = torch.cat([w1_t[:obs_dim], head.weight.detach().t() @ w1_ctx_t])   # [O + H, H1]
    return b1 + head.bias.detach() @ w1_ctx_t, w_t


class Policy:
    """The actor and (optionally) the online context encoder, for N environments at once.

    The encoder reads its input rows (``sami_ray.inputs``: (a_{t-1}, s_t) for the reference) with the
    previous values zero and a zero state at every episode start, the same stream the learner replays, so
    the context used online equals the one computed in training. PEARL's state is its posterior's running
    sums; it acts on a z drawn from the posterior at every step, or on its mean when deterministic.
    """

    def __init__(self, cfg: Config, env: EnvSpec):
        self.actor, self.encoder = make_actor(cfg, env), make_encoder(cfg, env)
        self.obs_dim, self.act_dim, self.hidden = env.obs_dim, env.act_dim, encoder_hidden(cfg)
        parts = method_parts(cfg)
        self.inputs, self.latent = parts.inputs, parts.encoder == "gaussian"
        self.needs_reward, self.needs_prev_obs = uses_previous_reward(self.inputs), uses_previous_obs(self.inputs)
        self.version = 0
        self._take_operands()

    def _take_operands(self) -> None:
        """The fused acting steps' operands, taken once per weight change (not once per step)."""
        layers, scale, bias = self.actor.acting_operands()
        self._cell_weight = None
        if self.encoder is not None and not self.latent:
            self._cell_weight = self.encoder.cell_operands()
            layers = (_fold_context_head(layers[0], self.encoder.head, self.obs_dim), *layers[1:])
        self._actor_operands = (layers, scale, bias)

    @classmethod
    def from_learner(cls, learner: Learner) -> "Policy":
        policy = cls(learner.cfg, learner.env)
        policy.load_weights(learner.version, learner.acting_weights())
        return policy

    def load_weights(self, version: int, weights: dict[str, dict[str, np.ndarray]]) -> None:
        self.actor.load_state_dict({k: torch.tensor(v) for k, v in weights["actor"].items()})
        if self.encoder is not None:
            self.encoder.load_state_dict({k: torch.tensor(v) for k, v in weights["encoder"].items()})
        self._take_operands()
        self.version = int(version)

    def initial_state(self, n: int) -> np.ndarray:
        """[n, 2, H]: the (h, c) rows per environment."""
        return np.zeros((n, 2, self.hidden), np.float32)

    def act(self, obs: np.ndarray, prev_action: np.ndarray, state: np.ndarray,
            episode_start: np.ndarray, deterministic: bool = False, prev_reward: np.ndarray | None = None,
            prev_obs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """obs [n, O], prev_action [n, A], state [n, 2, H], episode_start [n] -> (action [n, A], state);
        ``prev_reward`` [n] and ``prev_obs`` [n, O] where the method's encoder reads them
        (``needs_reward``, ``needs_prev_obs``).

        Runs in inference mode (cheaper dispatch than no_grad: no autograd or version-counter
        bookkeeping). A caller that acts in a loop enters it once around the loop, as ``EnvLoop.collect``
        does: entering it per call cost the rollout worker ~7% of its env steps at 4 envs."""
        if not torch.is_inference_mode_enabled():
            with torch.inference_mode():
                return self.act(obs, prev_action, state, episode_start, deterministic, prev_reward, prev_obs)
        obs_t = _float_tensor(obs)
        if self.encoder is None:
            return self.actor.act(obs_t, deterministic, self._actor_operands).numpy(), state
        if self.latent:
            z, state = self._posterior_step(obs, prev_action, state, episode_start, deterministic, prev_reward,
                                            prev_obs)
            return self.actor.act(torch.cat([obs_t, z], -1), deterministic, self._actor_operands).numpy(), state
        # the encoder's input and recurrent rows side by side, glued in numpy in one copy (cheaper than
        # torch.cat of small tensors); previous values zero and a zero state at an episode start
        state, prev_action, prev_reward, prev_obs = _zero_at_starts(episode_start, state, prev_action,
                                                                    prev_reward, prev_obs)
        x_and_h = encoder_inputs(self.inputs, obs, prev_action, prev_reward, prev_obs, ~episode_start, state[:, 0])
        h, c = self.encoder.cell(torch.from_numpy(x_and_h), _float_tensor(state[:, 1]), self._cell_weight)
        # the actor's first layer has the context head folded in: it reads (s_t, relu(h_t))
        action = self.actor.act(torch.cat([obs_t, h.relu()], -1), deterministic, self._actor_operands)
        return action.numpy(), torch.stack([h, c], 1).numpy()

    def _posterior_step(self, obs, prev_action, state, episode_start, deterministic, prev_reward, prev_obs
                        ) -> tuple[torch.Tensor, np.ndarray]:
        """PEARL: the newest transition's factor joins the running sums; z from the posterior."""
        state, prev_action, prev_reward, prev_obs = _zero_at_starts(episode_start, state, prev_action,
                                                                    prev_reward, prev_obs)
        rows = encoder_inputs(self.inputs, obs, prev_action, prev_reward, prev_obs, ~episode_start)
        precision, weighted = self.encoder.factors(torch.from_numpy(rows))
        sums = torch.from_numpy(state) + torch.stack([precision, weighted], 1)     # [n, 2, L]
        z = sample_latent(torch.cat(product_of_gaussians(sums[:, 0], sums[:, 1]), -1), deterministic)
        return z, sums.numpy()

    @torch.no_grad()
    def context(self, obs: np.ndarray, prev_action: np.ndarray, state: np.ndarray,
                prev_reward: np.ndarray | None = None, prev_obs: np.ndarray | None = None) -> np.ndarray:
        """The context after ``state`` has read one more step (the last observation of an episode) for
        plots and evaluation: [n, D]; c_t of the LSTM, PEARL's posterior mean."""
        if self.encoder is None:
            return np.zeros((len(obs), 0), np.float32)
        x = torch.from_numpy(encoder_inputs(self.inputs, np.asarray(obs, np.float32), prev_action, prev_reward,
                                            prev_obs, np.ones(len(obs), bool)))
        h = torch.as_tensor(state[:, 0])[None].contiguous()
        c = torch.as_tensor(state[:, 1])[None].contiguous()
        ctx, _ = self.encoder(x[:, None], (h, c))
        if self.latent:
            return ctx[:, 0, :self.encoder.context_dim].numpy()   # the posterior's mean
        return ctx[:, 0].numpy()


def _zero_at_starts(episode_start: np.ndarray, state: np.ndarray, *previous: np.ndarray | None) -> tuple:
    """The state and the previous-step arrays with the rows of starting episodes zeroed (copies only
    where an episode starts)."""
    if not episode_start.any():
        return (state, *previous)
    keep = ~episode_start
    return tuple(None if x is None else x * keep.reshape((-1,) + (1,) * (x.ndim - 1)).astype(np.float32)
                 for x in (state, *previous))
