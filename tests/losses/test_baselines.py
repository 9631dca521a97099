"""PEARL and the recurrent SAC: their maths against closed forms and an independent gradient step, where
each loss's gradient goes, and that acting and training read the same context stream.

The independent steps below are written from the methods' descriptions (PEARL: Rakelly et al. 2019; the
recurrent SAC: Ni et al. 2022), not from the learner's code: the posterior by one conjugate update per
transition (a loop), the KL from torch.distributions, plain Adam, and each loss's gradient taken by
``torch.autograd.grad`` over exactly the parameters it trains. Only the SAC loss functions are shared (each
is checked against numpy in test_sac.py).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from test_learner_step import _adam_step, _adam_update, _windows
from torch.distributions import Normal, kl_divergence

from sami_ray.algo.learner import Learner
from sami_ray.algo.policy import Policy
from sami_ray.algo.rollout import EnvLoop
from sami_ray.algo.task_envs import env_factory, probe_env
from sami_ray.config import load_config
from sami_ray.eval.synthetic_skills import to_tensors
from sami_ray.losses.latent import kl_to_standard_normal
from sami_ray.losses.sac import actor_loss, alpha_loss, critic_loss, td_target
from sami_ray.models import GaussianFactorEncoder
from sami_ray.replay.buffer import TrajectoryReplay

EPISODE, STRIDE = 24, 4


def _setup(method: str, *overrides: str):
    """A tiny learner of ``method`` on Pendulum, and a replay holding trajectories its own policy acted."""
    cfg = load_config(
        None,
        [
            "env.family=Pendulum",
            f"env.max_episode_steps={EPISODE}",
            f"algo.method={method}",
            "sac.hidden=[16,16]",
            "sac.init_alpha=0.2",
            "encoder.hidden=8",
            "encoder.context_dim=4",
            "pearl.hidden=[16,16]",
            "pearl.latent_dim=3",
            "replay.window=8",
            "replay.burn_in=4",
            f"replay.state_stride={STRIDE}",
            "replay.batch_trajectories=4",
            *overrides,
        ],
    )
    env = probe_env(cfg)
    learner = Learner(cfg, env)
    if method != "pearl":  # (PEARL's factors are far from uniform from the start)
        with torch.no_grad():
            for p in learner.encoder.parameters():
                p.mul_(3.0)  # gates away from their near-uniform init, so that a wrong one shows
    loop = EnvLoop(env_factory(cfg), 2, Policy.from_learner(learner), STRIDE, seed=0)
    trajs, _ = loop.collect(2 * EPISODE * 3)
    replay = TrajectoryReplay(cfg, env)
    return learner, replay, [(replay.add(traj), traj) for traj in trajs]


def _factor_rows(n: int, in_dim: int, has: list[bool], seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    rows = torch.randn(1, n, in_dim, generator=g)
    rows[..., -1] = torch.tensor(has, dtype=torch.float32)
    return rows


def _sequential_posterior(encoder: GaussianFactorEncoder, rows: torch.Tensor, mean=None, var=None):
    """[1, T, in] -> (mean, var) [T, L] after each step, one conjugate Gaussian update per transition."""
    L = encoder.context_dim
    mean = torch.zeros(L) if mean is None else mean
    var = torch.ones(L) if var is None else var
    means, variances = [], []
    for row in rows[0]:
        if row[-1] > 0:
            mu, raw = encoder.net(row[:-1]).chunk(2)
            v = torch.nn.functional.softplus(raw).clamp_min(1e-7)  # the reference's floor
            new_var = 1.0 / (1.0 / var + 1.0 / v)
            mean, var = new_var * (mean / var + mu / v), new_var
        means.append(mean)
        variances.append(var)
    return torch.stack(means), torch.stack(variances)


# ---- PEARL's posterior and KL ---------------------------------------------------------------------
@torch.no_grad()
def test_the_posterior_is_the_prior_times_every_factor_seen_so_far():
    encoder = GaussianFactorEncoder(7, (16,), 3)
    has = [False, True, True, True, True, False, False]  # an episode's first step, then padding past its end
    rows = _factor_rows(len(has), 7, has)
    posterior, (precision, weighted) = encoder(rows)
    mean, var = _sequential_posterior(encoder, rows)
    torch.testing.assert_close(posterior[0, :, :3], mean)
    torch.testing.assert_close(posterior[0, :, 3:], var)
    torch.testing.assert_close(posterior[0, 0], torch.cat([torch.zeros(3), torch.ones(3)]))  # the prior
    torch.testing.assert_close(posterior[0, -1], posterior[0, 4])  # padding adds nothing
    assert precision.shape == weighted.shape == (1, 1, 3)


@torch.no_grad()
def test_one_transition_gives_the_closed_form_posterior_and_kl():
    encoder = GaussianFactorEncoder(5, (8,), 2)
    rows = _factor_rows(1, 5, [True], seed=3)
    posterior = encoder(rows)[0][0, 0]
    mu, raw = encoder.net(rows[0, 0, :-1]).chunk(2)
    v = torch.nn.functional.softplus(raw)
    # N(0, 1) N(mu, v) normalised: variance v / (1 + v), mean mu / (1 + v)
    torch.testing.assert_close(posterior, torch.cat([mu / (1 + v), v / (1 + v)]))
    mean, var = posterior.chunk(2)
    expected_kl = kl_divergence(Normal(mean, var.sqrt()), Normal(torch.zeros(2), torch.ones(2))).sum()
    torch.testing.assert_close(kl_to_standard_normal(posterior), expected_kl)
    assert float(kl_to_standard_normal(torch.cat([torch.zeros(2), torch.ones(2)]))) == 0.0  # prior: KL 0


@torch.no_grad()
def test_the_posterior_ignores_order_and_resumes_from_its_running_sums():
    encoder = GaussianFactorEncoder(6, (8, 8), 4)
    rows = _factor_rows(9, 6, [True] * 9, seed=5)
    full, _ = encoder(rows)
    shuffled, _ = encoder(rows[:, torch.randperm(9, generator=torch.Generator().manual_seed(1))])
    torch.testing.assert_close(full[0, -1], shuffled[0, -1])
    _, state = encoder(rows[:, :4])
    rest, _ = encoder(rows[:, 4:], state)
    torch.testing.assert_close(rest, full[:, 4:])


# ---- acting and training read the same stream ----------------------------------------------------
@pytest.mark.parametrize("method", ["pearl", "rnn_sac", "tesac"])
def test_the_stored_acting_state_is_the_encoder_state_the_learner_computes(method):
    """Every trajectory's stored acting-time state (the policy's own, step by step) equals the state of
    the learner's encoder run over the replay's input rows from the episode's start: one stream."""
    learner, replay, trajs = _setup(method)
    assert len(trajs) >= 4
    for slot, traj in trajs:
        rows = to_tensors(replay.sequences(np.array([slot]), np.zeros(1, np.int64), traj.length, 0)).inputs
        with torch.no_grad():
            for j in range(1, len(traj.lstm_states)):
                _, (h, c) = learner.encoder(rows[:, : j * STRIDE])
                expected = torch.stack([h[0, 0], c[0, 0]]).numpy()
                np.testing.assert_allclose(traj.lstm_states[j], expected, rtol=1e-4, atol=1e-5)
    assert np.abs(trajs[0][1].lstm_states[-1]).max() > 1e-3  # the check saw a moving state


