"""The environment loop: M task environments stepped together with one batched policy call.

:class:`Lockstep` is the step every episode takes, in training and in evaluation alike: one policy call
for all M environments, then each environment's step. :class:`EnvLoop` is training's use of it:
episodes run across ``collect`` calls; a finished episode becomes one ``Trajectory``. New weights are
picked up at an episode boundary (the next time any environment finishes an episode), and every
trajectory is stamped with the oldest weight version that acted in it. An environment that raises in
``step`` or ``reset`` is rebuilt, and only its in-flight episode is lost.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from sami_ray.algo.policy import Policy
from sami_ray.types import Trajectory

log = logging.getLogger("sami_ray")


@dataclass
class _Episode:
    obs: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    states: list = field(default_factory=list)
    task_id: int = 0
    version: int = 0
    context: tuple = ()


@dataclass
class EpisodeStats:
    task_id: int
    episode_return: float
    length: int
    info: dict


Outcome = tuple  # (obs as float32, reward, terminated, truncated, info) of one environment's step


class Lockstep:
    """The acting state of M rows stepped together: their environments, observations, previous actions,
    encoder states and episode-start flags, one row each, and the step that moves them all.

    With ``block`` the policy is always called on ``block`` rows at a time, and a row may be empty
    (``None``: padding) and be given an environment later (:meth:`place`). A matrix product of a fixed
    shape computes each row position by the same operations whatever the other rows hold, but two
    positions may round differently (BLAS kernels split a block of rows into tiles of several widths):
    evaluation therefore keeps each episode at a row position of its own (``EpisodeJob.row``). Without
    ``block``, one call on exactly M rows (training: the fewest operations)."""

    def __init__(
        self, policy: Policy, envs: list[gym.Env | None], block: int = 0, obs_shape: tuple[int, ...] | None = None
    ):
        n = len(envs)
        self.rows = -(-n // block) * block if block else n
        self.block = block or self.rows
        # training's loop rebuilds a crashed environment in its own list: the lockstep steps that list
        self.policy, self.envs = policy, envs + [None] * (self.rows - n) if block else envs
        if obs_shape is None:
            obs_shape = next(env for env in self.envs if env is not None).observation_space.shape
        self.obs = np.zeros((self.rows,) + tuple(obs_shape), np.float32)
        self.prev_action = np.zeros((self.rows, policy.act_dim), np.float32)
        # the previous reward and observation, kept only for an encoder that reads them
        self.prev_reward = np.zeros(self.rows, np.float32) if policy.needs_reward else None
        self.prev_obs = np.zeros_like(self.obs) if policy.needs_prev_obs else None
        self.state = self.state_before = policy.initial_state(self.rows)
        self.episode_start = np.ones(self.rows, bool)
        # an inactive row is not stepped (padding, or an environment that has no episode to run)
        self.active = [env is not None for env in self.envs]

    def add_block(self) -> None:
        """``block`` more rows, empty."""
        grow = self.block

        def more(a: np.ndarray) -> np.ndarray:
            return np.concatenate([a, np.zeros((grow,) + a.shape[1:], a.dtype)])

        self.obs, self.prev_action = more(self.obs), more(self.prev_action)
        self.prev_reward = None if self.prev_reward is None else more(self.prev_reward)
        self.prev_obs = None if self.prev_obs is None else more(self.prev_obs)
        self.state = np.concatenate([self.state, self.policy.initial_state(grow)])
        self.state_before = self.state
        self.episode_start = np.concatenate([self.episode_start, np.ones(grow, bool)])
        self.envs += [None] * grow
        self.active += [False] * grow
        self.rows += grow

    def place(self, i: int, env: gym.Env | None) -> None:
        """Row ``i`` steps ``env`` from now on (``None``: the row becomes padding)."""
        self.envs[i], self.active[i] = env, env is not None

    def begin(self, i: int, obs: np.ndarray) -> None:
        """Environment ``i`` starts an episode at ``obs``: a zero state and a_{-1} = 0 (r_{-1} = 0, s_{-1} = 0)."""
        self.obs[i] = obs
        self.episode_start[i] = True
        self.prev_action[i] = 0.0
        for previous in (self.prev_reward, self.prev_obs):
            if previous is not None:
                previous[i] = 0.0

    def _rows(self, b: int, e: int) -> tuple:
        """The policy's arguments for rows [b, e) beside the state: obs, prev_action, and what it reads."""
        return (
            self.obs[b:e],
            self.prev_action[b:e],
            None if self.prev_reward is None else self.prev_reward[b:e],
            None if self.prev_obs is None else self.prev_obs[b:e],
        )

    def context(self, i: int) -> np.ndarray:
        """Row ``i``'s context once its encoder has read the newest step (an episode's last): [D]."""
        obs, prev_action, prev_reward, prev_obs = self._rows(i, i + 1)
        return self.policy.context_embedding(obs, prev_action, self.state[i : i + 1], prev_reward, prev_obs)[0]

    def act(self, deterministic: bool = False) -> np.ndarray:
        """One policy call per block for every row; the state moves on, ``state_before`` keeps the old one."""
        self.state_before = self.state
        if self.block == self.rows:
            obs, prev_action, prev_reward, prev_obs = self._rows(0, self.rows)
            action, self.state = self.policy.act(
                obs, prev_action, self.state, self.episode_start, deterministic, prev_reward, prev_obs
            )
        else:
            parts = []
            for b in range(0, self.rows, self.block):
                obs, prev_action, prev_reward, prev_obs = self._rows(b, b + self.block)
                parts.append(
                    self.policy.act(
                        obs,
                        prev_action,
                        self.state[b : b + self.block],
                        self.episode_start[b : b + self.block],
                        deterministic,
                        prev_reward,
                        prev_obs,
                    )
                )
            action = np.concatenate([a for a, _ in parts])
            self.state = np.concatenate([h for _, h in parts])
        self.episode_start[:] = False
        return action

    def step(self, action: np.ndarray) -> list[Outcome | Exception | None]:
        """Steps every active environment with its row of ``action``: per environment its outcome, the
        exception it raised (its row is left as it was), or None where it is inactive."""
        self.prev_action[:] = action  # rows of environments that begin an episode are zeroed there
        if self.prev_obs is not None:
            self.prev_obs[:] = self.obs
        outcomes: list[Outcome | Exception | None] = []
        # Hot path (~15 us of Python per env step against ~80 us of simulation): each row of the
        # fresh ``action`` array is kept as a view, and each observation is converted once.
        for i, env in enumerate(self.envs):
            if not self.active[i]:
                outcomes.append(None)
                continue
            try:
                obs, reward, terminated, truncated, info = env.step(action[i])
            except Exception as err:  # noqa: BLE001 - the caller decides what a failure costs
                outcomes.append(err)
                continue
            obs = np.asarray(obs, np.float32)
            self.obs[i] = obs
            if self.prev_reward is not None:
                self.prev_reward[i] = reward
            outcomes.append((obs, reward, terminated, truncated, info))
        return outcomes


