"""Fetch pick-and-place with the goal on the table: the manipulation family (Panda-gym's role in the paper).

Built on gymnasium-robotics' ``MujocoFetchPickAndPlaceEnv`` (``FetchPickAndPlace-v4``, mujoco 3.11) with
``target_in_the_air=False`` and a free gripper, so a policy may push, roll or pick and place the cube:

- a flat ``Box`` observation: ``observation (25) ++ achieved_goal (3) ++ desired_goal (3)``, float64;
- dense reward ``-||achieved - desired||``; success (distance < 0.05) terminates the episode;
- ``info["skill"]``: the episode's skill label so far (``push``, ``roll`` or ``pick&place``); at the last
  step of an episode (terminated or truncated) it is the episode's label. pick&place if at any step the
  cube was lifted with both fingers touching it and no table contact; else roll if it was ever lifted;
  else push. "Lifted": the cube centre is more than ``LIFT_MARGIN`` above its resting height (a cube
  tipped onto an edge rises by 0.25*(sqrt 2 - 1) of its side ~ 10 mm, so 5 mm counts rolling). The cube
  is checked every ``LABEL_SUBSTEPS`` physics substeps: a fast flip can pass the lifted range of
  angles (about 12-78 degrees) within one 40 ms control step.

Physics change from the stock env: **elliptic friction cones** (``opt.cone``). With MuJoCo's default
pyramidal cone, a sliding friction of 5 already lets the resting cube sink 15 mm into the table and at
10 or 30 it falls through the table within a second; with elliptic cones it rests at every grid value.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from sami_ray.tasks.compat import quiet_robotics_import

quiet_robotics_import()
from gymnasium_robotics.envs.fetch.fetch_env import MujocoFetchEnv  # noqa: E402
from gymnasium_robotics.envs.fetch.pick_and_place import MODEL_XML_PATH  # noqa: E402

LIFT_MARGIN = 0.005  # m above the resting height of the cube centre
LABEL_SUBSTEPS = 5  # the labeller looks at the cube every 5 physics substeps (100 Hz), not only per step
SKILLS = ("push", "roll", "pick&place")


def table_geoms(model: Any) -> list[int]:
    """The table's geoms (its one box geom is unnamed: found through geom_bodyid)."""
    tb = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "table0")
    return [int(g) for g in np.flatnonzero(np.asarray(model.geom_bodyid) == tb)]


def cube_geoms(model: Any) -> list[int]:
    return [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object0")]


class SkillLabeller:
    """Accumulates per-step contact/height evidence and labels the episode push / roll / pick&place."""

    def __init__(self, model: Any):
        self.cube = set(cube_geoms(model))
        self.table = set(table_geoms(model))
        fingers = []
        for name in ("robot0:r_gripper_finger_link", "robot0:l_gripper_finger_link"):
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            fingers.append(set(int(g) for g in np.flatnonzero(np.asarray(model.geom_bodyid) == bid)))
        self.fingers = fingers
        self.cube_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object0")
        self.rest_z = 0.0
        self.reset(0.0)

    def reset(self, rest_z: float) -> None:
        self.rest_z = rest_z
        self.lifted = False
        self.grasp_lifted = False

    def contacts(self, data: Any) -> tuple[bool, bool, bool]:
        """(right finger touches cube, left finger touches cube, table touches cube)."""
        r = l = t = False
        n = data.ncon
        if n:
            g1 = data.contact.geom1[:n]
            g2 = data.contact.geom2[:n]
            for a, b in zip(g1.tolist(), g2.tolist()):
                if a in self.cube:
                    other = b
                elif b in self.cube:
                    other = a
                else:
                    continue
                r |= other in self.fingers[0]
                l |= other in self.fingers[1]
                t |= other in self.table
        return r, l, t

    def update(self, data: Any) -> str:
        z = float(data.xpos[self.cube_body, 2])
        if z > self.rest_z + LIFT_MARGIN:
            self.lifted = True
            if not self.grasp_lifted:
                r, l, t = self.contacts(data)
                self.grasp_lifted = r and l and not t
        return self.label

    @property
    def label(self) -> str:
        return "pick&place" if self.grasp_lifted else ("roll" if self.lifted else "push")


class FetchTableEnv(MujocoFetchEnv):
    """FetchPickAndPlace-v4 with the goal on the table, flat observations, dense reward and success
    termination (see the module docstring)."""

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 25}

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        initial_qpos = {
            "robot0:slide0": 0.405,
            "robot0:slide1": 0.48,
            "robot0:slide2": 0.0,
            "object0:joint": [1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0],
        }
        super().__init__(
            model_path=MODEL_XML_PATH,
            has_object=True,
            block_gripper=False,
            n_substeps=20,
            gripper_extra_height=0.2,
            target_in_the_air=False,
            target_offset=0.0,
            obj_range=0.15,
            target_range=0.15,
            distance_threshold=0.05,
            initial_qpos=initial_qpos,
            reward_type="dense",
            render_mode=render_mode,
            **kwargs,
        )
        n = sum(int(np.prod(s.shape)) for s in self.observation_space.spaces.values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self.skills = SkillLabeller(self.model)

    def _initialize_simulation(self) -> None:
        super()._initialize_simulation()
        # Before _env_setup settles the robot, so the initial state is computed with the same physics.
        self.model.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC

    def _mujoco_step(self, action: Any = None) -> None:
        left = self.n_substeps
        while left > 0:
            k = min(LABEL_SUBSTEPS, left)
            self._mujoco.mj_step(self.model, self.data, nstep=k)
            self.skills.update(self.data)
            left -= k

    @staticmethod
    def _flat(obs: dict) -> np.ndarray:
        return np.concatenate([obs["observation"], obs["achieved_goal"], obs["desired_goal"]])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # RobotEnv.reset without GoalEnv's check that the observation space is a Dict.
        gym.Env.reset(self, seed=seed)
        while not self._reset_sim():
            pass
        self.goal = self._sample_goal().copy()
        obs = self._get_obs()
        if self.render_mode == "human":
            self.render()
        self.skills.reset(float(self.height_offset))
        info = {
            "is_success": False,
            "distance": float(np.linalg.norm(obs["achieved_goal"] - self.goal)),
            "skill": self.skills.label,
        }
        return self._flat(obs), info

    def step(self, action: Any):
        obs, _, _, _, info = super().step(action)
        d = float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
        success = d < self.distance_threshold
        info["is_success"] = success
        info["distance"] = d
        info["skill"] = self.skills.label
        return self._flat(obs), -d, success, False, info
