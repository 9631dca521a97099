"""The acting step (numpy, on copies of the weights) computes what the training modules compute."""

import numpy as np
import pytest
import torch

from sami_ray.algo.learner import Learner
from sami_ray.algo.policy import Policy
from sami_ray.algo.task_envs import probe_env
from sami_ray.config import load_config


def _policy(method: str) -> Policy:
    cfg = load_config(None, ["env.family=Pendulum", f"algo.method={method}", "encoder.hidden=16", "sac.hidden=[32,32]"])
    learner = Learner(cfg, probe_env(cfg))
    for p in list(learner.actor.parameters()) + list((learner.encoder or learner.actor).parameters()):
        p.data.normal_(0, 0.5)  # away from the init, so that a wrong gate order or layer would show
    return Policy.from_learner(learner)


@pytest.mark.parametrize("deterministic", [True, False])
def test_act_equals_encoder_and_actor_modules_over_episodes_with_resets(deterministic):
    policy = _policy("satesac")
    rng = np.random.default_rng(0)
    n, T, O, A = 3, 7, 3, 1
    obs = rng.normal(size=(T, n, O)).astype(np.float32)
    starts = np.zeros((T, n), bool)
    starts[0] = True
    starts[4, 1] = True  # env 1 begins a new episode at step 4
    state, prev = policy.initial_state(n), rng.normal(size=(n, A)).astype(np.float32)
    got, expected = [], []
    with torch.no_grad():
        for t in range(T):
            policy.rng = np.random.default_rng(t)
            action, state = policy.act(obs[t], prev, state, starts[t], deterministic)
            got.append(action)
            prev = action
    # The modules: the encoder over each env's episode stream (a_{t-1}, s_t) from a zero state,
    # then the actor on (s_t, c_t) with the same noise draw.
    with torch.no_grad():
        ctx = np.zeros((T, n, policy.encoder.context_dim), np.float32)
        acts = np.stack(got)
        for i in range(n):
            begin = [t for t in range(T) if starts[t, i]] + [T]
            for b, e in zip(begin[:-1], begin[1:]):
                prev_seq = np.concatenate([np.zeros((1, A), np.float32), acts[b : e - 1, i]])
                seq = torch.as_tensor(np.concatenate([prev_seq, obs[b:e, i]], -1))[None]
                ctx[b:e, i] = policy.encoder(seq)[0][0].numpy()
        for t in range(T):
            noise = torch.from_numpy(np.random.default_rng(t).standard_normal((n, A), np.float32))
            x = torch.as_tensor(np.concatenate([obs[t], ctx[t]], -1))
            expected.append(policy.actor(x, deterministic, noise)[0].numpy())
    np.testing.assert_allclose(np.stack(got), np.stack(expected), atol=1e-5)


def test_act_without_encoder_equals_actor_module():
    policy = _policy("sac")
    obs = np.random.default_rng(1).normal(size=(5, 3)).astype(np.float32)
    policy.rng = np.random.default_rng(3)
    action, state = policy.act(obs, np.zeros((5, 1), np.float32), policy.initial_state(5), np.zeros(5, bool))
    noise = torch.from_numpy(np.random.default_rng(3).standard_normal((5, 1), np.float32))
    with torch.no_grad():
        expected = policy.actor(torch.as_tensor(obs), False, noise)[0].numpy()
    np.testing.assert_allclose(action, expected, atol=1e-6)
    assert state.shape == (5, 2, 0)


def test_act_follows_every_weight_broadcast():
    """The fused acting operands are copies, retaken at each weight load: every broadcast must reach them."""
    policy = _policy("satesac")
    obs = np.random.default_rng(2).normal(size=(4, 3)).astype(np.float32)
    args = (obs, np.zeros((4, 1), np.float32), policy.initial_state(4), np.ones(4, bool), True)
    before, _ = policy.act(*args)
    cfg = load_config(None, ["env.family=Pendulum", "algo.method=satesac", "encoder.hidden=16", "sac.hidden=[32,32]"])
    other = Learner(cfg, probe_env(cfg))
    for p in list(other.actor.parameters()) + list(other.encoder.parameters()):
        p.data.normal_(0, 0.1)  # small: actions away from the bounds, where tanh would saturate
    policy.load_weights(2, other.acting_weights())
    after, _ = policy.act(*args)
    expected, _ = Policy.from_learner(other).act(*args)
    assert np.abs(after - before).max() > 1e-3
    np.testing.assert_allclose(after, expected, atol=1e-6)
