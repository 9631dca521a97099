"""`sami-ray reproduce`: a claim's sweep, evaluation, report and verdict, resumable, committed as it goes."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from sami_ray.eval.collect import CURVES_FILE
from sami_ray.reproduce import children, claims, publish, running, verdicts
from sami_ray.reproduce.sitting import Reproduction

ROOT = Path(__file__).resolve().parents[1]


def _numbers(table: dict, welch: list[tuple], splits=("train", "moderate", "extreme"), std=5.0, n=5) -> dict:
    """A family's entry of results.json: method -> split -> mean (sample std, seeds), and Welch rows."""
    return {
        "splits": list(splits),
        "table": {
            m: {s: {"mean": v, "std": std, "n": n} for s, v in zip(splits, values)} for m, values in table.items()
        },
        "welch": [
            {"methods": list(methods), "split": split, "p": p, "detectable": 4 * std} for methods, split, p in welch
        ],
    }


PAIR = [("satesac", "tesac")]


def test_each_claim_evaluates_as_many_episodes_as_its_budget_states():
    medium = {claim: c.evaluation_episodes("medium") for claim, c in claims.CLAIMS.items()}
    # Hopper's 47 tasks of 2,000 steps take fewer episodes; the others the protocol's 100
    assert medium == {"generalisation": (100, 20), "small-k": (100, 20), "skills": (100, 20), "one-skill": (20, 10)}
    assert claims.CLAIMS["one-skill"].evaluation_episodes("small") == (10, 0)
    rep = Reproduction("one-skill", "medium", root=Path("runs"), out=Path("report"))
    assert publish.episodes_text(rep) == (
        "20 deterministic episodes per task at the final checkpoint, 10 at 100,000, 200,000 env steps"
    )


def test_a_verdict_read_from_strict_json_takes_null_for_a_missing_test():
    from sami_ray.eval import store

    numbers = _numbers(
        {"tesac": [100, 50, 20], "satesac": [110, 80, 60]},
        [(("satesac", "tesac"), "moderate", float("nan")), (("satesac", "tesac"), "extreme", 0.01)],
    )
    text = store.dumps(numbers)
    assert "NaN" not in text and '"p": null' in text
    word, why = verdicts.verdict_generalisation(store.loads(text), PAIR)
    assert word == "reproduced" and "moderate: +30.0 (p = nan)" in why


def test_generalisation_verdicts_follow_the_stated_rule():
    table = {"tesac": [100, 50, 20], "satesac": [110, 80, 60]}
    significant = [(("satesac", "tesac"), "moderate", 0.2), (("satesac", "tesac"), "extreme", 0.01)]
    word, why = verdicts.verdict_generalisation(_numbers(table, significant), PAIR)
    assert word == "reproduced" and "+40.0 (p = 0.010)" in why
    moderate_only = [(("satesac", "tesac"), "moderate", 0.01), (("satesac", "tesac"), "extreme", 0.3)]
    assert verdicts.verdict_generalisation(_numbers(table, moderate_only), PAIR)[0] == "partly"
    not_significant = [(("satesac", "tesac"), "moderate", 0.2), (("satesac", "tesac"), "extreme", 0.3)]
    assert verdicts.verdict_generalisation(_numbers(table, not_significant), PAIR)[0] == "not reproduced"
    behind = {"tesac": [100, 50, 20], "satesac": [110, 80, 10]}
    assert verdicts.verdict_generalisation(_numbers(behind, significant), PAIR)[0] == "not reproduced"
    assert verdicts.verdict_generalisation(_numbers(table, [], splits=("train",)), PAIR)[0] == "not run"


def test_one_skill_is_not_reproduced_by_a_significant_loss_only():
    rows = [(("satesac", "tesac"), s, 0.01) for s in ("train", "moderate", "extreme")]
    word, why = verdicts.verdict_one_skill(_numbers({"tesac": [10, 10, 10], "satesac": [12, 11, 10.5]}, rows), PAIR)
    # no loss seen: the reason says how large a loss the seeds could have shown
    assert word == "reproduced" and "extreme: +0.5 (p = 0.010, detectable 20.0)" in why
    word, why = verdicts.verdict_one_skill(_numbers({"tesac": [10, 10, 10], "satesac": [12, 11, 9]}, rows), PAIR)
    assert word == "not reproduced" and why == "SaTESAC vs TESAC on extreme: -1.0 (p = 0.010)"


