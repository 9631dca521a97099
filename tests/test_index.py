"""The end-of-sweep table: mean ± sample std over the finished trials' seeds, per method x family."""

from pathlib import Path

import pandas as pd
import pytest

from sami_ray.runtime.index import summary_table


def test_the_summary_table_gives_mean_and_sample_std_of_finished_trials():
    frame = pd.DataFrame(
        {
            "method": ["tesac", "tesac", "tesac", "satesac"],
            "family": ["Hopper"] * 4,
            "status": ["TERMINATED", "TERMINATED", "ERROR", "TERMINATED"],
            "eval_train": [100.0, 200.0, 9999.0, 50.0],
        }
    )
    rows = {line.split()[0]: line for line in summary_table(frame).splitlines()[1:]}
    assert "150.0 ±   70.7" in rows["tesac"] and "2/3" in rows["tesac"]  # sample std of 100, 200; the error left out
    assert "50.0 ±      -" in rows["satesac"]  # one seed: no std


def test_the_sweep_ends_with_the_table_the_outcomes_the_paths_and_the_next_commands(tmp_path, capsys):
    import io
    import json

    from sami_ray.config import read_yaml
    from sami_ray.runtime.index import print_ending, trial_row, write_index

    bases = {"": read_yaml(Path(__file__).resolve().parents[1] / "configs" / "quickstart.yaml")}
    done = {
        "status": "completed",
        "env_steps": 1200,
        "updates": 40,
        "time_total_s": 31.5,
        "eval/train/return_mean": -900.0,
        "eval/moderate/return_mean": -1000.0,
        "eval/extreme/return_mean": -1100.0,
    }
    rows = [
        trial_row("a", {"algo.seed": 1}, "TERMINATED", {**done, "run_dir": str(tmp_path / "trials/a")}, bases),
        trial_row("b", {"algo.seed": 2}, "TERMINATED", {**done, "run_dir": str(tmp_path / "trials/b")}, bases),
        trial_row(
            "c",
            {"algo.seed": 3},
            "ERROR",
            {},
            bases,
            ("ValueError: boom", str(tmp_path / "train_trial_c" / "error.txt")),
        ),
    ]
    index = write_index(tmp_path, rows)
    print_ending(tmp_path)
    lines = [" ".join(x.split()) for x in capsys.readouterr().out.strip().splitlines()]
    assert lines[0].startswith("method family trials train moderate extreme") and "-900.0 ± 0.0" in lines[1]
    assert "trials 2 finished, 1 errored (of 3)" in lines and f"experiment {tmp_path}" in lines
    assert f"index {index}" in lines and f"next sami-ray report {tmp_path} --out report/" in lines
    errors = lines.index("errors c: ValueError: boom")  # the errored trial: its error, then its traceback's file
    assert lines[errors + 1] == str(tmp_path / "train_trial_c" / "error.txt")
    assert sum(x.startswith("errors") for x in lines) == 1
    out = io.StringIO()
    print_ending(tmp_path, json_out=out)
    assert capsys.readouterr().out == ""
    printed = json.loads(out.getvalue())  # strict JSON: the errored trial's missing scores are null
    assert [r["trial_id"] for r in printed] == ["a", "b", "c"] and printed[2]["eval_train"] is None
    assert printed[0]["run_dir"] == str(tmp_path / "trials/a") and printed[0]["env_steps"] == 1200
    assert (printed[2]["error"], printed[2]["error_file"]) == (
        "ValueError: boom",
        str(tmp_path / "train_trial_c" / "error.txt"),
    )
    assert printed[0]["error"] == printed[0]["error_file"] == ""


def _bases() -> dict:
    from sami_ray.config import read_yaml

    return {"": read_yaml(Path(__file__).resolve().parents[1] / "configs" / "quickstart.yaml")}


def test_a_run_that_failed_on_its_own_names_its_status_and_its_train_log(tmp_path):
    """Tune holds such a trial as finished; the run's last report (or, where it made none at the end, its
    summary.json) says failed or stopped, and its train.log holds what it logged."""
    import json

    from sami_ray.runtime.index import trial_row

    failed = {"status": "failed: OSError: [Errno 28] No space left on device", "run_dir": str(tmp_path / "a")}
    row = trial_row("a", {}, "TERMINATED", failed, _bases())
    assert (row["error"], row["error_file"]) == (failed["status"], str(tmp_path / "a" / "train.log"))
    quiet = tmp_path / "b"  # no final report: the final checkpoint could not be written
    quiet.mkdir()
    (quiet / "summary.json").write_text(json.dumps({"status": "stopped: 3 consecutive updates were NaN/Inf"}))
    row = trial_row("b", {}, "TERMINATED", {"run_dir": str(quiet), "status": ""}, _bases())
    assert (row["error"], row["error_file"]) == (
        "stopped: 3 consecutive updates were NaN/Inf",
        str(quiet / "train.log"),
    )
    again = trial_row("b", {}, "RUNNING", {"run_dir": str(quiet)}, _bases())  # resumed: its old summary is past
    assert again["error"] == again["error_file"] == ""
    for fine in ({"status": "completed", "run_dir": str(tmp_path / "c")}, {"status": "interrupted"}, {}):
        row = trial_row("c", {}, "TERMINATED", fine, _bases())
        assert row["error"] == row["error_file"] == ""


