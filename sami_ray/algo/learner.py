"""The learner: SAC with an LSTM context encoder, its momentum copy, and an optional contrastive term.

One ``update`` is one gradient step in the reference order (see ``Learner.update``): the weighted
contrastive step on the encoder, alpha, the TD step of the critic and the encoder, the actor on the
updated critic, then Polyak. The encoder has one Adam for both of its gradients. The contexts c_t come
from the online encoder, c'_{t+1} for the TD target from its momentum copy.

The baselines differ only in where the contexts come from (``MethodParts.encoder``, ``_method_inputs``):
PEARL's z is sampled from its posterior, the critic's gradient reaches the encoder through it and a KL
term joins the TD loss; the recurrent SAC's actor and critic each read their own LSTM, each trained by its
network's loss.
No Ray here: the runtime wraps this class in an actor.
"""
from __future__ import annotations

import contextlib
import copy
import logging

import numpy as np
import torch
from torch import nn

from sami_ray.algo.optim import adam, optimiser_step, polyak_
from typing import NamedTuple

from sami_ray.inputs import input_dim
from sami_ray.losses.contrastive import contrastive_weight, encoder_contrastive_loss
from sami_ray.losses.latent import kl_to_standard_normal, sample_latent
from sami_ray.losses.sac import actor_loss, alpha_loss, critic_loss, td_target
from sami_ray.models import ContextEncoder, GaussianFactorEncoder, TanhGaussianActor, TwinQ
from sami_ray.config import Config, context_dim, contrast_weight_rule, method_parts
from sami_ray.types import ContrastBatch, EnvSpec, LearnerBatch, SequenceBatch

log = logging.getLogger("sami_ray")


def target_entropy(cfg: Config, env: EnvSpec) -> float:
    """-scale * dim(A): the entropy target of log pi in the unit box."""
    return -cfg.sac.target_entropy_scale * env.act_dim


def make_actor(cfg: Config, env: EnvSpec) -> TanhGaussianActor:
    """The policy on (s_t, c_t): built the same way by the learner and by every rollout worker."""
    return TanhGaussianActor(env.obs_dim + context_dim(cfg), env.act_dim, cfg.sac.hidden,
                             torch.tensor(env.action_low), torch.tensor(env.action_high))


Encoder = ContextEncoder | GaussianFactorEncoder


def make_encoder(cfg: Config, env: EnvSpec) -> Encoder | None:
    """The acting context encoder of ``cfg``'s method (the actor's, for the recurrent SAC), or None for
    plain SAC."""
    parts = method_parts(cfg)
    in_dim = input_dim(parts.inputs, env.obs_dim, env.act_dim)
    if parts.encoder == "none":
        return None
    if parts.encoder == "gaussian":
        return GaussianFactorEncoder(in_dim, cfg.pearl.hidden, cfg.pearl.latent_dim)
    return ContextEncoder(in_dim, cfg.encoder.hidden, cfg.encoder.context_dim, cfg.encoder.key_projection)


class SACInputs(NamedTuple):
    """What the SAC losses read over the valid transitions [N, O + D]: the critic's (s_t, c_t) and its
    target's (s_{t+1}, c'_{t+1}), the actor's on both, and PEARL's KL(q(z | c) || N(0, I)) or None."""

    critic: torch.Tensor
    critic_next: torch.Tensor
    actor: torch.Tensor
    actor_next: torch.Tensor
    kl: torch.Tensor | None = None


def _window_steps(out: torch.Tensor, b: SequenceBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """An encoder's outputs [B, S, D] at each window's steps t and t + 1: [B, W, D] each."""
    W = b.actions.shape[1]
    idx = (b.offset[:, None] + torch.arange(W + 1, device=b.offset.device))[..., None]
    steps = out.gather(1, idx.expand(-1, -1, out.shape[-1]))
    return steps[:, :W], steps[:, 1:]


def _as_tensor(x, device: torch.device) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device)
    return torch.tensor(x, device=device)  # copy: Ray hands out read-only views


