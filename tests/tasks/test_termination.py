"""Early termination and reward terms as in the reference environments."""

import numpy as np
import pytest

from sami_ray.config import ConfigError, load_config
from sami_ray.tasks import get_family, make_task_env


def run_episode(env, policy):
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(policy(env))
        steps += 1
    return steps, terminated, truncated


ZERO = lambda env: np.zeros(env.action_space.shape)  # noqa: E731


@pytest.mark.parametrize("family", ["Hopper", "Walker", "SlimHumanoid", "CrippledHopper"])
def test_reference_families_run_to_the_step_limit_after_falling(family):
    env = make_task_env(family)
    steps, terminated, truncated = run_episode(env, ZERO)
    assert not env.unwrapped.is_healthy  # it did fall: gymnasium's default would have ended it
    assert (steps, terminated, truncated) == (get_family(family).max_episode_steps, False, True)


def test_random_actions_hopper_also_runs_to_the_limit():
    env = make_task_env("Hopper")
    rng = np.random.default_rng(0)
    steps, terminated, _ = run_episode(env, lambda e: rng.uniform(-1, 1, e.action_space.shape))
    assert steps == 2000 and not terminated


def test_early_termination_can_be_switched_on():
    env = make_task_env("Hopper", terminate_when_unhealthy=True)
    steps, terminated, _ = run_episode(env, ZERO)
    assert terminated and steps < 500


def test_hopper_control_cost_is_the_reference_one():
    base = get_family("Hopper").make_base()
    assert base._ctrl_cost_weight == pytest.approx(0.1)
    base.reset(seed=0)
    action = np.full(3, 0.5)
    _, _, _, _, info = base.step(action)
    assert info["reward_ctrl"] == pytest.approx(-0.1 * np.sum(action**2))


def test_config_refuses_switching_a_family_without_health_check():
    assert load_config(overrides=["env.family=Hopper", "env.early_termination=enabled"])
    with pytest.raises(ConfigError, match="env.early_termination"):
        load_config(overrides=["env.family=HalfCheetah", "env.early_termination=disabled"])
