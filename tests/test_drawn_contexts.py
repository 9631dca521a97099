"""A run whose training contexts are drawn from distributions trains, resumes, evaluates and reports like
any other; its replay and its evaluation rows hold every episode's drawn values."""

import json

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import TINY_PENDULUM

from sami_ray import cli
from sami_ray.replay.replay_files import TrajectoryLog

TASKS = {
    "family": "Pendulum",
    "splits": {
        "train": {"draw": {"mass": {"uniform": [0.5, 2.0]}, "length": {"normal": [1.0, 0.3]}}, "bins": 2},
        "held_out": {"sample": 3, "seed": 4, "draw": {"mass": {"log_uniform": [2.0, 4.0]}}},
    },
}


@pytest.fixture(scope="module")
def drawn_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("drawn")
    (root / "tasks.yaml").write_text(yaml.safe_dump(TASKS))
    overrides = [o for o in TINY_PENDULUM if not o.startswith(("env.eval_splits", "algo.total_env_steps"))] + [
        f"env.task_file={root / 'tasks.yaml'}",
        "env.eval_splits=[train,held_out]",
        "env.max_episode_steps=100",
        "algo.total_env_steps=800",
        "runtime.backend=inprocess",
        f"log.root={root / 'runs'}",
        "log.name=drawn",
    ]
    argv = ["train"] + [a for o in overrides for a in ("--set", o)]
    assert cli.main(argv) == 0
    run = root / "runs" / "drawn"
    assert cli.main(["train", "--resume", str(run), "--set", "algo.total_env_steps=1200"]) == 0
    return root, run


def test_a_drawn_run_resumes_where_it_stopped(drawn_run):
    _, run = drawn_run
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["counters"]["env_steps"] == 1200
    assert summary["replay"]["recovered"] >= 1  # the first session's episodes came back from the log


def test_the_saved_task_sets_hold_the_sample_split_drawn_once(drawn_run):
    _, run = drawn_run
    saved = yaml.safe_load((run / "tasks.yaml").read_text())
    assert saved["splits"]["train"] == TASKS["splits"]["train"]
    held_out = saved["splits"]["held_out"]["tasks"]
    assert len(held_out) == 3 and all(2.0 <= t["mass"][0] <= 4.0 for t in held_out)
    assert saved["drawn"]["held_out"] == TASKS["splits"]["held_out"]


def summary_episodes(run) -> int:
    """Episodes the first session acknowledged: the checkpoint the resume started from holds them."""
    first = sorted((run / "checkpoints").glob("ckpt-*"))[0]
    return json.loads((first / "counters.json").read_text())["replay_position"]


def test_the_replay_keeps_every_episodes_drawn_values(drawn_run):
    _, run = drawn_run
    contexts = [traj.context for _, traj in TrajectoryLog(run / "replay").recover()]
    assert len(contexts) >= 8 and all(len(c) == 2 for c in contexts)
    mass = np.array([c[0] for c in contexts])
    # one session's episodes each drew their own (a resumed session's workers start again from algo.seed)
    first = mass[: summary_episodes(run)]
    assert mass.min() >= 0.5 and mass.max() <= 2.0 and len(np.unique(first)) == len(first) >= 4


def test_eval_and_report_read_a_drawn_run_like_any_other(drawn_run, tmp_path):
    root, run = drawn_run
    assert cli.main(["eval", str(run), "--episodes", "2", "--backend", "inprocess", "--no-progress"]) == 0
    (episodes,) = sorted((run / "eval").glob("*/episodes.parquet"))[-1:]
    rows = pd.read_parquet(episodes)
    train = rows[rows["split"] == "train"]
    assert set(train["task_id"]) == {0, 1, 2, 3}  # the four bins
    assert train["feature.mass"].nunique() == len(train)  # each episode drew its own context
    held = rows[rows["split"] == "held_out"]
    saved = yaml.safe_load((run / "tasks.yaml").read_text())["splits"]["held_out"]["tasks"]
    assert sorted(set(held["feature.mass"])) == sorted(t["mass"][0] for t in saved)
    assert cli.main(["report", str(run), "--out", str(tmp_path / "report"), "--no-embeddings"]) == 0
    assert "## Pendulum" in (tmp_path / "report" / "report.md").read_text()


def test_a_carl_context_set_is_a_task_file_a_run_accepts(tmp_path, monkeypatch, capsys):
    """A CARL-shaped file, ``{id: {feature: value}}`` as CARL's users keep their contexts, named by
    env.task_file: its one split, train, is what the run trains and evaluates on."""
    monkeypatch.chdir(tmp_path)
    carl = {0: {"mass": 1.0, "length": 1.0}, 1: {"mass": 2.0, "length": 0.5}, 7: {"mass": 0.5, "length": 1.5}}
    (tmp_path / "contexts.yaml").write_text(yaml.safe_dump(carl))
    argv = ["train", "--dry-run", "--set", "env.family=Pendulum", "--set", "env.task_file=contexts.yaml"]
    assert cli.main(argv + ["--set", "env.eval_splits=[train]"]) == 0
    assert "task_file:" in capsys.readouterr().out
    assert cli.main(argv) == 2  # the default eval splits: the file has no moderate split
    assert "env.eval_splits: 'moderate' is not a split of Pendulum: choose from train" in capsys.readouterr().err
