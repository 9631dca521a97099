"""Fetch family: goal on the table, flat observations, dense reward, success termination, the physical
effect of friction and mass on a scripted push, and the push / roll / pick&place skill labeller."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sami_ray.tasks import make_task_env

from .fetch_scripts import pick_and_lift, slow_push, strike
from .test_features import task_env

TABLE_TOP = 0.4  # table0 body at z=0.2 with a box half-height of 0.2


@pytest.fixture(scope="module")
def env():
    # task 0: defaults (1.0 friction, 2.0 kg); 1: high friction; 2: heavy; 3: both
    return task_env(
        "Fetch",
        [
            {"friction": [1.0], "mass": [2.0]},
            {"friction": [30.0], "mass": [2.0]},
            {"friction": [1.0], "mass": [30.0]},
            {"friction": [30.0], "mass": [30.0]},
        ],
    )


def test_goal_on_table_reward_and_termination():
    env = make_task_env("Fetch", "train")
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        goal = obs[-3:]
        assert abs(goal[2] - obs[5]) < 1e-6, "goal must sit on the table at the cube's resting height"
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert r == pytest.approx(-np.linalg.norm(obs[25:28] - obs[28:31]))
        assert info["skill"] in ("push", "roll", "pick&place")
    # success ends the episode: put the cube on the goal
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    adr = base.model.jnt_qposadr[mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_JOINT, "object0:joint")]
    base.data.qpos[adr : adr + 3] = base.goal
    mujoco.mj_forward(base.model, base.data)
    obs, r, term, trunc, info = env.step(np.zeros(4, dtype=np.float32))
    assert term and info["is_success"] and r > -0.05


def test_episode_is_50_steps():
    env = make_task_env("Fetch", "moderate")
    env.reset(seed=0)
    for t in range(50):  # noqa: B007  (the last t is asserted below)
        _, _, term, trunc, _ = env.step(np.zeros(4, dtype=np.float32))
        assert not term
    assert trunc and t == 49


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_push_moves_cube_less_under_high_friction_and_mass(env, seed):
    travel = [strike(env, tid, seed).cube_travel for tid in range(4)]
    default, friction, heavy, both = travel
    assert default > 0.06, travel  # the strike does move the cube
    assert friction < 0.85 * default and heavy < 0.85 * default and both < 0.85 * default, travel


def test_low_friction_slides_further(env):
    low = task_env("Fetch", [{"friction": [0.1], "mass": [1.0]}])
    assert strike(low, 0, 1).cube_travel > 3 * strike(env, 0, 1).cube_travel


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_label_push(env, seed):
    ep = slow_push(env, 0, seed)
    assert ep.cube_travel > 0.03 and ep.max_cube_z < TABLE_TOP + 0.03
    assert ep.skill == "push"


@pytest.mark.parametrize("seed,task_id", [(1, 0), (2, 0), (3, 2)])
def test_label_pick_and_place(env, seed, task_id):
    ep = pick_and_lift(env, task_id, seed)
    assert ep.max_cube_z > TABLE_TOP + 0.1  # really lifted
    assert ep.skill == "pick&place"


def quat_angle(q0, q1) -> float:
    d = abs(float(np.dot(q0, q1)))
    return 2 * np.arccos(min(1.0, d))


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
def test_label_roll(env, axis):
    """Cube state set directly: the velocity of a rigid rotation at 15 rad/s about one of its bottom
    edges (enough to lift the centre over the edge), gripper open and rising. It rolls onto the next
    face (rotates 90 degrees) without being grasped."""
    env.reset(seed=4, options={"task_id": 0})
    base = env.unwrapped
    jid = mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_JOINT, "object0:joint")
    qadr, vadr = base.model.jnt_qposadr[jid], base.model.jnt_dofadr[jid]
    q0 = base.data.qpos[qadr + 3 : qadr + 7].copy()
    w, half = 15.0, 0.025
    omega = w * np.asarray(axis)
    # centre velocity omega x r, r = centre - pivot edge (on the bottom face, half a side away)
    r = np.array([-half * axis[1], half * axis[0], half])
    base.data.qvel[vadr : vadr + 3] = np.cross(omega, r)
    base.data.qvel[vadr + 3 : vadr + 6] = omega
    info = {}
    for _ in range(20):
        _, _, term, trunc, info = env.step(np.array([0, 0, 0.2, 1], dtype=np.float32))
        if term:
            break
    assert abs(np.degrees(quat_angle(q0, base.data.qpos[qadr + 3 : qadr + 7])) - 90) < 5
    assert info["skill"] == "roll"


def test_label_resets_each_episode(env):
    assert pick_and_lift(env, 0, 1).skill == "pick&place"
    env.reset(seed=1, options={"task_id": 0})
    _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["skill"] == "push"


def test_friction_is_set_on_cube_and_table():
    env = make_task_env("Fetch", "extreme")
    _, info = env.reset(seed=0, options={"task_id": 0})
    m = env.unwrapped.model
    cube = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object0")
    table = int(np.flatnonzero(m.geom_bodyid == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "table0"))[0])
    assert m.geom_friction[cube, 0] == m.geom_friction[table, 0] == info["features"]["friction"]
    assert m.body_mass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object0")] == info["features"]["mass"]


@pytest.mark.parametrize("friction", [0.1, 1.0, 5.0, 10.0, 30.0])
def test_cube_rests_on_table_at_every_friction(friction):
    """Regression: with MuJoCo's default pyramidal cones the cube sinks through the table at f >= 10."""
    env = task_env("Fetch", [{"friction": [friction], "mass": [30.0]}])
    obs, _ = env.reset(seed=0)
    z0 = obs[5]
    for _ in range(25):
        obs, *_ = env.step(np.array([0, 0, 0, 1], dtype=np.float32))
    assert abs(obs[5] - z0) < 2e-3
