"""Trajectory replay: per-task rings of whole episodes, RL windows and contrastive draws (no Ray).

``buffer.TrajectoryReplay`` is the replay; ``samplers`` the RL window and contrastive draws (the config
takes its sampler choices from there, so this package imports none of its modules eagerly).
"""
