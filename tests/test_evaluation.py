"""Zero-shot evaluation of a real checkpoint on real Ray workers: files, rows, off-grid features, sweeps,
videos, and one-line errors for bad input."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers import exit_and_stderr

from sami_ray.cli import main

PENDULUM_MIN_STEP_REWARD = -(np.pi**2 + 0.1 * 8**2 + 0.001 * 2**2)  # Pendulum-v1's worst step
CKPT = "ckpt-000000001200"


def test_the_training_runs_final_evaluation_writes_the_same_files(pendulum_run):
    run_dir, summary = pendulum_run
    assert set(summary["eval"]) == {"train", "extreme"}
    assert len(summary["eval"]["train"]["per_task"]) == 9 and len(summary["eval"]["extreme"]["per_task"]) == 4
    assert summary["eval"]["train"]["episodes"] == 9  # eval.episodes=1
    rows = pq.read_table(run_dir / "eval" / CKPT / "episodes.parquet")
    assert rows.num_rows == 9 + 4


def test_eval_writes_episodes_and_summaries(pendulum_run):
    run_dir, _ = pendulum_run
    assert main(["eval", str(run_dir), "--split", "train,extreme", "--episodes", "2", "--no-progress"]) == 0
    out = run_dir / "eval" / CKPT
    df = pq.read_table(out / "episodes.parquet").to_pandas()
    assert len(df) == (9 + 4) * 2
    assert set(df.groupby(["split", "task_id"]).size()) == {2}
    assert (df["length"] == 200).all() and df["success"].isna().all() and df["skill"].isna().all()
    assert df["return"].between(200 * PENDULUM_MIN_STEP_REWARD, 0).all()
    assert (df["context"].map(len) == 4).all() and df["method"].eq("satesac").all()
    assert df.loc[df.split == "extreme", "feature.mass"].isin([0.5, 1.5]).all()
    per_split = json.loads((out / "per_split.json").read_text())
    per_task = json.loads((out / "per_task.json").read_text())
    task_means = df[df.split == "extreme"].groupby("task_id")["return"].mean()
    assert per_split["extreme"]["mean"] == pytest.approx(task_means.mean())
    assert per_task["extreme"]["3"]["return_mean"] == pytest.approx(task_means[3])
    assert per_split["train"]["tasks"] == 9 and per_split["train"]["episodes"] == 18


def test_results_do_not_depend_on_where_or_on_how_many_workers_they_run(pendulum_run):
    import dataclasses

    from sami_ray.eval.evaluate import episode_jobs, eval_seed
    from sami_ray.eval.protocol import evaluate_checkpoint, run_in_process
    from sami_ray.eval.runs import acting_weights, open_run, resolve_checkpoint, run_env
    from sami_ray.eval.targets import run_splits
    from sami_ray.runtime.evaluation import ray_runner, run_parallel

    run = open_run(pendulum_run[0])
    ckpt, splits = resolve_checkpoint(run), run_splits(run.cfg, ["train", "extreme"])
    here = evaluate_checkpoint(run, ckpt, splits, 2, progress=False)  # in this process, no Ray
    one = evaluate_checkpoint(run, ckpt, splits, 2, ray_runner(workers=1), progress=False)
    two = evaluate_checkpoint(run, ckpt, splits, 2, ray_runner(workers=2), progress=False)
    assert here["extreme"]["per_task"] == one["extreme"]["per_task"] == two["extreme"]["per_task"]
    # episode by episode, at other lockstep widths too
    jobs = episode_jobs({s: len(t) for s, t in splits.items()}, 2, eval_seed(run.seed))
    args = (run_env(run), acting_weights(ckpt), splits, jobs)

    def episodes(results):
        return sorted((r.split, r.task_id, r.episode, r.episode_return, r.length, r.context) for r in results)

    def at_width(width):
        return dataclasses.replace(run.cfg, eval=dataclasses.replace(run.cfg.eval, width=width))

    alone = episodes(run_in_process(at_width(1), *args, False))
    assert len(alone) == (9 + 4) * 2
    assert episodes(run_in_process(at_width(32), *args, False)) == alone
    assert episodes(run_parallel(at_width(7), *args, workers=1, progress=False)) == alone
    assert episodes(run_parallel(at_width(3), *args, workers=2, progress=False)) == alone


def test_eval_in_process_gives_the_ray_workers_results(pendulum_run, capsys):
    """... and the command ends with the per-split table, or with --json the results alone on stdout."""
    run_dir, _ = pendulum_run
    out = run_dir / "eval" / CKPT / "per_task.json"
    capsys.readouterr()
    assert main(["eval", str(run_dir), "--split", "extreme", "--episodes", "2", "--no-progress"]) == 0
    ending = capsys.readouterr().out.splitlines()
    on_ray = json.loads(out.read_text())["extreme"]
    assert ending[0] == f"sami-ray eval: {run_dir}  {CKPT}" and len(ending) == 5, ending
    mean = json.loads((out.parent / "per_split.json").read_text())["extreme"]["mean"]
    assert ending[2].split()[:4] == ["extreme", "4", "2", f"{mean:.1f}"]
    assert f"{out.parent}/ (per_split.json, episodes.parquet)" in ending[3]
    assert (
        main(
            [
                "eval",
                str(run_dir),
                "--split",
                "extreme",
                "--episodes",
                "2",
                "--no-progress",
                "--backend",
                "inprocess",
                "--json",
                "--width",
                "3",
            ]
        )
        == 0
    )
    printed = json.loads(capsys.readouterr().out)["runs"]
    assert json.loads(out.read_text())["extreme"] == on_ray
    assert printed[0]["per_split"]["extreme"]["per_task"] == {t: v["return_mean"] for t, v in on_ray.items()}
    assert printed[0]["eval_dir"] == str(out.parent)
    capsys.readouterr()
    assert main(["eval", str(run_dir), "--backend", "inprocess", "--address", "auto"]) == 2
    assert "--backend inprocess --address auto" in capsys.readouterr().err


def test_off_grid_features_change_the_simulator_and_are_recorded(pendulum_run):
    from sami_ray.eval.runs import open_run
    from sami_ray.eval.targets import feature_target, make_target_env

    run_dir, _ = pendulum_run
    ((split, task_set),) = feature_target("Pendulum", "mass=0.37,length=1.9").items()
    env = make_target_env(open_run(run_dir).cfg, task_set)
    pristine_m, pristine_l = env.unwrapped.m, env.unwrapped.l
    env.reset(seed=0, options={"task_id": 0})
    assert env.unwrapped.m == pytest.approx(0.37 * pristine_m) and env.unwrapped.l == pytest.approx(1.9 * pristine_l)
    assert main(["eval", str(run_dir), "--features", "mass=0.37,length=1.9", "--episodes", "2", "--no-progress"]) == 0
    df = pq.read_table(run_dir / "eval" / CKPT / "episodes.parquet").to_pandas()
    custom = df[df.split == split]
    assert len(custom) == 2 and (custom["feature.mass"] == 0.37).all() and (custom["feature.length"] == 1.9).all()
    assert (df.split == "extreme").sum() >= 4  # the earlier splits' rows are kept


def test_off_grid_features_rescale_the_mujoco_model_from_its_pristine_values():
    from sami_ray.config import load_config
    from sami_ray.eval.targets import feature_target, make_target_env

    ((_, task_set),) = feature_target("HalfCheetah", "mass=0.37,damping=1.9").items()
    env = make_target_env(load_config(None, ["env.family=HalfCheetah"]), task_set)
    model = env.unwrapped.model
    mass, damping = model.body_mass.copy(), model.dof_damping.copy()
    for _ in range(2):  # re-applied from the pristine values at every reset: never compounded
        env.reset(seed=0, options={"task_id": 0})
        assert np.allclose(model.body_mass, 0.37 * mass) and np.allclose(model.dof_damping, 1.9 * damping)
    env.close()


def test_a_task_file_names_its_splits_after_the_file(pendulum_run, tmp_path):
    run_dir, _ = pendulum_run
    task_file = tmp_path / "far.yaml"
    task_file.write_text("family: Pendulum\nsplits:\n  heavy:\n    tasks:\n      - {mass: 3.0, length: 0.7}\n")
    assert main(["eval", str(run_dir), "--task-file", str(task_file), "--episodes", "1", "--no-progress"]) == 0
    df = pq.read_table(run_dir / "eval" / CKPT / "episodes.parquet").to_pandas()
    heavy = df[df.split == "far:heavy"]
    assert len(heavy) == 1 and heavy["feature.mass"].item() == 3.0 and heavy["feature.length"].item() == 0.7


def test_sweep_feature_evaluates_along_one_axis_and_plots_it(pendulum_run, tmp_path):
    from PIL import Image

    run_dir, _ = pendulum_run
    png = tmp_path / "sweep.png"
    assert (
        main(
            [
                "eval",
                str(run_dir),
                "--sweep-feature",
                "mass=0.5:2:4",
                "--episodes",
                "1",
                "--no-progress",
                "--plot",
                str(png),
            ]
        )
        == 0
    )
    df = pq.read_table(run_dir / "eval" / CKPT / "episodes.parquet").to_pandas()
    sweep = df[df.split == "sweep:mass"]
    assert sorted(sweep["feature.mass"]) == pytest.approx([0.5, 1.0, 1.5, 2.0])
    assert (sweep["feature.length"] == 1.0).all()
    img = Image.open(png)
    assert img.format == "PNG" and img.size == (640, 420)
    assert np.asarray(img.convert("L")).std() > 10


def _frames(path):
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = list(reader)
    return meta["size"], len(frames), np.frombuffer(frames[-1], np.uint8)


def test_render_writes_the_requested_frames_at_the_requested_size(pendulum_run, tmp_path):
    run_dir, _ = pendulum_run
    grid = tmp_path / "grid.mp4"
    assert (
        main(
            [
                "render",
                str(run_dir),
                "--split",
                "extreme",
                "--tasks",
                "0,1,3",
                "--grid",
                "--steps",
                "6",
                "--size",
                "160x96",
                "--out",
                str(grid),
            ]
        )
        == 0
    )
    size, count, last = _frames(grid)
    assert size == (160, 96) and count == 7  # the reset state and 6 steps
    assert last.std() > 10  # drawn tiles, not a blank canvas
    single = tmp_path / "one.mp4"
    assert main(["render", str(run_dir), "--task", "2", "--steps", "4", "--size", "64x48", "--out", str(single)]) == 0
    assert _frames(single)[:2] == ((64, 48), 5)


def test_bad_inputs_are_one_line_errors_with_exit_2_and_write_nothing(pendulum_run, tmp_path, capsys, monkeypatch):
    """The first case as a real command line (the exit status of the process), the others through the
    same entry point in this process."""
    run_dir, _ = pendulum_run
    bare = tmp_path / "no-ckpt"
    bare.mkdir()
    shutil.copy(run_dir / "config.yaml", bare / "config.yaml")
    cases = {
        ("eval", str(bare)): "no checkpoints",
        ("eval", str(run_dir), "--split", "hard"): "unknown split 'hard'",
        ("eval", str(run_dir), "--features", "damping=2"): "unknown feature 'damping'",
        ("eval", str(run_dir), "--features", "mass=20"): "out of range",
        ("eval", str(run_dir), "--sweep-feature", "length=0:3:5"): "out of range",
        ("eval", str(run_dir), "--checkpoint", "77"): "has checkpoints at env steps 1200",
        ("eval", str(run_dir), "--width", "2000"): "0 <= width <= 1024",
        ("render", str(bare), "--out", str(tmp_path / "v.mp4")): "no checkpoints",
        ("render", str(run_dir), "--split", "extreme", "--task", "4", "--out", str(tmp_path / "v.mp4")): "tasks 0..3",
        ("report", str(bare), "--out", str(tmp_path / "rep")): "has an evaluation yet",
    }
    before = sorted(p.relative_to(run_dir) for p in run_dir.rglob("*"))
    monkeypatch.chdir(tmp_path)  # where a command would write its default outputs
    for i, (args, message) in enumerate(cases.items()):
        code, err = exit_and_stderr(list(args), tmp_path, capsys, as_process=i == 0, timeout=120)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("sami-ray: error: "), (args, err)
        assert message in lines[0], (args, lines[0])
    assert sorted(p.relative_to(run_dir) for p in run_dir.rglob("*")) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["no-ckpt"] and list(bare.iterdir()) == [bare / "config.yaml"]


def test_render_draws_a_mujoco_family_headless(tmp_path):
    """A MuJoCo task (HalfCheetah, EGL or OSMesa) from a checkpoint of a tiny in-process run."""
    from sami_ray.config import load_config
    from sami_ray.runtime.local import run

    cfg = load_config(
        None,
        [
            "env.family=HalfCheetah",
            "env.max_episode_steps=40",
            "algo.method=satesac",
            "algo.total_env_steps=160",
            "algo.learning_starts=80",
            "sac.hidden=[16]",
            "encoder.hidden=8",
            "runtime.backend=inprocess",
            "log.progress=false",
            f"log.root={tmp_path}",
            "log.name=cheetah",
        ],
    )
    assert run(cfg, eval_episodes=0)["status"] == "completed"
    video = tmp_path / "cheetah.mp4"
    assert (
        main(
            [
                "render",
                str(tmp_path / "cheetah"),
                "--split",
                "extreme",
                "--task",
                "1",
                "--steps",
                "3",
                "--size",
                "96x64",
                "--out",
                str(video),
            ]
        )
        == 0
    )
    size, count, last = _frames(video)
    assert size == (96, 64) and count == 4
    assert last.std() > 10  # a drawn scene, not a blank frame


def test_rendering_takes_egl_when_it_opens_else_osmesa_and_keeps_a_hand_set_backend(monkeypatch):
    """`choose_gl` probes EGL in a subprocess (here the probe's outcome is the one thing replaced)."""
    import os

    from sami_ray.eval import render

    monkeypatch.setenv("MUJOCO_GL", "glfw")
    assert render.choose_gl() == "glfw"
    for code, backend in ((0, "egl"), (1, "osmesa")):
        monkeypatch.delenv("MUJOCO_GL", raising=False)
        monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
        monkeypatch.setattr(
            render.subprocess, "run", lambda args, code=code, **kw: subprocess.CompletedProcess(args, code)
        )
        assert render.choose_gl() == backend and os.environ["PYOPENGL_PLATFORM"] == backend


def test_a_stopped_evaluation_exits_130_writes_nothing_and_leaves_no_process(pendulum_run, tmp_path):
    """``kill`` (SIGTERM) while the evaluation actors run: exit 130 with one line and no traceback, no
    partial results in the run directory, and the command's own Ray gone with it."""
    import signal

    import psutil
    from helpers import wait_for

    run_dir = tmp_path / "run"
    shutil.copytree(pendulum_run[0], run_dir, ignore=shutil.ignore_patterns("eval"))
    err_file = tmp_path / "stderr.txt"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sami_ray.cli", "eval", str(run_dir), "--episodes", "500", "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=err_file.open("w"),
        start_new_session=True,
    )

    def evaluating() -> list:
        try:
            return [
                p for p in psutil.Process(proc.pid).children(recursive=True) if "EvalWorker" in " ".join(p.cmdline())
            ]
        except psutil.Error:
            return []

    wait_for(evaluating, 300, proc, "an evaluation actor")
    started = psutil.Process(proc.pid).children(recursive=True)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=180) == 130, err_file.read_text()[-3000:]
    err = err_file.read_text()
    assert "sami-ray: stopped (eval)" in err and "Traceback" not in err, err[-3000:]
    assert not (run_dir / "eval").exists()
    _, alive = psutil.wait_procs(started, timeout=60)
    assert alive == [], alive
