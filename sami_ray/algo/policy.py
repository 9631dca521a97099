"""Batched acting with explicit recurrent state: act(obs, prev_action, state, episode_start, ...)."""

from __future__ import annotations

import numpy as np
import torch

from sami_ray.algo.acting import actor_action, single_threaded_blas
from sami_ray.algo.contexts import Steps, make_context
from sami_ray.algo.networks import make_actor
from sami_ray.config import Config
from sami_ray.inputs import uses_previous_obs, uses_previous_reward
from sami_ray.types import EnvSpec


class Policy:
    """The actor and (optionally) the online context encoder, for N environments at once.

    The encoder reads its input rows (``sami_ray.inputs``: (a_{t-1}, s_t) for the reference) with the
    previous values zero and a zero state at every episode start, the same stream the learner replays, so
    the context used online equals the one computed in training. What the state holds and how one step
    moves it is the context kind's (``sami_ray.algo.contexts``): the LSTM's (h, c), or PEARL's posterior
    sums (it acts on a z drawn from the posterior, or on its mean when deterministic).

    The step runs in numpy (``sami_ray.algo.acting``) on copies of the weights taken at each weight load;
    the exploration noise comes from the policy's own generator, seeded by ``seed``.
    """

    def __init__(self, cfg: Config, env: EnvSpec, seed: int | None = None):
        single_threaded_blas()
        self.rng = np.random.default_rng(seed)
        self.actor = make_actor(cfg, env)
        self.context = make_context(cfg, env, training=False)
        self.encoder = self.context.encoder
        self.obs_dim, self.act_dim, self.hidden = env.obs_dim, env.act_dim, self.context.state_width
        self.inputs = self.context.inputs
        self.needs_reward, self.needs_prev_obs = uses_previous_reward(self.inputs), uses_previous_obs(self.inputs)
        self.version = 0
        self._actor_operands = self.context.acting_operands(self.actor)

    @classmethod
    def from_learner(cls, learner) -> Policy:
        """A policy acting with ``learner``'s current weights (a ``sami_ray.algo.learner.Learner``)."""
        policy = cls(learner.cfg, learner.env)
        policy.load_weights(learner.version, learner.acting_weights())
        return policy

    def load_weights(self, version: int, weights: dict[str, dict[str, np.ndarray]]) -> None:
        self.actor.load_state_dict({k: torch.tensor(v) for k, v in weights["actor"].items()})
        if self.encoder is not None:
            self.encoder.load_state_dict({k: torch.tensor(v) for k, v in weights["encoder"].items()})
        # the acting step's operands: numpy copies taken once per weight change, not once per step
        self._actor_operands = self.context.acting_operands(self.actor)
        self.version = int(version)

    def initial_state(self, n: int) -> np.ndarray:
        """[n, 2, H]: the (h, c) rows per environment."""
        return np.zeros((n, 2, self.hidden), np.float32)

    def act(
        self,
        obs: np.ndarray,
        prev_action: np.ndarray,
        state: np.ndarray,
        episode_start: np.ndarray,
        deterministic: bool = False,
        prev_reward: np.ndarray | None = None,
        prev_obs: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """obs [n, O], prev_action [n, A], state [n, 2, H], episode_start [n] -> (action [n, A], state);
        ``prev_reward`` [n] and ``prev_obs`` [n, O] where the method's encoder reads them
        (``needs_reward``, ``needs_prev_obs``)."""
        obs = np.asarray(obs, np.float32)
        noise = None if deterministic else self.rng.standard_normal((len(obs), self.act_dim), np.float32)
        steps = Steps(obs, prev_action, prev_reward, prev_obs, state, episode_start)
        x, state = self.context.acting_input(steps, deterministic)
        return actor_action(x, *self._actor_operands, noise), state

    def context_embedding(
        self,
        obs: np.ndarray,
        prev_action: np.ndarray,
        state: np.ndarray,
        prev_reward: np.ndarray | None = None,
        prev_obs: np.ndarray | None = None,
    ) -> np.ndarray:
        """The context after ``state`` has read one more step (the last observation of an episode) for
        plots and evaluation: [n, D]; c_t of the LSTM, PEARL's posterior mean."""
        steps = Steps(obs, prev_action, prev_reward, prev_obs, state, np.zeros(len(obs), bool))
        return self.context.acting_context(steps)
