"""Panda push-or-pick (panda-gym on PyBullet): its features set PyBullet's own values and change the
physics, its skill labels follow scripted pushes and picks, and a seed replays. gymnasium's checker runs
on it in tests/tasks/test_check_env.py with every family. The error without the extra is tested in
tests/test_bad_input.py, where the extra need not be installed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("panda_gym", reason='the panda extra is not installed (pip install -e ".[panda]")')

import sami_ray.tasks  # noqa: E402,F401
from sami_ray.tasks.panda import cube_dynamics, table_friction  # noqa: E402

from .panda_scripts import CUBE, cube_travel, pick, push, run  # noqa: E402

ENV_ID = "sami_ray:sami/PandaPushOrPick-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID, split="train")
    yield e
    e.close()


def test_the_features_set_the_cube_mass_and_the_table_friction_in_pybullet():
    env = gym.make(ENV_ID, split="extreme")
    try:
        for task_id in range(env.get_wrapper_attr("num_tasks")):
            _, info = env.reset(seed=0, options={"task_id": task_id})
            values = info["features"]
            mass, inertia = cube_dynamics(env.unwrapped)
            assert mass == pytest.approx(values["mass"])
            # a uniform 4 cm cube of that mass: I = m s^2 / 6
            np.testing.assert_allclose(inertia, [values["mass"] * 0.04**2 / 6] * 3, rtol=1e-6)
            assert table_friction(env.unwrapped) == pytest.approx(values["friction"])
    finally:
        env.close()


def test_low_table_friction_lets_a_pushed_cube_slide_further(env):
    # train task 0 is (f=0.1, m=1), task 3 is (f=1, m=1)
    slippery, rough = (cube_travel(run(env, task_id, 1, push)[1]) for task_id in (0, 3))
    assert slippery > rough + 0.1, (slippery, rough)


@pytest.mark.parametrize("task_id", [0, 3])
def test_a_scripted_grasp_and_lift_is_labelled_pick_and_place(env, task_id):
    info, seen = run(env, task_id, 0, pick)
    assert info["skill"] == "pick&place"
    assert seen[-1, CUBE][2] > seen[0, CUBE][2] + 0.05


def test_a_scripted_push_is_labelled_push_and_the_label_resets_each_episode(env):
    assert run(env, 3, 0, pick)[0]["skill"] == "pick&place"
    info, seen = run(env, 3, 1, push)
    assert info["skill"] == "push" and cube_travel(seen) > 0.05
    _, info = env.reset(seed=2)
    assert info["skill"] == "push"


def test_a_seed_replays_whatever_ran_before(env):
    action = np.array([0.3, -0.2, 0.1, 0.5], np.float32)

    def first_steps():
        obs, _ = env.reset(seed=123, options={"task_id": 1})
        return np.stack([obs] + [env.step(action)[0] for _ in range(3)])

    reference = first_steps()
    run(env, 0, 7, push)  # another task, and a cube left elsewhere
    np.testing.assert_array_equal(first_steps(), reference)
