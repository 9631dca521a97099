"""SAC losses against float64 numpy, and the Learner's routing: the actor never reaches the encoder."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from _learner_fixtures import grads, is_zero, learner_and_batch, sac_losses, snapshot, tensors, zero_grads

from sami_ray.algo.optim import optimiser_step
from sami_ray.losses.sac import actor_loss, alpha_loss, critic_loss, td_target


def t(x):
    return torch.as_tensor(np.asarray(x, np.float32))


@pytest.fixture
def sample():
    rng = np.random.default_rng(0)
    n, e = 11, 2
    return dict(
        r=rng.standard_normal(n),
        d=(rng.random(n) < 0.3).astype(float),
        nq=rng.standard_normal((e, n)),
        nlp=rng.standard_normal(n),
        q=rng.standard_normal((e, n)),
        qpi=rng.standard_normal((e, n)),
        lp=rng.standard_normal(n),
        alpha=0.37,
        gamma=0.95,
    )


def test_td_target_matches_numpy(sample):
    s = sample
    y = td_target(t(s["r"]), t(s["d"]), t(s["nq"]), t(s["nlp"]), torch.tensor(s["alpha"]), s["gamma"])
    expected = s["r"] + s["gamma"] * (1 - s["d"]) * (np.minimum(s["nq"][0], s["nq"][1]) - s["alpha"] * s["nlp"])
    np.testing.assert_allclose(y.numpy(), expected, rtol=1e-5, atol=1e-6)
    # truncation is not termination: with terminated = 0 every step bootstraps
    y0 = td_target(t(s["r"]), torch.zeros(11), t(s["nq"]), t(s["nlp"]), torch.tensor(s["alpha"]), s["gamma"])
    assert torch.all((y0 - t(s["r"])).abs() > 0)


def test_critic_loss_matches_numpy_and_detaches_target(sample):
    s = sample
    q = t(s["q"]).requires_grad_(True)
    y = t(s["r"]).requires_grad_(True)
    loss = critic_loss(q, y)
    expected = sum(0.5 * np.mean((s["q"][i] - s["r"]) ** 2) for i in range(2))
    assert float(loss.detach()) == pytest.approx(expected, rel=1e-5)
    loss.backward()
    np.testing.assert_allclose(q.grad.numpy(), (s["q"] - s["r"][None]) / 11, rtol=1e-4, atol=1e-6)
    assert y.grad is None


def test_actor_loss_matches_numpy_and_alpha_is_detached(sample):
    s = sample
    alpha = torch.tensor(s["alpha"], requires_grad=True)
    lp = t(s["lp"]).requires_grad_(True)
    qpi = t(s["qpi"]).requires_grad_(True)
    loss = actor_loss(qpi, lp, alpha)
    expected = np.mean(s["alpha"] * s["lp"] - np.minimum(s["qpi"][0], s["qpi"][1]))
    assert float(loss.detach()) == pytest.approx(expected, rel=1e-5)
    loss.backward()
    assert alpha.grad is None
    np.testing.assert_allclose(lp.grad.numpy(), np.full(11, s["alpha"] / 11), rtol=1e-5)
    first_min = s["qpi"][0] <= s["qpi"][1]
    np.testing.assert_allclose(qpi.grad.numpy()[0], -first_min.astype(float) / 11, atol=1e-7)


def test_alpha_loss_matches_numpy_and_only_moves_log_alpha(sample):
    s = sample
    log_alpha = torch.tensor(np.log(s["alpha"]), dtype=torch.float32, requires_grad=True)
    lp = t(s["lp"]).requires_grad_(True)
    loss = alpha_loss(log_alpha, lp, -2.0)
    assert float(loss.detach()) == pytest.approx(-np.mean(np.log(s["alpha"]) * (s["lp"] - 2.0)), rel=1e-5)
    loss.backward()
    assert lp.grad is None
    assert float(log_alpha.grad) == pytest.approx(-np.mean(s["lp"] - 2.0), rel=1e-5)


# ---- routing in the real Learner --------------------------------------------------------------
def test_actor_and_alpha_losses_never_reach_the_encoder_or_critic():
    learner, batch = learner_and_batch()
    rl, _ = tensors(batch)
    losses = sac_losses(learner, rl)
    zero_grads(learner.encoder, learner.critic, learner.actor)
    (losses["actor"] + losses["alpha"]).backward(retain_graph=True)
    assert all(is_zero(g) for g in grads(learner.encoder).values())
    assert all(is_zero(g) for g in grads(learner.critic).values())
    assert not all(is_zero(g) for g in grads(learner.actor).values())
    assert learner.log_alpha.grad is not None
    zero_grads(learner.encoder, learner.critic, learner.actor)
    losses["critic"].backward()
    assert all(is_zero(g) for g in grads(learner.actor).values())
    assert not is_zero(grads(learner.encoder)["lstm.weight_ih_l0"])
    assert all(p.grad is None for p in learner.encoder_target.parameters())
    assert all(p.grad is None for p in learner.critic_target.parameters())


def test_update_without_contrast_moves_the_encoder_only_through_the_critic():
    """Two learners from the same weights: one takes a full update, the other only the critic step.
    The encoder ends up identical, so the actor and alpha losses contributed nothing to it."""
    a, batch = learner_and_batch()
    b, _ = learner_and_batch()
    rl, _ = tensors(batch)
    batch = batch._replace(contrast=None)
    torch.manual_seed(1)
    a.update(batch)
    torch.manual_seed(1)
    losses = sac_losses(b, rl)
    optimiser_step(losses["critic"], b.critic_opt, b.encoder_opt)
    for name, val in snapshot(a.encoder).items():
        np.testing.assert_allclose(val, b.encoder.state_dict()[name].numpy(), rtol=1e-6, atol=1e-7)


def test_sac_losses_exclude_padding_from_the_means():
    """The same valid transitions with and without trailing padding give the same losses."""
    learner, batch = learner_and_batch()
    rl, _ = tensors(batch)
    m = rl.mask.clone()
    m[0, 3:] = False  # drop the tail of sequence 0: now padding
    padded = rl._replace(
        mask=m,
        rewards=torch.where(m, rl.rewards, torch.full_like(rl.rewards, 1e3)),
        terminated=torch.where(m, rl.terminated, torch.ones_like(rl.terminated)),
    )
    torch.manual_seed(2)
    base = sac_losses(learner, rl._replace(mask=m))
    torch.manual_seed(2)
    garbage = sac_losses(learner, padded)
    for k in ("critic", "actor", "alpha"):
        assert float(base[k].detach()) == pytest.approx(float(garbage[k].detach()), rel=1e-6)
    n_valid = int(m.sum())
    assert n_valid < m.numel()
    torch.manual_seed(2)
    full = sac_losses(learner, rl)
    assert float(full["critic"].detach()) != pytest.approx(float(base["critic"].detach()), rel=1e-3)
