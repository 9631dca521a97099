"""Videos of the deterministic policy: one task, or several side by side in a grid, as an mp4.

Rendering is headless: MuJoCo through EGL (``MUJOCO_GL=egl``), falling back to OSMesa when no EGL
device opens; classic-control families through pygame's off-screen surfaces. Every frame carries the
task's feature values and, where the family labels skills (Fetch), the skill detected so far. Each task
plays episode 0 of its evaluation (the same reset seed as ``sami-ray eval``); a task whose episode ends
first holds its last frame.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sami_ray.algo.policy import Policy
from sami_ray.eval.evaluate import EpisodeJob, episode_row, episode_seed, eval_seed, run_lockstep
from sami_ray.eval.runs import EvalError, Run, acting_weights, run_env
from sami_ray.eval.targets import make_target_env
from sami_ray.tasks.tasksets import TaskSet

FONT_FRACTION = 24  # text height = frame height / 24


def choose_gl() -> str:
    """EGL when an EGL context opens (probed in a subprocess: a failed backend cannot be swapped in-process),
    else OSMesa. A ``MUJOCO_GL`` the user set is kept."""
    if "MUJOCO_GL" in os.environ:
        return os.environ["MUJOCO_GL"]
    probe = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"
    ok = (
        subprocess.run(
            [sys.executable, "-c", probe], env={**os.environ, "MUJOCO_GL": "egl"}, capture_output=True, timeout=60
        ).returncode
        == 0
    )
    os.environ["MUJOCO_GL"] = "egl" if ok else "osmesa"
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    return os.environ["MUJOCO_GL"]


def quiet_pygame() -> None:
    """Off-screen pygame (classic-control rendering): no display, no audio device, no banner."""
    for key, value in (("SDL_VIDEODRIVER", "dummy"), ("SDL_AUDIODRIVER", "dummy"), ("PYGAME_HIDE_SUPPORT_PROMPT", "1")):
        os.environ.setdefault(key, value)


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise EvalError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 480x480") from None
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise EvalError(f"--size {text}: width and height must be even and at least 16 (H.264)")
    return w, h


def caption(features: dict, skill: str | None, task_id: int) -> str:
    values = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in features.items())
    return f"task {task_id}: {values}" + (f" | skill: {skill}" if skill else "")


def annotate(frame: np.ndarray, text: str, size: tuple[int, int]) -> np.ndarray:
    """The frame resized to ``size`` (w, h) with ``text`` on a dark band at the top."""
    from PIL import Image, ImageDraw, ImageFont

    img = Image.fromarray(np.ascontiguousarray(frame[..., :3])).resize(size)
    font = ImageFont.load_default(size=max(8, size[1] // FONT_FRACTION))
    draw = ImageDraw.Draw(img)
    box = draw.textbbox((4, 2), text, font=font)
    draw.rectangle((0, 0, size[0], box[3] + 2), fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255), font=font)
    return np.asarray(img)


def tile(frames: list[np.ndarray], size: tuple[int, int]) -> np.ndarray:
    """Frames of equal tile size laid out in a near-square grid on a ``size`` (w, h) black canvas."""
    cols = math.ceil(math.sqrt(len(frames)))
    canvas = np.zeros((size[1], size[0], 3), np.uint8)
    th, tw = frames[0].shape[:2]
    for i, f in enumerate(frames):
        r, c = divmod(i, cols)
        canvas[r * th : (r + 1) * th, c * tw : (c + 1) * tw] = f
    return canvas


def grid_tile_size(n: int, size: tuple[int, int]) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    return size[0] // cols, size[1] // rows


def write_mp4(frames: list[np.ndarray], out: Path, fps: int) -> Path:
    """H.264 mp4 through imageio-ffmpeg's bundled ffmpeg, written to a temporary name and renamed."""
    import imageio_ffmpeg

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix or '.mp4'}")
    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(
        str(tmp), (w, h), fps=fps, macro_block_size=1, pix_fmt_out="yuv420p", ffmpeg_log_level="error"
    )
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f, np.uint8))
    writer.close()
    tmp.replace(out)
    return out


def record(policy: Policy, env, job: EpisodeJob, tile_size: tuple[int, int], max_steps: int) -> list[np.ndarray]:
    """Frames of one episode: the reset state and each step's (at most ``max_steps`` steps; 0 = all)."""
    frames: list[np.ndarray] = []

    def on_step(_: int, env, info: dict) -> None:
        if not max_steps or len(frames) <= max_steps:
            text = caption(info.get("features", {}), info.get("skill"), job.task_id)
            frames.append(annotate(env.render(), text, tile_size))

    run_lockstep(policy, [env], [job], on_step)  # the evaluation's episode, as the evaluation runs it
    return frames


def render_tasks(
    run: Run,
    ckpt: Path,
    task_set: TaskSet,
    task_ids: list[int],
    size: tuple[int, int],
    max_steps: int,
    fps: int,
    out: Path,
    grid: bool,
) -> Path:
    """Episode 0 of each task (the evaluation's seed), side by side (``grid``) or one after another."""
    choose_gl()
    quiet_pygame()
    policy = Policy(run.cfg, run_env(run))
    policy.load_weights(*acting_weights(ckpt))
    tile_size = grid_tile_size(len(task_ids), size) if grid else size
    env = make_target_env(run.cfg, task_set, render_mode="rgb_array")
    episodes = []
    try:
        for task_id in tqdm(task_ids, desc="render", unit="task"):
            # the run's final evaluation's episode 0 of the task: its seed and its row position
            job = EpisodeJob(
                task_set.split,
                task_id,
                0,
                episode_seed(eval_seed(run.seed), task_set.split, task_id, 0),
                episode_row(task_id, 0, run.cfg.eval.episodes),
            )
            episodes.append(record(policy, env, job, tile_size, max_steps))
    finally:
        env.close()
    if not grid:
        return write_mp4([f for ep in episodes for f in ep], out, fps)
    length = max(len(ep) for ep in episodes)
    frames = [tile([ep[min(i, len(ep) - 1)] for ep in episodes], size) for i in range(length)]
    return write_mp4(frames, out, fps)
