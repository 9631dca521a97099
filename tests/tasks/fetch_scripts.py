"""Scripted Fetch episodes driven through the task env's own action interface (mocap displacement and
gripper command), with actions computed from the observation: obs[0:3] gripper, obs[3:6] cube."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Episode:
    observations: np.ndarray
    skill: str
    start_cube: np.ndarray
    end_cube: np.ndarray
    max_cube_z: float

    @property
    def cube_travel(self) -> float:
        return float(np.linalg.norm(self.end_cube[:2] - self.start_cube[:2]))


def toward(obs: np.ndarray, target, grip: float, gain: float = 10.0) -> np.ndarray:
    a = np.zeros(4, dtype=np.float32)
    a[:3] = np.clip((np.asarray(target) - obs[:3]) * gain, -1, 1)
    a[3] = grip
    return a


def run(env, task_id: int, seed: int, policy, steps: int = 50) -> Episode:
    obs, info = env.reset(seed=seed, options={"task_id": task_id})
    start = obs[3:6].copy()
    seq, max_z = [obs], float(obs[5])
    for t in range(steps):
        obs, _, term, trunc, info = env.step(policy(t, obs, start))
        seq.append(obs)
        max_z = max(max_z, float(obs[5]))
        if term or trunc:
            break
    return Episode(np.asarray(seq), info["skill"], start, obs[3:6].copy(), max_z)


def strike(env, task_id: int, seed: int, fast_steps: int = 3) -> Episode:
    """Closed gripper placed 8 cm beside the cube (-y side) at cube height, then driven at full speed
    along +y for ``fast_steps`` steps and held still: the cube's travel depends on friction and mass."""
    d = np.array([0.0, 1.0, 0.0])

    def policy(t, obs, start):
        pre = start - d * 0.08
        if t < 12:
            return toward(obs, pre + [0, 0, 0.08], -1)
        if t < 20:
            return toward(obs, pre, -1)
        if t < 20 + fast_steps:
            return np.r_[d, -1.0].astype(np.float32)
        return np.array([0, 0, 0, -1], dtype=np.float32)

    return run(env, task_id, seed, policy)


def slow_push(env, task_id: int, seed: int) -> Episode:
    """Closed gripper lowered behind the cube (-x side) and moved 2 cm per step along +x for 12 steps,
    then raised: the cube slides on the table."""
    d = np.array([1.0, 0.0, 0.0])

    def policy(t, obs, start):
        pre = start - d * 0.07
        if t < 12:
            return toward(obs, pre + [0, 0, 0.08], -1)
        if t < 20:
            return toward(obs, pre, -1)
        if t < 32:
            return toward(obs, obs[:3] + d * 0.02, -1)
        return np.array([0, 0, 0.5, -1], dtype=np.float32)

    return run(env, task_id, seed, policy)


def pick_and_lift(env, task_id: int, seed: int) -> Episode:
    """Open gripper above the cube, descend, close, lift to z = 0.6."""

    def policy(t, obs, start):
        c = obs[3:6]
        if t < 10:
            return toward(obs, c + [0, 0, 0.06], 1)
        if t < 18:
            return toward(obs, c, 1)
        if t < 24:
            return toward(obs, c, -1)
        return toward(obs, np.r_[c[:2], 0.6], -1)

    return run(env, task_id, seed, policy)
