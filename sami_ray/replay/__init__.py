"""Trajectory replay: per-task rings of whole episodes, RL windows and contrastive draws (no Ray)."""
from sami_ray.replay.buffer import TrajectoryReplay

__all__ = ["TrajectoryReplay"]
