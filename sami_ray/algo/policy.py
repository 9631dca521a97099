"""Batched acting with explicit recurrent state: act(obs, prev_action, state, episode_start, ...)."""
from __future__ import annotations

import numpy as np
import torch

from sami_ray.algo.acting import Layers, actor_action, cell_operands, lstm_cell, single_threaded_blas
from sami_ray.algo.learner import Learner, make_actor, make_encoder
from sami_ray.config import Config, encoder_hidden, method_parts
from sami_ray.inputs import encoder_inputs, uses_previous_obs, uses_previous_reward
from sami_ray.losses.latent import sample_latent
from sami_ray.models import product_of_gaussians
from sami_ray.types import EnvSpec


def _numpy(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float32)


def actor_operands(actor: torch.nn.Module) -> tuple[Layers, np.ndarray, np.ndarray]:
    """((bias, weight^T) per layer, action scale, action bias) of the actor as numpy copies."""
    layers = tuple((_numpy(m.bias), np.ascontiguousarray(_numpy(m.weight).T))
                   for m in actor.net if isinstance(m, torch.nn.Linear))
    return layers, _numpy(actor.action_scale), _numpy(actor.action_bias)


def _fold_context_head(first_layer: tuple[np.ndarray, np.ndarray], head: torch.nn.Linear, obs_dim: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The actor's first layer (bias, W1^T) on (s_t, relu(h_t)) instead of (s_t, c_t): the context
    c_t = W_head relu(h_t) + b_head is linear in relu(h_t), so W1 [s; c] + b1 =
    W1_s s + (W1_c W_head) relu(h) + (b1 + W1_c b_head), one matmul fewer per acting step."""
    b1, w1_t = first_layer                                    # W1^T [O + D, H1]
    w1_ctx_t = w1_t[obs_dim:]                                 # W1_c^T [D, H1]
    w_t = np.concatenate([w1_t[:obs_dim], _numpy(head.weight).T @ w1_ctx_t])   # [O + H, H1]
    return b1 + _numpy(head.bias) @ w1_ctx_t, np.ascontiguousarray(w_t)


class Policy:
    """The actor and (optionally) the online context encoder, for N environments at once.

    The encoder reads its input rows (``sami_ray.inputs``: (a_{t-1}, s_t) for the reference) with the
    previous values zero and a zero state at every episode start, the same stream the learner replays, so
    the context used online equals the one computed in training. PEARL's state is its posterior's running
    sums; it acts on a z drawn from the posterior at every step, or on its mean when deterministic.

    The step runs in numpy (``sami_ray.algo.acting``) on copies of the weights taken at each weight load;
    the exploration noise comes from the policy's own generator, seeded by ``seed``.
    """

    def __init__(self, cfg: Config, env: EnvSpec, seed: int | None = None):
        single_threaded_blas()
        self.rng = np.random.default_rng(seed)
        self.actor, self.encoder = make_actor(cfg, env), make_encoder(cfg, env)
        self.obs_dim, self.act_dim, self.hidden = env.obs_dim, env.act_dim, encoder_hidden(cfg)
        parts = method_parts(cfg)
        self.inputs, self.latent = parts.inputs, parts.encoder == "gaussian"
        self.needs_reward, self.needs_prev_obs = uses_previous_reward(self.inputs), uses_previous_obs(self.inputs)
        self.version = 0
        self._take_operands()

    def _take_operands(self) -> None:
        """The acting step's operands, numpy copies taken once per weight change (not once per step)."""
        layers, scale, bias = actor_operands(self.actor)
        self._cell_weight = None
        if self.encoder is not None and not self.latent:
            lstm = self.encoder.lstm
            self._cell_weight = cell_operands(_numpy(lstm.weight_ih_l0), _numpy(lstm.weight_hh_l0))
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
        (``needs_reward``, ``needs_prev_obs``)."""
        obs = np.asarray(obs, np.float32)
        noise = None if deterministic else self.rng.standard_normal((len(obs), self.act_dim), np.float32)
        if self.encoder is None:
            return actor_action(obs, *self._actor_operands, noise), state
        if self.latent:
            z, state = self._posterior_step(obs, prev_action, state, episode_start, deterministic, prev_reward,
                                            prev_obs)
            return actor_action(np.concatenate([obs, z], 1), *self._actor_operands, noise), state
        # previous values zero and a zero state at an episode start; the encoder's input and recurrent
        # rows side by side in one copy
        state, prev_action, prev_reward, prev_obs = _zero_at_starts(episode_start, state, prev_action,
                                                                    prev_reward, prev_obs)
        x_and_h = encoder_inputs(self.inputs, obs, prev_action, prev_reward, prev_obs, ~episode_start, state[:, 0])
        h, c = lstm_cell(x_and_h, state[:, 1], self._cell_weight)
        # the actor's first layer has the context head folded in: it reads (s_t, relu(h_t))
        action = actor_action(np.concatenate([obs, np.maximum(h, 0.0)], 1), *self._actor_operands, noise)
        return action, np.stack([h, c], 1)

    @torch.inference_mode()
    def _posterior_step(self, obs, prev_action, state, episode_start, deterministic, prev_reward, prev_obs
                        ) -> tuple[np.ndarray, np.ndarray]:
        """PEARL: the newest transition's factor joins the running sums; z from the posterior (torch: its
        noise from torch's generator)."""
        state, prev_action, prev_reward, prev_obs = _zero_at_starts(episode_start, state, prev_action,
                                                                    prev_reward, prev_obs)
        rows = encoder_inputs(self.inputs, obs, prev_action, prev_reward, prev_obs, ~episode_start)
        precision, weighted = self.encoder.factors(torch.from_numpy(rows))
        sums = torch.from_numpy(state) + torch.stack([precision, weighted], 1)     # [n, 2, L]
        z = sample_latent(torch.cat(product_of_gaussians(sums[:, 0], sums[:, 1]), -1), deterministic)
        return z.numpy(), sums.numpy()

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
