"""The learner: SAC with an LSTM context encoder, its momentum copy, and an optional contrastive term.

One ``update`` is one gradient step, in paper order:
  1. encoder (online) -> contexts c_t; momentum encoder -> c'_{t+1} for the TD target;
  2. critic + encoder step on the TD loss (TESAC: the critic trains the encoder), and in the same
     backward pass the actor and entropy-coefficient steps on a detached context (the actor's Q is
     the critic as it was before this step's update);
  4. contrastive step on the encoder (SaNCE / InfoNCE), weighted by the return gap;
  5. Polyak updates of the target critics (tau) and the momentum encoder (tau_e).
No Ray here: the runtime wraps this class in an actor.
"""
from __future__ import annotations

import copy
import logging
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from sami_ray.losses.contrastive import LOSS_FORMS, contrastive_weight
from sami_ray.losses.sac import actor_loss, alpha_loss, critic_loss, td_target
from sami_ray.models import ContextEncoder, TanhGaussianActor, TwinQ
from sami_ray.types import ContrastBatch, LearnerBatch, SequenceBatch

log = logging.getLogger("sami_ray")


@dataclass(frozen=True)
class LearnerSpec:
    obs_dim: int
    act_dim: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    hidden: tuple[int, ...]
    gamma: float
    tau: float
    lr: float
    init_alpha: float
    target_entropy: float
    encoder_hidden: int          # 0 = no encoder (plain SAC)
    context_dim: int
    encoder_tau: float
    encoder_lr: float
    key_projection: bool
    contrast_form: str           # "nce" | "infonce"
    contrast_temperature: float
    contrast_weight_rule: str    # "return_gap" | "constant"
    contrast_weight_coef: float
    seed: int
    precision: str = "fp32"      # "fp32" | "bf16" (autocast of the forward passes)


def context_dim(spec: LearnerSpec) -> int:
    return spec.context_dim if spec.encoder_hidden else 0


def make_actor(spec: LearnerSpec) -> TanhGaussianActor:
    """The policy on (s_t, c_t): built the same way by the learner and by every rollout worker."""
    return TanhGaussianActor(spec.obs_dim + context_dim(spec), spec.act_dim, spec.hidden,
                             torch.tensor(spec.action_low), torch.tensor(spec.action_high))


def make_encoder(spec: LearnerSpec) -> ContextEncoder | None:
    """The context encoder on (a_{t-1}, s_t), or None for plain SAC."""
    if not spec.encoder_hidden:
        return None
    return ContextEncoder(spec.act_dim + spec.obs_dim, spec.encoder_hidden, spec.context_dim,
                          spec.key_projection)


def _adam(params, lr: float) -> torch.optim.Adam:
    # fused: one kernel per step over all parameters (CPU and CUDA), ~4x cheaper than foreach here
    return torch.optim.Adam(params, lr=lr, fused=True)


def _as_tensor(x, device: torch.device) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device)
    return torch.tensor(x, device=device)  # copy: Ray hands out read-only views


def _as_tensors(batch: SequenceBatch, device: torch.device) -> SequenceBatch:
    return SequenceBatch(*(_as_tensor(x, device) for x in batch))


def _all_finite(*tensors: torch.Tensor) -> bool:
    """One host sync for all the checks."""
    return bool(torch.stack([torch.isfinite(t).all() for t in tensors]).all())


