"""The context kinds: what the actor and the critic read beside s_t, and the networks that make it.

One class per kind, named in the config by :class:`~sami_ray.config_choices.ContextKind` (through the
method's ``METHOD_PARTS`` row):

- :class:`NoContext`: plain SAC reads s_t alone.
- :class:`SharedLSTMContext`: one LSTM context encoder read by both networks (TESAC, CCM, SaTESAC,
  SaCCM). The TD loss trains it through c_t, the optional contrastive term (SaNCE, InfoNCE) beside it;
  its momentum copy gives the TD target's c'_{t+1} and the contrastive keys.
- :class:`PerNetworkLSTMContext`: the recurrent SAC (RL²-style): an LSTM of the actor's and one of the
  critic's, each trained by its own network's loss; the critic's has a Polyak target.
- :class:`GaussianFactorContext`: PEARL's per-transition Gaussian factors, multiplied into a posterior
  over z; the critic's TD loss and a KL term train it.

Each class owns its modules and their target copies (``modules``: the checkpoint's keys), its optimiser
groups, the inputs the SAC losses read (``sac_inputs``), and its acting step: the numpy operands a rollout
worker takes at each weight load, one step of the recurrent state (``state_width`` wide) and the actor's
input; the same deterministic step as one torch graph (``onnx_step``, for export), and the context a
state holds (``state_context``). A policy builds its context with ``training=False``: the acting encoder only.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from sami_ray.algo.acting import Layers, cell_operands, lstm_cell
from sami_ray.algo.acting_graph import ActingStep, LSTMCellStep, PosteriorSumsStep
from sami_ray.algo.optim import adam, polyak_
from sami_ray.config import Config, context_dim, encoder_hidden, method_parts
from sami_ray.config_choices import ContextKind
from sami_ray.inputs import encoder_inputs, input_dim
from sami_ray.losses.contrastive import encoder_contrastive_loss
from sami_ray.losses.latent import kl_to_standard_normal, sample_latent
from sami_ray.models import ContextEncoder, GaussianFactorEncoder, product_of_gaussians
from sami_ray.types import ContrastBatch, EnvSpec, SequenceBatch

ActorOperands = tuple[Layers, np.ndarray, np.ndarray]  # (layers, action scale, action bias)


class SACInputs(NamedTuple):
    """What the SAC losses read over the valid transitions [N, O + D]: the critic's (s_t, c_t) and its
    target's (s_{t+1}, c'_{t+1}), the actor's on both, and PEARL's KL(q(z | c) || N(0, I)) or None."""

    critic: torch.Tensor
    critic_next: torch.Tensor
    actor: torch.Tensor
    actor_next: torch.Tensor
    kl: torch.Tensor | None = None


def numpy_copy(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float32)


def actor_operands(actor: nn.Module) -> ActorOperands:
    """((bias, weight^T) per layer, action scale, action bias) of the actor as numpy copies."""
    layers = tuple(
        (numpy_copy(m.bias), np.ascontiguousarray(numpy_copy(m.weight).T))
        for m in actor.net
        if isinstance(m, nn.Linear)
    )
    return layers, numpy_copy(actor.action_scale), numpy_copy(actor.action_bias)


def window_steps(out: torch.Tensor, b: SequenceBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """An encoder's outputs [B, S, D] at each window's steps t and t + 1: [B, W, D] each."""
    W = b.actions.shape[1]
    idx = (b.offset[:, None] + torch.arange(W + 1, device=b.offset.device))[..., None]
    steps = out.gather(1, idx.expand(-1, -1, out.shape[-1]))
    return steps[:, :W], steps[:, 1:]


def zero_at_starts(episode_start: np.ndarray, state: np.ndarray, *previous: np.ndarray | None) -> tuple:
    """The state and the previous-step arrays with the rows of starting episodes zeroed (copies only
    where an episode starts)."""
    if not episode_start.any():
        return (state, *previous)
    keep = ~episode_start
    return tuple(
        None if x is None else x * keep.reshape((-1,) + (1,) * (x.ndim - 1)).astype(np.float32)
        for x in (state, *previous)
    )


class Steps(NamedTuple):
    """One acting step's inputs for n environments: obs [n, O], the previous action [n, A], reward [n]
    and observation [n, O] (None where the encoder reads none), the state [n, 2, H] and episode starts."""

    obs: np.ndarray
    prev_action: np.ndarray
    prev_reward: np.ndarray | None
    prev_obs: np.ndarray | None
    state: np.ndarray
    episode_start: np.ndarray


class Context:
    """What every context kind provides; the defaults are those of no context at all."""

    kind: ContextKind

    def __init__(self, cfg: Config, env: EnvSpec, training: bool = True):
        self.cfg, self.env = cfg, env
        self.inputs = method_parts(cfg).inputs
        self.state_width, self.dim = encoder_hidden(cfg), context_dim(cfg)
        self.encoder: nn.Module | None = self._build_encoder()
        if training:
            self._build_training_parts()

    # ---- the networks ----------------------------------------------------------------------------
    def _build_encoder(self) -> nn.Module | None:
        return None

    def _build_training_parts(self) -> None:
        """Target copies (optimisers come later, in ``make_optimisers``, once the modules sit on their
        device)."""

    def modules(self) -> dict[str, nn.Module]:
        """Every module by its checkpoint key."""
        return {}

    def make_optimisers(self) -> dict[str, torch.optim.Optimizer]:
        """One Adam per encoder, by its checkpoint key (the encoder's holds its moments for both of its
        gradients, TD and contrastive, so a second Adam's running RMS cannot divide the weight away)."""
        return {}

    # ---- what the SAC losses read ----------------------------------------------------------------
    def sac_inputs(self, b: SequenceBatch, obs: torch.Tensor, next_obs: torch.Tensor) -> SACInputs:
        """The SAC losses' inputs over the valid transitions, from the window's s_t and s_{t+1} [N, O]."""
        return SACInputs(obs, next_obs, obs, next_obs)

    def td_optimisers(self) -> tuple[torch.optim.Optimizer, ...]:
        """The encoder optimisers that step with the critic's on the TD loss."""
        return ()

    def actor_optimisers(self) -> tuple[torch.optim.Optimizer, ...]:
        """The encoder optimisers that step with the actor's on the actor loss."""
        return ()

    @property
    def learns_contrast(self) -> bool:
        """Whether a contrastive draw trains this context (only the shared LSTM's)."""
        return False

    def polyak(self) -> None:
        """The encoders' targets towards their online networks."""

    # ---- acting ----------------------------------------------------------------------------------
    def acting_operands(self, actor: nn.Module) -> ActorOperands:
        """The actor's operands as the acting step reads them, copied at each weight load."""
        return actor_operands(actor)

    def acting_input(self, s: Steps, deterministic: bool) -> tuple[np.ndarray, np.ndarray]:
        """(the actor's input [n, O + D], the new state [n, 2, H]) for one step."""
        return s.obs, s.state

    def acting_context(self, s: Steps) -> np.ndarray:
        """The context after the state has read one more step, for plots and evaluation: [n, D]."""
        return np.zeros((len(s.obs), 0), np.float32)

    def _one_more_step(self, s: Steps) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        x = torch.from_numpy(
            encoder_inputs(
                self.inputs,
                np.asarray(s.obs, np.float32),
                s.prev_action,
                s.prev_reward,
                s.prev_obs,
                np.ones(len(s.obs), bool),
            )
        )
        h = torch.as_tensor(s.state[:, 0])[None].contiguous()
        c = torch.as_tensor(s.state[:, 1])[None].contiguous()
        return x[:, None], (h, c)

    def state_context(self, state: np.ndarray) -> np.ndarray:
        """The context the actor read at the step that made ``state`` [n, 2, H]: [n, D]."""
        return np.zeros((len(state), 0), np.float32)

    def onnx_step(self, actor: nn.Module) -> ActingStep:
        """The deterministic acting step as one torch graph (``sami_ray.algo.acting_graph``), for export."""
        return ActingStep(actor)


class NoContext(Context):
    """Plain SAC: s_t alone, no encoder, no recurrent state."""

    kind = ContextKind.NONE


class SharedLSTMContext(Context):
    """One LSTM on (a_{t-1}, s_t) -> c_t read by actor and critic; c'_{t+1} of the TD target and the
    contrastive keys from its momentum copy."""

    kind = ContextKind.SHARED_LSTM

    def _build_encoder(self) -> ContextEncoder:
        e = self.cfg.encoder
        return ContextEncoder(
            input_dim(self.inputs, self.env.obs_dim, self.env.act_dim), e.hidden, e.context_dim, e.key_projection
        )

    def _build_training_parts(self) -> None:
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)

    def modules(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "encoder_target": self.encoder_target}

    def make_optimisers(self) -> dict[str, torch.optim.Optimizer]:
        self.encoder_opt = adam(self.encoder.parameters(), self.cfg.encoder.lr)
        return {"encoder_opt": self.encoder_opt}

    def sac_inputs(self, b: SequenceBatch, obs: torch.Tensor, next_obs: torch.Tensor) -> SACInputs:
        m, state = b.mask, (b.init_h, b.init_c)
        online, _ = self.encoder(b.inputs, state)  # [B, S, D]
        with torch.no_grad():
            momentum, _ = self.encoder_target(b.inputs, state)  # [B, S, D]
        ctx, next_ctx = window_steps(online, b)[0][m], window_steps(momentum, b)[1][m]  # [N, D]
        x, x_next = torch.cat([obs, ctx], -1), torch.cat([next_obs, next_ctx], -1)
        # the actor reads a detached c_t: only the TD loss and the contrastive term train the encoder
        return SACInputs(x, x_next, x.detach(), x_next)

    def td_optimisers(self) -> tuple[torch.optim.Optimizer, ...]:
        return (self.encoder_opt,)

    @property
    def learns_contrast(self) -> bool:
        return True

    def contrastive_loss(self, cb: ContrastBatch) -> torch.Tensor:
        """The configured estimator (``contrast.form``) over a draw of the method's sampler: queries from
        the online encoder, keys from its momentum copy."""
        c = self.cfg.contrast
        return encoder_contrastive_loss(self.encoder, self.encoder_target, cb, c.form, c.temperature)

    def polyak(self) -> None:
        polyak_(self.encoder_target, self.encoder, self.cfg.encoder.momentum_tau)

    def acting_operands(self, actor: nn.Module) -> ActorOperands:
        """The LSTM's gate weights, and the actor's first layer with the context head folded in: c_t =
        W_head relu(h_t) + b_head is linear in relu(h_t), so W1 [s; c] + b1 = W1_s s + (W1_c W_head)
        relu(h) + (b1 + W1_c b_head), one matmul fewer per acting step."""
        lstm, head = self.encoder.lstm, self.encoder.head
        self._cell_weight = cell_operands(numpy_copy(lstm.weight_ih_l0), numpy_copy(lstm.weight_hh_l0))
        layers, scale, bias = actor_operands(actor)
        b1, w1_t = layers[0]  # W1^T [O + D, H1]
        w1_ctx_t = w1_t[self.env.obs_dim :]  # W1_c^T [D, H1]
        w_t = np.concatenate([w1_t[: self.env.obs_dim], numpy_copy(head.weight).T @ w1_ctx_t])  # [O + H, H1]
        first = (b1 + numpy_copy(head.bias) @ w1_ctx_t, np.ascontiguousarray(w_t))
        return (first, *layers[1:]), scale, bias

    def acting_input(self, s: Steps, deterministic: bool) -> tuple[np.ndarray, np.ndarray]:
        # previous values zero and a zero state at an episode start; the encoder's input and recurrent
        # rows side by side in one copy
        state, prev_action, prev_reward, prev_obs = zero_at_starts(
            s.episode_start, s.state, s.prev_action, s.prev_reward, s.prev_obs
        )
        x_and_h = encoder_inputs(self.inputs, s.obs, prev_action, prev_reward, prev_obs, ~s.episode_start, state[:, 0])
        h, c = lstm_cell(x_and_h, state[:, 1], self._cell_weight)
        # the actor's first layer has the context head folded in: it reads (s_t, relu(h_t))
        return np.concatenate([s.obs, np.maximum(h, 0.0)], 1), np.stack([h, c], 1)

    @torch.no_grad()
    def acting_context(self, s: Steps) -> np.ndarray:
        ctx, _ = self.encoder(*self._one_more_step(s))
        return ctx[:, 0].numpy()

    @torch.no_grad()
    def state_context(self, state: np.ndarray) -> np.ndarray:
        return self.encoder.head(torch.relu(torch.as_tensor(state[:, 0]))).numpy()

    def onnx_step(self, actor: nn.Module) -> ActingStep:
        return ActingStep(actor, self.inputs, LSTMCellStep(self.encoder))