def test_pearl_acts_on_the_posterior_mean_when_deterministic():
    learner, replay, trajs = _setup("pearl")
    policy = Policy.from_learner(learner)
    slot, traj = trajs[0]
    rows = to_tensors(replay.sequences(np.array([slot]), np.zeros(1, np.int64), traj.length, 0)).inputs
    with torch.no_grad():
        posterior = learner.encoder(rows)[0][0]  # [S, 2L]
        x = torch.cat([torch.as_tensor(traj.obs[:-1]), posterior[: traj.length, :3]], -1)
        expected = learner.actor(x, deterministic=True)[0].numpy()
    state, got = policy.initial_state(1), []
    for t in range(traj.length):
        prev_a = traj.actions[t - 1 : t] if t else np.zeros((1, 1), np.float32)
        prev_r = traj.rewards[t - 1 : t] if t else np.zeros(1, np.float32)
        prev_o = traj.obs[t - 1 : t] if t else np.zeros((1, 3), np.float32)
        action, state = policy.act(traj.obs[t : t + 1], prev_a, state, np.array([t == 0]), True, prev_r, prev_o)
        got.append(action[0])
    np.testing.assert_allclose(np.stack(got), expected, rtol=1e-4, atol=1e-5)


# ---- one update against an independent step --------------------------------------------------------
def _plain_adam_step(params_and_lrs, loss, state):
    params = [p for group, _ in params_and_lrs for p in group]
    grads = torch.autograd.grad(loss, params, allow_unused=True)
    i = 0
    for group, lr in params_and_lrs:
        _adam_update(group, grads[i : i + len(group)], state, lr)
        i += len(group)


