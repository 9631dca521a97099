"""The end-of-sweep table: mean ± sample std over the finished trials' seeds, per method x family."""
from pathlib import Path

import pandas as pd

from sami_ray.runtime.index import summary_table


def test_the_summary_table_gives_mean_and_sample_std_of_finished_trials():
    frame = pd.DataFrame({
        "method": ["tesac", "tesac", "tesac", "satesac"], "family": ["Hopper"] * 4,
        "status": ["TERMINATED", "TERMINATED", "ERROR", "TERMINATED"],
        "eval_train": [100.0, 200.0, 9999.0, 50.0]})
    rows = {line.split()[0]: line for line in summary_table(frame).splitlines()[1:]}
    assert "150.0 ±   70.7" in rows["tesac"] and "2/3" in rows["tesac"]  # sample std of 100, 200; the error left out
    assert "50.0 ±      -" in rows["satesac"]  # one seed: no std


def test_the_sweep_ends_with_the_table_the_outcomes_the_paths_and_the_next_commands(tmp_path, capsys):
    import io
    import json

    from sami_ray.config import read_yaml
    from sami_ray.runtime.index import print_ending, trial_row, write_index

    bases = {"": read_yaml(Path(__file__).resolve().parents[1] / "configs" / "quickstart.yaml")}
    done = {"status": "completed", "env_steps": 1200, "updates": 40, "time_total_s": 31.5,
            "eval/train/return_mean": -900.0, "eval/moderate/return_mean": -1000.0,
            "eval/extreme/return_mean": -1100.0}
    rows = [trial_row("a", {"algo.seed": 1}, "TERMINATED", {**done, "run_dir": str(tmp_path / "trials/a")}, bases),
            trial_row("b", {"algo.seed": 2}, "TERMINATED", {**done, "run_dir": str(tmp_path / "trials/b")}, bases),
            trial_row("c", {"algo.seed": 3}, "ERROR", {}, bases)]
    index = write_index(tmp_path, rows)
    print_ending(tmp_path)
    lines = [" ".join(x.split()) for x in capsys.readouterr().out.strip().splitlines()]
    assert lines[0].startswith("method family trials train moderate extreme") and "-900.0 ± 0.0" in lines[1]
    assert "trials 2 finished, 1 errored (of 3)" in lines and f"experiment {tmp_path}" in lines
    assert f"index {index}" in lines and f"next sami-ray report {tmp_path} --out report/" in lines
    out = io.StringIO()
    print_ending(tmp_path, json_out=out)
    assert capsys.readouterr().out == ""
    printed = json.loads(out.getvalue())  # strict JSON: the errored trial's missing scores are null
    assert [r["trial_id"] for r in printed] == ["a", "b", "c"] and printed[2]["eval_train"] is None
    assert printed[0]["run_dir"] == str(tmp_path / "trials/a") and printed[0]["env_steps"] == 1200