def test_small_k_needs_sance_ahead_at_small_k_and_ccm_losing_more():
    welch = [(("satesac k=8", "ccm k=8"), s, 0.01) for s in ("train", "moderate", "extreme")]
    holds = {
        "ccm k=8": [50, 40, 30],
        "ccm k=64": [90, 80, 70],
        "satesac k=8": [95, 85, 75],
        "satesac k=64": [96, 86, 76],
    }
    word, why = verdicts.verdict_small_k(_numbers(holds, welch), [])
    assert word == "reproduced" and "ccm from K=64 to K=8 on train: -40.0" in why
    noisy = verdicts.verdict_small_k(_numbers(holds, welch, std=60.0, n=3), [])  # CCM's fall within noise
    assert noisy[0] == "partly"
    ccm_robust = dict(holds, **{"ccm k=64": [50, 40, 30]})  # CCM loses nothing: only one half holds
    assert verdicts.verdict_small_k(_numbers(ccm_robust, welch), [])[0] == "partly"
    neither = dict(ccm_robust, **{"satesac k=8": [40, 30, 20]})
    assert verdicts.verdict_small_k(_numbers(neither, welch), [])[0] == "not reproduced"
    one_k = {"ccm k=8": [1, 1, 1], "satesac k=8": [2, 2, 2]}
    assert verdicts.verdict_small_k(_numbers(one_k, welch), [])[0] == "not run"


def test_every_claim_has_a_sweep_file_per_budget_and_they_validate():
    from sami_ray.runtime.experiment import check_all, grid_combinations, read_sweep_file
    from sami_ray.runtime.sweep import load_bases

    for claim in claims.CLAIMS:
        for budget in ("small", "medium", "paper"):
            exp = read_sweep_file(claims.SWEEPS / f"{claim}-{budget}.yaml")
            cwd = os.getcwd()
            os.chdir(ROOT)  # base files are named relative to the checkout
            try:
                configs = check_all(load_bases(None, [], exp, None), exp, grid_combinations(exp))
            finally:
                os.chdir(cwd)
            assert {c.algo.seed for c in configs} <= {100, 101, 102, 103, 104}
            assert exp.eval_episodes == 0  # evaluated by `sami-ray eval` afterwards
            if budget == "small":
                assert max(c.algo.total_env_steps for c in configs) <= 100_000
            if budget == "medium":  # 5 seeds a cell, and the trend's checkpoints are kept
                steps = {c.algo.total_env_steps for c in configs}
                assert steps == {400_000} and {c.algo.seed for c in configs} == {100, 101, 102, 103, 104}
                assert all(
                    set(claims.TREND_STEPS["medium"])
                    <= set(range(c.log.checkpoint_every, 400_001, c.log.checkpoint_every))
                    and c.log.keep_checkpoints * c.log.checkpoint_every >= 400_000
                    for c in configs
                )
            assert {c.env.family for c in configs} >= {claims.CLAIMS[claim].family}


def test_the_kept_runs_are_not_ignored_by_git(tmp_path):
    """``--commit`` adds the output folder through git: the kept runs must match no rule of the
    project's .gitignore (checked in a repository of its own, which holds only that file)."""
    subprocess.run(["git", "init", "-q"], cwd=tmp_path, check=True)
    shutil.copy(ROOT / ".gitignore", tmp_path / ".gitignore")

    def ignored(path: str) -> bool:
        return subprocess.run(["git", "check-ignore", "-q", "--no-index", path], cwd=tmp_path).returncode == 0

    assert not ignored("results/reproduction/generalisation/medium/runs/run-s100/eval/ckpt-000000400000/per_split.json")
    assert ignored("runs/reproduction/generalisation-medium/trials/run-s100/config.yaml")  # the sweep's own