class EnvLoop:
    def __init__(
        self,
        make_env: Callable[[int], gym.Env],
        num_envs: int,
        policy: Policy,
        state_stride: int,
        seed: int,
        worker_id: int = 0,
    ):
        self.make_env = make_env
        self.envs = [make_env(i) for i in range(num_envs)]
        self.policy, self.stride, self.worker_id = policy, state_stride, worker_id
        self.acting = Lockstep(policy, self.envs)
        self.rng = np.random.default_rng(seed)
        self.uid_rng = np.random.default_rng()  # ids must differ across restarts, so not from the seed
        self.env_crashes = 0
        act_space = self.envs[0].action_space
        self.act_low, self.act_high = act_space.low, act_space.high
        self.act_dim = act_space.shape[0]
        self.pending: tuple[int, dict] | None = None
        self.acting_steps: dict[int, int] = {}  # weight version -> env steps acted with it, in the last call
        self.episodes_done = 0
        self.env_steps = 0
        self._reset_all(seed)

    def _reset_all(self, seed: int) -> None:
        self.eps = [_Episode() for _ in self.envs]
        for i, env in enumerate(self.envs):
            self._begin(i, *env.reset(seed=seed * 1000 + self.worker_id * 100 + i))

    def _begin(self, i: int, obs: np.ndarray, info: dict) -> None:
        self.acting.begin(i, obs)
        self.eps[i] = _Episode(
            obs=[np.asarray(obs, np.float32)],
            task_id=int(info.get("task_id", 0)),
            version=self.policy.version,
            context=tuple(info.get("context", ())),
        )

    def set_weights(self, version: int, weights: dict, at_once: bool = False) -> None:
        """Newer weights are taken when an episode ends (so that an episode is mostly acted by one
        policy), or ``at_once`` (under a lag bound: SAC learns off-policy, a switch mid-episode is fine)."""
        if version > max(self.policy.version, self.pending[0] if self.pending else -1):
            self.pending = (version, weights)
        if at_once or all(not ep.actions for ep in self.eps):  # nothing acted yet (new or restarted): resync now
            self._apply_pending()

    def _apply_pending(self) -> None:
        if self.pending is not None:
            self.policy.load_weights(*self.pending)
            self.pending = None

    def collect(self, num_steps: int, random_actions: bool = False) -> tuple[list[Trajectory], list[EpisodeStats]]:
        """Steps every env ``ceil(num_steps / M)`` times; returns the episodes that finished. The steps
        acted by each weight version are counted in ``acting_steps`` (random actions are not)."""
        trajs, stats = [], []
        self.acting_steps = {}
        recurrent, acting = bool(self.policy.hidden), self.acting
        for _ in range(-(-num_steps // len(self.envs))):
            action = acting.act()
            if not random_actions:
                self.acting_steps[self.policy.version] = self.acting_steps.get(self.policy.version, 0) + len(self.envs)
            if random_actions:
                action = self.rng.uniform(self.act_low, self.act_high, action.shape).astype(np.float32)
            state_before = acting.state_before
            finished = False
            for i, outcome in enumerate(acting.step(action)):
                ep = self.eps[i]
                if recurrent and len(ep.actions) % self.stride == 0:
                    ep.states.append(state_before[i] if ep.actions else np.zeros_like(state_before[i]))
                if isinstance(outcome, Exception):  # any simulator failure costs only this episode
                    self._rebuild(i, outcome)
                    continue
                obs, reward, terminated, truncated, info = outcome
                ep.actions.append(action[i])
                ep.rewards.append(float(reward))
                ep.obs.append(obs)
                if terminated or truncated:
                    trajs.append(self._finish(ep, bool(terminated)))
                    stats.append(EpisodeStats(ep.task_id, float(np.sum(ep.rewards)), len(ep.rewards), info))
                    self._restart_episode(i)
                    finished = True
            self.env_steps += len(self.envs)
            if finished:
                self._apply_pending()
        return trajs, stats

    def _restart_episode(self, i: int) -> None:
        try:
            self._begin(i, *self.envs[i].reset())
        except Exception as err:  # noqa: BLE001
            self._rebuild(i, err)

    def _rebuild(self, i: int, err: Exception) -> None:
        """Replaces a crashed environment; its in-flight episode is dropped."""
        self.env_crashes += 1
        log.warning(
            "worker %d env %d crashed (%s: %s); rebuilding it, its episode is lost",
            self.worker_id,
            i,
            type(err).__name__,
            err,
        )
        try:
            self.envs[i].close()
        except Exception:  # noqa: BLE001 - a broken env may fail to close too
            pass
        self.envs[i] = self.make_env(i)  # the same list the lockstep steps
        seed = int(self.rng.integers(2**31))
        self._begin(i, *self.envs[i].reset(seed=seed))

    def _finish(self, ep: _Episode, terminated: bool) -> Trajectory:
        self.episodes_done += 1
        hidden = self.policy.hidden
        states = np.stack(ep.states) if hidden else np.zeros((0, 2, 0), np.float32)
        return Trajectory(
            obs=np.stack(ep.obs),
            actions=np.stack(ep.actions),
            rewards=np.asarray(ep.rewards, np.float32),
            terminated=terminated,
            task_id=ep.task_id,
            policy_version=ep.version,
            lstm_states=states,
            worker_id=self.worker_id,
            uid=int(self.uid_rng.integers(1, 2**63 - 1)),
            context=ep.context,
        )
