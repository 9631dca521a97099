"""The environment loop: weights are picked up between episodes, and at once by a fresh loop."""
import numpy as np

from sami_ray.algo.learner import Learner
from sami_ray.algo.policy import Policy
from sami_ray.algo.rollout import EnvLoop
from sami_ray.algo.specs import env_factory, learner_spec, probe_env
from sami_ray.config import load_config

CFG = ["env.family=Pendulum", "algo.method=tesac", "sac.hidden=[16]", "encoder.hidden=8"]


def make():
    cfg = load_config(None, CFG)
    learner = Learner(learner_spec(cfg, probe_env(cfg)))
    loop = EnvLoop(env_factory(cfg), 2, Policy(learner.spec), 16, seed=0)
    return learner, loop


def test_a_fresh_or_restarted_loop_resyncs_before_it_samples():
    learner, loop = make()
    loop.set_weights(7, learner.acting_weights())
    assert loop.policy.version == 7   # applied at once: no episode has acted yet


def test_weights_arrive_only_at_an_episode_boundary_and_stamp_trajectories():
    learner, loop = make()
    loop.collect(20)                  # mid-episode (Pendulum episodes are 200 steps)
    loop.set_weights(3, learner.acting_weights())
    assert loop.policy.version == 0   # pending until an episode ends
    trajs, _ = loop.collect(2 * 200)
    assert loop.policy.version == 3
    assert [t.policy_version for t in trajs] == [0, 0]   # both episodes began under version 0
    assert all(t.length == 200 and np.isfinite(t.rewards).all() for t in trajs)