def _polyak(target, online, tau):
    with torch.no_grad():
        for pt, po in zip(target.parameters(), online.parameters()):
            pt.mul_(1 - tau).add_(tau * po)


def reference_pearl_step(learner: Learner, rl, seed: int) -> dict:
    cfg, m, W = learner.cfg, rl.mask, rl.actions.shape[1]
    sac, L = cfg.sac, cfg.pearl.latent_dim
    enc, actor = copy.deepcopy(learner.encoder), copy.deepcopy(learner.actor)
    critic, critic_t = copy.deepcopy(learner.critic), copy.deepcopy(learner.critic_target)
    log_alpha = learner.log_alpha.detach().clone().requires_grad_(True)
    adam = {}
    # the posterior after each step of each sequence, from its stored sums, by conjugate updates
    posts = []
    for b in range(rl.inputs.shape[0]):
        p0, w0 = rl.init_h[0, b], rl.init_c[0, b]
        mean, var = _sequential_posterior(enc, rl.inputs[b : b + 1], w0 / (1 + p0), 1 / (1 + p0))
        posts.append(torch.cat([mean, var], -1))
    post = torch.stack(posts)  # [B, S, 2L]
    here, there = _windows(post, rl.offset, W, 0)[m], _windows(post, rl.offset, W, 1)[m].detach()
    torch.manual_seed(seed)
    z = here[:, :L] + here[:, L:].sqrt() * torch.randn(here.shape[0], L)
    z_next = there[:, :L] + there[:, L:].sqrt() * torch.randn(there.shape[0], L)
    x, x_next = torch.cat([rl.obs[:, :-1][m], z], -1), torch.cat([rl.obs[:, 1:][m], z_next], -1)
    a_pi, logp = actor(x.detach())
    alpha = log_alpha.detach().exp()
    _adam_step([log_alpha], alpha_loss(log_alpha, logp, -1.0), adam, sac.lr)
    with torch.no_grad():
        next_a, next_logp = actor(x_next)
        y = td_target(rl.rewards[m], rl.terminated[m], critic_t(x_next, next_a), next_logp, alpha, sac.gamma)
    kl = kl_divergence(Normal(here[:, :L], here[:, L:].sqrt()), Normal(0.0, 1.0)).sum(-1).mean()
    loss = critic_loss(critic(x, rl.actions[m]), y) + cfg.pearl.kl_lambda * kl
    _plain_adam_step([(list(critic.parameters()), sac.lr), (list(enc.parameters()), cfg.encoder.lr)], loss, adam)
    _plain_adam_step([(list(actor.parameters()), sac.lr)], actor_loss(critic(x.detach(), a_pi), logp, alpha), adam)
    _polyak(critic_t, critic, sac.tau)
    return {
        "encoder": enc,
        "actor": actor,
        "critic": critic,
        "critic_target": critic_t,
        "log_alpha": log_alpha,
        "kl": float(kl.detach()),
    }