class PerNetworkLSTMContext(SharedLSTMContext):
    """The recurrent SAC: the actor's LSTM (the acting one) and the critic's, each trained by its own
    network's loss; the critic's target LSTM is Polyak-averaged with the critic's tau."""

    kind = ContextKind.PER_NETWORK_LSTM

    def _build_training_parts(self) -> None:
        self.critic_encoder = self._build_encoder()
        self.critic_encoder_target = copy.deepcopy(self.critic_encoder).requires_grad_(False)

    def modules(self) -> dict[str, nn.Module]:
        return {
            "encoder": self.encoder,
            "critic_encoder": self.critic_encoder,
            "critic_encoder_target": self.critic_encoder_target,
        }

    def make_optimisers(self) -> dict[str, torch.optim.Optimizer]:
        lr = self.cfg.encoder.lr
        self.encoder_opt = adam(self.encoder.parameters(), lr)
        self.critic_encoder_opt = adam(self.critic_encoder.parameters(), lr)
        return {"encoder_opt": self.encoder_opt, "critic_encoder_opt": self.critic_encoder_opt}

    def sac_inputs(self, b: SequenceBatch, obs: torch.Tensor, next_obs: torch.Tensor) -> SACInputs:
        # the actor's LSTM from the acting-time state stored with the sequence, the critic's (whose
        # acting-time state nobody computed) from zeros, warmed up by the burn-in
        m = b.mask
        ctx_pi, next_ctx_pi = window_steps(self.encoder(b.inputs, (b.init_h, b.init_c))[0], b)
        ctx_q = window_steps(self.critic_encoder(b.inputs)[0], b)[0]
        with torch.no_grad():
            next_ctx_q = window_steps(self.critic_encoder_target(b.inputs)[0], b)[1]
        return SACInputs(
            torch.cat([obs, ctx_q[m]], -1),
            torch.cat([next_obs, next_ctx_q[m]], -1),
            torch.cat([obs, ctx_pi[m]], -1),
            torch.cat([next_obs, next_ctx_pi[m].detach()], -1),
        )

    def td_optimisers(self) -> tuple[torch.optim.Optimizer, ...]:
        return (self.critic_encoder_opt,)

    def actor_optimisers(self) -> tuple[torch.optim.Optimizer, ...]:
        return (self.encoder_opt,)

    @property
    def learns_contrast(self) -> bool:
        return False

    def polyak(self) -> None:
        polyak_(self.critic_encoder_target, self.critic_encoder, self.cfg.sac.tau)


