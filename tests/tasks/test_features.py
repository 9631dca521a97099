"""Features act on the real simulator: no drift over many resets, trajectories depend on the feature
values (and only on them), and a crippled joint's action has no effect."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import sami_ray.tasks as T
from sami_ray.tasks.env import TaskEnv
from sami_ray.tasks.tasksets import parse_task_sets

from .fetch_scripts import strike
from .panda_scripts import push as panda_push
from .panda_scripts import run as panda_run

SCALES = [0.3, 0.75, 1.0, 1.6, 2.5]
MUJOCO_SCALED = ["HalfCheetah", "Hopper", "Walker", "SlimHumanoid", "HumanoidStandup"]
CRIPPLED = {  # family -> (candidate cripple values, shrink?)
    "CrippledHalfCheetah": ([(), (0,), (3,), (1, 5), (0, 1, 2, 3, 4, 5)], False),
    "CrippledHopper": ([(), (0,), (1,), (2,), (0, 2)], False),
    "CrippledWalker": ([(), (0,), (4,), (3, 4, 5)], True),
    "CrippledAnt": ([(), (0,), (3,), (1, 2)], True),
}
# Geoms moved by each actuator (HalfCheetah, Hopper, Walker) or leg (Ant), by name, from the XML files.
CRIPPLE_GEOMS = {
    "CrippledHalfCheetah": [["bthigh"], ["bshin"], ["bfoot"], ["fthigh"], ["fshin"], ["ffoot"]],
    "CrippledHopper": [["thigh_geom"], ["leg_geom"], ["foot_geom"]],
    "CrippledWalker": [
        ["thigh_geom"],
        ["leg_geom"],
        ["foot_geom"],
        ["thigh_left_geom"],
        ["leg_left_geom"],
        ["foot_left_geom"],
    ],
    "CrippledAnt": [
        ["left_leg_geom", "left_ankle_geom"],
        ["right_leg_geom", "right_ankle_geom"],
        ["back_leg_geom", "third_ankle_geom"],
        ["rightback_leg_geom", "fourth_ankle_geom"],
    ],
}
ANT_UP_BODIES = [2, 3, 4, 5, 6, 7]  # front_left_leg, aux_1, its foot; front_right_leg, aux_2, foot
ANT_DOWN_BODIES = [8, 9, 10, 11, 12, 13]  # back_leg ...; right_back_leg ...


def task_env(family: str, tasks: list[dict], max_steps: int | None = None) -> gym.Env:
    fam = T.get_family(family)
    ts = parse_task_sets(family, {"splits": {"t": {"tasks": tasks}}}, fam.features())["t"]
    return gym.wrappers.TimeLimit(TaskEnv(fam.make_base(), fam, ts), max_steps or fam.max_episode_steps)


def gid(model, name):
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)


def bid(model, name):
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


def expected_model(family: str, pristine, values: dict) -> dict[str, np.ndarray]:
    """What the model fields must be for ``values``, computed from a separately built pristine model."""
    m = pristine
    out = {}
    s_m, s_d = values.get("mass", 1.0), values.get("damping", 1.0)
    if family in ("Ant", "CrippledAnt"):
        fb = np.ones(m.nbody)
        fb[ANT_UP_BODIES], fb[ANT_DOWN_BODIES] = s_m, 1.0 / s_m
        out["body_mass"] = m.body_mass * fb
        out["body_inertia"] = m.body_inertia * fb[:, None]
        fd = np.ones(m.nv)
        dof_body = np.asarray(m.dof_bodyid)
        fd[np.isin(dof_body, ANT_UP_BODIES)] = s_d
        fd[np.isin(dof_body, ANT_DOWN_BODIES)] = 1.0 / s_d
        out["dof_damping"] = m.dof_damping * fd
    elif family == "Fetch":
        cube, table = gid(m, "object0"), int(np.flatnonzero(m.geom_bodyid == bid(m, "table0"))[0])
        mass, inertia = m.body_mass.copy(), m.body_inertia.copy()
        b = bid(m, "object0")
        mass[b] = values["mass"]
        inertia[b] = m.body_inertia[b] * values["mass"] / 2.0
        fr = m.geom_friction.copy()
        fr[[cube, table], 0] = values["friction"]
        out.update(body_mass=mass, body_inertia=inertia, geom_friction=fr)
    else:
        out["body_mass"] = m.body_mass * s_m
        out["body_inertia"] = m.body_inertia * s_m
        out["dof_damping"] = m.dof_damping * s_d
    if family in CRIPPLED:
        rgba, size, pos = m.geom_rgba.copy(), m.geom_size.copy(), m.geom_pos.copy()
        for unit in values["cripple"]:
            for name in CRIPPLE_GEOMS[family][unit]:
                g = gid(m, name)
                rgba[g, :3] = [1, 0, 0]
                if CRIPPLED[family][1]:
                    size[g, :2] = m.geom_size[g, :2] * 0.5
                    # shrunk towards the joint of the geom's body
                    j = int(np.flatnonzero(m.jnt_bodyid == m.geom_bodyid[g])[0])
                    pos[g] = m.jnt_pos[j] + 0.5 * (m.geom_pos[g] - m.jnt_pos[j])
        out.update(geom_rgba=rgba, geom_size=size, geom_pos=pos)
    return out


def drift_task(family: str) -> dict:
    if family in ("Fetch", "PandaPushOrPick"):
        return {"friction": [0.1, 1.0, 5.0, 30.0], "mass": [0.5, 1.0, 2.0, 10.0, 30.0]}
    if family == "Pendulum":
        return {"mass": SCALES, "length": SCALES}
    task = {"mass": SCALES, "damping": SCALES}
    if family in CRIPPLED:
        task["cripple"] = [list(v) for v in CRIPPLED[family][0]]
    return task


N_RESETS = 1000


@pytest.mark.parametrize("family", sorted(T.FAMILIES))
def test_no_drift_over_resets(family):
    env = task_env(family, [drift_task(family)])
    base = env.unwrapped
    pristine_env = T.get_family(family).make_base()
    seen = set()
    env.reset(seed=0)
    for i in range(N_RESETS):
        _, info = env.reset()
        vals = info["features"]
        seen.add(tuple(sorted(vals.items())))
        if family == "Pendulum":
            assert base.m == pristine_env.m * vals["mass"] and base.l == pristine_env.l * vals["length"]
            continue
        if family == "PandaPushOrPick":  # PyBullet's own values (1 kg pristine cube)
            from sami_ray.tasks.panda import cube_dynamics, table_friction

            mass, inertia = cube_dynamics(base)
            pristine_inertia = np.asarray(cube_dynamics(pristine_env)[1])
            assert mass == vals["mass"] and table_friction(base) == vals["friction"], (i, vals)
            np.testing.assert_allclose(inertia, pristine_inertia * vals["mass"], rtol=1e-12)
            continue
        for field, want in expected_model(family, pristine_env.model, vals).items():
            np.testing.assert_allclose(
                getattr(base.model, field),
                want,
                rtol=1e-12,
                atol=0,
                err_msg=f"{family} {field} after {i + 1} resets, {vals}",
            )
    assert len(seen) >= 10  # many different feature values were applied along the way


def traj(env, task_id: int, seed: int, actions) -> np.ndarray:
    obs, _ = env.reset(seed=seed, options={"task_id": task_id})
    out = [obs]
    for a in actions:
        obs, _, term, trunc, _ = env.step(a)
        out.append(obs)
        if term or trunc:
            break
    return np.asarray(out)


FEATURE_PAIRS = {"mass": (1.0, 1.5), "damping": (1.0, 1.5), "length": (1.0, 1.5)}


def feature_cases():
    for family in sorted(T.FAMILIES):
        for name in T.get_family(family).features():
            if family == "Fetch":
                pair = {"mass": (2.0, 30.0), "friction": (1.0, 30.0)}[name]
            elif family == "PandaPushOrPick":
                pair = {"mass": (1.0, 30.0), "friction": (0.1, 30.0)}[name]
            elif name == "cripple":
                pair = ([], [0])
            else:
                pair = FEATURE_PAIRS[name]
            yield family, name, pair


@pytest.mark.parametrize("family,feature,pair", list(feature_cases()))
def test_trajectories_depend_on_features(family, feature, pair):
    a, b = pair
    env = task_env(family, [{feature: [a]}, {feature: [b]}, {feature: [a]}])
    other = task_env(family, [{feature: [a]}])  # a second instance: equal across instances too
    if family == "Fetch":
        # random actions rarely touch the cube: a scripted strike (actions follow the observation)
        runs = [strike(env, tid, seed=5).observations for tid in (0, 1, 2)]
        again = strike(other, 0, seed=5).observations
    elif family == "PandaPushOrPick":  # the same for the Panda: a scripted push through the cube
        runs = [panda_run(env, tid, 5, panda_push)[1] for tid in (0, 1, 2)]
        again = panda_run(other, 0, 5, panda_push)[1]
    else:
        rng = np.random.default_rng(0)
        actions = [rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32) for _ in range(40)]
        runs = [traj(env, tid, seed=7, actions=actions) for tid in (0, 1, 2)]
        again = traj(other, 0, seed=7, actions=actions)
    np.testing.assert_array_equal(runs[0], runs[2])
    np.testing.assert_array_equal(runs[0], again)
    assert runs[0].shape != runs[1].shape or not np.array_equal(runs[0], runs[1]), (
        f"{family}: {feature}={a} and {feature}={b} gave the same trajectory"
    )


@pytest.mark.parametrize("family", sorted(CRIPPLED))
def test_crippled_joint_action_has_no_effect(family):
    values = [v for v in CRIPPLED[family][0] if v]
    env = task_env(family, [{"cripple": [[]]}] + [{"cripple": [list(v)]} for v in values])
    groups = T.families.ANT_LEGS if family == "CrippledAnt" else [(i,) for i in range(env.action_space.shape[0])]
    rng = np.random.default_rng(1)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(60, env.action_space.shape[0]))

    def qpos_run(task_id, acts):
        env.reset(seed=3, options={"task_id": task_id})
        qs = [env.unwrapped.data.qpos.copy()]
        for a in acts:
            _, _, term, trunc, _ = env.step(a.astype(np.float32))
            qs.append(env.unwrapped.data.qpos.copy())
            if term or trunc:
                break
        return np.asarray(qs)

    for task_id, value in enumerate(values, start=1):
        cols = [a for unit in value for a in groups[unit]]
        zeroed = actions.copy()
        zeroed[:, cols] = 0.0
        other = actions.copy()
        other[:, cols] = rng.uniform(low[cols], high[cols], size=(len(actions), len(cols)))
        ref = qpos_run(task_id, actions)
        np.testing.assert_array_equal(ref, qpos_run(task_id, zeroed), err_msg=f"{family} {value}")
        np.testing.assert_array_equal(ref, qpos_run(task_id, other), err_msg=f"{family} {value}")
        # control: with nothing crippled the same change of those actions does change the motion
        healthy = qpos_run(0, actions)
        assert not np.array_equal(healthy, qpos_run(0, zeroed))
