import gymnasium as gym
import numpy as np
import pytest

import sami_ray.tasks  # noqa: F401  registers sami/*
from sami_ray.tasks import TaskError


def test_feature_wrapper_sets_model_fields_to_pristine_times_scale_after_many_resets():
    env = gym.make("sami/HalfCheetah-v0", split="extreme")
    model = env.unwrapped.model
    pristine_mass, pristine_inertia = model.body_mass.copy(), model.body_inertia.copy()
    pristine_damping = model.dof_damping.copy()
    seen = set()
    for i in range(300):
        _, info = env.reset(seed=i)
        mass, damping = info["features"]["mass"], info["features"]["damping"]
        seen.add((mass, damping))
        np.testing.assert_allclose(model.body_mass, pristine_mass * mass, rtol=1e-12)
        np.testing.assert_allclose(model.body_inertia, pristine_inertia * mass, rtol=1e-12)
        np.testing.assert_allclose(model.dof_damping, pristine_damping * damping, rtol=1e-12)
    assert len(seen) == 16  # every extreme task was drawn
    assert pristine_mass.sum() == pytest.approx(14.0, abs=0.1)


def test_info_carries_task_and_features_on_every_step():
    env = gym.make("sami/Pendulum-v0", split="moderate")
    _, info = env.reset(seed=0, options={"task_id": 3})
    assert info["task_id"] == 3 and info["split"] == "moderate"
    assert env.unwrapped.m == pytest.approx(info["features"]["mass"])
    _, _, _, _, info2 = env.step(env.action_space.sample())
    assert info2["task_id"] == 3 and info2["features"] == info["features"]


def test_unknown_split_and_task_id_are_clear_errors():
    with pytest.raises(TaskError, match="unknown split 'nope' for HalfCheetah: choose one of train"):
        gym.make("sami/HalfCheetah-v0", split="nope")
    env = gym.make("sami/Pendulum-v0")
    with pytest.raises(TaskError, match="task_id=99 out of range"):
        env.reset(options={"task_id": 99})