class GaussianFactorContext(Context):
    """PEARL: q(z | transitions so far) as the product of per-transition Gaussian factors; the networks
    read a sampled z. Online, the state is the posterior's two running sums."""

    kind = ContextKind.GAUSSIAN_FACTORS

    def _build_encoder(self) -> GaussianFactorEncoder:
        p = self.cfg.pearl
        return GaussianFactorEncoder(input_dim(self.inputs, self.env.obs_dim, self.env.act_dim), p.hidden, p.latent_dim)

    def modules(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder}

    def make_optimisers(self) -> dict[str, torch.optim.Optimizer]:
        self.encoder_opt = adam(self.encoder.parameters(), self.cfg.encoder.lr)
        return {"encoder_opt": self.encoder_opt}

    def sac_inputs(self, b: SequenceBatch, obs: torch.Tensor, next_obs: torch.Tensor) -> SACInputs:
        # q(z | transitions up to t) at every step in one pass; z_{t+1} for the target from the same
        # pass, detached (PEARL's target reads the task's z without a gradient)
        posterior, next_posterior = window_steps(self.encoder(b.inputs, (b.init_h, b.init_c))[0], b)
        posterior = posterior[b.mask]  # [N, 2L]
        z, z_next = sample_latent(posterior), sample_latent(next_posterior[b.mask].detach())
        x, x_next = torch.cat([obs, z], -1), torch.cat([next_obs, z_next], -1)
        return SACInputs(x, x_next, x.detach(), x_next, kl_to_standard_normal(posterior).mean())

    def td_optimisers(self) -> tuple[torch.optim.Optimizer, ...]:
        return (self.encoder_opt,)

    def acting_input(self, s: Steps, deterministic: bool) -> tuple[np.ndarray, np.ndarray]:
        z, state = self._posterior_step(s, deterministic)
        return np.concatenate([s.obs, z], 1), state

    @torch.inference_mode()
    def _posterior_step(self, s: Steps, deterministic: bool) -> tuple[np.ndarray, np.ndarray]:
        """The newest transition's factor joins the running sums; z from the posterior (its noise from
        torch's generator)."""
        state, prev_action, prev_reward, prev_obs = zero_at_starts(
            s.episode_start, s.state, s.prev_action, s.prev_reward, s.prev_obs
        )
        rows = encoder_inputs(self.inputs, s.obs, prev_action, prev_reward, prev_obs, ~s.episode_start)
        precision, weighted = self.encoder.factors(torch.from_numpy(rows))
        sums = torch.from_numpy(state) + torch.stack([precision, weighted], 1)  # [n, 2, L]
        z = sample_latent(torch.cat(product_of_gaussians(sums[:, 0], sums[:, 1]), -1), deterministic)
        return z.numpy(), sums.numpy()

    @torch.no_grad()
    def acting_context(self, s: Steps) -> np.ndarray:
        ctx, _ = self.encoder(*self._one_more_step(s))
        return ctx[:, 0, : self.encoder.context_dim].numpy()  # the posterior's mean

    def state_context(self, state: np.ndarray) -> np.ndarray:
        return (state[:, 1] / (1.0 + state[:, 0])).astype(np.float32)  # the posterior's mean

    def onnx_step(self, actor: nn.Module) -> ActingStep:
        return ActingStep(actor, self.inputs, PosteriorSumsStep(self.encoder))


CONTEXTS: dict[ContextKind, type[Context]] = {
    c.kind: c for c in (NoContext, SharedLSTMContext, PerNetworkLSTMContext, GaussianFactorContext)
}


def make_context(cfg: Config, env: EnvSpec, training: bool = True) -> Context:
    """The context of ``cfg``'s method on ``env``'s shapes: with targets (``training``) for a learner,
    the acting encoder alone for a policy."""
    return CONTEXTS[method_parts(cfg).context](cfg, env, training)
