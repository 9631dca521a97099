"""Contrastive losses against independent float64 numpy computations, and their gradient routing."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from _learner_fixtures import grads, is_zero, learner_and_batch, sac_losses, snapshot, tensors, zero_grads

from sami_ray.algo.optim import optimiser_step
from sami_ray.losses.contrastive import (
    LOSS_FORMS,
    contrastive_weight,
    infonce_estimate,
    infonce_loss,
    nce_loss,
    similarity,
)
from sami_ray.models.encoder import ContextEncoder


# ---- independent numpy references (float64, explicit loops where cheap) --------------------------
def np_valid(x, mask):
    x = np.asarray(x, np.float64).reshape(-1, np.shape(x)[-1])
    return x if mask is None else x[np.asarray(mask).reshape(-1).astype(bool)]


def np_cos(q, k, tau):
    qn = q / np.sqrt((q * q).sum(1, keepdims=True))
    kn = k / np.sqrt((k * k).sum(1, keepdims=True))
    return qn @ kn.T / tau


def np_nce(q, kp, kn, tau, qm=None, pm=None, nm=None):
    q, kp, kn = np_valid(q, qm), np_valid(kp, pm), np_valid(kn, nm)
    sp, sn = np_cos(q, kp, tau), np_cos(q, kn, tau)
    # -log sigma(s) = log(1 + e^{-s});  -log(1 - sigma(s)) = log(1 + e^{s})
    return np.logaddexp(0.0, -sp).mean() + np.logaddexp(0.0, sn).mean()


def np_infonce(q, kp, kn, tau, qm=None, pm=None, nm=None):
    q, kp, kn = np_valid(q, qm), np_valid(kp, pm), np_valid(kn, nm)
    sp, sn = np_cos(q, kp, tau), np_cos(q, kn, tau)
    terms = []
    for i in range(sp.shape[0]):
        for j in range(sp.shape[1]):
            logits = np.concatenate([[sp[i, j]], sn[i]])  # positive first, K = 1 + Nn
            m = logits.max()
            terms.append(m + np.log(np.exp(logits - m).sum()) - logits[0])
    return float(np.mean(terms))


# a new loss form in LOSS_FORMS is tested once it has its plain-numpy reference here
NUMPY_REFERENCE = {"nce": np_nce, "infonce": np_infonce}


def rand(rng, *shape):
    return torch.as_tensor(rng.standard_normal(shape), dtype=torch.float32)


def rand_mask(rng, b, t):
    m = rng.random((b, t)) < 0.6
    m[:, 0] = True  # every row keeps at least one step
    return torch.as_tensor(m)


# ---- values -----------------------------------------------------------------------------------
def test_similarity_is_cosine_over_temperature():
    rng = np.random.default_rng(0)
    q, k = rand(rng, 5, 3), rand(rng, 7, 3)
    np.testing.assert_allclose(similarity(q, k, 0.3).numpy(), np_cos(q.numpy(), k.numpy(), 0.3), rtol=1e-5)


def test_nce_hand_computed():
    """2 queries, 1 positive, 1 negative, tau = 0.5, with unnormalised vectors.

    q1 = (3, 0), q2 = (0, 0.5), k+ = (2, 0), k- = (0, 7): cosines q.k+ = (1, 0), q.k- = (0, 1),
    so the scores are s+ = (2, 0) and s- = (0, 2).
    positive term = mean(log(1 + e^-2), log 2)           = (0.126928 + 0.693147) / 2 = 0.410038
    negative term = mean(log(1 + e^0), log(1 + e^2))     = (0.693147 + 2.126928) / 2 = 1.410038
    L = 1.820075  (= 1 + log 2 + log(1 + e^-2))
    """
    q = torch.tensor([[3.0, 0.0], [0.0, 0.5]])
    kp, kn = torch.tensor([[2.0, 0.0]]), torch.tensor([[0.0, 7.0]])
    expected = 1.0 + math.log(2.0) + math.log1p(math.exp(-2.0))
    assert expected == pytest.approx(1.820075, abs=1e-6)
    assert float(nce_loss(q, kp, kn, 0.5)) == pytest.approx(expected, rel=1e-6)
    # InfoNCE on the same tensors: rows (s+, s-) = (2, 0) and (0, 2):
    # mean(log(1 + e^-2), log(1 + e^2)) = (0.126928 + 2.126928) / 2 = 1.126928
    assert float(infonce_loss(q, kp, kn, 0.5)) == pytest.approx(1.0 + math.log1p(math.exp(-2.0)), rel=1e-6)


@pytest.mark.parametrize("tau", [0.05, 0.1, 1.0])
@pytest.mark.parametrize("form", sorted(LOSS_FORMS))
def test_losses_match_numpy_unmasked(form, tau):
    rng = np.random.default_rng(1)
    q, kp, kn = rand(rng, 6, 4), rand(rng, 5, 4), rand(rng, 9, 4)
    ref = NUMPY_REFERENCE[form]
    got = float(LOSS_FORMS[form](q, kp, kn, tau))
    assert got == pytest.approx(ref(q.numpy(), kp.numpy(), kn.numpy(), tau), rel=1e-4, abs=1e-5)


@pytest.mark.parametrize("form", sorted(LOSS_FORMS))
def test_losses_match_numpy_masked_and_padding_is_excluded(form):
    """[B, T, D] inputs with masks: the loss is the numpy loss over the valid steps only, the padding's
    values never matter (NaN padding still gives a finite loss), and it is not the diluted mean."""
    rng = np.random.default_rng(2)
    q, kp, kn = rand(rng, 3, 5, 4), rand(rng, 3, 5, 4), rand(rng, 4, 5, 4)
    qm, nm = rand_mask(rng, 3, 5), rand_mask(rng, 4, 5)
    ref = NUMPY_REFERENCE[form]
    expected = ref(q.numpy(), kp.numpy(), kn.numpy(), 0.1, qm.numpy(), qm.numpy(), nm.numpy())
    got = float(LOSS_FORMS[form](q, kp, kn, 0.1, qm, qm, nm))
    assert got == pytest.approx(expected, rel=1e-4)
    nan_q, nan_kp, nan_kn = q.clone(), kp.clone(), kn.clone()
    nan_q[~qm], nan_kp[~qm], nan_kn[~nm] = float("nan"), float("nan"), float("nan")
    assert float(LOSS_FORMS[form](nan_q, nan_kp, nan_kn, 0.1, qm, qm, nm)) == pytest.approx(got, rel=1e-6)
    unmasked = ref(q.numpy(), kp.numpy(), kn.numpy(), 0.1)
    assert abs(unmasked - got) > 1e-3  # the mask really changed which pairs enter the mean


def test_infonce_equals_cross_entropy_with_positive_first():
    rng = np.random.default_rng(3)
    q, kp, kn = rand(rng, 4, 3), rand(rng, 2, 3), rand(rng, 6, 3)
    sp, sn = similarity(q, kp, 0.2), similarity(q, kn, 0.2)
    logits = torch.cat([sp.unsqueeze(-1), sn.unsqueeze(1).expand(-1, 2, -1)], -1).reshape(-1, 7)
    ce = torch.nn.functional.cross_entropy(logits, torch.zeros(8, dtype=torch.long))
    assert float(infonce_loss(q, kp, kn, 0.2)) == pytest.approx(float(ce), rel=1e-5)


def test_infonce_estimate_is_log_k_minus_loss_and_bounded():
    assert infonce_estimate(0.0, 7) == pytest.approx(math.log(8))
    assert infonce_estimate(torch.tensor(1.5), 3) == pytest.approx(math.log(4) - 1.5)
    rng = np.random.default_rng(4)
    for _ in range(5):  # the loss is >= 0, so the estimate never exceeds log K
        q, kp, kn = rand(rng, 5, 3), rand(rng, 5, 3), rand(rng, 15, 3)
        assert infonce_estimate(infonce_loss(q, kp, kn, 0.05), 15) <= math.log(16) + 1e-6


@pytest.mark.parametrize("form", sorted(LOSS_FORMS))
def test_loss_gradients_match_numpy_finite_differences(form):
    rng = np.random.default_rng(5)
    q = rand(rng, 3, 4).double().requires_grad_(True)
    kp, kn = rand(rng, 2, 4).double(), rand(rng, 3, 4).double()
    LOSS_FORMS[form](q, kp, kn, 0.5).backward()
    ref = NUMPY_REFERENCE[form]
    qn, eps = q.detach().numpy().copy(), 1e-6
    fd = np.zeros_like(qn)
    for idx in np.ndindex(*qn.shape):
        up, dn = qn.copy(), qn.copy()
        up[idx] += eps
        dn[idx] -= eps
        fd[idx] = (ref(up, kp.numpy(), kn.numpy(), 0.5) - ref(dn, kp.numpy(), kn.numpy(), 0.5)) / (2 * eps)
    np.testing.assert_allclose(q.grad.numpy(), fd, rtol=1e-4, atol=1e-7)


# ---- key projection ---------------------------------------------------------------------------
def test_key_projection_path():
    torch.manual_seed(0)
    enc = ContextEncoder(5, 8, 6, key_projection=True)
    plain = ContextEncoder(5, 8, 6, key_projection=False)
    rng = np.random.default_rng(6)
    ctx = rand(rng, 3, 4, 6)
    W = enc.key_projection.weight.detach().double().numpy()
    np.testing.assert_allclose(enc.keys(ctx).detach().numpy(), ctx.double().numpy() @ W.T, rtol=1e-5, atol=1e-6)
    assert plain.keys(ctx) is ctx
    q, kp, kn = rand(rng, 2, 4, 6), rand(rng, 2, 4, 6), rand(rng, 3, 4, 6)
    qm, nm = rand_mask(rng, 2, 4), rand_mask(rng, 3, 4)
    for form in sorted(LOSS_FORMS):
        ref = NUMPY_REFERENCE[form]
        got = LOSS_FORMS[form](q, enc.keys(kp), enc.keys(kn), 0.1, qm, qm, nm)
        expected = ref(
            q.numpy(), kp.double().numpy() @ W.T, kn.double().numpy() @ W.T, 0.1, qm.numpy(), qm.numpy(), nm.numpy()
        )
        assert float(got.detach()) == pytest.approx(expected, rel=1e-4)
        enc.zero_grad()
        got.backward()
        assert enc.key_projection.weight.grad is not None and enc.key_projection.weight.grad.abs().sum() > 0


# ---- weight rules -----------------------------------------------------------------------------
def test_contrastive_weight_rules():
    pos, neg = torch.tensor([0.9, 1.1]), torch.tensor([0.2, 0.0])  # gap = 0.9
    assert contrastive_weight("return_gap", 0.1, pos, neg) == pytest.approx(0.09)
    assert contrastive_weight("return_gap", 1.0, pos, neg) == pytest.approx(0.9)
    assert contrastive_weight("return_gap", 10.0, pos, neg) == 1.0  # clipped above
    assert contrastive_weight("return_gap", 0.1, neg, pos) == 0.0  # negative gap -> 0
    assert contrastive_weight("return_gap", 0.1, pos, pos) == 0.0
    assert contrastive_weight("constant", 0.3, neg, pos) == pytest.approx(0.3)  # CCM ignores returns
    assert contrastive_weight("constant", 0.3, pos, neg) == pytest.approx(0.3)
    assert (
        contrastive_weight(
            "return_gap", 1.0, torch.tensor([3], dtype=torch.int64), torch.tensor([1], dtype=torch.int64)
        )
        == 1.0
    )  # integer tags are fine


# ---- gradient routing in the real Learner -----------------------------------------------------
@pytest.mark.parametrize("form", sorted(LOSS_FORMS))
def test_contrastive_loss_never_touches_the_critic(form):
    learner, batch = learner_and_batch(key_projection=True, form=form)
    _, cb = tensors(batch)
    critic0, target0 = snapshot(learner.critic), snapshot(learner.critic_target)
    actor0 = snapshot(learner.actor)
    zero_grads(learner.critic, learner.actor, learner.encoder)
    loss, w = learner._contrastive_loss(cb)
    assert torch.isfinite(loss) and 0 < w <= 1
    loss.backward()
    assert all(is_zero(g) for g in grads(learner.critic).values())
    assert all(is_zero(g) for g in grads(learner.actor).values())
    assert all(p.grad is None for p in learner.encoder_target.parameters())  # keys are from the momentum copy
    enc_grads = grads(learner.encoder)
    assert not is_zero(enc_grads["lstm.weight_ih_l0"]) and not is_zero(enc_grads["key_projection.weight"])
    # the contrastive step itself: only the encoder moves
    enc0 = snapshot(learner.encoder)
    optimiser_step(w * learner._contrastive_loss(cb)[0], learner.encoder_opt)
    for name, before in {**critic0}.items():
        np.testing.assert_array_equal(learner.critic.state_dict()[name].numpy(), before)
    for name, before in target0.items():
        np.testing.assert_array_equal(learner.critic_target.state_dict()[name].numpy(), before)
    for name, before in actor0.items():
        np.testing.assert_array_equal(learner.actor.state_dict()[name].numpy(), before)
    assert any(not np.array_equal(learner.encoder.state_dict()[n].numpy(), v) for n, v in enc0.items())
    assert not learner.critic_opt.state or all("exp_avg" not in s for p, s in learner.critic_opt.state.items())


def test_key_projection_is_trained_only_by_the_contrastive_loss():
    learner, batch = learner_and_batch(key_projection=True)
    rl, _ = tensors(batch)
    kp_ids = {id(learner.encoder.key_projection.weight)}
    assert not any(id(p) in kp_ids for g in learner.critic_opt.param_groups for p in g["params"])
    zero_grads(learner.encoder)
    sac_losses(learner, rl)["critic"].backward()
    assert is_zero(learner.encoder.key_projection.weight.grad)
    assert not is_zero(learner.encoder.lstm.weight_ih_l0.grad)  # TESAC: the critic trains psi
