"""Run directories and checkpoints on real files, without Ray: one process per run directory, unique
names, a resume that cannot load its weights refused up front, crashes that never leave no checkpoint."""

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sami_ray import checkpoint as ck
from sami_ray import cli
from sami_ray.config import ConfigError, load_config, to_yaml
from sami_ray.preflight import check_runnable
from sami_ray.rundir import RunDir, default_name, is_completed, read_summary

SMALL = ["env.family=Pendulum", "algo.method=tesac", "sac.hidden=[16,16]", "encoder.hidden=8", "env.eval_splits=[]"]


def _cfg(tmp_path, *extra):
    return load_config(None, SMALL + [f"log.root={tmp_path}", "log.name=r", *extra])


def _learner_state(cfg) -> dict:
    from sami_ray.preflight import _fresh_learner_state, _probe

    return _fresh_learner_state(cfg, _probe(cfg))


def _run_with_checkpoints(tmp_path, steps=(100, 200), keep=3) -> Path:
    cfg = _cfg(tmp_path)
    run = RunDir.create(cfg)
    state = _learner_state(cfg)
    for s in steps:
        ck.save_checkpoint(run.path, s, state, {"env_steps": s}, to_yaml(cfg), keep)
    run.close()
    return run.path


def test_resume_with_other_network_shapes_is_refused_before_anything_starts(tmp_path, capsys):
    path = _run_with_checkpoints(tmp_path)
    assert cli.main(["train", "--resume", str(path), "--dry-run"]) == 0
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(path), "--set", "sac.hidden=[8]", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sac.hidden: [16, 16] -> [8]" in err[0] and "ckpt-000000000200" in err[0]
    with pytest.raises(ConfigError, match="encoder.hidden: 8 -> 4"):
        check_runnable(load_config(path / "config.yaml", ["encoder.hidden=4"]), resume=path)


