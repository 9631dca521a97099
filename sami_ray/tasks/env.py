"""The task environment: a gymnasium wrapper that re-samples a task's features at every reset."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sami_ray.tasks.families import TaskFamily, family_task_document, get_family
from sami_ray.tasks.features import TaskError, feature_vector
from sami_ray.tasks.mujoco_any import MUJOCO_FAMILY, mujoco_family
from sami_ray.tasks.tasksets import TaskSet, parse_task_sets


class TaskEnv(gym.Wrapper):
    """Applies a sampled task's feature values at every reset, from the pristine simulator values.

    ``reset(options={"task_id": i})`` forces task ``i`` of the split; otherwise a task is drawn uniformly.
    ``info`` carries ``task_id``, ``split``, ``features`` (the sampled values) and ``context`` (those values
    as numbers, :func:`~sami_ray.tasks.features.feature_vector`) at reset and every step.
    Features with an ``action_mask`` (crippling) have the mask multiplied into every action.
    With ``expose_context`` the numeric feature values are appended to the observation (oracle baseline).
    """

    def __init__(self, env: gym.Env, family: TaskFamily, task_set: TaskSet, expose_context: bool = False):
        super().__init__(env)
        self.family, self.task_set, self.expose_context = family, task_set, expose_context
        self.features = family.features()
        base = env.unwrapped
        self._pristine = {name: f.capture(base) for name, f in self.features.items()}
        for f in self.features.values():
            if f.validate is not None:
                for task in task_set.tasks:
                    for v in task.values[f.name]:
                        f.validate(base, v)
        self._rng = np.random.default_rng()
        self.task_id = 0
        self.values = {n: f.default for n, f in self.features.items()}
        self._features_info = dict(self.values)
        self._split = task_set.split
        self._extra = {"task_id": self.task_id, "split": self._split, "features": self._features_info}
        self._mask: np.ndarray | None = None
        self._context = feature_vector(self.features, self.values)
        if expose_context:
            n_ctx = len(feature_vector(self.features, self.values))
            low = np.concatenate([env.observation_space.low, np.full(n_ctx, -np.inf)]).astype(np.float32)
            high = np.concatenate([env.observation_space.high, np.full(n_ctx, np.inf)]).astype(np.float32)
            self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

    @property
    def num_tasks(self) -> int:
        return len(self.task_set)

    def _info(self, info: dict) -> dict:
        # The base envs return a fresh info dict every call, so it is updated in place from one dict
        # built per episode; ``features`` is shared by that episode's steps: treat it as read-only.
        info.update(self._extra)
        return info

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        if not self.expose_context:
            return obs
        return np.concatenate([obs, self._context]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = dict(options or {})
        task_id = options.pop("task_id", None)
        if task_id is None:
            task_id = int(self._rng.integers(self.num_tasks))
        elif not 0 <= task_id < self.num_tasks:
            raise TaskError(
                f"task_id={task_id} out of range: split {self.task_set.split} of "
                f"{self.family.name} has tasks 0..{self.num_tasks - 1}"
            )
        self.task_id = int(task_id)
        self.values = self.task_set.tasks[self.task_id].sample(self._rng)
        self._features_info = dict(self.values)
        self._extra = {"task_id": self.task_id, "split": self._split, "features": self._features_info}
        # the numbers the replay keeps with the episode (drawn contexts differ within a task)
        self._extra["context"] = tuple(float(x) for x in feature_vector(self.features, self.values))
        base = self.env.unwrapped
        mask = None
        for name, feature in self.features.items():
            feature.apply(base, self._pristine[name], self.values[name])
            if feature.action_mask is not None:
                m = feature.action_mask(self.values[name])
                if m is not None:
                    mask = m if mask is None else mask * m
        self._mask = mask
        if self.expose_context:
            self._context = feature_vector(self.features, self.values)
        obs, info = self.env.reset(seed=seed, options=options or None)
        return self._obs(obs), self._info(dict(info))

    def step(self, action: Any):
        # Hot path: no dict copies, no feature re-encoding (the context vector is cached per episode).
        if self._mask is not None:
            action = np.asarray(action) * self._mask
        obs, reward, terminated, truncated, info = self.env.step(action)
        info.update(self._extra)
        if self.expose_context:
            obs = np.concatenate([obs, self._context]).astype(np.float32)
        return obs, reward, terminated, truncated, info


def make_task_env(
    family: str | TaskFamily,
    split: str = "train",
    *,
    task_file: str | None = None,
    max_episode_steps: int | None = None,
    expose_context: bool = False,
    render_mode: str | None = None,
    terminate_when_unhealthy: bool | None = None,
    task_sets: dict | None = None,
    mujoco_id: str = "",
    features: tuple[str, ...] | list[str] = (),
) -> gym.Env:
    """Builds ``family`` on ``split``: TimeLimit(TaskEnv(base env)). The entry point of sami/<family>-v0.

    ``terminate_when_unhealthy`` (None: the family's reference choice) for families with a health check.
    ``task_sets`` (a task-set document, see :func:`~sami_ray.tasks.tasksets.freeze_task_sets`) is used
    instead of reading a task file. ``mujoco_id`` and ``features``: the mujoco family's ``env.id`` and
    ``env.features``.
    """
    fam = mujoco_family(mujoco_id, tuple(features)) if family == MUJOCO_FAMILY else get_family(family)
    doc = task_sets if task_sets is not None else family_task_document(fam, task_file)
    sets = parse_task_sets(fam.name, doc, fam.features(), "the run's task sets" if task_sets else fam.name)
    if split not in sets:
        raise TaskError(f"unknown split {split!r} for {fam.name}: choose one of {', '.join(sets)}")
    return task_set_env(
        fam,
        sets[split],
        max_episode_steps=max_episode_steps,
        expose_context=expose_context,
        render_mode=render_mode,
        terminate_when_unhealthy=terminate_when_unhealthy,
    )


def task_set_env(
    fam: TaskFamily,
    task_set: TaskSet,
    *,
    max_episode_steps: int | None = None,
    expose_context: bool = False,
    render_mode: str | None = None,
    terminate_when_unhealthy: bool | None = None,
) -> gym.Env:
    """TimeLimit(TaskEnv(base env)) on one task set: every task env, of training or evaluation, is this."""
    base = fam.make_base(render_mode=render_mode, terminate_when_unhealthy=terminate_when_unhealthy)
    env = TaskEnv(base, fam, task_set, expose_context)
    return gym.wrappers.TimeLimit(env, max_episode_steps or fam.max_episode_steps)
