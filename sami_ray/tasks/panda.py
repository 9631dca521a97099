"""Panda push-or-pick: the paper's own manipulation benchmark, on panda-gym 3.0.7 (PyBullet).

The authors' modified environment (uoe-agents/Skill-aware-Panda-gym) is panda-gym's ``PickAndPlace``
with the goal on the table (``goal_z_range=0``) and a free gripper, so a policy may push, roll or pick and
place the cube; the cube's mass and the table's lateral friction are set through PyBullet's
``changeDynamics``. Here, as for the Fetch family:

- a flat ``Box`` observation: ``observation (19) ++ achieved_goal (3) ++ desired_goal (3)``, float32;
- dense reward ``-||achieved - desired||``; success (distance < 0.05) terminates the episode;
- ``info["skill"]``: the episode's skill label so far (``push``, ``roll`` or ``pick&place``), by the rule
  of ``sami_ray.tasks.fetch``: pick&place if at some check the cube was lifted with both fingers touching
  it and no table contact; else roll if it was ever lifted; else push. The cube is checked every
  ``LABEL_SUBSTEPS`` of the 20 physics substeps of a control step.

Needs the ``panda`` extra (``pip install -e ".[panda]"``); nothing here is imported without it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from typing import Any

import gymnasium as gym
import numpy as np

LIFT_MARGIN = 0.005  # m above the resting height of the cube centre (as Fetch's)
LABEL_SUBSTEPS = 5
FINGER_LINKS = (9, 10)  # the Panda's two finger links in panda-gym's URDF


@contextlib.contextmanager
def _quiet_output():
    """PyBullet's C code prints its build time (stderr) and its connection options (stdout, where a command
    may be printing JSON) on every process's first use: both kept off the console."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
        yield
    finally:
        libc.fflush(None)  # what C's stdio still holds goes to /dev/null, not to the restored streams
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)


def _panda_classes():
    with _quiet_output():  # pybullet prints its build time at import
        import pybullet  # noqa: F401
    from panda_gym.envs.core import RobotTaskEnv
    from panda_gym.envs.robots.panda import Panda
    from panda_gym.envs.tasks.pick_and_place import PickAndPlace
    from panda_gym.pybullet import PyBullet

    return RobotTaskEnv, Panda, PickAndPlace, PyBullet


class PandaSkillLabeller:
    """Contact and height evidence per check, labelling the episode push / roll / pick&place."""

    def __init__(self, sim: Any, rest_z: float):
        self.client, self.rest_z = sim.physics_client, rest_z
        self.cube, self.table, self.robot = (sim._bodies_idx[n] for n in ("object", "table", "panda"))
        self.reset()

    def reset(self) -> None:
        self.lifted = self.grasp_lifted = False

    def update(self) -> str:
        z = self.client.getBasePositionAndOrientation(self.cube)[0][2]
        if z > self.rest_z + LIFT_MARGIN:
            self.lifted = True
            if not self.grasp_lifted:
                fingers = all(
                    self.client.getContactPoints(bodyA=self.robot, bodyB=self.cube, linkIndexA=link)
                    for link in FINGER_LINKS
                )
                table = self.client.getContactPoints(bodyA=self.table, bodyB=self.cube)
                self.grasp_lifted = fingers and not table
        return self.label

    @property
    def label(self) -> str:
        return "pick&place" if self.grasp_lifted else ("roll" if self.lifted else "push")


