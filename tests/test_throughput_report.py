"""tools/bench/throughput_report.py's merge: a re-measured row replaces its old one, and rows of another
machine never stay beside new ones (no ratio may be formed across machines); tools/bench/bench_throughput.py
refuses at start a peer that is not installed; a row with the policy lag bounded says what the bound costs
against the unbounded row beside it."""

import importlib.util

import pytest

from tools.bench.throughput_report import add_ratios, bound_lines, merge

HERE = {"cores": 2, "cpu": "AMD EPYC", "gpu": None}
THERE = {"cores": 2, "cpu": "Intel(R) Xeon(R) Processor @ 2.00GHz", "gpu": None}


def _row(system: str, rate: float, machine: dict, schedule: str = "utd1") -> dict:
    return {
        "system": system,
        "schedule": schedule,
        "env_steps_per_s": rate,
        "updates_per_s": rate,
        "machine": machine,
        "date": "2026-12-22",
    }


def test_a_remeasured_row_replaces_the_old_one_and_the_others_stay():
    old = [_row("sb3-sac", 25.0, HERE), _row("rllib-sac", 12.0, HERE)]
    merged = merge(old, [_row("sb3-sac", 30.0, HERE)])
    assert [(r["system"], r["env_steps_per_s"]) for r in merged] == [("rllib-sac", 12.0), ("sb3-sac", 30.0)]


def test_rows_of_another_machine_are_dropped():
    old = [_row("sb3-sac", 25.0, THERE), _row("rllib-sac", 12.0, THERE, "reference"), _row("bare-env", 9e3, HERE)]
    merged = merge(old, [_row("sami-ray-sac", 72.0, HERE)])
    assert [r["system"] for r in merged] == ["bare-env", "sami-ray-sac"]
    assert all(r["machine"]["cpu"] == "AMD EPYC" for r in merged)


def test_nothing_new_keeps_everything():
    old = [_row("sb3-sac", 25.0, THERE)]
    assert merge(old, []) == old


def test_the_benchmark_refuses_a_peer_that_is_not_installed(monkeypatch, capsys):
    # Importing the tool sets a torch allocator variable for the Ray workers it starts; this keeps it
    # out of the environment of the tests that run after this one.
    monkeypatch.setenv("THP_MEM_ALLOC_ENABLE", "0")
    from tools.bench import bench_throughput

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "stable_baselines3" else real(name, *a)
    )
    with pytest.raises(SystemExit) as stop:
        bench_throughput.parse_args([])
    assert stop.value.code == 2 and 'pip install -e ".[bench]"' in capsys.readouterr().err
    assert bench_throughput.parse_args(["--systems", "bare-env,rollout-worker"]).systems == [
        "bare-env",
        "rollout-worker",
    ]


def test_a_bounded_row_is_set_against_the_unbounded_one_of_its_schedule():
    bounded = {**_row("sami-ray-sac-bounded", 60.0, HERE), "max_policy_lag": 16}
    bounded["policy_lag"] = {"mean": 7.5, "max": 16, "steps": 2000}
    rows = [_row("sami-ray-sac", 80.0, HERE), _row("sami-ray-sac", 40.0, HERE, "reference"), bounded]
    add_ratios(rows)
    assert bounded["ratio_vs_unbounded"] == 0.75 and "ratio_vs_unbounded" not in rows[0]
    assert bound_lines(rows)[-1] == (
        "- sami-ray-sac-bounded, utd1 (runtime.max_policy_lag 16): 0.75 of the unbounded env steps/s; "
        "policy lag per env step mean 7.5, max 16 updates"
    )
    assert bound_lines(rows[:2]) == []
