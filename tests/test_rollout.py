"""The environment loop: weights are picked up between episodes, and at once by a fresh loop; what it stores
is what the learner bootstraps from and the encoder state it would recompute."""

import numpy as np
import pytest
import torch

from sami_ray.algo.learner import Learner
from sami_ray.algo.policy import Policy
from sami_ray.algo.rollout import EnvLoop
from sami_ray.algo.task_envs import env_factory, probe_env
from sami_ray.config import load_config
from sami_ray.eval.synthetic_skills import to_tensors
from sami_ray.losses.sac import td_target
from sami_ray.replay.buffer import TrajectoryReplay

CFG = ["env.family=Pendulum", "algo.method=tesac", "sac.hidden=[16]", "encoder.hidden=8"]


def make():
    cfg = load_config(None, CFG)
    learner = Learner(cfg, probe_env(cfg))
    loop = EnvLoop(env_factory(cfg), 2, Policy.from_learner(learner), 16, seed=0)
    return learner, loop


def test_a_fresh_or_restarted_loop_resyncs_before_it_samples():
    learner, loop = make()
    loop.set_weights(7, learner.acting_weights())
    assert loop.policy.version == 7  # applied at once: no episode has acted yet


def test_weights_arrive_only_at_an_episode_boundary_and_stamp_trajectories():
    learner, loop = make()
    loop.collect(20)  # mid-episode (Pendulum episodes are 200 steps)
    loop.set_weights(3, learner.acting_weights())
    assert loop.policy.version == 0  # pending until an episode ends
    trajs, _ = loop.collect(2 * 200)
    assert loop.policy.version == 3
    assert [t.policy_version for t in trajs] == [0, 0]  # both episodes began under version 0
    assert all(t.length == 200 and np.isfinite(t.rewards).all() for t in trajs)


# ---- from the env loop to the TD target ---------------------------------------------------------
def _loop_and_learner(overrides, num_envs=1, stride=4):
    cfg = load_config(
        None, CFG + ["replay.batch_mode=full", f"replay.state_stride={stride}", "replay.burn_in=0"] + overrides
    )
    env = probe_env(cfg)
    learner = Learner(cfg, env)
    loop = EnvLoop(env_factory(cfg), num_envs, Policy.from_learner(learner), stride, seed=0)
    replay = TrajectoryReplay(cfg, env)
    return cfg, learner, loop, replay


def _last_step_targets(learner, replay, slot):
    """(reward, terminated, TD target) of the last transition of the trajectory in ``slot``."""
    T = int(replay.storage.length[slot])
    rl = to_tensors(replay.sequences(np.array([slot]), np.zeros(1, np.int64), T, 0))
    x, x_next = learner._sac_inputs(rl)
    with torch.no_grad():
        next_a, next_logp = learner.actor(x_next)
        y = td_target(
            rl.rewards[rl.mask],
            rl.terminated[rl.mask],
            learner.critic_target(x_next, next_a),
            next_logp,
            learner.log_alpha.exp(),
            learner.sac.gamma,
        )
    return float(rl.rewards[rl.mask][-1]), rl.terminated[rl.mask], float(y[-1])


def test_a_time_limited_episode_is_stored_unterminated_and_bootstraps():
    _, learner, loop, replay = _loop_and_learner([])
    trajs, _ = loop.collect(200)  # one whole Pendulum episode: truncated at 200
    assert len(trajs) == 1 and trajs[0].length == 200 and not trajs[0].terminated
    slot = replay.add(trajs[0])
    reward, terminated, target = _last_step_targets(learner, replay, slot)
    assert not terminated.any()  # every step, the last one included, bootstraps
    assert abs(target - reward) > 1e-3


def test_a_terminated_episode_does_not_bootstrap_its_last_step():
    _, learner, loop, replay = _loop_and_learner(["env.family=Hopper", "env.early_termination=enabled"])
    trajs = []
    while not trajs:
        trajs, _ = loop.collect(100)
    assert trajs[0].terminated and trajs[0].length < 2000
    reward, terminated, target = _last_step_targets(learner, replay, replay.add(trajs[0]))
    assert terminated[-1] and not terminated[:-1].any()
    assert target == pytest.approx(reward)


def test_stored_lstm_states_equal_the_encoder_state_recomputed_from_the_trajectory():
    """states[j] is the acting-time state before step j * stride: an independent nn.LSTM pass over the
    stored stream (a_{t-1}, s_t), a_{-1} = 0, from a zero state must give the same (h, c)."""
    stride = 4
    _, learner, loop, _ = _loop_and_learner([], num_envs=2, stride=stride)
    trajs, _ = loop.collect(2 * 200)
    assert len(trajs) == 2
    for traj in trajs:
        prev = np.concatenate([np.zeros((1, traj.actions.shape[1]), np.float32), traj.actions[:-1]])
        stream = torch.as_tensor(np.concatenate([prev, traj.obs[:-1]], -1))[None]  # [1, T, A + O]
        assert len(traj.lstm_states) == 200 // stride
        with torch.no_grad():
            for j, stored in enumerate(traj.lstm_states):
                if j == 0:
                    np.testing.assert_array_equal(stored, 0.0)
                    continue
                _, (h, c) = learner.encoder.lstm(stream[:, : j * stride])
                np.testing.assert_allclose(stored[0], h[0, 0].numpy(), rtol=1e-4, atol=1e-5)
                np.testing.assert_allclose(stored[1], c[0, 0].numpy(), rtol=1e-4, atol=1e-5)