def test_git_commit_commits_the_output_folder_alone(tmp_path, monkeypatch):
    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    subprocess.run(git + ["commit", "-q", "--allow-empty", "-m", "start"], cwd=repo, check=True)
    (repo / "other.txt").write_text("work in progress")
    subprocess.run(["git", "add", "other.txt"], cwd=repo, check=True)
    out = repo / "results" / "claim"
    out.mkdir(parents=True)
    (out / "report.md").write_text("# report")
    for who in ("AUTHOR", "COMMITTER"):
        monkeypatch.setenv(f"GIT_{who}_NAME", "t")
        monkeypatch.setenv(f"GIT_{who}_EMAIL", "t@t")
    children.git_commit(out, "one finished run", repo=repo)
    files = subprocess.run(
        ["git", "show", "--name-only", "--format=%s", "HEAD"], cwd=repo, capture_output=True, text=True, check=True
    ).stdout.split()
    assert files[:3] == ["one", "finished", "run"] and files[3:] == ["results/claim/report.md"]
    staged = subprocess.run(
        ["git", "diff", "--cached", "--name-only"], cwd=repo, capture_output=True, text=True, check=True
    ).stdout.split()
    assert staged == ["other.txt"]  # the user's staged work is left as it was


def _stop_after_first_report(command: list[str], out: Path, cwd: Path) -> str:
    """Starts the command, and once a first run is in the report stops it as `kill` does (SIGTERM);
    returns its stderr after checking that it ended cleanly with every process it started."""
    import signal

    import psutil
    from helpers import wait_for

    with open(cwd / "stderr.txt", "w") as err:
        proc = subprocess.Popen(command, cwd=cwd, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
        wait_for(
            (out / "verdict.json").is_file,
            600,
            proc,
            "a first report (verdict.json)",
            poll=1,
            seen=lambda: (cwd / "stderr.txt").read_text()[-3000:],
        )
        started = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=180) == 130
    _, alive = psutil.wait_procs(started, timeout=60)
    assert alive == [], alive  # the sweep, its trials and any evaluation ended with it
    return (cwd / "stderr.txt").read_text()


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_a_smoke_reproduction_runs_end_to_end_and_resumes(tmp_path):
    """The whole pipeline on the small-k grid (two methods x two K, one seed, tiny runs): sweep, the
    evaluation of each finished run's final and trend checkpoints, the report grouped by K with the gap
    over training and its verdict. Stopped with SIGTERM after its first report, the same command again
    continues the experiment. On a machine without the run directories and with two runs' results kept
    in the output folder, it trains only the two others and evaluates nothing twice."""
    out, root = tmp_path / "out", tmp_path / "runs"
    command = [
        sys.executable,
        "-m",
        "sami_ray.cli",
        "reproduce",
        "--claim",
        "small-k",
        "--budget",
        "smoke",
        "--root",
        str(root),
        "--out",
        str(out),
    ]
    stderr = _stop_after_first_report(command, out, tmp_path)
    assert "reproduce: stopped" in stderr and "Traceback" not in stderr, stderr[-3000:]
    first = {p: p.stat().st_mtime_ns for p in root.glob("small-k-smoke/trials/*/eval/*/episodes.parquet")}
    assert first  # the run in the first report was evaluated
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=800)
    assert done.returncode == 0, done.stderr[-3000:]
    assert {p: p.stat().st_mtime_ns for p in first} == first  # not evaluated again after the stop
    assert "4 of 4 evaluated" in done.stdout  # its ending
    report = (out / "report.md").read_text()
    for variant in ("CCM (k=4)", "CCM (k=8)", "SaTESAC (k=4)", "SaTESAC (k=8)"):
        assert f"| {variant} (1 seed) |" in report
    assert "| SaTESAC (k=4) vs CCM (k=4) |" in report and "## Verdict: " in report
    verdict = json.loads((out / "verdict.json").read_text())
    assert verdict["runs"] == verdict["of"] == 4 and verdict["verdict"] in (
        "reproduced",
        "partly",
        "not reproduced",
        "not run",
    )
    index = pd.read_parquet(out / "index.parquet")
    assert sorted(index["k"]) == [4, 4, 8, 8] and index["eval_extreme"].notna().all()
    assert (index["env_steps"] == 1200).all()
    configs = sorted(p.name for p in (out / "configs").iterdir())
    assert "small-k-smoke.yaml" in configs and len(configs) == 5
    episodes = sorted(root.glob("small-k-smoke/trials/*/eval/*/episodes.parquet"))
    assert len(episodes) == 8  # each run's final checkpoint (1200) and its trend checkpoint (600)
    gaps = json.loads((out / "trend.json").read_text())
    assert {(r["pair"], r["env_steps"]) for r in gaps} == {
        (f"SaTESAC (k={k}) - CCM (k={k})", steps) for k in (4, 8) for steps in (600, 1200)
    }
    assert "## The gap over training" in report and (out / "trend.png").is_file()
    assert report.index("## The gap over training") < report.index("## CrippledHalfCheetah")  # the headline
    # another sitting: no run directories, and the results of two runs kept (committed) in the output
    kept = sorted((out / "runs").iterdir())
    assert [p.name for p in kept] == sorted(
        Path(json.loads((r / "summary.json").read_text())["run_dir"]).name for r in root.glob("small-k-smoke/trials/*")
    )
    assert not list((out / "runs").glob("*/checkpoints")) and not list((out / "runs").glob("*/replay"))
    assert all([p.name for p in (k / "tb").iterdir()] == [CURVES_FILE] for k in kept)  # the returns alone
    curves = {k: (k / "tb" / CURVES_FILE).read_bytes() for k in kept[:2]}
    shutil.rmtree(root)
    for gone in kept[2:]:
        shutil.rmtree(gone)
    stamps = {p.relative_to(out): p.stat().st_mtime_ns for p in (out / "runs").glob("*/eval/*/episodes.parquet")}
    again = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=800)
    assert again.returncode == 0, again.stderr[-3000:]
    trials = list(root.glob("small-k-smoke/trials/*"))
    trained = sorted(t for t in trials if (t / "checkpoints").is_dir())
    assert len(trials) == 4 and len(trained) == 2  # the two kept runs were copied in, not trained
    assert {p: (out / p).stat().st_mtime_ns for p in stamps} == stamps  # not evaluated again
    assert {k: (k / "tb" / CURVES_FILE).read_bytes() for k in curves} == curves  # kept again, unchanged
    assert len(list((out / "runs").iterdir())) == 4 and json.loads((out / "verdict.json").read_text())["runs"] == 4


