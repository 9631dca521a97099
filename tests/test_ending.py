"""What the commands print at their end, from the summaries real tiny runs return (in process, no Ray)."""

import json
import math

import pytest
from helpers import TINY_MODEL

from sami_ray import command_output
from sami_ray.config import load_config

TINY = [
    "algo.method=satesac",
    "algo.seed=3",
    "algo.learning_starts=200",
    "algo.train_every=100",
    "algo.gradient_steps=2",
    *TINY_MODEL,
    "encoder.context_dim=4",
    "runtime.envs_per_worker=2",
    "runtime.backend=inprocess",
    "eval.episodes=1",
    "log.progress=false",
]


def _run(root, name: str, extra: list[str]) -> dict:
    from sami_ray.runtime.local import run

    summary = run(load_config(None, TINY + extra + [f"log.root={root}", f"log.name={name}"]))
    assert summary["status"] == "completed"
    return summary


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory) -> dict:
    return _run(
        tmp_path_factory.mktemp("ending"),
        "pendulum",
        [
            "env.family=Pendulum",
            "env.eval_splits=[train,extreme]",
            "algo.total_env_steps=1200",
            "runtime.envs_per_worker=4",
        ],
    )


@pytest.fixture(scope="module")
def fetch(tmp_path_factory) -> dict:
    return _run(tmp_path_factory.mktemp("ending"), "fetch", ["env.family=Fetch", "algo.total_env_steps=400"])


def _value(lines: list[str], key: str) -> str:
    line = next(x for x in lines if x.strip().startswith(key + " "))
    return line.strip()[len(key) :].strip()


def _row(lines: list[str], split: str) -> str:
    return next(x for x in lines if x.split()[0] == split)


def test_numbers_are_rounded_for_reading():
    assert [command_output.sig(x) for x in (5871.17, 117.42, 57.058, 0.012345, 0.0, math.nan)] == [
        "5,870",
        "117",
        "57.1",
        "0.0123",
        "0",
        "-",
    ]
    assert [command_output.duration(s) for s in (4.24, 187.0, 7530.0)] == ["4.2 s", "3 min 07 s", "2 h 05 min"]
    assert command_output.count(1234567) == "1,234,567"


def test_key_values_align_the_values_and_continue_lines_under_them():
    lines = command_output.key_values([("a", "1"), ("longer key", ["x", "y"])])
    assert lines == ["  a           1", "  longer key  x", "              y"]


def test_a_completed_run_ends_with_a_short_summary(pendulum):
    text = command_output.train_ending(pendulum)
    lines = text.splitlines()
    run, c = pendulum["run_dir"], pendulum["counters"]
    assert lines[0] == "sami-ray train: completed" and len(lines) < 25
    assert _value(lines, "run directory") == run and _value(lines, "checkpoint") == pendulum["checkpoint"]
    assert _value(lines, "env steps") == "1,200" and _value(lines, "updates") == f"{c['updates']:,}"
    assert _value(lines, "wall time").endswith(" s") and pendulum["wall_s"] > 0
    assert command_output.sig(pendulum["steady"]["env_steps_per_s"]) + " env steps/s" in _value(lines, "steady rates")
    for split, r in pendulum["eval"].items():  # return to 1 decimal, std over tasks
        row = _row(lines, split)
        assert f"{r['mean']:.1f} ± {r['task_std']:.1f}" in row and f" {r['tasks']} " in row
    assert "return (mean ± std over tasks)" in text
    for command in (
        f"tensorboard --logdir {run}/tb --host 127.0.0.1",
        f"sami-ray eval {run}",
        f"sami-ray report {run} --out report/",
    ):
        assert command in text
    assert "e+" not in text and "0000000000" not in text.replace(pendulum["checkpoint"], "")  # no long floats


def test_a_fetch_run_shows_the_success_rate(fetch):
    text = command_output.train_ending(fetch)
    assert "success rate (mean ± std over tasks)" in text
    for split, r in fetch["eval"].items():
        assert f"{r['success_rate']:.2f} ± {r['success_task_std']:.2f}" in _row(text.splitlines(), split)


def test_a_stopped_run_says_so_and_where_its_checkpoint_is(pendulum):
    stopped = {**pendulum, "status": "stopped: 3 consecutive updates were NaN/Inf", "eval": None}
    lines = command_output.train_ending(stopped).splitlines()
    assert lines[0] == "sami-ray train: stopped: 3 consecutive updates were NaN/Inf"
    assert _value(lines, "checkpoint") == pendulum["checkpoint"]
    assert f"sami-ray train --resume {pendulum['run_dir']}" in lines[-2]
    assert not any("zero-shot" in x for x in lines)
    failed = command_output.train_ending({**pendulum, "status": "failed: OSError: disk full", "checkpoint": None})
    assert "none written at the end" in failed


def test_the_eval_ending_gives_the_table_and_where_it_was_written(pendulum):
    ckpt = pendulum["checkpoint"]
    eval_dir = ckpt.replace("/checkpoints/", "/eval/")
    text = command_output.eval_ending(
        [{"run_dir": pendulum["run_dir"], "checkpoint": ckpt, "eval_dir": eval_dir, "per_split": pendulum["eval"]}]
    )
    assert text.splitlines()[0] == f"sami-ray eval: {pendulum['run_dir']}  ckpt-000000001200"
    assert f"{eval_dir}/ (per_split.json, episodes.parquet)" in text
    assert f"sami-ray report {pendulum['run_dir']} --out report/" in text
    assert f"{pendulum['eval']['extreme']['mean']:.1f} ±" in text


def test_the_json_is_the_whole_summary(pendulum):
    assert json.loads(command_output.json_text(pendulum)) == json.loads(json.dumps(pendulum, default=str))


def test_the_reproduction_ending_names_claim_runs_verdict_and_report(tmp_path):
    verdict = {
        "claim": "small-k",
        "budget": "smoke",
        "verdict": "partly",
        "why": "SaTESAC is ahead",
        "runs": 3,
        "of": 4,
    }
    text = command_output.reproduce_ending(verdict, tmp_path / "report.md")
    assert "small-k (smoke budget)" in text and "3 of 4 evaluated" in text and "partly: SaTESAC is ahead" in text
    assert str(tmp_path / "report.md") in text
    assert "no run was evaluated" in command_output.reproduce_ending(None, tmp_path / "report.md")
