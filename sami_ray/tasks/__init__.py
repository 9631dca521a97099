"""Randomized-feature task families, registered with gymnasium as ``sami/<Family>-v0``."""

from sami_ray.tasks.env import TaskEnv, make_task_env
from sami_ray.tasks.families import FAMILIES, TaskFamily, get_family, register_family
from sami_ray.tasks.features import ContextFeature, TaskError
from sami_ray.tasks.registry import register_envs
from sami_ray.tasks.tasksets import Task, TaskSet, load_task_sets

register_envs()

__all__ = [
    "ContextFeature",
    "FAMILIES",
    "Task",
    "TaskEnv",
    "TaskError",
    "TaskFamily",
    "TaskSet",
    "get_family",
    "load_task_sets",
    "make_task_env",
    "register_envs",
    "register_family",
]
