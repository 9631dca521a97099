"""SB3's replay with sami-ray's data delay, for the SAC parity benchmark (needs the ``bench`` extra).

sami-ray's workers send whole trajectories, so a transition can be sampled only once its episode has
ended; SB3 samples it from the next step on. This buffer makes SB3 wait as sami-ray does.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer


class WholeEpisodeReplay(ReplayBuffer):
    """Samples only the transitions of ended episodes (one env; the buffer must not wrap)."""

    ended = 0  # transitions stored before the newest episode end

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        if self.full:
            raise ValueError("WholeEpisodeReplay: the buffer wrapped; give it room for every transition")
        super().add(obs, next_obs, action, reward, done, infos)
        if np.any(done):
            self.ended = self.buffer_size if self.full else self.pos

    def sample(self, batch_size: int, env=None):
        if self.ended == 0:
            raise ValueError("WholeEpisodeReplay: no episode has ended yet")
        return self._get_samples(np.random.randint(0, self.ended, size=batch_size), env=env)
