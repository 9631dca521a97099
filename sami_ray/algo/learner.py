"""The learner: SAC on (s_t, context), the context's networks, and an optional contrastive term.

One ``update`` is one gradient step in the paper's order (``Learner.update``): the weighted contrastive
step on the encoder, alpha, the TD step of the critic and the encoder, the actor on the updated critic,
then Polyak. Where the context comes from, which encoder each loss trains and what the targets are is
the context kind's (``sami_ray.algo.contexts``): the learner reads ``SACInputs`` and steps the
optimisers the context names. No Ray here: the runtime wraps this class in an actor.
"""

from __future__ import annotations

import contextlib
import copy
import logging

import numpy as np
import torch
from torch import nn

from sami_ray.algo.contexts import SACInputs, make_context
from sami_ray.algo.networks import make_actor, make_critic
from sami_ray.algo.optim import adam, optimiser_step, polyak_
from sami_ray.config import Config, contrast_weight_rule
from sami_ray.losses.contrastive import contrastive_weight
from sami_ray.losses.sac import actor_loss, alpha_loss, critic_loss, td_target
from sami_ray.types import ContrastBatch, EnvSpec, LearnerBatch, SequenceBatch

log = logging.getLogger("sami_ray")

__all__ = ["Learner", "SACInputs", "make_actor", "target_entropy"]


