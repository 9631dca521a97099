"""Scripted Panda push-or-pick episodes through the task env's own action interface (end-effector
displacement and gripper command), with actions computed from the observation: obs[0:3] gripper,
obs[7:10] cube."""

from __future__ import annotations

import numpy as np

EE, CUBE = slice(0, 3), slice(7, 10)


def toward(obs: np.ndarray, target, grip: float) -> np.ndarray:
    a = np.zeros(4, np.float32)
    a[:3] = np.clip((np.asarray(target) - obs[EE]) * 10.0, -1, 1)
    a[3] = grip
    return a


def pick(t: int, obs: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Open above the cube, descend, close, lift 12 cm."""
    if t < 12:
        return toward(obs, start + [0, 0, 0.06], 1.0)
    if t < 20:
        return toward(obs, start, 1.0)
    return toward(obs, start if t < 26 else start + [0, 0, 0.12], -1.0)


def push(t: int, obs: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Closed gripper 8 cm behind the cube at its height, then driven through it along +x."""
    return toward(obs, start + ([-0.08, 0, 0] if t < 10 else [0.1, 0, 0]), -1.0)


def run(env, task_id: int, seed: int, policy) -> tuple[dict, np.ndarray]:
    """(the last step's info, every observation of the episode)."""
    obs, info = env.reset(seed=seed, options={"task_id": task_id})
    start, seen = obs[CUBE].copy(), [obs]
    for t in range(50):
        obs, _, terminated, truncated, info = env.step(policy(t, obs, start))
        seen.append(obs)
        if terminated or truncated:
            break
    return info, np.asarray(seen)


def cube_travel(observations: np.ndarray) -> float:
    return float(np.linalg.norm((observations[-1, CUBE] - observations[0, CUBE])[:2]))
