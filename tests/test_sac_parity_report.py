"""The SAC parity benchmark's table: its statistics and its target, on given scores (the runs themselves
are the benchmark's, in results/bench/)."""

from sami_ray.config import load_config
from tools.bench.bench_sac_parity import plan, run_key, sami_overrides, summarise, write_markdown


def _rows(system, scores, bound=None):
    lag = {"mean": 1.0, "max": 3, "steps": 10} if bound is not None else None
    return [
        {"system": system, "seed": s, "bound": bound, "score": v, "wall_s": 60.0, "policy_lag": lag}
        for s, v in enumerate(scores)
    ]


def test_the_table_compares_each_system_with_sb3_and_checks_the_target(tmp_path):
    rows = _rows("sb3 2.9.2", [4232, 4472, 4300]) + _rows("sami-ray", [4709, 779, 3345], 0)
    rows += _rows("sami-ray lag<=16", [4400, 4350, 4500], 16)
    table = {t["system"]: t for t in summarise(rows)}
    assert table["sb3 2.9.2"]["welch_p_vs_sb3"] is None and table["sami-ray"]["worst"] == 779
    assert 0.05 < table["sami-ray"]["welch_p_vs_sb3"] < 1 and table["sami-ray lag<=16"]["max_policy_lag"] == 3
    write_markdown(tmp_path / "parity.md", rows, 100_000)
    text = (tmp_path / "parity.md").read_text()
    assert "| sami-ray | 3 |" in text and "missed: a seed below 2167" in text  # 779 < 4335 / 2
    assert "| sami-ray lag<=16 | 3 |" in text and "| met |" in text


def test_the_runs_interleave_by_seed_and_the_config_is_valid():
    assert plan([0, 1], [0, 16]) == [("sb3", 0, None), ("sami", 0, 0), ("sami", 0, 16)] + [
        ("sb3", 1, None),
        ("sami", 1, 0),
        ("sami", 1, 16),
    ]
    cfg = load_config(None, sami_overrides(100_000, 3, 16, 10, "runs"))
    assert (cfg.algo.train_every, cfg.algo.gradient_steps, cfg.replay.batch_trajectories) == (1, 1, 256)
    assert cfg.runtime.max_policy_lag == 16 and cfg.replay.capacity_per_task * 1000 >= 100_000


def test_a_single_seed_shows_its_score_without_a_spread(tmp_path):
    rows = _rows("sb3 2.9.2", [4335]) + _rows("sami-ray", [1185], 0)
    write_markdown(tmp_path / "parity.md", rows, 100_000)
    text = (tmp_path / "parity.md").read_text()
    assert "| sami-ray | 1 | 1185 (one seed) |" in text and "nan" not in text


def test_sb3_with_whole_episode_replay_is_compared_with_plain_sb3_not_part_of_it(tmp_path):
    rows = _rows("sb3 2.9.2", [4232, 4472, 4300]) + _rows("sb3 2.9.2 whole-episode replay", [1200, 4400, 1300])
    table = {t["system"]: t for t in summarise(rows)}
    assert abs(table["sb3 2.9.2"]["mean"] - 4334.7) < 0.1  # the baseline is plain SB3's three seeds alone
    assert table["sb3 2.9.2 whole-episode replay"]["welch_p_vs_sb3"] is not None
    write_markdown(tmp_path / "parity.md", rows, 100_000)
    assert "| sb3 2.9.2 whole-episode replay | 3 |" in (tmp_path / "parity.md").read_text()
    assert "missed: a seed below 2167" in (tmp_path / "parity.md").read_text()


def test_a_rerun_skips_each_finished_run_by_its_place_in_the_plan():
    assert plan([0], [16], whole_episodes=True) == [("sb3", 0, None), ("sb3-whole-episodes", 0, None), ("sami", 0, 16)]
    rows = _rows("sb3 2.9.2", [1]) + _rows("sb3 2.9.2 whole-episode replay", [1]) + _rows("sami-ray lag<=16", [1], 16)
    assert [run_key(r) for r in rows] == plan([0], [16], whole_episodes=True)
