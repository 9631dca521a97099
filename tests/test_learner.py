"""The learner in isolation: a gradient step changes the right parameters; non-finite input changes none."""

import copy

import numpy as np
import torch
from helpers import make_replay, make_traj, tiny_env

from sami_ray.algo.learner import Learner
from sami_ray.config import load_config

TINY = [
    "algo.method=satesac",
    "sac.hidden=[16,16]",
    "sac.gamma=0.9",
    "sac.init_alpha=1.0",
    "encoder.hidden=4",
    "encoder.context_dim=3",
    "contrast.weight_coef=0.1",
]


def make_learner(*overrides: str) -> Learner:
    return Learner(load_config(None, TINY + list(overrides)), tiny_env(num_tasks=2))


def batch():
    replay = make_replay(num_tasks=2, max_len=20, hidden=4, stride=4, window=4, burn_in=4, sampler="one", k=4)
    rng = np.random.default_rng(0)
    for i in range(8):
        t = make_traj(i % 2, rng.normal(size=12), seed=i)
        replay.add(t._replace(actions=np.clip(t.actions / 20, -1, 1), obs=t.obs / 20))
    return replay.sample()


def params(module):
    return [p.detach().clone() for p in module.parameters()]


def test_one_update_moves_every_trained_network_and_the_targets():
    learner = make_learner()
    before = {n: params(getattr(learner, n)) for n in ("actor", "critic", "encoder", "critic_target", "encoder_target")}
    metrics = learner.update(batch())
    for name, old in before.items():
        new = params(getattr(learner, name))
        assert any(not torch.equal(a, b) for a, b in zip(old, new)), name
    assert {"critic", "actor", "alpha", "contrastive", "encoder_td"} <= set(metrics)
    assert learner.updates == learner.version == 1


def test_a_nan_in_the_batch_skips_the_update_and_touches_nothing():
    learner = make_learner()
    b = batch()
    rl = b.rl._replace(
        rewards=np.where(np.arange(b.rl.rewards.size).reshape(b.rl.rewards.shape) == 3, np.nan, b.rl.rewards)
    )
    state = copy.deepcopy(learner.state_dict())
    assert learner.update(b._replace(rl=rl)) == {"skipped": 1.0}
    assert learner.skipped_updates == 1 and learner.updates == 0
    for k, v in learner.actor.state_dict().items():
        assert torch.equal(v, state["actor"][k])


def test_a_non_finite_loss_skips_the_update():
    learner = make_learner()
    with torch.no_grad():
        next(learner.critic.parameters()).fill_(float("inf"))
    actor_before = params(learner.actor)
    assert "skipped" in learner.update(batch())
    assert all(torch.equal(a, b) for a, b in zip(actor_before, params(learner.actor)))


def test_state_dict_round_trip_restores_everything():
    a, b = make_learner("algo.seed=0"), make_learner("algo.seed=1")
    a.update(batch())
    b.load_state_dict(a.state_dict())
    for name in ("actor", "critic", "critic_target", "encoder", "encoder_target"):
        for x, y in zip(params(getattr(a, name)), params(getattr(b, name))):
            assert torch.equal(x, y), name
    assert b.updates == a.updates and float(b.log_alpha.detach()) == float(a.log_alpha.detach())


def test_bf16_precision_tracks_fp32_and_keeps_fp32_weights_and_optimiser_state():
    b = batch()
    full = make_learner("sac.hidden=[64,64]")
    mixed = make_learner("sac.hidden=[64,64]", "runtime.learner_precision=bf16")
    mixed.load_state_dict(full.state_dict())
    names = ("actor", "critic", "encoder", "critic_target", "encoder_target")
    start = {n: torch.cat([p.detach().flatten() for p in getattr(full, n).parameters()]) for n in names}
    for step in range(3):
        torch.manual_seed(step)
        m_full = full.update(b)
        torch.manual_seed(step)  # the same policy noise for both
        m_mixed = mixed.update(b)
        for k in ("critic", "actor", "contrastive"):
            assert abs(m_mixed[k] - m_full[k]) <= 0.02 * abs(m_full[k]) + 1e-3, (step, k)
    for name in names:
        assert all(p.dtype == torch.float32 for p in getattr(mixed, name).parameters())
        moved = [
            torch.cat([p.detach().flatten() for p in getattr(learner, name).parameters()]) - start[name]
            for learner in (full, mixed)
        ]
        assert not torch.equal(*moved), name  # bf16 matmuls really ran, and moved the weights the same way:
        assert torch.nn.functional.cosine_similarity(*moved, dim=0) > 0.95, name
    adam = mixed.critic_opt.state[next(iter(mixed.critic.parameters()))]
    assert adam["exp_avg"].dtype == adam["exp_avg_sq"].dtype == torch.float32


def test_a_cpu_learner_flushes_denormal_floats():
    """Adam's moments decay into denormals, on which x86 arithmetic is slow: a CPU learner flushes them."""
    torch.set_flush_denormal(False)
    try:
        tiny = torch.full((4,), 1e-39)  # denormal in float32
        assert (tiny * 1.0).ne(0).all()  # kept while flushing is off
        make_learner()
        assert (tiny * 1.0).eq(0).all()  # flushed to zero once a learner is built
    finally:
        torch.set_flush_denormal(True)
