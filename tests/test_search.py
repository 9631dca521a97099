"""`sami-ray tune`: a 2-sample ASHA search and a 2-member PBT search with tiny budgets complete; PBT's
exploit step makes a trial adopt another trial's checkpoint."""

import json
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
TINY = yaml.safe_load((ROOT / "configs" / "sweeps" / "smoke.yaml").read_text())
# one episode per 200-step chunk: a training return at every checkpoint; each trial in its own process
# (the schedulers act on trials: their nested actors are the sweep tests' subject)
SET = {
    **TINY["set"],
    "algo.total_env_steps": 600,
    "env.eval_splits": ["extreme"],
    "runtime.envs_per_worker": 1,
    "runtime.backend": "inprocess",
}


def _search(tmp_path: Path, scheduler: dict, space: dict) -> pd.DataFrame:
    from sami_ray.runtime.sweep import search

    path = tmp_path / "search.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "space": space,
                "metric": "return_recent",
                "mode": "max",
                "num_samples": 2,
                "scheduler": scheduler,
                "set": SET,
                "resources": TINY["resources"],
            }
        )
    )
    assert search(ROOT / "configs" / "quickstart.yaml", path, [f"log.root={tmp_path}"], "s") == 0
    return pd.read_parquet(tmp_path / "s" / "index.parquet")


@pytest.mark.timeout(900)
def test_an_asha_search_completes(ray_session, tmp_path, caplog):
    index = _search(
        tmp_path,
        {"type": "asha", "max_t": 5, "grace_period": 1, "reduction_factor": 2},
        {"contrast.temperature": {"loguniform": [0.05, 0.5]}, "contrast.k": {"choice": [4, 6]}},
    )
    assert list(index["status"]) == ["TERMINATED"] * 2
    assert index["contrast.temperature"].between(0.05, 0.5).all() and set(index["contrast.k"]) <= {4, 6}
    # ASHA may stop the weaker trial at its first rung; the other one runs to the end and is evaluated
    finished = index[index["run_status"] == "completed"]
    assert len(finished) >= 1 and finished["env_steps"].eq(600).all() and finished["eval_extreme"].notna().all()
    # no warning about result files that the sweep does not write (each run keeps its own logs)
    assert not [r for r in caplog.records if r.getMessage().startswith("Failed to fetch metrics")]


@pytest.mark.timeout(900)
def test_pbt_exploit_loads_another_trials_checkpoint(ray_session, tmp_path):
    mutations = {"contrast.weight_coef": {"loguniform": [0.01, 1.0]}}
    index = _search(
        tmp_path,
        {"type": "pbt", "perturbation_interval": 2, "mutations": mutations},
        {"contrast.weight_coef": {"loguniform": [0.01, 1.0]}},
    )
    assert list(index["status"]) == ["TERMINATED"] * 2
    exploits = [
        json.loads(line)
        for d in index["run_dir"]
        if (Path(d) / "exploits.jsonl").is_file()
        for line in (Path(d) / "exploits.jsonl").read_text().splitlines()
    ]
    assert exploits, "no trial adopted another trial's checkpoint"
    by_id = dict(zip(index["trial_id"], index["run_dir"]))
    for step in exploits:
        assert step["from_run_dir"] == by_id[step["from_trial"]]  # the donor is the other trial
    adopter = next(Path(d) for d in index["run_dir"] if (Path(d) / "exploits.jsonl").is_file())
    summary = json.loads((adopter / "summary.json").read_text())
    assert summary["status"] == "completed"
    # it kept its own replay: the log it wrote before its first exploit is still there, and its replay
    # reloaded from its own directory what it holds
    from sami_ray.replay.replay_files import TrajectoryLog

    first_exploit = json.loads((adopter / "exploits.jsonl").read_text().splitlines()[0])["time"]
    assert (adopter / "replay" / "log-000000.arrow").stat().st_mtime < first_exploit
    logged = sum(1 for _ in TrajectoryLog(adopter / "replay").recover())
    assert 0 < summary["replay"]["recovered"] <= summary["replay"]["inserted_total"] <= logged
    saved = yaml.safe_load((adopter / "config.yaml").read_text())
    row = index[index["run_dir"] == str(adopter)].iloc[0]
    assert saved["contrast"]["weight_coef"] == pytest.approx(row["contrast.weight_coef"])  # its own value


def test_the_optuna_searcher_is_optional(tmp_path, monkeypatch):
    from sami_ray.config import ConfigError
    from sami_ray.runtime import sweep
    from sami_ray.runtime.experiment import read_search_file

    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"space": {"contrast.k": {"choice": [4, 8]}}, "searcher": "optuna"}))
    exp = read_search_file(path)
    try:
        import optuna  # noqa: F401  (`.[dev]` installs it, as `.[tune]` does)
    except ImportError:
        pass
    else:
        assert type(sweep._searcher(exp)).__name__ == "OptunaSearch"
    monkeypatch.setitem(sys.modules, "optuna", None)  # as without the extra
    with pytest.raises(ConfigError, match=r"pip install '\.\[tune\]'"):
        sweep._searcher(exp)
