"""gymnasium's env checker passes for every registered sami/ environment (the full wrapper stack as
gymnasium.make returns it), with and without the oracle context in the observation."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sami_ray.tasks as T
from sami_ray.tasks.registry import env_id


def checker_warnings(env) -> set[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    return {str(w.message) for w in caught}


@pytest.mark.parametrize("family", sorted(T.FAMILIES))
@pytest.mark.parametrize("expose_context", [False, True])
def test_check_env(family, expose_context):
    # The base environment's own warnings (unbounded Box observations, Humanoid's [-0.4, 0.4] actions)
    # are the baseline: the task wrapper stack may add only the checker's note that it got a wrapper.
    base = T.get_family(family).make_base()
    baseline = checker_warnings(base)
    base.close()
    env = gym.make(env_id(family), expose_context=expose_context)
    try:
        extra = {w for w in checker_warnings(env) - baseline if "unwrapped" not in w}
        if expose_context:  # the appended context is unbounded as well
            extra = {w for w in extra if "infinity" not in w}
        assert not extra, extra
        obs, _ = env.reset(seed=1)
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_context_is_fixed_size():
    env = gym.make(env_id("CrippledHalfCheetah"), split="extreme", expose_context=True)
    base = gym.make("HalfCheetah-v5").observation_space.shape[0]
    n = env.observation_space.shape[0]
    assert n == base + 6 + 2  # 0/1 mask over the 6 actuators, then mass and damping
    for tid in range(env.get_wrapper_attr("num_tasks")):
        obs, info = env.reset(options={"task_id": tid})
        assert obs.shape == (n,)
        mask = obs[base : base + 6]
        assert set(np.flatnonzero(mask == 0)) == set(info["features"]["cripple"])