def test_skill_rates_per_method_and_feature_cell():
    episodes = pd.DataFrame(
        {
            "method": ["saccm"] * 4 + ["tesac"] * 2,
            "feature.mass": [1, 1, 30, 30, 1, 1],
            "feature.friction": [0.1] * 6,
            "skill": ["push", "pick_and_place", "push", "push", "push", "push"],
        }
    )
    rates = verdicts.skill_rates(episodes).set_index(["method", "cell"])
    assert rates.loc[("saccm", "1, 0.1"), "pick_and_place"] == 0.5
    assert rates.loc[("saccm", "30, 0.1"), "push"] == 1.0 and rates.loc[("tesac", "1, 0.1"), "push"] == 1.0
    numbers = _numbers(
        {"tesac": [0.5, 0.3, 0.2], "saccm": [0.9, 0.6, 0.4]},
        [(("saccm", "tesac"), "moderate", 0.01), (("saccm", "tesac"), "extreme", 0.01)],
    )
    numbers["score"] = "success"
    word, why = verdicts.verdict_skills(numbers, [("saccm", "tesac")], verdicts.skill_rates(episodes))
    assert word == "reproduced" and "saccm uses 2 skills in at least 10% of its episodes (pick_and_place, push;" in why
    assert "SaCCM vs TESAC on extreme: +0.200 (p = 0.010)" in why  # a rate's difference, to 3 digits
    one_skill = episodes.assign(skill="push")
    word, why = verdicts.verdict_skills(numbers, [("saccm", "tesac")], verdicts.skill_rates(one_skill))
    assert word == "partly" and why.endswith(
        "saccm uses 1 skill in at least 10% of its episodes (push; the rule asks for 2)"
    )


def test_a_partial_report_has_no_verdict_below_two_seeds_a_side():
    one_seed = _numbers({"tesac": [10, 10, 10], "satesac": [12, 11, 10.5]}, [], n=1)
    assert "fewer than 2 evaluated seeds of satesac, tesac" == verdicts.too_few_seeds(one_seed, PAIR)
    assert verdicts.too_few_seeds(_numbers({"tesac": [10, 10, 10]}, []), []) != ""  # no pair yet
    assert verdicts.too_few_seeds(_numbers({"tesac": [10, 10, 10], "satesac": [12, 11, 10.5]}, [], n=2), PAIR) == ""