@pytest.mark.parametrize(
    "change, named",
    [
        ("algo.method=satesac", "algo.method: 'tesac' -> 'satesac'"),
        ("env.family=HalfCheetah", "env.family: 'Pendulum' -> 'HalfCheetah'"),
    ],
)
def test_resume_as_another_method_or_family_is_refused(tmp_path, capsys, change, named):
    path = _run_with_checkpoints(tmp_path)
    if change.startswith("algo."):  # TESAC and SaTESAC build the same networks: shapes alone would allow it
        assert _learner_state_shapes(load_config(path / "config.yaml")) == _learner_state_shapes(
            load_config(path / "config.yaml", [change])
        )
    assert cli.main(["train", "--resume", str(path), "--set", change, "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0] and "start a new run" in err[0]


def _learner_state_shapes(cfg) -> dict:
    from sami_ray.checkpoint import network_shapes

    return network_shapes(_learner_state(cfg))


@pytest.mark.parametrize("damage", ["empty", "corrupt"])
def test_unreadable_newest_checkpoint_falls_back_to_the_older_one_with_a_warning(tmp_path, damage, caplog):
    path = _run_with_checkpoints(tmp_path)
    newest = ck.list_checkpoints(path)[-1] / "learner.pt"
    newest.write_bytes(b"" if damage == "empty" else newest.read_bytes()[:1000])
    with caplog.at_level(logging.WARNING, logger="sami_ray"):
        assert ck.load_checkpoint(path)[1] == {"env_steps": 100}
        check_runnable(load_config(path / "config.yaml"), resume=path)  # as `train --resume` does first
        run = RunDir.resume(path)
    run.close()
    assert "ckpt-000000000200" in caplog.text and "unreadable" in caplog.text
    assert [p.name for p in ck.list_checkpoints(path)] == ["ckpt-000000000100"]  # every reader agrees
    assert (path / "checkpoints" / "unreadable-ckpt-000000000200").is_dir()  # kept for inspection


def test_resume_with_no_readable_checkpoint_is_refused_and_renames_nothing(tmp_path, capsys):
    path = _run_with_checkpoints(tmp_path, steps=(100,))
    (ck.list_checkpoints(path)[0] / "learner.pt").write_bytes(b"")
    assert cli.main(["train", "--resume", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no readable checkpoint to resume from (1 unreadable)" in err[0]
    assert [p.name for p in ck.list_checkpoints(path)] == ["ckpt-000000000100"]


def test_resume_of_a_checkpoint_directory_is_refused_and_names_the_run(tmp_path, capsys):
    path = _run_with_checkpoints(tmp_path)
    ckpt = ck.list_checkpoints(path)[-1]
    before = sorted(p.name for p in ckpt.iterdir())
    assert cli.main(["train", "--resume", str(ckpt)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--resume {path} " in err[0]
    assert sorted(p.name for p in ckpt.iterdir()) == before


def test_train_and_resume_run_the_checks_before_a_run_once(tmp_path, monkeypatch, capsys):
    """The command that starts a run checks it, once; the run directory below does not check again."""
    from sami_ray import preflight

    checked, real = [], preflight._check_splits  # the first of check_runnable's checks, whoever calls it
    monkeypatch.setattr(preflight, "_check_splits", lambda cfg: (checked.append(cfg.log.name), real(cfg))[1])
    run = SMALL + [
        f"log.root={tmp_path}",
        "log.name=r",
        "runtime.backend=inprocess",
        "log.progress=false",
        "eval.episodes=0",
        "algo.total_env_steps=200",
        "algo.learning_starts=200",
    ]
    assert cli.main(["train", *[a for item in run for a in ("--set", item)]]) == 0, capsys.readouterr().err
    assert checked == ["r"]
    assert cli.main(["train", "--resume", str(tmp_path / "r"), "--set", "algo.total_env_steps=400"]) == 0
    assert checked == ["r", "r"]
    assert ck.load_checkpoint(tmp_path / "r")[1]["env_steps"] == 400  # the resume did run


def test_a_second_process_on_a_running_directory_is_refused(tmp_path):
    run = RunDir.resume(_run_with_checkpoints(tmp_path))
    try:
        out = subprocess.run(
            [sys.executable, "-m", "sami_ray.cli", "train", "--resume", str(run.path)],
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert out.returncode == 2, out.stderr
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and f"in use by another run (pid {os.getpid()})" in lines[0], out.stderr
        with pytest.raises(ConfigError, match="in use by another run"):
            RunDir.resume(run.path)
    finally:
        run.close()
    RunDir.resume(run.path).close()  # free again once the first run let go


def test_a_new_run_never_reuses_a_directory_with_a_run_in_it(tmp_path):
    (tmp_path / "r" / "replay").mkdir(parents=True)  # a crashed run's log, no checkpoint yet
    (tmp_path / "r" / "replay" / "log-000000.arrow").write_bytes(b"\0" * 64)
    with pytest.raises(ConfigError, match="already holds a run; resume it with --resume"):
        RunDir.create(_cfg(tmp_path))
    assert (
        cli.main(
            [
                "train",
                "--dry-run",
                "--set",
                f"log.root={tmp_path}",
                "--set",
                "log.name=r",
                "--set",
                "env.family=Pendulum",
            ]
        )
        == 2
    )  # --dry-run says so too
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["replay"]


def test_empty_directories_made_beforehand_are_no_run(tmp_path):
    """``<run>/replay`` linked beforehand to an empty directory on another disk holds no run's files."""
    empty, used = tmp_path / "empty-disk", tmp_path / "used-disk"
    for disk, name in ((empty, "r"), (used, "r2")):
        disk.mkdir()
        (tmp_path / name).mkdir()
        (tmp_path / name / "replay").symlink_to(disk)
    (used / "log-000000.arrow").write_bytes(b"\0" * 64)  # a file behind the link: a run's log
    RunDir.create(_cfg(tmp_path)).close()
    with pytest.raises(ConfigError, match="already holds a run"):
        RunDir.create(_cfg(tmp_path, "log.name=r2"))


def test_a_run_is_completed_only_once_its_summary_says_so(tmp_path):
    run = RunDir.create(_cfg(tmp_path))
    assert read_summary(run.path) is None and not is_completed(run.path)  # running: no summary yet
    run.write_summary({"status": "stopped", "counters": {"env_steps": 100}})
    assert read_summary(run.path)["counters"] == {"env_steps": 100} and not is_completed(run.path)
    run.write_summary({"status": "completed"})
    assert is_completed(run.path)
    assert sorted(p.name for p in run.path.iterdir() if "summary" in p.name) == ["summary.json"]  # no temp left
    run.close()


def test_default_names_are_unique_within_one_second(tmp_path):
    cfg = load_config(None, SMALL + [f"log.root={tmp_path}"])
    assert len({default_name(cfg) for _ in range(200)}) == 200
    runs = [RunDir.create(cfg) for _ in range(3)]
    assert len({r.path for r in runs}) == 3
    for r in runs:
        r.close()


def test_keep_one_never_leaves_no_checkpoint_when_the_new_one_fails(tmp_path, monkeypatch):
    path = _run_with_checkpoints(tmp_path, steps=(100,), keep=1)
    cfg, state = _cfg(tmp_path), _learner_state(_cfg(tmp_path))
    real_replace = os.replace

    def crash_on_rename_into_place(src, dst):
        if Path(src).name.startswith(ck.TMP_PREFIX):
            raise OSError(28, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(ck.os, "replace", crash_on_rename_into_place)
    for step in (200, 100):  # a new step, and the same step saved again (moved aside first)
        with pytest.raises(OSError):
            ck.save_checkpoint(path, step, state, {"env_steps": step}, to_yaml(cfg), keep=1)
    monkeypatch.setattr(ck.os, "replace", real_replace)
    (path / "checkpoints" / ".tmp-leftover").mkdir()
    RunDir.resume(path).close()  # restores the moved-aside one, removes tmp leftovers
    assert [p.name for p in (path / "checkpoints").iterdir()] == ["ckpt-000000000100"]
    assert ck.load_checkpoint(path)[1] == {"env_steps": 100}


def test_the_directory_is_fsynced_after_the_rename_and_before_old_ones_go(tmp_path, monkeypatch):
    path = _run_with_checkpoints(tmp_path, steps=(100,), keep=1)
    cfg = _cfg(tmp_path)
    events = []
    real_replace, real_fsync_dir, real_rmtree = os.replace, ck._fsync_dir, ck.shutil.rmtree
    monkeypatch.setattr(ck.os, "replace", lambda s, d: (events.append(("rename", Path(d).name)), real_replace(s, d)))
    monkeypatch.setattr(ck, "_fsync_dir", lambda p: (events.append(("fsync", Path(p).name)), real_fsync_dir(p)))
    monkeypatch.setattr(
        ck.shutil, "rmtree", lambda p, **kw: (events.append(("delete", Path(p).name)), real_rmtree(p, **kw))
    )
    state = _learner_state(cfg)
    ck.save_checkpoint(path, 200, state, {"env_steps": 200}, to_yaml(cfg), keep=1)
    renamed = events.index(("rename", "ckpt-000000000200"))
    assert events[renamed + 1] == ("fsync", "checkpoints")
    assert events.index(("delete", "ckpt-000000000100")) > renamed + 1
    meta = json.loads((path / "checkpoints" / "ckpt-000000000200" / "metadata.json").read_text())
    assert meta["shapes"] == ck.network_shapes(state) and meta["shapes"]["encoder"]  # recorded shapes
