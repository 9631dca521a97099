"""Fault injection for reliability tests: an environment that raises in ``step`` (as RLlib's
``CartPoleCrashing`` does), switched on per run with ``env.crash_probability``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class EnvCrash(RuntimeError):
    """The injected simulator failure."""


class CrashingEnv(gym.Wrapper):
    def __init__(self, env: gym.Env, probability: float, seed: int | None = None):
        super().__init__(env)
        self.probability = probability
        self._rng = np.random.default_rng(seed)

    def step(self, action):
        if self._rng.random() < self.probability:
            raise EnvCrash(f"injected crash (probability {self.probability})")
        return self.env.step(action)