def test_the_reproduction_ends_with_its_claim_runs_verdict_and_report(tmp_path, capsys):
    rep = Reproduction("small-k", "smoke", tmp_path / "runs", tmp_path / "out")
    rep.out.mkdir()
    running.print_ending(rep)
    assert "no run was evaluated" in capsys.readouterr().out
    (rep.out / "report.md").write_text("# report\n")
    publish.append_verdict(rep, "partly", "SaTESAC is ahead of CCM at K=4", 3, 4)
    running.print_ending(rep)
    lines = [" ".join(x.split()) for x in capsys.readouterr().out.splitlines()]
    assert lines == [
        "claim small-k (smoke budget)",
        "runs 3 of 4 evaluated",
        "verdict partly: SaTESAC is ahead of CCM at K=4",
        f"report {rep.out / 'report.md'}",
    ]


def test_the_large_budget_runs_the_papers_steps_and_keeps_five_checkpoints_to_evaluate():
    from sami_ray.runtime.experiment import check_all, grid_combinations, read_sweep_file
    from sami_ray.runtime.sweep import load_bases

    assert claims.budgets_of("generalisation") == ["smoke", "small", "medium", "large", "paper"]
    assert "large" not in claims.budgets_of("one-skill")
    exp = read_sweep_file(claims.SWEEPS / "generalisation-large.yaml")
    configs = check_all(load_bases(None, [], exp, None), exp, grid_combinations(exp))
    assert {(c.algo.method, c.algo.seed) for c in configs} == {
        (m, s) for m in ("tesac", "satesac") for s in range(100, 105)
    }
    assert {c.algo.total_env_steps for c in configs} == {1_600_000} and exp.eval_episodes == 0
    for c in configs:  # every checkpoint the evaluation wants is written and still kept at the end
        written = set(range(c.log.checkpoint_every, 1_600_001, c.log.checkpoint_every))
        kept = sorted(written)[-c.log.keep_checkpoints :]
        assert set(claims.TREND_STEPS["large"]) | {1_600_000} <= set(kept)
    assert claims.TREND_STEPS["large"] == (100_000, 200_000, 400_000, 800_000)
    assert claims.CLAIMS["generalisation"].evaluation_episodes("large") == (100, 20)
    rep = Reproduction("generalisation", "large", root=Path("runs"), out=Path("report"))
    assert publish.episodes_text(rep) == (
        "100 deterministic episodes per task at the final checkpoint, 20 at 100,000, 200,000, 400,000, "
        "800,000 env steps"
    )
    args = publish.report_args(rep, [], 10)
    note = args[args.index("--note") + 1]
    assert "`configs/reproduction/generalisation-large.yaml`" in note  # the report names the sweep file it ran
    assert (claims.ROOT / "configs/reproduction/generalisation-large.yaml").is_file()
    at = args.index("--paper-gap")
    assert args[at : at + 4] == ["--paper-gap", "moderate=1392", "--paper-gap", "extreme=817"]


def test_a_budget_a_claim_lacks_is_one_line_exit_2_and_writes_nothing(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "sami_ray.cli",
            "reproduce",
            "--claim",
            "one-skill",
            "--budget",
            "large",
            "--root",
            str(tmp_path / "runs"),
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines() == [
        "sami-ray reproduce: error: --budget large: the one-skill claim has no such budget "
        "(it has smoke, small, medium, paper)"
    ]
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


def test_a_generalisation_verdict_says_whether_the_papers_gap_would_have_shown():
    numbers = _numbers(
        {"tesac": [100, 50, 20], "satesac": [110, 80, 30]},
        [(("satesac", "tesac"), "moderate", 0.3), (("satesac", "tesac"), "extreme", 0.4)],
    )
    for row, power in zip(numbers["welch"], (0.91, 0.42)):
        row["reference"] = {"gap": 1392.0 if row["split"] == "moderate" else 817.0, "welch_power": power}
    word, why = verdicts.verdict_generalisation(numbers, PAIR)
    assert word == "not reproduced"
    assert "extreme: +10.0 (p = 0.400, power 0.42 against the paper's +817.0)" in why
    assert why.endswith("probability 0.91 on moderate, 0.42 on extreme (80% or more on moderate)")
    weak = _numbers({"tesac": [100, 50, 20], "satesac": [110, 80, 30]}, [(("satesac", "tesac"), "extreme", 0.4)])
    weak["welch"][0]["reference"] = {"gap": 817.0, "welch_power": 0.3}
    assert verdicts.verdict_generalisation(weak, PAIR)[1].endswith("(under 80% on every test split)")
