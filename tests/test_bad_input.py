"""Every bad input is one line on stderr naming the field, exit code 2, and no file written.

The table is generated from the config dataclasses themselves: every field gets values of the wrong
type, NaN, +-inf, out of its range, empty and huge, so a new field is covered the day it is added.
Cases run through ``sami_ray.cli.main`` in-process (fast; the run itself is replaced by a failing
stub, so a case that gets past validation fails loudly instead of training); a few run as real
``sami-ray train`` subprocesses.
"""

import dataclasses
import subprocess
import sys
import typing
from pathlib import Path

import pytest
import torch

from sami_ray import cli
from sami_ray.config import Config

# Fields whose empty value is meaningful (the default or documented): "" / [] are not bad there.
EMPTY_OK = {
    "runtime.address",
    "log.name",
    "log.storage",
    "env.eval_splits",
    "env.crash_workers",
    "runtime.learner_resources",
    "env.id",
    "env.features",
    "env.task_file",
}
# Values that pass the type and range checks but cannot run: found by preflight.check_runnable.
NOT_RUNNABLE = {
    "env.train_split": ["nope"],
    "env.eval_splits": ["[train, nope]", "['']"],
    "log.root": ["/dev/null", "/proc/no-such-dir/runs"],
    "log.name": ["../escape", "/abs/run", "a/../../b", "'" + "x" * 300 + "'"],
    "log.storage": ["shared/runs", "~/shared", "s3:/bucket"],
    "runtime.address": ["'not an address'", "http://host:1"],
    "replay.capacity_bytes": ["1048576"],  # under two HalfCheetah trajectories per task
    "env.task_file": ["/no/such/tasks.yaml"],
}
if not torch.cuda.is_available():
    NOT_RUNNABLE["runtime.device"] = ["cuda"]
HUGE_INT, HUGE_FLOAT = str(10**30), "1.0e+300"
BASE = ["env.family=Pendulum"]  # the cheapest env to probe; a case on env.family overrides it


def _fields():
    for sec in dataclasses.fields(Config):
        cls = typing.get_type_hints(Config)[sec.name]
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            yield f"{sec.name}.{f.name}", hints[f.name], dict(f.metadata)


def _numeric_cases(tp, meta: dict) -> list[str]:
    cases = [".nan", ".inf", "-.inf", "abc", "''", "true", HUGE_INT if tp is int else HUGE_FLOAT]
    if tp is int:
        cases.append("1.5")
    low, high = meta.get("low"), meta.get("high")
    if low is not None:
        cases.append(str(low if meta.get("low_open") else low - 1))
    if high is not None:
        cases.append(str(high * 2 + 1))
    return cases


def _cases(name: str, tp, meta: dict) -> list[str]:
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        cases = ["abc", "5", "[.nan]", "[[1]]", f"[{HUGE_INT}]" if item is int else "['" + "x" * 5000 + "']"]
        if item is int:
            cases += ["[.inf]", "[-1]"]
        return cases + ([] if name in EMPTY_OK else ["[]"])
    if tp is bool:
        return ["maybe", "2", ".nan", "''", "[true]"]
    if tp is str:
        cases = ["3", ".nan", "[a]", "'" + "x" * 5000 + "'"] + ([] if name in EMPTY_OK else ["''"])
        if meta.get("choices"):
            cases.append("no_such_choice")
        return cases
    return _numeric_cases(tp, meta)


CASES = [(name, value) for name, tp, meta in _fields() for value in _cases(name, tp, meta)]
CASES += [(name, value) for name, values in NOT_RUNNABLE.items() for value in values]


def _argv(name: str, value: str, root: Path) -> list[str]:
    overrides = list(BASE)
    if name == "replay.capacity_bytes":
        overrides = ["env.family=HalfCheetah"]
    if name != "log.root":
        overrides.append(f"log.root={root}")
    argv = ["train"]
    for item in overrides + [f"{name}={value}"]:
        argv += ["--set", item]
    return argv


@pytest.fixture
def no_training(monkeypatch):
    def refuse(*_args, **_kwargs):
        raise AssertionError("validation let a bad value through to the run")

    monkeypatch.setattr(cli, "_start_run", refuse)


def test_the_table_covers_every_field_with_every_kind_of_bad_value():
    names = {name for name, _, _ in _fields()}
    assert names == {name for name, _ in CASES}
    assert len(names) >= 50 and len(CASES) >= 8 * len(names) // 2


@pytest.mark.parametrize("dry_run", [False, True], ids=["train", "dry-run"])
@pytest.mark.parametrize("name, value", CASES, ids=[f"{n}={v[:20]}" for n, v in CASES])
def test_bad_value_is_one_line_exit_2_naming_the_field_and_writes_nothing(
    name, value, dry_run, tmp_path, monkeypatch, capsys, no_training
):
    monkeypatch.chdir(tmp_path)
    argv = _argv(name, value, tmp_path / "runs") + (["--dry-run"] if dry_run else [])
    code = cli.main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, (argv, captured.err)
    assert len(lines) == 1 and lines[0].startswith("sami-ray: error: "), captured.err
    assert name.split(".")[1] in lines[0] and len(lines[0]) < 400, lines[0]
    assert list(tmp_path.iterdir()) == [], "a bad value wrote files"


ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "override", ["algo.seed=[1", "contrast.negative_ratio=.nan", "log.name=../out", "env.eval_splits=[train, nope]"]
)
def test_real_command_line_refuses_before_ray_starts(override, tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "sami_ray.cli",
            "train",
            "--set",
            "env.family=Pendulum",
            "--set",
            f"log.root={tmp_path}/runs",
            "--set",
            override,
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and override.split("=")[0] in lines[0], out.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_family_whose_extra_is_missing_names_the_extra(tmp_path, monkeypatch, capsys, no_training):
    """Without the panda extra, PandaPushOrPick is not registered; naming it says which extra to install
    (here the extra's absence is made by dropping the family, installed or not)."""
    from sami_ray.tasks import families

    monkeypatch.delitem(families.FAMILIES, "PandaPushOrPick", raising=False)
    monkeypatch.chdir(tmp_path)
    code = cli.main(["train", "--set", "env.family=PandaPushOrPick", "--set", f"log.root={tmp_path}/runs"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert "env.family=PandaPushOrPick needs the panda extra" in lines[0] and ".[panda]" in lines[0], lines[0]
    with pytest.raises(families.TaskError, match="needs the panda extra"):
        families.get_family("PandaPushOrPick")
    assert list(tmp_path.iterdir()) == []
