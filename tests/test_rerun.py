"""A sweep's or search's setup: an error while Tune creates a trial is one line naming the trial, and a
rerun of an experiment runs exactly the grid it is given (never another one it restored)."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
QUICKSTART = ROOT / "configs" / "quickstart.yaml"
SMOKE = ROOT / "configs" / "sweeps" / "smoke.yaml"


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sami_ray.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def test_an_error_in_a_trials_resource_request_is_one_line_naming_the_trial(tmp_path):
    """Each search field's values are checked on their own before Ray starts; a combination of them that
    is invalid (a burn-in that is no multiple of the state stride) fails while Tune creates the trial."""
    search = tmp_path / "search.yaml"
    search.write_text(
        yaml.safe_dump({"space": {"replay.state_stride": {"choice": [12]}, "replay.burn_in": {"choice": [16]}}})
    )
    base = ["replay.burn_in=24", "replay.window=24", "replay.state_stride=8", f"log.root={tmp_path}/out"]
    done = _cli("tune", "--config", str(QUICKSTART), "--search", str(search), *[a for b in base for a in ("--set", b)])
    assert done.returncode == 2, done.stderr[-3000:]
    (line,) = done.stderr.strip().splitlines()[-1:]
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    assert line.startswith(f"sami-ray: error: {search}: trial replay."), line
    named, error = line.split(": trial ")[1].split(": ", 1)
    assert set(named.split(", ")) == {"replay.state_stride=12", "replay.burn_in=16"}, line
    assert error.startswith("replay.burn_in=16 must be a multiple of replay.state_stride=12"), line


def _index(root: Path) -> list[dict]:
    import pandas as pd

    return pd.read_parquet(root / "exp" / "index.parquet").to_dict("records")


@pytest.mark.timeout(600)
def test_a_rerun_runs_exactly_the_grid_it_is_given(tmp_path):
    """A first attempt that died while Tune created its first trial leaves Tune's state with no trial:
    the same name again runs the grid it is given (both seeds), not what was saved; a later command
    with another grid under that name is one line naming the experiment, exit 2, nothing changed."""
    root = tmp_path / "out"
    search = tmp_path / "search.yaml"
    search.write_text(
        yaml.safe_dump({"space": {"replay.state_stride": {"choice": [12]}, "replay.burn_in": {"choice": [16]}}})
    )
    died = _cli(
        "tune",
        "--config",
        str(QUICKSTART),
        "--search",
        str(search),
        "--name",
        "exp",
        "--set",
        f"log.root={root}",
        "--set",
        "replay.burn_in=24",
        "--set",
        "replay.window=24",
        "--set",
        "replay.state_stride=8",
    )
    assert died.returncode == 2 and (root / "exp" / "tuner.pkl").is_file(), died.stderr[-2000:]
    sweep = ["sweep", "--config", str(QUICKSTART), "--name", "exp", "--set", f"log.root={root}"]
    grid = tmp_path / "grid.yaml"
    smoke = yaml.safe_load(SMOKE.read_text())
    grid.write_text(yaml.safe_dump({**smoke, "eval_episodes": 0}))
    done = _cli(*sweep, "--grid", str(grid))
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    rows = _index(root)
    assert sorted(r["seed"] for r in rows) == [100, 101] and {r["status"] for r in rows} == {"TERMINATED"}, rows
    for run in rows:  # the trials' bundles (0.8 of 2 CPUs each) say what their actors hold: none is sized
        # from the CPUs left free, which two trials side by side leave under half a CPU
        assert "CPUs are free on the cluster" not in (Path(run["run_dir"]) / "train.log").read_text()
    before = {p: p.stat().st_mtime_ns for p in (root / "exp").rglob("*")}
    grid.write_text(yaml.safe_dump({**smoke, "eval_episodes": 0, "grid": {"algo.seed": [7]}}))
    other = _cli(*sweep, "--grid", str(grid))
    assert other.returncode == 2, other.stdout[-2000:] + other.stderr[-2000:]
    (line,) = other.stderr.strip().splitlines()
    assert line.startswith(f"sami-ray: error: experiment {root / 'exp'} cannot be continued"), line
    assert "another grid's" in line and "--name" in line, line
    assert {p: p.stat().st_mtime_ns for p in (root / "exp").rglob("*")} == before  # nothing changed


def test_only_the_recorded_grid_may_have_trials_that_tune_has_not_created_yet():
    """A restored state holding some of the grid's trials is the same experiment only where Tune saved its
    variant generator and the grid is the one recorded at the first start (the generator was made from
    it): a grid that grew since is another grid, though every restored trial is in it."""
    from sami_ray.runtime.continuation import _mismatch, experiment_record

    bases = {"": {"algo": {"total_env_steps": 600}, "log": {"root": "runs"}}}
    first = [{"algo.seed": s} for s in (100, 101, 102)]
    stored = experiment_record(bases, ["algo.seed"], first)
    created = [({"algo.seed": 100}, True), ({"algo.seed": 101}, True)]  # the third: not created yet
    assert _mismatch(stored, stored, created, generator_saved=True) == ""
    assert "another grid's (2 restored, 3 in the grid" in _mismatch(stored, stored, created, generator_saved=False)
    grown = experiment_record(bases, ["algo.seed"], [*first, {"algo.seed": 103}])
    assert "another grid's (2 restored, 4 in the grid" in _mismatch(grown, stored, created, generator_saved=True)
    assert "another grid's" in _mismatch(grown, None, created, generator_saved=True)  # nothing recorded
    assert "another config" in _mismatch(experiment_record({"": {}}, ["algo.seed"], first), stored, created, True)