class _PandaTable:
    """panda-gym's PickAndPlace with the goal on the table, flat observations, dense reward, success
    termination and skill labels (see the module docstring). A mixin: panda-gym is imported only when
    an env is made (``make_panda_env`` puts panda-gym's ``RobotTaskEnv`` behind it)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, render_mode: str | None = None):
        _, Panda, PickAndPlace, PyBullet = _panda_classes()
        with _quiet_output():
            sim = PyBullet(render_mode="rgb_array", renderer="Tiny")
        robot = Panda(sim, block_gripper=False, base_position=np.array([-0.6, 0.0, 0.0]), control_type="ee")
        task = PickAndPlace(sim, reward_type="dense", goal_z_range=0.0)
        self.skills = PandaSkillLabeller(sim, task.object_size / 2)  # before the first reset
        self._flat_observations = False  # panda-gym's constructor resets and reads a dict observation
        super().__init__(robot, task)
        self._flat_observations = True
        # the state every episode starts from: velocities, motor targets and the solver's contact
        # cache of the last episode would otherwise carry over (the same seed would not replay)
        self._initial_state = sim.physics_client.saveState()
        self.render_mode = render_mode
        self.distance_threshold = task.distance_threshold
        n = sum(int(np.prod(s.shape)) for s in self.observation_space.spaces.values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)

    @staticmethod
    def _flat(obs: dict) -> np.ndarray:
        return np.concatenate([obs["observation"], obs["achieved_goal"], obs["desired_goal"]])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # one generator for every reset, seeded once (panda-gym reseeds the task from the OS at every
        # reset without a seed: a run would not replay)
        if not self._flat_observations:
            return super().reset(seed=seed, options=options)
        gym.Env.reset(self, seed=seed)
        self.task.np_random = self.np_random
        self.sim.physics_client.restoreState(self._initial_state)
        with self.sim.no_rendering():
            self.robot.reset()
            self.task.reset()
        self._forget_cube_contacts()
        self.skills.reset()
        obs = self._get_obs()
        d = float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
        return self._flat(obs), {"is_success": False, "distance": d, "skill": self.skills.label}

    def _forget_cube_contacts(self) -> None:
        """Drops the cube's cached contacts: Bullet warm-starts the next step from the contact manifold
        of where the cube rested before the reset moved it, so the same seed would step differently
        after different episodes (seen at 1e-6 to 4e-3). Masking its collisions once clears them."""
        cube, client = self.sim._bodies_idx["object"], self.sim.physics_client
        client.setCollisionFilterGroupMask(cube, -1, 0, 0)
        client.performCollisionDetection()
        client.setCollisionFilterGroupMask(cube, -1, 1, -1)  # Bullet's default group and mask

    def step(self, action: Any):
        self.robot.set_action(np.asarray(action, np.float32))
        client = self.sim.physics_client
        for done in range(0, self.sim.n_substeps, LABEL_SUBSTEPS):
            for _ in range(min(LABEL_SUBSTEPS, self.sim.n_substeps - done)):
                client.stepSimulation()
            self.skills.update()
        obs = self._get_obs()
        d = float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
        success = d < self.distance_threshold
        info = {"is_success": success, "distance": d, "skill": self.skills.label}
        return self._flat(obs), -d, success, False, info

    def render(self):
        return super().render() if self.render_mode == "rgb_array" else None


def make_panda_env(render_mode: str | None = None) -> gym.Env:
    RobotTaskEnv = _panda_classes()[0]

    class PandaTableEnv(_PandaTable, RobotTaskEnv):
        pass

    return PandaTableEnv(render_mode)


# ---- the two features, on PyBullet's own values --------------------------------------------------
def cube_dynamics(env: Any) -> tuple[float, tuple[float, float, float]]:
    """(mass, local inertia diagonal) of the cube as PyBullet has them."""
    info = env.sim.physics_client.getDynamicsInfo(env.sim._bodies_idx["object"], -1)
    return float(info[0]), tuple(info[2])


def table_friction(env: Any) -> float:
    return float(env.sim.physics_client.getDynamicsInfo(env.sim._bodies_idx["table"], -1)[1])


def set_cube_mass(env: Any, pristine: tuple, mass: float) -> None:
    """The cube's absolute mass in kg, its inertia scaled alike (a uniform cube of that mass)."""
    mass0, inertia0 = pristine
    env.sim.physics_client.changeDynamics(
        env.sim._bodies_idx["object"],
        -1,
        mass=float(mass),
        localInertiaDiagonal=[float(i) * mass / mass0 for i in inertia0],
    )


def set_table_friction(env: Any, pristine: float, friction: float) -> None:
    env.sim.physics_client.changeDynamics(env.sim._bodies_idx["table"], -1, lateralFriction=float(friction))
