"""Trajectory replay: per-task rings of whole episodes, RL windows and contrastive draws (no Ray).

``buffer.TrajectoryReplay`` is the replay; ``samplers`` the RL window and contrastive draws, whose names
the config takes from ``sami_ray.config_choices`` (below both); ``durable_replay.DurableReplay`` the
replay with its files (``replay_files``: the Arrow log and snapshots).
"""
