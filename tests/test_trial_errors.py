"""A sweep whose trial raises: the index names the error and the file with its traceback, and the sweep's
ending prints both. A real Tune sweep of two tiny Pendulum trials; one fails the check it makes before its
run (its episodes are too long for its replay), which only the trial itself can make."""

import io
import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SMOKE = yaml.safe_load((ROOT / "configs" / "sweeps" / "smoke.yaml").read_text())
# 20,000-step episodes of 480,076 bytes each: 1 MiB holds fewer than 2 per task; 200-step ones fit
TOO_LONG = 20000
SET = {
    **SMOKE["set"],
    "algo.total_env_steps": 600,
    "env.eval_splits": ["extreme"],
    "runtime.envs_per_worker": 1,
    "runtime.backend": "inprocess",
    "replay.capacity_bytes": 1 << 20,
}


@pytest.mark.timeout(900)
def test_an_errored_trial_names_its_error_and_its_traceback_file(ray_session, tmp_path, capsys):
    from sami_ray.runtime.index import print_ending
    from sami_ray.runtime.sweep import sweep

    grid = tmp_path / "grid.yaml"
    grid.write_text(
        yaml.safe_dump(
            {
                "grid": {"env.max_episode_steps": [0, TOO_LONG]},
                "set": SET,
                "resources": SMOKE["resources"],
                "max_concurrent_trials": 2,
                "eval_episodes": 0,
            }
        )
    )
    code = sweep(ROOT / "configs" / "quickstart.yaml", grid, [f"log.root={tmp_path}"], "errs")
    out = capsys.readouterr().out
    assert code == 1, out[-3000:]  # a trial errored
    index = pd.read_parquet(tmp_path / "errs" / "index.parquet")
    bad = index[index["env.max_episode_steps"] == TOO_LONG].iloc[0]
    good = index[index["env.max_episode_steps"] == 0].iloc[0]
    assert bad["status"] == "ERROR" and good["status"] == "TERMINATED" and good["run_status"] == "completed"
    assert bad["error"].endswith(
        "holds fewer than 2 trajectories per task (480076 bytes each, 9 tasks): "
        f"raise it (one trajectory is up to {TOO_LONG} steps)"
    ), bad["error"]
    assert "ConfigError: replay.capacity_bytes=1048576" in bad["error"]
    error_file = Path(bad["error_file"])
    assert error_file.name == "error.txt" and error_file.parent.parent == tmp_path / "errs"
    text = error_file.read_text()  # the whole traceback, down to the check that raised
    assert bad["error"] in text and "in check_runnable" in text
    assert good["error"] == good["error_file"] == ""
    # the ending: the errored trial's id and error, then its file
    lines = [" ".join(x.split()) for x in out.splitlines()]
    at = lines.index(f"errors {bad['trial_id']}: {' '.join(bad['error'].split())}")
    assert lines[at + 1] == str(error_file) and "trials 1 finished, 1 errored (of 2)" in lines
    printed = io.StringIO()
    print_ending(tmp_path / "errs", json_out=printed)
    rows = {r["trial_id"]: r for r in json.loads(printed.getvalue())}
    assert (rows[bad["trial_id"]]["error"], rows[bad["trial_id"]]["error_file"]) == (bad["error"], str(error_file))