class Learner:
    def __init__(self, spec: LearnerSpec, device: str = "cpu"):
        torch.manual_seed(spec.seed)
        self.spec, self.device = spec, torch.device(device)
        self.context_dim = context_dim(spec)
        self.actor = make_actor(spec)
        self.critic = TwinQ(spec.obs_dim + self.context_dim, spec.act_dim, spec.hidden)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.encoder = make_encoder(spec)
        self.encoder_target: ContextEncoder | None = None
        critic_params = list(self.critic.parameters())
        if self.encoder is not None:
            self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
            critic_params += [p for n, p in self.encoder.named_parameters() if not n.startswith("key_")]
        self.log_alpha = nn.Parameter(torch.tensor(float(np.log(spec.init_alpha))))
        self.to(self.device)
        self.critic_opt = _adam(critic_params, spec.lr)
        self.actor_opt = _adam(self.actor.parameters(), spec.lr)
        self.alpha_opt = _adam([self.log_alpha], spec.lr)
        self.encoder_opt = _adam(self.encoder.parameters(), spec.encoder_lr) if self.encoder else None
        self.version = 0
        self.updates = 0
        self.skipped_updates = 0
        # bf16: forward passes under autocast (matmuls and the LSTM in bf16); the networks' outputs, the
        # losses, gradients and optimiser states stay fp32, and backward runs outside the autocast region.
        self.low_precision = spec.precision == "bf16"
        if self.low_precision and self.device.type == "cpu" and not torch.ops.mkldnn._is_mkldnn_bf16_supported():
            log.warning("learner_precision=bf16 on a CPU without native bf16 (AVX512-BF16/AMX): the updates "
                        "will be slower than in fp32")

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.low_precision)

    def to(self, device: torch.device) -> "Learner":
        for m in self._modules().values():
            m.to(device)
        self.log_alpha.data = self.log_alpha.data.to(device)
        return self

    def _modules(self) -> dict[str, nn.Module]:
        mods = {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}
        if self.encoder is not None:
            mods.update(encoder=self.encoder, encoder_target=self.encoder_target)
        return mods

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"critic_opt": self.critic_opt, "actor_opt": self.actor_opt, "alpha_opt": self.alpha_opt}
        if self.encoder_opt is not None:
            opts["encoder_opt"] = self.encoder_opt
        return opts

    # ---- the maths of one gradient step ---------------------------------------------------------
    def _contexts(self, b: SequenceBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(c_t online [B, W, D], c'_{t+1} momentum [B, W, D]) gathered from the encoder sequences."""
        W = b.actions.shape[1]
        if self.encoder is None:
            empty = b.obs.new_zeros(b.obs.shape[0], W, 0)
            return empty, empty
        state = (b.init_h, b.init_c)
        online, _ = self.encoder(b.inputs, state)                       # [B, S, D]
        with torch.no_grad():
            momentum, _ = self.encoder_target(b.inputs, state)          # [B, S, D]
        idx = (b.offset[:, None] + torch.arange(W + 1, device=b.offset.device))[..., None]
        idx = idx.expand(-1, -1, self.context_dim)
        return online.gather(1, idx[:, :W]), momentum.gather(1, idx[:, 1:])

    def _sac_losses(self, b: SequenceBatch) -> dict[str, torch.Tensor]:
        m = b.mask                                                       # [B, W] valid steps only
        obs, next_obs = b.obs[:, :-1][m], b.obs[:, 1:][m]                # [N, O]
        if self.encoder is None:                                         # plain SAC: no context
            x, x_next = obs, next_obs
        else:
            ctx, next_ctx = self._contexts(b)                            # [B, W, D]
            x = torch.cat([obs, ctx[m]], -1)                             # [N, O + D]
            x_next = torch.cat([next_obs, next_ctx[m]], -1)
        alpha = self.log_alpha.exp()
        with torch.no_grad():
            next_a, next_logp = self.actor(x_next)
            y = td_target(b.rewards[m], b.terminated[m], self.critic_target(x_next, next_a), next_logp,
                          alpha, self.spec.gamma)
        q = self.critic(x, b.actions[m])
        x_det = x.detach()  # the actor and entropy losses never reach the encoder
        a_pi, logp = self.actor(x_det)
        q_pi = self.critic(x_det, a_pi, frozen=True)                     # [E, N], no weight gradients
        return {"critic": critic_loss(q, y), "actor": actor_loss(q_pi, logp, alpha),
                "alpha": alpha_loss(self.log_alpha, logp, self.spec.target_entropy),
                "q": q.mean().detach(), "entropy": -logp.mean().detach()}

    def _contrastive_loss(self, cb: ContrastBatch) -> tuple[torch.Tensor, float]:
        pos, neg = cb.positives, cb.negatives
        with self._autocast():
            queries, _ = self.encoder(pos.inputs, (pos.init_h, pos.init_c))  # [Kp, S, D]
            with torch.no_grad():
                pos_keys, _ = self.encoder_target(pos.inputs, (pos.init_h, pos.init_c))
                neg_keys, _ = self.encoder_target(neg.inputs, (neg.init_h, neg.init_c))
            pos_keys, neg_keys = self.encoder.keys(pos_keys[:, :-1]), self.encoder.keys(neg_keys[:, :-1])
        # the similarity matrix stays fp32: its cost is small next to the networks'
        loss = LOSS_FORMS[self.spec.contrast_form](
            queries[:, :-1], pos_keys, neg_keys, self.spec.contrast_temperature, pos.mask, pos.mask, neg.mask)
        w = contrastive_weight(self.spec.contrast_weight_rule, self.spec.contrast_weight_coef,
                               pos.returns, neg.returns)
        return loss, w

    @staticmethod
    def _step(opt: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def to_device(self, batch: LearnerBatch) -> LearnerBatch:
        """The batch as tensors on the learner's device (copied from numpy; tensors already there pass)."""
        contrast = None if batch.contrast is None else ContrastBatch(
            *(_as_tensors(x, self.device) for x in batch.contrast))
        return LearnerBatch(_as_tensors(batch.rl, self.device), contrast)

    def update(self, batch: LearnerBatch) -> dict[str, float]:
        """One gradient step. A non-finite loss skips the whole step, leaving every weight untouched."""
        batch = self.to_device(batch)
        rl = batch.rl
        if not _all_finite(rl.obs, rl.rewards, rl.actions, rl.inputs):
            self.skipped_updates += 1
            return {"skipped": 1.0}
        with self._autocast():
            losses = self._sac_losses(rl)
        if not _all_finite(*losses.values()):
            self.skipped_updates += 1
            return {"skipped": 1.0}
        # Critic(+encoder), actor and alpha own disjoint parameters and every cross-term is detached,
        # so one backward pass of the sum gives each optimiser exactly its own loss's gradient.
        sac_opts = (self.critic_opt, self.actor_opt, self.alpha_opt)
        for opt in sac_opts:
            opt.zero_grad(set_to_none=True)
        (losses["critic"] + losses["actor"] + losses["alpha"]).backward()
        for opt in sac_opts:
            opt.step()
        metrics = {k: float(v.detach()) for k, v in losses.items()}
        if self.encoder is not None:
            metrics["encoder_td"] = metrics["critic"]  # the TD loss is what trains the encoder (TESAC)
        if batch.contrast is not None and self.encoder is not None:
            loss, w = self._contrastive_loss(batch.contrast)
            if torch.isfinite(loss) and w > 0:
                self._step(self.encoder_opt, w * loss)
            metrics.update(contrastive=float(loss.detach()), contrastive_weight=w)
        self._polyak()
        self.updates += 1
        self.version += 1
        metrics["alpha_value"] = float(self.log_alpha.detach().exp())
        return metrics

    @torch.no_grad()
    def _polyak(self) -> None:
        pairs = [(self.critic_target, self.critic, self.spec.tau)]
        if self.encoder is not None:
            pairs.append((self.encoder_target, self.encoder, self.spec.encoder_tau))
        for target, online, tau in pairs:
            t, o = list(target.parameters()), list(online.parameters())
            torch._foreach_lerp_(t, o, tau)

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