def target_entropy(cfg: Config, env: EnvSpec) -> float:
    """-scale * dim(A): the entropy target of log pi in the unit box."""
    return -cfg.sac.target_entropy_scale * env.act_dim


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
        ``sac``, ``encoder``, ``pearl``, ``contrast`` (with the method's weight rule), ``algo.seed`` and
        ``runtime.learner_precision``."""
        torch.manual_seed(cfg.algo.seed)
        self.cfg, self.env, self.device = cfg, env, torch.device(device)
        self.sac, self.contrast = cfg.sac, cfg.contrast
        self.weight_rule, self.target_entropy = contrast_weight_rule(cfg), target_entropy(cfg, env)
        self.actor = make_actor(cfg, env)
        self.critic = make_critic(cfg, env)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.context = make_context(cfg, env)
        self.context_dim, self.kind = self.context.dim, self.context.kind
        self.log_alpha = nn.Parameter(torch.tensor(float(np.log(cfg.sac.init_alpha))))
        self.to(self.device)
        if self.device.type == "cpu":
            # Adam's second moments of rarely active units decay into denormal floats (< 1.2e-38) within
            # a few hundred updates, and x86 arithmetic on denormals is slow: SAC's updates ran ~20%
            # slower from then on. Flushing them to zero (this process's CPU arithmetic) changes no value
            # that could matter: Adam's eps is 1e-8.
            torch.set_flush_denormal(True)
        self.critic_opt = adam(self.critic.parameters(), cfg.sac.lr)
        self.actor_opt = adam(self.actor.parameters(), cfg.sac.lr)
        self.alpha_opt = adam([self.log_alpha], cfg.sac.lr)
        self.context_opts = self.context.make_optimisers()
        self.version = self.updates = self.skipped_updates = 0
        self._set_precision(cfg.runtime.learner_precision == "bf16")

    def _set_precision(self, low_precision: bool) -> None:
        # bf16: forward passes under autocast (matmuls and the LSTM in bf16); the networks' outputs, the
        # losses, gradients and optimiser states stay fp32, and backward runs outside the autocast region.
        self.low_precision = low_precision
        # oneDNN has no bf16 LSTM for a CPU without native bf16 ("could not create a primitive descriptor
        # for the LSTM forward propagation primitive"): there the region runs on torch's own kernels
        self.without_onednn = (
            self.low_precision and self.device.type == "cpu" and not torch.ops.mkldnn._is_mkldnn_bf16_supported()
        )
        if self.without_onednn:
            log.warning(
                "learner_precision=bf16 on a CPU without native bf16 (AVX512-BF16/AMX): the updates "
                "will be slower than in fp32"
            )

    # the context's networks under the names the tests, tools and checkpoints use
    encoder = property(lambda self: self.context.encoder)
    encoder_target = property(lambda self: getattr(self.context, "encoder_target", None))
    critic_encoder = property(lambda self: getattr(self.context, "critic_encoder", None))
    critic_encoder_target = property(lambda self: getattr(self.context, "critic_encoder_target", None))
    encoder_opt = property(lambda self: self.context_opts.get("encoder_opt"))
    critic_encoder_opt = property(lambda self: self.context_opts.get("critic_encoder_opt"))

    def _autocast(self) -> contextlib.ExitStack:
        region = contextlib.ExitStack()
        region.enter_context(torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.low_precision))
        if self.without_onednn:
            region.enter_context(torch.backends.mkldnn.flags(enabled=False))
        return region

    def to(self, device: torch.device) -> Learner:
        for m in self._modules().values():
            m.to(device)
        self.log_alpha.data = self.log_alpha.data.to(device)
        return self

    def _modules(self) -> dict[str, nn.Module]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "critic_target": self.critic_target,
            **self.context.modules(),
        }

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {
            "critic_opt": self.critic_opt,
            "actor_opt": self.actor_opt,
            "alpha_opt": self.alpha_opt,
            **self.context_opts,
        }

    # ---- the maths of one gradient step ---------------------------------------------------------
    def _method_inputs(self, b: SequenceBatch) -> SACInputs:
        """The SAC losses' inputs for this method, over the valid transitions."""
        m = b.mask  # [B, W] valid steps only
        return self.context.sac_inputs(b, b.obs[:, :-1][m], b.obs[:, 1:][m])  # s_t, s_{t+1} [N, O]

    def _sac_inputs(self, b: SequenceBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(s_t, c_t) and (s_{t+1}, c'_{t+1}) of the critic over the valid transitions: [N, O + D] each."""
        inputs = self._method_inputs(b)
        return inputs.critic, inputs.critic_next

    def _critic_loss(
        self,
        b: SequenceBatch,
        x: torch.Tensor,
        x_next: torch.Tensor,
        alpha: torch.Tensor,
        actor_next: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The TD loss (through the encoder: TESAC trains it this way) and Q [E, N]; the target's next
        action from the actor on ``actor_next`` (default: the critic's ``x_next``)."""
        with torch.no_grad():
            next_a, next_logp = self.actor(x_next if actor_next is None else actor_next)
            y = td_target(
                b.rewards[b.mask],
                b.terminated[b.mask],
                self.critic_target(x_next, next_a),
                next_logp,
                alpha,
                self.sac.gamma,
            )
        q = self.critic(x, b.actions[b.mask])
        return critic_loss(q, y), q

    def _contrastive_loss(self, cb: ContrastBatch) -> tuple[torch.Tensor, float]:
        with self._autocast():
            loss = self.context.contrastive_loss(cb)
        w = contrastive_weight(self.weight_rule, self.contrast.weight_coef, cb.positives.returns, cb.negatives.returns)
        return loss, w

    def to_device(self, batch: LearnerBatch) -> LearnerBatch:
        """The batch as tensors on the learner's device (copied from numpy; tensors already there pass)."""
        contrast = (
            None if batch.contrast is None else ContrastBatch(*(_as_tensors(x, self.device) for x in batch.contrast))
        )
        return LearnerBatch(_as_tensors(batch.rl, self.device), contrast)

    def _skip(self) -> dict[str, float]:
        self.skipped_updates += 1
        return {"skipped": 1.0}

    def update(self, batch: LearnerBatch) -> dict[str, float]:
        """One gradient step in the paper's order (its reference implementation's):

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
        if batch.contrast is not None and self.context.learns_contrast:
            metrics = self._contrastive_step(batch.contrast)  # 1.
        sac = None if metrics is None else self._sac_step(rl)  # 2.-4.
        if sac is None:
            return self._skip()
        self._polyak()  # 5.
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
        optimiser_step(loss_td, self.critic_opt, *self.context.td_optimisers())
        with self._autocast():
            q_pi = self.critic(inputs.critic.detach(), a_pi, frozen=True)  # [E, N] updated critic, no weight grads
        loss_actor = actor_loss(q_pi, logp, alpha)
        if not torch.isfinite(loss_actor):
            return None
        optimiser_step(loss_actor, self.actor_opt, *self.context.actor_optimisers())
        metrics = {
            "critic": float(loss_critic.detach()),
            "actor": float(loss_actor.detach()),
            "alpha": float(loss_alpha.detach()),
            "q": float(q.detach().mean()),
            "entropy": float(-logp.detach().mean()),
            "alpha_value": float(self.log_alpha.detach().exp()),
        }
        if self.encoder is not None:
            metrics["encoder_td"] = metrics["critic"]  # the TD loss is what trains the (critic's) encoder
        if inputs.kl is not None:
            metrics["kl"] = float(inputs.kl.detach())
        return metrics

    def _polyak(self) -> None:
        polyak_(self.critic_target, self.critic, self.sac.tau)
        self.context.polyak()

    # ---- weights and state -----------------------------------------------------------------------
    def acting_weights(self) -> dict[str, dict[str, np.ndarray]]:
        """What a rollout worker needs: the actor and the online encoder, as numpy arrays."""
        mods = {"actor": self.actor}
        if self.encoder is not None:
            mods["encoder"] = self.encoder
        return {k: {n: t.detach().cpu().numpy().copy() for n, t in m.state_dict().items()} for k, m in mods.items()}

    def state_dict(self) -> dict:
        state = {k: m.state_dict() for k, m in self._modules().items()}
        state.update({k: o.state_dict() for k, o in self._optimizers().items()})
        state["log_alpha"] = self.log_alpha.detach().cpu()
        state["counters"] = {"version": self.version, "updates": self.updates, "skipped_updates": self.skipped_updates}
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