def reference_rnn_sac_step(learner: Learner, rl, seed: int) -> dict:
    cfg, m, W = learner.cfg, rl.mask, rl.actions.shape[1]
    sac = cfg.sac
    enc_pi, enc_q = copy.deepcopy(learner.encoder), copy.deepcopy(learner.critic_encoder)
    enc_q_t = copy.deepcopy(learner.critic_encoder_target)
    actor, critic, critic_t = (
        copy.deepcopy(learner.actor),
        copy.deepcopy(learner.critic),
        copy.deepcopy(learner.critic_target),
    )
    log_alpha = learner.log_alpha.detach().clone().requires_grad_(True)
    adam = {}
    obs, next_obs = rl.obs[:, :-1], rl.obs[:, 1:]
    out_pi = enc_pi(rl.inputs, (rl.init_h, rl.init_c))[0]  # the actor's LSTM: stored state
    out_q = enc_q(rl.inputs)[0]  # the critic's: from zeros
    with torch.no_grad():
        out_q_t = enc_q_t(rl.inputs)[0]
    x_pi = torch.cat([obs, _windows(out_pi, rl.offset, W, 0)], -1)[m]
    x_pi_next = torch.cat([next_obs, _windows(out_pi, rl.offset, W, 1)], -1)[m].detach()
    x_q = torch.cat([obs, _windows(out_q, rl.offset, W, 0)], -1)[m]
    x_q_next = torch.cat([next_obs, _windows(out_q_t, rl.offset, W, 1)], -1)[m]
    torch.manual_seed(seed)
    a_pi, logp = actor(x_pi)
    alpha = log_alpha.detach().exp()
    _adam_step([log_alpha], alpha_loss(log_alpha, logp, -1.0), adam, sac.lr)
    with torch.no_grad():
        next_a, next_logp = actor(x_pi_next)
        y = td_target(rl.rewards[m], rl.terminated[m], critic_t(x_q_next, next_a), next_logp, alpha, sac.gamma)
    _plain_adam_step(
        [(list(critic.parameters()), sac.lr), (list(enc_q.parameters()), cfg.encoder.lr)],
        critic_loss(critic(x_q, rl.actions[m]), y),
        adam,
    )
    _plain_adam_step(
        [(list(actor.parameters()), sac.lr), (list(enc_pi.parameters()), cfg.encoder.lr)],
        actor_loss(critic(x_q.detach(), a_pi), logp, alpha),
        adam,
    )
    _polyak(critic_t, critic, sac.tau)
    _polyak(enc_q_t, enc_q, sac.tau)
    return {
        "encoder": enc_pi,
        "critic_encoder": enc_q,
        "critic_encoder_target": enc_q_t,
        "actor": actor,
        "critic": critic,
        "critic_target": critic_t,
        "log_alpha": log_alpha,
    }


@pytest.mark.parametrize("method, reference", [("pearl", reference_pearl_step), ("rnn_sac", reference_rnn_sac_step)])
def test_one_update_equals_the_independent_step(method, reference):
    learner, replay, _ = _setup(method)
    batch = replay.sample()
    assert batch.contrast is None
    rl = to_tensors(batch.rl)
    assert rl.offset.max() > 0 and rl.init_h.abs().max() > 0  # burn-in from stored, moving states
    encoders = [n for n in ("encoder", "critic_encoder") if getattr(learner, n) is not None]
    before = {n: copy.deepcopy(getattr(learner, n)) for n in encoders}
    expected = reference(learner, rl, seed=11)
    torch.manual_seed(11)
    metrics = learner.update(batch)
    assert "skipped" not in metrics
    for name, want in expected.items():
        if name == "kl":
            assert metrics["kl"] == pytest.approx(want, rel=1e-4)
            continue
        if name == "log_alpha":
            torch.testing.assert_close(learner.log_alpha.detach(), want.detach())
            continue
        for (pname, got), w in zip(getattr(learner, name).named_parameters(), want.parameters()):
            torch.testing.assert_close(got, w, rtol=1e-4, atol=2e-6, msg=f"{name}.{pname}")
    for name in encoders:  # the comparison saw the encoders move
        assert any(
            not torch.equal(a, b) for a, b in zip(getattr(learner, name).parameters(), before[name].parameters())
        ), name