def test_the_last_line_of_an_error_file_is_its_exception(tmp_path):
    from sami_ray.runtime.index import last_line

    path = tmp_path / "error.txt"
    path.write_text(
        'Failure # 1 (occurred at 2026-12-24)\nray::ImplicitFunc.train()\n  File "x.py", line 3\nValueError: boom\n\n'
    )
    assert last_line(str(path)) == "ValueError: boom"
    assert last_line(str(tmp_path / "missing.txt")) == "" and last_line(None) == ""


@pytest.mark.parametrize(
    "outcome, why",
    [
        ((2, 2), "none in the index: every trial errored (2 of 2): see error.txt in each of Tune's trial directories"),
        ((0, 0), "none in the index: no trial started"),
        (None, "none in the index: no trial started"),
    ],
)
def test_an_index_without_rows_ends_with_why(tmp_path, capsys, outcome, why):
    import io
    import json

    from sami_ray.runtime.index import print_ending, write_index

    index = write_index(tmp_path, [])
    print_ending(tmp_path, outcome=outcome)
    lines = [" ".join(x.split()) for x in capsys.readouterr().out.strip().splitlines()]
    assert lines == [f"trials {why}", f"experiment {tmp_path}", f"index {index}"]
    out = io.StringIO()
    print_ending(tmp_path, json_out=out, outcome=outcome)
    assert json.loads(out.getvalue()) == []
    captured = capsys.readouterr()
    assert captured.out == "" and why in " ".join(captured.err.split())  # stdout: the JSON's alone


def test_a_sweep_that_wrote_no_index_says_so_once_tune_has_ended(tmp_path, capsys):
    from sami_ray.runtime.index import print_ending

    print_ending(tmp_path)  # Tune ended before it gave an outcome (an interrupt while it started)
    assert capsys.readouterr().out == ""
    print_ending(tmp_path, outcome=(0, 0))
    lines = [" ".join(x.split()) for x in capsys.readouterr().out.strip().splitlines()]
    assert lines == ["trials none in the index: no trial started", f"experiment {tmp_path}", "index none written"]


def test_a_callback_pickled_by_an_older_version_is_rebuilt_with_this_versions_fields(tmp_path):
    """Tune keeps the index callback pickled in the experiment (tuner.pkl) and a continuing command
    unpickles it; one pickled before the callback had its per-session sets must still run."""
    import copyreg
    import pickle
    from types import SimpleNamespace

    from sami_ray.config import read_yaml
    from sami_ray.runtime.index import INDEX_FILE, STOPPED, IndexCallback

    bases = {"": read_yaml(Path(__file__).resolve().parents[1] / "configs" / "quickstart.yaml")}
    older = {"directory": tmp_path, "bases": bases, "stored": "", "trials": []}

    class OlderPickle:  # what pickle wrote for an older version's callback: its class and its __dict__
        def __reduce__(self):
            return copyreg._reconstructor, (IndexCallback, object, None), older

    callback = pickle.loads(pickle.dumps(OlderPickle()))
    trial = SimpleNamespace(trial_id="t0", config={"algo.seed": 1}, status="RUNNING", last_result={})
    callback.on_trial_start(0, [trial], trial)
    trial.status = "TERMINATED"  # as Tune leaves a trial still running when the experiment stops
    callback.on_experiment_end([trial])
    assert pd.read_parquet(tmp_path / INDEX_FILE)["status"].tolist() == [STOPPED]

    again = pickle.loads(pickle.dumps(callback))  # this version's own pickle: the arguments, no session state
    assert (again.directory, again.stored, again.ran, again.ended, again.trials) == (tmp_path, "", set(), set(), [])


def test_the_index_is_written_where_no_trial_made_the_experiment_directory(tmp_path):
    """With log.storage, a sweep whose trials all ran on other nodes has no experiment directory on the
    driver's node until the index is written there."""
    from sami_ray.runtime.index import write_index

    index = write_index(tmp_path / "sweeps" / "smoke", [{"trial_id": "a", "status": "TERMINATED"}])
    assert pd.read_parquet(index)["trial_id"].tolist() == ["a"]
