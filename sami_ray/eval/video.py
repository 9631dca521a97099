"""Recording the deterministic policy's episodes as annotated frames, and composing them into a video."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from sami_ray.algo.policy import Policy
from sami_ray.eval import render
from sami_ray.eval.evaluate import EpisodeJob, episode_seed, run_episode
from sami_ray.eval.runs import Run, acting_weights, run_spec
from sami_ray.eval.targets import make_target_env
from sami_ray.tasks.tasksets import TaskSet


def record(policy: Policy, env, job: EpisodeJob, tile: tuple[int, int], max_steps: int) -> list[np.ndarray]:
    """Frames of one episode: the reset state and each step's (at most ``max_steps`` steps; 0 = all)."""
    frames: list[np.ndarray] = []

    def on_step(env, info: dict) -> None:
        if not max_steps or len(frames) <= max_steps:
            text = render.caption(info.get("features", {}), info.get("skill"), job.task_id)
            frames.append(render.annotate(env.render(), text, tile))

    run_episode(policy, env, job, on_step)
    return frames


def render_tasks(run: Run, ckpt: Path, task_set: TaskSet, task_ids: list[int], size: tuple[int, int],
                 max_steps: int, fps: int, out: Path, grid: bool) -> Path:
    """Episode 0 of each task (the evaluation's seed), side by side (``grid``) or one after another."""
    render.choose_gl()
    render.quiet_pygame()
    policy = Policy(run_spec(run))
    policy.load_weights(*acting_weights(ckpt))
    tile = render.grid_tile_size(len(task_ids), size) if grid else size
    env = make_target_env(run.cfg, task_set, render_mode="rgb_array")
    episodes = []
    try:
        for task_id in tqdm(task_ids, desc="render", unit="task"):
            job = EpisodeJob(task_set.split, task_id, 0, episode_seed(100 + run.seed, task_set.split, task_id, 0))
            episodes.append(record(policy, env, job, tile, max_steps))
    finally:
        env.close()
    if not grid:
        return render.write_mp4([f for ep in episodes for f in ep], out, fps)
    length = max(len(ep) for ep in episodes)
    frames = [render.tile([ep[min(i, len(ep) - 1)] for ep in episodes], size) for i in range(length)]
    return render.write_mp4(frames, out, fps)
