"""A trained agent outside the runtime: ``sami_ray.load_agent(path)`` for a plain gymnasium loop.

The agent is the evaluation's policy (:class:`~sami_ray.algo.policy.Policy`, its numpy acting step) on
the checkpoint's actor and online encoder, with one episode's context state kept inside: the LSTM's (h, c)
or PEARL's posterior sums, the previous action, and the previous reward and observation for the methods
that read them. It needs neither Ray nor a GPU: the weights load onto the CPU whatever device trained them.

Each step runs as the evaluation runs it (``sami_ray.eval.evaluate``): one policy call on a block of
``ACT_BLOCK`` rows, on one thread, with the episode at one row position (``reset(row=...)``, 0 by
default). A matrix product of a fixed shape computes a row position by the same operations whatever the
other rows hold, so an episode reset with the evaluation's seed and played at the evaluation's row
(``episode_row``) gives exactly the return that ``sami-ray eval`` records for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from sami_ray.algo.policy import Policy
from sami_ray.checkpoint import PREFIX, CheckpointError, check_format_version, list_checkpoints, load_checkpoint
from sami_ray.config import Config, load_config, registered_env_id, task_family, terminate_when_unhealthy
from sami_ray.eval.evaluate import ACT_BLOCK, one_thread
from sami_ray.tasks.tasksets import RUN_TASKS_FILE, read_task_document
from sami_ray.types import EnvSpec


@dataclass(frozen=True)
class Source:
    """Where an agent comes from: its checkpoint directory and the run directory holding it (None for a
    checkpoint copied out of its run)."""

    checkpoint: Path
    run_dir: Path | None


def resolve_source(path: str | Path, which: str = "latest") -> Source:
    """A run directory (its checkpoint ``which``: latest or a number of env steps) or a checkpoint
    directory; a one-line CheckpointError for anything else."""
    path = Path(path)
    if (path / "learner.pt").is_file() and which != "latest":
        raise CheckpointError(
            f"--checkpoint {which}: {path} is a checkpoint directory (choose one with a run directory)"
        )
    if (path / "learner.pt").is_file():
        parent = path.parent.parent
        return Source(path, parent if (parent / "config.yaml").is_file() else None)
    if not (path / "config.yaml").is_file():
        raise CheckpointError(f"{path}: neither a run directory (config.yaml) nor a checkpoint ({PREFIX}*/learner.pt)")
    found = list_checkpoints(path)
    if not found:
        raise CheckpointError(f"{path}: the run has no checkpoints (checkpoints/{PREFIX}* is empty)")
    if which == "latest":
        return Source(found[-1], path)
    by_steps = {int(c.name[len(PREFIX) :]): c for c in found}
    if not str(which).isdigit() or int(which) not in by_steps:
        steps = ", ".join(str(n) for n in by_steps)
        raise CheckpointError(f"--checkpoint {which}: {path} has checkpoints at env steps {steps} (or latest)")
    return Source(by_steps[int(which)], path)


class Agent:
    """``reset()`` at each episode's start, then ``act(obs, reward=...)`` at every step, where ``reward`` is
    the reward of the previous step (methods that read it: rnn_sac, pearl; the others ignore it)."""

    def __init__(
        self, cfg: Config, source: Source, task_sets: dict | None, seed: int | None = None, device: str | None = None
    ):
        self.config, self.checkpoint, self.run_dir, self.task_sets = cfg, source.checkpoint, source.run_dir, task_sets
        self.method, self.family, self.env_id = cfg.algo.method, cfg.env.family, registered_env_id(cfg)
        self.feature_names = tuple(task_family(cfg).features())
        env = self.make_env(cfg.env.train_split)
        try:
            self.observation_space, self.action_space = env.observation_space, env.action_space
            spec = _env_spec(env)
        finally:
            env.close()
        state, _, _ = load_checkpoint(self.checkpoint)
        self.policy = Policy(cfg, spec, seed)
        weights = {k: {n: t.numpy() for n, t in state[k].items()} for k in ("actor", "encoder") if k in state}
        self.policy.load_weights(int(state["counters"]["version"]), weights)
        # a torch device: the export's deterministic graph on it (the same maths; not the evaluation's bits)
        self.device = None if device is None else torch.device(device)
        self.graph = None
        if self.device is not None:
            self.graph = self.policy.context.onnx_step(self.policy.actor).to(self.device).eval()
        self.reset()

    def env_kwargs(self, split: str = "train") -> dict[str, Any]:
        """``gymnasium.make(agent.env_id, **agent.env_kwargs(split))`` builds the run's env of ``split``:
        its task sets, episode length, exposed context and early termination."""
        return run_env_kwargs(self.config, self.task_sets, split)

    def make_env(self, split: str = "train", **kwargs: Any) -> gym.Env:
        return gym.make(self.env_id, **self.env_kwargs(split), **kwargs)

    def reset(self, row: int = 0) -> None:
        """A new episode: zero state and previous values. ``row``: the position in the block of rows that
        the episode acts at (the evaluation's ``episode_row`` to reproduce its numbers bit for bit)."""
        if not 0 <= row < ACT_BLOCK:
            raise ValueError(f"row={row}: allowed 0 <= row < {ACT_BLOCK}")
        p, n = self.policy, ACT_BLOCK
        self.row, self.steps = row, 0
        self._obs = np.zeros((n, p.obs_dim), np.float32)
        self._prev_action = np.zeros((n, p.act_dim), np.float32)
        self._prev_reward = np.zeros(n, np.float32) if p.needs_reward else None
        self._prev_obs = np.zeros((n, p.obs_dim), np.float32) if p.needs_prev_obs else None
        self._state = p.initial_state(n)
        self._start = np.ones(n, bool)

    def act(self, obs: np.ndarray, deterministic: bool = True, reward: float | None = None) -> np.ndarray:
        """The action [A] for ``obs`` [O]: the mean action if ``deterministic`` (as the evaluation acts)."""
        if self.steps and self._prev_reward is not None:
            if reward is None:
                raise ValueError(f"{self.method} reads the previous reward: pass act(obs, reward=<last step's reward>)")
            self._prev_reward[self.row] = reward
        if self._prev_obs is not None:
            self._prev_obs = self._obs.copy()
        self._obs[self.row] = np.asarray(obs, np.float32)
        if self.graph is not None:
            return self._graph_act(deterministic)
        with one_thread(), torch.inference_mode():
            action, self._state = self.policy.act(
                self._obs, self._prev_action, self._state, self._start, deterministic, self._prev_reward, self._prev_obs
            )
        self._start[:] = False
        self._prev_action, self.steps = action, self.steps + 1
        return action[self.row].copy()

    @torch.inference_mode()
    def _graph_act(self, deterministic: bool) -> np.ndarray:
        """One step of the torch graph on ``device`` for the agent's row (deterministic only)."""
        if not deterministic:
            raise ValueError("act(deterministic=False) samples with the numpy step: load_agent(path) without device")
        r = self.row
        rows = {"obs": self._obs[r], "prev_action": self._prev_action[r], "state": self._state[r]}
        rows["prev_reward"] = None if self._prev_reward is None else self._prev_reward[r : r + 1]
        rows["prev_obs"] = None if self._prev_obs is None else self._prev_obs[r]
        rows["has_transition"] = np.float32([1.0 if self.steps else 0.0])
        feed = [torch.as_tensor(np.asarray(rows[n], np.float32), device=self.device) for n in self.graph.input_names]
        out = self.graph(
            *(x if n in ("prev_reward", "has_transition") else x[None] for n, x in zip(self.graph.input_names, feed))
        )
        action, state = (out, None) if self.graph.recurrent is None else out
        if state is not None:
            self._state[r] = state[0].cpu().numpy()
        self._prev_action[r] = action[0].cpu().numpy()
        self._start[:] = False
        self.steps += 1
        return self._prev_action[r].copy()

    @property
    def state(self) -> np.ndarray:
        """The context state [2, H] after the last step: the LSTM's (h, c) or PEARL's posterior sums."""
        return self._state[self.row].copy()

    @property
    def context(self) -> np.ndarray:
        """The context embedding [D] the actor read at the last step: c_t of the LSTM, PEARL's posterior
        mean; empty for plain SAC."""
        with torch.inference_mode():
            return self.policy.context.state_context(self._state[self.row : self.row + 1])[0]


def run_env_kwargs(cfg: Config, task_sets: dict | None, split: str) -> dict[str, Any]:
    """The keyword arguments of ``sami/<Family>-v0`` that build a run's env of ``split`` as the run built
    it (``task_sets``: the run's task-set document, None for the family's task file)."""
    return {
        "split": split,
        "task_sets": task_sets,
        "max_episode_steps": cfg.env.max_episode_steps or None,
        "expose_context": cfg.env.expose_context,
        "terminate_when_unhealthy": terminate_when_unhealthy(cfg),
    }


def run_task_sets(cfg: Config, run_dir: Path | None) -> dict | None:
    """The run's saved task-set document (``tasks.yaml``), or None where there is none."""
    saved = run_dir / RUN_TASKS_FILE if run_dir is not None else None
    return read_task_document(cfg.env.family, saved) if saved is not None and saved.is_file() else None


def _env_spec(env: gym.Env) -> EnvSpec:
    obs_space, act_space = env.observation_space, env.action_space
    return EnvSpec(
        obs_dim=int(obs_space.shape[0]),
        act_dim=int(act_space.shape[0]),
        action_low=tuple(float(x) for x in act_space.low),
        action_high=tuple(float(x) for x in act_space.high),
        num_tasks=int(env.get_wrapper_attr("num_tasks")),
        max_episode_steps=int(env.get_wrapper_attr("_max_episode_steps")),
    )


def load_agent(
    path: str | Path, checkpoint: str = "latest", seed: int | None = None, device: str | None = None
) -> Agent:
    """The agent of a run directory (its newest checkpoint, or ``checkpoint``: a number of env steps) or
    of one checkpoint directory. ``seed`` seeds the exploration noise of ``act(deterministic=False)``.
    ``device`` None (the default) acts with the evaluation's numpy step on the CPU, bit for bit as
    ``sami-ray eval``; a torch device (``"cpu"``, ``"cuda"``) runs the exported graph's deterministic step
    there instead (agreeing to about 1e-6, not bit for bit)."""
    source = resolve_source(path, checkpoint)
    check_format_version(source.checkpoint)
    cfg = load_config(source.checkpoint / "config.yaml")
    return Agent(cfg, source, run_task_sets(cfg, source.run_dir), seed, device)
