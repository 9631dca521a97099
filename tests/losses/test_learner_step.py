"""One Learner.update against an independent computation of the reference gradient step.

The independent step below is written from the paper's order (docs/methods.md, "One gradient step"), not
from the learner's code: its own context gathering (a loop over the windows), its own (non-fused) Adam
optimisers, one of them holding the encoder for both of its gradients, and the reference order: weighted contrastive step -> alpha -> TD step
of critic and encoder -> actor on the updated critic -> Polyak. Only the loss functions are shared (each is
checked against numpy in test_sac.py / test_contrastive.py).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from _learner_fixtures import DATA, ENV, learner_and_batch, tensors, tiny_config
from torch import nn

from sami_ray.algo.learner import Learner
from sami_ray.eval.synthetic_skills import make_replay, make_skill_data
from sami_ray.losses.contrastive import LOSS_FORMS
from sami_ray.losses.sac import actor_loss, alpha_loss, critic_loss, td_target
from sami_ray.models.actor import TanhGaussianActor


def _adam_step(params, loss, state, lr):
    _adam_update(params, torch.autograd.grad(loss, params, allow_unused=True), state, lr)


def _adam_update(params, grads, state, lr):
    """One plain Adam step (Kingma & Ba, Algorithm 1; eps 1e-8) on ``params``, state keyed by param id."""
    with torch.no_grad():
        for p, g in zip(params, grads):
            if g is None:
                continue
            m, v, t = state.get(id(p), (torch.zeros_like(p), torch.zeros_like(p), 0))
            t += 1
            m = 0.9 * m + 0.1 * g
            v = 0.999 * v + 0.001 * g * g
            p -= lr * (m / (1 - 0.9**t)) / ((v / (1 - 0.999**t)).sqrt() + 1e-8)
            state[id(p)] = (m, v, t)


def _windows(seq_out: torch.Tensor, offset: torch.Tensor, width: int, shift: int) -> torch.Tensor:
    """[B, S, D] encoder outputs -> [B, W, D], row b taken from steps offset_b + shift ... (a plain loop)."""
    return torch.stack(
        [torch.stack([seq_out[b, int(offset[b]) + shift + t] for t in range(width)]) for b in range(seq_out.shape[0])]
    )


def reference_step(learner: Learner, rl, cb, seed: int) -> dict[str, nn.Module]:
    """The reference gradient step on deep copies of the learner's networks (fresh Adam states)."""
    cfg = learner.cfg
    sac, contrast, lr_enc, tau_enc = cfg.sac, cfg.contrast, cfg.encoder.lr, cfg.encoder.momentum_tau
    target_entropy = -float(learner.env.act_dim)  # -dim(A) (scale 1)
    enc, enc_t = copy.deepcopy(learner.encoder), copy.deepcopy(learner.encoder_target)
    actor, critic = copy.deepcopy(learner.actor), copy.deepcopy(learner.critic)
    critic_t = copy.deepcopy(learner.critic_target)
    log_alpha = learner.log_alpha.detach().clone().requires_grad_(True)
    enc_adam, other_adam = {}, {}
    enc_params = list(enc.parameters())
    # 1. the weighted contrastive step on the encoder
    pos, neg = cb.positives, cb.negatives
    q = enc(pos.inputs, (pos.init_h, pos.init_c))[0][:, :-1]
    with torch.no_grad():
        kp = enc_t(pos.inputs, (pos.init_h, pos.init_c))[0][:, :-1]
        kn = enc_t(neg.inputs, (neg.init_h, neg.init_c))[0][:, :-1]
    loss_c = LOSS_FORMS[contrast.form](
        q, enc.keys(kp), enc.keys(kn), contrast.temperature, pos.mask, pos.mask, neg.mask
    )
    gap = float(pos.returns.mean() - neg.returns.mean())
    w = float(np.clip(contrast.weight_coef * gap, 0.0, 1.0))
    _adam_step(enc_params, w * loss_c, enc_adam, lr_enc)
    # contexts of the updated encoder for the RL windows
    W, m = rl.actions.shape[1], rl.mask
    online = enc(rl.inputs, (rl.init_h, rl.init_c))[0]
    with torch.no_grad():
        momentum = enc_t(rl.inputs, (rl.init_h, rl.init_c))[0]
    x = torch.cat([rl.obs[:, :-1], _windows(online, rl.offset, W, 0)], -1)[m]
    x_next = torch.cat([rl.obs[:, 1:], _windows(momentum, rl.offset, W, 1)], -1)[m]
    torch.manual_seed(seed)
    a_pi, logp = actor(x.detach())
    alpha = log_alpha.detach().exp()
    # 2. alpha
    _adam_step([log_alpha], alpha_loss(log_alpha, logp, target_entropy), other_adam, sac.lr)
    # 3. the TD step: the critic's Adam and the encoder's (the same state as in 1.)
    with torch.no_grad():
        next_a, next_logp = actor(x_next)
        y = td_target(rl.rewards[m], rl.terminated[m], critic_t(x_next, next_a), next_logp, alpha, sac.gamma)
    loss_q = critic_loss(critic(x, rl.actions[m]), y)
    grads = torch.autograd.grad(loss_q, list(critic.parameters()) + enc_params, allow_unused=True)
    n_critic = len(list(critic.parameters()))
    _adam_update(list(critic.parameters()), grads[:n_critic], other_adam, sac.lr)
    _adam_update(enc_params, grads[n_critic:], enc_adam, lr_enc)
    # 4. the actor on the updated critic
    loss_pi = actor_loss(critic(x.detach(), a_pi), logp, alpha)
    _adam_step(list(actor.parameters()), loss_pi, other_adam, sac.lr)
    # 5. Polyak
    with torch.no_grad():
        for target, online_net, tau in ((critic_t, critic, sac.tau), (enc_t, enc, tau_enc)):
            for pt, po in zip(target.parameters(), online_net.parameters()):
                pt.mul_(1 - tau).add_(tau * po)
    return {
        "encoder": enc,
        "encoder_target": enc_t,
        "actor": actor,
        "critic": critic,
        "critic_target": critic_t,
        "log_alpha": log_alpha,
    }