# ---- where each loss's gradient goes ------------------------------------------------------------------
def _reaches(loss: torch.Tensor, module: torch.nn.Module) -> bool:
    grads = torch.autograd.grad(loss, list(module.parameters()), retain_graph=True, allow_unused=True)
    return any(g is not None and bool(g.abs().sum() > 0) for g in grads)


def _losses(learner: Learner, rl):
    inputs = learner._method_inputs(rl)
    a_pi, logp = learner.actor(inputs.actor)
    alpha = learner.log_alpha.detach().exp()
    critic, _ = learner._critic_loss(rl, inputs.critic, inputs.critic_next, alpha, inputs.actor_next)
    actor = actor_loss(learner.critic(inputs.critic.detach(), a_pi, frozen=True), logp, alpha)
    return inputs, critic, actor


def test_pearl_trains_its_encoder_by_the_critic_and_the_kl_only():
    learner, replay, _ = _setup("pearl")
    inputs, critic, actor = _losses(learner, to_tensors(replay.sample().rl))
    assert _reaches(critic, learner.encoder) and _reaches(inputs.kl, learner.encoder)
    assert not _reaches(actor, learner.encoder)  # the actor reads a detached z
    assert not _reaches(inputs.kl, learner.critic) and not _reaches(inputs.kl, learner.actor)
    assert learner.encoder_target is None  # the target's z comes from the same pass


def test_the_recurrent_sac_trains_each_lstm_by_its_own_network_loss():
    learner, replay, _ = _setup("rnn_sac")
    _, critic, actor = _losses(learner, to_tensors(replay.sample().rl))
    assert _reaches(critic, learner.critic_encoder) and not _reaches(critic, learner.encoder)
    assert _reaches(actor, learner.encoder) and not _reaches(actor, learner.critic_encoder)
    assert not _reaches(actor, learner.critic)  # the critic is frozen in the actor's loss
    owners = {n: {id(p) for g in o.param_groups for p in g["params"]} for n, o in learner._optimizers().items()}
    assert owners["encoder_opt"] == {id(p) for p in learner.encoder.parameters()}
    assert owners["critic_encoder_opt"] == {id(p) for p in learner.critic_encoder.parameters()}


@pytest.mark.parametrize("method", ["pearl", "rnn_sac"])
def test_the_state_dict_round_trip_restores_every_network_and_optimiser(method):
    a, replay, _ = _setup(method)
    b, _, _ = _setup(method, "algo.seed=1")
    a.update(replay.sample())
    b.load_state_dict(a.state_dict())
    for name, module in a._modules().items():
        for x, y in zip(module.parameters(), b._modules()[name].parameters()):
            assert torch.equal(x, y), name
    assert set(a._optimizers()) == set(b._optimizers()) and b.updates == a.updates == 1
    torch.manual_seed(0)
    batch = replay.sample()
    ma = a.update(batch)
    torch.manual_seed(0)
    # the optimiser states came along: the next step is the same, to the rounding of kernels whose
    # summation order follows where the weights lie in memory
    mb = b.update(batch)
    assert mb.keys() == ma.keys() and all(mb[k] == pytest.approx(ma[k], rel=1e-2, abs=1e-3) for k in ma)