def _as_tensors(batch: SequenceBatch, device: torch.device) -> SequenceBatch:
    return SequenceBatch(*(_as_tensor(x, device) for x in batch))


def _contrast_inputs(contrast: ContrastBatch | None) -> list[torch.Tensor]:
    return [] if contrast is None else [contrast.positives.inputs, contrast.negatives.inputs]


def _all_finite(*tensors: torch.Tensor) -> bool:
    """One host sync for all the checks."""
    return bool(torch.stack([torch.isfinite(t).all() for t in tensors]).all())


class Learner:
    def __init__(self, cfg: Config, env: EnvSpec, device: str = "cpu"):
        """The networks and optimisers for ``cfg``'s method on ``env``'s shapes; the sections it reads:
        ``sac``, ``encoder``, ``contrast`` (with the method's weight rule), ``algo.seed`` and
        ``runtime.learner_precision``."""
        torch.manual_seed(cfg.algo.seed)
        self.cfg, self.env, self.device = cfg, env, torch.device(device)
        self.sac, self.contrast = cfg.sac, cfg.contrast
        self.weight_rule, self.target_entropy = contrast_weight_rule(cfg), target_entropy(cfg, env)
        self.context_dim, self.kind = context_dim(cfg), method_parts(cfg).encoder
        self.actor = make_actor(cfg, env)
        self.critic = TwinQ(env.obs_dim + self.context_dim, env.act_dim, cfg.sac.hidden)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.encoder = make_encoder(cfg, env)
        # the momentum copy: the TD target's contexts and the contrastive keys (the LSTM context encoder)
        self.encoder_target: ContextEncoder | None = None
        if self.kind == "lstm":
            self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        # the recurrent SAC's critic LSTM and its target, Polyak-averaged with the critic's tau
        self.critic_encoder = self.critic_encoder_target = None
        if self.kind == "lstm_per_network":
            self.critic_encoder = make_encoder(cfg, env)
            self.critic_encoder_target = copy.deepcopy(self.critic_encoder).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(float(np.log(cfg.sac.init_alpha))))
        self.to(self.device)
        if self.device.type == "cpu":
            # Adam's second moments of rarely active units decay into denormal floats (< 1.2e-38) within
            # a few hundred updates, and x86 arithmetic on denormals is slow: SAC's updates ran ~20%
            # slower from then on. Flushing them to zero (this process's CPU arithmetic) changes no value
            # that could matter: Adam's eps is 1e-8.
            torch.set_flush_denormal(True)
        # One Adam per network: the encoder's holds its moments for both of its gradients (TD and
        # contrastive), so the contrastive weight is not divided away by a second Adam's running RMS.
        self.critic_opt = adam(self.critic.parameters(), cfg.sac.lr)
        self.actor_opt = adam(self.actor.parameters(), cfg.sac.lr)
        self.alpha_opt = adam([self.log_alpha], cfg.sac.lr)
        self.encoder_opt = adam(self.encoder.parameters(), cfg.encoder.lr) if self.encoder else None
        self.critic_encoder_opt = (adam(self.critic_encoder.parameters(), cfg.encoder.lr)
                                   if self.critic_encoder else None)
        self.version = 0
        self.updates = 0
        self.skipped_updates = 0
        # bf16: forward passes under autocast (matmuls and the LSTM in bf16); the networks' outputs, the
        # losses, gradients and optimiser states stay fp32, and backward runs outside the autocast region.
        self.low_precision = cfg.runtime.learner_precision == "bf16"
        # oneDNN has no bf16 LSTM for a CPU without native bf16 ("could not create a primitive descriptor
        # for the LSTM forward propagation primitive"): there the region runs on torch's own kernels
        self.without_onednn = (self.low_precision and self.device.type == "cpu"
                               and not torch.ops.mkldnn._is_mkldnn_bf16_supported())
        if self.without_onednn:
            log.warning("learner_precision=bf16 on a CPU without native bf16 (AVX512-BF16/AMX): the updates "
                        "will be slower than in fp32")

    def _autocast(self) -> contextlib.ExitStack:
        region = contextlib.ExitStack()
        region.enter_context(torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.low_precision))
        if self.without_onednn:
            region.enter_context(torch.backends.mkldnn.flags(enabled=False))
        return region

    def to(self, device: torch.device) -> "Learner":
        for m in self._modules().values():
            m.to(device)
        self.log_alpha.data = self.log_alpha.data.to(device)
        return self

    def _modules(self) -> dict[str, nn.Module]:
        mods = {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target,
                "encoder": self.encoder, "encoder_target": self.encoder_target,
                "critic_encoder": self.critic_encoder, "critic_encoder_target": self.critic_encoder_target}
        return {k: m for k, m in mods.items() if m is not None}

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"critic_opt": self.critic_opt, "actor_opt": self.actor_opt, "alpha_opt": self.alpha_opt,
                "encoder_opt": self.encoder_opt, "critic_encoder_opt": self.critic_encoder_opt}
        return {k: o for k, o in opts.items() if o is not None}

    # ---- the maths of one gradient step ---------------------------------------------------------
    def _contexts(self, b: SequenceBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(c_t online [B, W, D], c'_{t+1} momentum [B, W, D]) gathered from the encoder sequences."""
        state = (b.init_h, b.init_c)
        online, _ = self.encoder(b.inputs, state)                       # [B, S, D]
        with torch.no_grad():
            momentum, _ = self.encoder_target(b.inputs, state)          # [B, S, D]
        return _window_steps(online, b)[0], _window_steps(momentum, b)[1]

    def _method_inputs(self, b: SequenceBatch) -> SACInputs:
        """The SAC losses' inputs for this method, over the valid transitions."""
        m = b.mask                                                       # [B, W] valid steps only
        obs, next_obs = b.obs[:, :-1][m], b.obs[:, 1:][m]                # [N, O]
        if self.kind == "none":                                          # plain SAC: no context
            return SACInputs(obs, next_obs, obs, next_obs)
        if self.kind == "lstm":
            ctx, next_ctx = self._contexts(b)                            # [B, W, D]
            x, x_next = torch.cat([obs, ctx[m]], -1), torch.cat([next_obs, next_ctx[m]], -1)
            return SACInputs(x, x_next, x.detach(), x_next)
        if self.kind == "gaussian":
            # q(z | transitions up to t) at every step in one pass; z_{t+1} for the target from the same
            # pass, detached (PEARL's target reads the task's z without a gradient)
            posterior, next_posterior = _window_steps(self.encoder(b.inputs, (b.init_h, b.init_c))[0], b)
            posterior = posterior[m]                                     # [N, 2L]
            z, z_next = sample_latent(posterior), sample_latent(next_posterior[m].detach())
            x, x_next = torch.cat([obs, z], -1), torch.cat([next_obs, z_next], -1)
            return SACInputs(x, x_next, x.detach(), x_next, kl_to_standard_normal(posterior).mean())
        # the recurrent SAC: the actor's LSTM from the acting-time state stored with the sequence, the
        # critic's (whose acting-time state nobody computed) from zeros, warmed up by the burn-in
        ctx_pi, next_ctx_pi = _window_steps(self.encoder(b.inputs, (b.init_h, b.init_c))[0], b)
        ctx_q = _window_steps(self.critic_encoder(b.inputs)[0], b)[0]
        with torch.no_grad():
            next_ctx_q = _window_steps(self.critic_encoder_target(b.inputs)[0], b)[1]
        return SACInputs(torch.cat([obs, ctx_q[m]], -1), torch.cat([next_obs, next_ctx_q[m]], -1),
                         torch.cat([obs, ctx_pi[m]], -1), torch.cat([next_obs, next_ctx_pi[m].detach()], -1))

    def _sac_inputs(self, b: SequenceBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(s_t, c_t) and (s_{t+1}, c'_{t+1}) of the critic over the valid transitions: [N, O + D] each."""
        inputs = self._method_inputs(b)
        return inputs.critic, inputs.critic_next

    def _critic_loss(self, b: SequenceBatch, x: torch.Tensor, x_next: torch.Tensor,
                     alpha: torch.Tensor, actor_next: torch.Tensor | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """The TD loss (through the encoder: TESAC trains it this way) and Q [E, N]; the target's next
        action from the actor on ``actor_next`` (default: the critic's ``x_next``)."""
        with torch.no_grad():
            next_a, next_logp = self.actor(x_next if actor_next is None else actor_next)
            y = td_target(b.rewards[b.mask], b.terminated[b.mask], self.critic_target(x_next, next_a),
                          next_logp, alpha, self.sac.gamma)
        q = self.critic(x, b.actions[b.mask])
        return critic_loss(q, y), q

    def _contrastive_loss(self, cb: ContrastBatch) -> tuple[torch.Tensor, float]:
        with self._autocast():
            loss = encoder_contrastive_loss(self.encoder, self.encoder_target, cb, self.contrast.form,
                                            self.contrast.temperature)
        w = contrastive_weight(self.weight_rule, self.contrast.weight_coef,
                               cb.positives.returns, cb.negatives.returns)
        return loss, w

    def to_device(self, batch: LearnerBatch) -> LearnerBatch:
        """The batch as tensors on the learner's device (copied from numpy; tensors already there pass)."""
        contrast = None if batch.contrast is None else ContrastBatch(
            *(_as_tensors(x, self.device) for x in batch.contrast))
        return LearnerBatch(_as_tensors(batch.rl, self.device), contrast)

    def _skip(self) -> dict[str, float]:
        self.skipped_updates += 1
        return {"skipped": 1.0}

    def update(self, batch: LearnerBatch) -> dict[str, float]:
        """One gradient step in the reference order (spec section 2):

        1. the weighted contrastive loss steps the encoder's Adam;
        2. alpha steps towards the target entropy;
        3. the TD loss steps the critic's Adam and, through c_t, the encoder's (the same Adam state as 1);
        4. the actor steps on the *updated* critic, with a detached context;
        5. Polyak updates of the target critics (tau) and the momentum encoder (tau_e).
        alpha in the TD target and the actor loss is this step's value before its own update (as SB3).
        A non-finite batch or loss skips the rest of the step: no optimiser ever steps on a non-finite
        loss, so every weight stays finite (a skip after step 1 keeps that finite encoder step).
        """
        batch = self.to_device(batch)
        rl = batch.rl
        if not _all_finite(rl.inputs, rl.obs, rl.rewards, rl.actions, *_contrast_inputs(batch.contrast)):
            return self._skip()
        metrics: dict[str, float] | None = {}
        if batch.contrast is not None and self.encoder is not None:
            metrics = self._contrastive_step(batch.contrast)                                          # 1.
        sac = None if metrics is None else self._sac_step(rl)                                         # 2.-4.
        if sac is None:
            return self._skip()
        self._polyak()                                                                                # 5.
        self.updates += 1
        self.version += 1
        return {**metrics, **sac}

    def _contrastive_step(self, cb: ContrastBatch) -> dict[str, float] | None:
        """The weighted contrastive step on the encoder's Adam; None if the loss is not finite."""
        loss, w = self._contrastive_loss(cb)
        if not torch.isfinite(loss):
            return None
        if w > 0:
            optimiser_step(w * loss, self.encoder_opt)
        return {"contrastive": float(loss.detach()), "contrastive_weight": w}

    def _sac_step(self, rl: SequenceBatch) -> dict[str, float] | None:
        """alpha, then critic + encoder on the TD loss, then the actor on the updated critic; None (and no
        further step) at the first non-finite loss."""
        with self._autocast():
            inputs = self._method_inputs(rl)
            # the actor and entropy losses reach an encoder only where it is the actor's own (recurrent SAC)
            a_pi, logp = self.actor(inputs.actor)
        alpha = self.log_alpha.detach().exp()
        loss_alpha = alpha_loss(self.log_alpha, logp, self.target_entropy)
        with self._autocast():
            loss_critic, q = self._critic_loss(rl, inputs.critic, inputs.critic_next, alpha, inputs.actor_next)
        # PEARL's encoder steps on the TD loss and the weighted KL together, as the reference's does
        loss_td = loss_critic if inputs.kl is None else loss_critic + self.cfg.pearl.kl_lambda * inputs.kl
        if not _all_finite(loss_alpha, loss_td):
            return None
        optimiser_step(loss_alpha, self.alpha_opt)
        optimiser_step(loss_td, self.critic_opt, *self._td_encoder_opt())
        with self._autocast():
            q_pi = self.critic(inputs.critic.detach(), a_pi, frozen=True)  # [E, N] updated critic, no weight grads
        loss_actor = actor_loss(q_pi, logp, alpha)
        if not torch.isfinite(loss_actor):
            return None
        optimiser_step(loss_actor, self.actor_opt, *self._actor_encoder_opt())
        metrics = {"critic": float(loss_critic.detach()), "actor": float(loss_actor.detach()),
                   "alpha": float(loss_alpha.detach()), "q": float(q.detach().mean()),
                   "entropy": float(-logp.detach().mean()),
                   "alpha_value": float(self.log_alpha.detach().exp())}
        if self.kind != "none":
            metrics["encoder_td"] = metrics["critic"]  # the TD loss is what trains the (critic's) encoder
        if inputs.kl is not None:
            metrics["kl"] = float(inputs.kl.detach())
        return metrics

    def _td_encoder_opt(self) -> tuple[torch.optim.Optimizer, ...]:
        """The encoder the TD loss trains with the critic: the shared one, or the critic's own."""
        opt = self.critic_encoder_opt if self.kind == "lstm_per_network" else self.encoder_opt
        return () if opt is None else (opt,)

    def _actor_encoder_opt(self) -> tuple[torch.optim.Optimizer, ...]:
        return (self.encoder_opt,) if self.kind == "lstm_per_network" else ()

    def _polyak(self) -> None:
        polyak_(self.critic_target, self.critic, self.sac.tau)
        if self.encoder_target is not None:
            polyak_(self.encoder_target, self.encoder, self.cfg.encoder.momentum_tau)
        if self.critic_encoder_target is not None:
            polyak_(self.critic_encoder_target, self.critic_encoder, self.sac.tau)

    # ---- weights and state -----------------------------------------------------------------------
    def acting_weights(self) -> dict[str, dict[str, np.ndarray]]:
        """What a rollout worker needs: the actor and the online encoder, as numpy arrays."""
        mods = {"actor": self.actor}
        if self.encoder is not None:
            mods["encoder"] = self.encoder
        return {k: {n: t.detach().cpu().numpy().copy() for n, t in m.state_dict().items()}
                for k, m in mods.items()}

    def state_dict(self) -> dict:
        state = {k: m.state_dict() for k, m in self._modules().items()}
        state.update({k: o.state_dict() for k, o in self._optimizers().items()})
        state["log_alpha"] = self.log_alpha.detach().cpu()
        state["counters"] = {"version": self.version, "updates": self.updates,
                             "skipped_updates": self.skipped_updates}
        state["torch_rng"] = torch.get_rng_state()
        return state

    def load_state_dict(self, state: dict) -> None:
        for k, m in self._modules().items():
            m.load_state_dict(state[k])
        for k, o in self._optimizers().items():
            o.load_state_dict(state[k])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        c = state["counters"]
        self.version, self.updates, self.skipped_updates = c["version"], c["updates"], c["skipped_updates"]
        torch.set_rng_state(state["torch_rng"])