@pytest.mark.parametrize("form", ["nce", "infonce"])
def test_update_equals_the_reference_gradient_step(form):
    learner, batch = learner_and_batch(key_projection=True, form=form)
    rl, cb = tensors(batch)
    expected = reference_step(learner, rl, cb, seed=7)
    torch.manual_seed(7)
    metrics = learner.update(batch)
    assert "skipped" not in metrics and metrics["contrastive_weight"] > 0
    for name in ("encoder", "encoder_target", "actor", "critic", "critic_target"):
        for (pname, got), want in zip(getattr(learner, name).named_parameters(), expected[name].parameters()):
            torch.testing.assert_close(got, want, rtol=1e-4, atol=2e-6, msg=f"{name}.{pname}")
    torch.testing.assert_close(learner.log_alpha.detach(), expected["log_alpha"].detach())


def test_encoder_parameters_are_in_exactly_one_optimiser():
    learner, _ = learner_and_batch(key_projection=True)
    owners = {id(p): [] for p in learner.encoder.parameters()}
    for name, opt in learner._optimizers().items():
        for group in opt.param_groups:
            for p in group["params"]:
                if id(p) in owners:
                    owners[id(p)].append(name)
    assert all(v == ["encoder_opt"] for v in owners.values()), owners
    critic_ids = {id(p) for g in learner.critic_opt.param_groups for p in g["params"]}
    assert critic_ids == {id(p) for p in learner.critic.parameters()}


def _encoder_update(state: dict, batch, coef: float | None) -> torch.Tensor:
    """The encoder's weight change of one CCM update from ``state``; coef None = no contrastive loss."""
    cfg = tiny_config(False, "nce", "contrast.weight_rule=constant", f"contrast.weight_coef={coef or 0.0}")
    learner = Learner(cfg, ENV)
    learner.load_state_dict(state)
    before = torch.cat([p.detach().flatten().clone() for p in learner.encoder.parameters()])
    torch.manual_seed(3)
    learner.update(batch if coef is not None else batch._replace(contrast=None))
    return torch.cat([p.detach().flatten() for p in learner.encoder.parameters()]) - before


def test_ccm_weight_coef_scales_the_contrastive_step():
    """With one Adam state for the encoder, 10x the CCM weight changes the update by a sizeable fraction
    of what switching the contrastive loss on does (two separate Adams divide the weight away)."""
    replay, _ = make_replay(make_skill_data(DATA), hidden=8, sampler="env_diff", k=4, n_neg=2)
    batch = replay.sample()
    assert batch.contrast is not None
    warm = Learner(tiny_config(key_projection=False), ENV)
    torch.manual_seed(0)
    for _ in range(5):  # TD steps warm the encoder's Adam moments up, as in a run
        warm.update(batch._replace(contrast=None))
    state = warm.state_dict()
    off, low, high = (_encoder_update(state, batch, c) for c in (None, 0.1, 1.0))
    switch_on, scale_up = float((low - off).norm()), float((high - low).norm())
    assert switch_on > 0
    # measured: 0.0136 vs 0.0217 (ratio 0.63); with two Adams 0.0009 vs 0.0222 (ratio 0.04)
    assert scale_up > 0.3 * switch_on, (scale_up, switch_on)


def test_log_prob_is_of_the_tanh_output_in_the_unit_box():
    """On a +-0.4 action space log pi equals that of the same actor on +-1 (no action-scale term), and
    the analytic tanh-Gaussian density."""
    torch.manual_seed(0)
    narrow = TanhGaussianActor(3, 2, (8,), torch.full((2,), -0.4), torch.full((2,), 0.4))
    unit = TanhGaussianActor(3, 2, (8,))
    unit.net.load_state_dict(narrow.net.state_dict())
    obs = torch.randn(5, 3)
    torch.manual_seed(1)
    a_narrow, lp_narrow = narrow(obs)
    torch.manual_seed(1)
    a_unit, lp_unit = unit(obs)
    torch.testing.assert_close(a_narrow, 0.4 * a_unit)
    torch.testing.assert_close(lp_narrow, lp_unit)
    mean, log_std = unit.net(obs).chunk(2, -1)
    u = torch.atanh(a_unit.clamp(-1 + 1e-6, 1 - 1e-6))
    dist = torch.distributions.Normal(mean, log_std.clamp(-20, 2).exp())
    analytic = (dist.log_prob(u) - torch.log1p(-a_unit.pow(2) + 1e-12)).sum(-1)
    torch.testing.assert_close(lp_unit, analytic, rtol=1e-3, atol=1e-3)
