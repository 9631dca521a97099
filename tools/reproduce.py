"""Put one of the paper's claims to the test: its sweep, the zero-shot evaluation and the report.

    python tools/reproduce.py --claim generalisation --budget small [--address auto] [--commit]

Claims: ``generalisation`` (the Sa-methods beat their bases zero-shot, most on the extreme split),
``one-skill`` (no loss on Hopper, where one skill suffices), ``small-k`` (SaTESAC keeps its return at
small K where CCM degrades), ``skills`` (SaCCM finds distinct skills on Fetch push-or-pick).
Budgets: ``small`` (a 2-core machine: about an hour each for generalisation and small-k, several
hours for one-skill and skills, docs/results.md), ``medium`` (400,000 env steps a run, 5 seeds; its
100k and 200k checkpoints evaluated too, with fewer episodes, for the gap's trend), ``paper`` (the reference
scale, for a cluster with GPU learners), ``smoke`` (minutes: the small grid with one seed and tiny
runs, each trial in one process (``runtime.backend=inprocess``) and a report without embedding figures,
to check the pipeline).

Steps, all through the project's commands: ``sami-ray sweep --grid configs/reproduction/<claim>-<budget>.yaml``
(a Tune experiment under ``<root>/<claim>-<budget>/``; the same command again continues it), then
``sami-ray eval`` of each run as soon as it finishes, then ``sami-ray report``. The output folder
(default ``results/reproduction/<claim>/<budget>/``) holds report.md (tables, tests, figures and the claim's
verdict), index.parquet (one row per run with its zero-shot scores), configs/ (the sweep file
and every run's config) and runs/ (each evaluated run's small files and episode returns, no checkpoint,
replay or loss). It is rewritten after each finished run, and with ``--commit`` committed to git each
time, so nothing finished is lost if the machine goes away mid-sweep; in a later sitting the sweep
copies the kept runs in (``sami-ray sweep --reuse``) and trains only the missing ones.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import yaml

from sami_ray import stopping

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "configs" / "reproduction"
SIGNIFICANT = 0.05
MIN_SEEDS = 2  # Welch's test needs two seeds a side: below that a partial report has no verdict yet
# the smoke budget: the small grid, one seed, runs of seconds (episodes of 50 steps), each trial in its
# own process (Ray's actor start-up would be most of a run this short)
SMOKE_SET = {"algo.total_env_steps": 1200, "algo.learning_starts": 400, "algo.train_every": 200,
             "algo.gradient_steps": 2, "env.max_episode_steps": 50, "sac.hidden": [16, 16],
             "encoder.hidden": 8, "contrast.window": 16, "replay.batch_trajectories": 4,
             "replay.window": 8, "replay.burn_in": 8, "replay.state_stride": 8, "runtime.envs_per_worker": 2,
             "runtime.chunk_steps": 200, "log.checkpoint_every": 600,
             "runtime.backend": "inprocess"}
BUDGETS = ("smoke", "small", "medium", "paper")
EPISODES = {"smoke": 1, "small": 10, "medium": 100, "paper": 100}  # evaluation episodes per task
# earlier checkpoints evaluated too (env steps), with fewer episodes: the gap's trend over training
TREND_STEPS = {"smoke": (600,), "medium": (100_000, 200_000)}
TREND_EPISODES = {"smoke": 1, "medium": 20}
POLL_S = {"smoke": 1.0, "small": 20.0, "medium": 60.0, "paper": 60.0}  # how often finished runs are looked for
BOOTSTRAP = {"smoke": 200, "small": 2000, "medium": 2000, "paper": 2000}  # replications of the report's CIs


@dataclass(frozen=True)
class Claim:
    statement: str
    family: str            # the family the verdict reads
    paper: str             # the paper's finding, with its numbers
    pairs: tuple = (("satesac", "tesac"), ("saccm", "ccm"))
    group_by: str = ""     # a config field that tells variants of one method apart
    # budget -> (final, trend) episodes per task where this claim's evaluation would not fit the sitting
    episodes: dict = field(default_factory=dict)

    def evaluation_episodes(self, budget: str) -> tuple[int, int]:
        """(episodes per task at the final checkpoint, at each trend checkpoint) for ``budget``."""
        return self.episodes.get(budget, (EPISODES[budget], TREND_EPISODES.get(budget, 0)))


CLAIMS = {
    "generalisation": Claim(
        "The Sa-methods generalise better zero-shot than their bases, most on the extreme split.",
        "CrippledHalfCheetah",
        "Crippled HalfCheetah test return (train / moderate / extreme): TESAC 4042 / 1050 / 782, SaTESAC "
        "4385 / 2442 / 1599; HalfCheetah: TESAC 6298 / 3173 / 1159, CCM 6955 / 3963 / 1325, SaTESAC "
        "7430 / 4058 / 1780, SaCCM 7154 / 3849 / 1926 (1.6M env steps, 5 seeds)."),
    "one-skill": Claim(
        "Where one skill suffices (Hopper), the Sa-methods lose nothing against their bases.", "Hopper",
        "Hopper shows no gain from the Sa-methods (one skill suffices there).",
        # 47 tasks of 2,000-step episodes (no early end): the protocol's 100 would be 9.4M env steps a run
        episodes={"medium": (20, 10)}),
    "small-k": Claim(
        "SaTESAC keeps its zero-shot return with few contrastive samples K, where CCM (InfoNCE over "
        "tasks) degrades.", "CrippledHalfCheetah",
        "SaNCE needs a small K (its negatives come from the same task); InfoNCE-style CCM needs a large K "
        "(the log-K bound).", pairs=(("satesac", "ccm"),), group_by="contrast.k"),
    "skills": Claim(
        "SaCCM learns distinct skills (push as against pick and place) as cube mass and table friction "
        "change, and succeeds more often than TESAC.", "Fetch",
        "Panda-gym success rate (train / moderate / extreme): TESAC 0.50 / 0.31 / 0.22, SaCCM 0.93 / 0.57 / "
        "0.36; skills change with cube mass and friction.", pairs=(("saccm", "tesac"),)),
}


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "sami_ray.cli", *args]


def run_child(command: list[str], check: bool = False) -> int:
    """Runs one of the project's commands and waits for it; stopped (SIGTERM or Ctrl-C here), it passes
    the stop on as SIGTERM (a child started in the background ignores SIGINT) and waits until the child
    has stopped cleanly, so that nothing it started outlives this process."""
    child = subprocess.Popen(command, env=_env())
    try:
        child.wait()
    finally:
        if child.poll() is None:
            child.send_signal(signal.SIGTERM)
            child.wait()
    if check and child.returncode:
        raise subprocess.CalledProcessError(child.returncode, command)
    return child.returncode


def _env() -> dict:
    """This checkout's code for every command and the Ray workers they start."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}


def sweep_file(claim: str, budget: str, out: Path) -> Path:
    """The sweep file this budget runs, copied to ``out/configs/`` (the smoke budget's is derived)."""
    data = yaml.safe_load((SWEEPS / f"{claim}-{'small' if budget == 'smoke' else budget}.yaml").read_text())
    if budget == "smoke":
        data["grid"]["algo.seed"] = [100]
        data["set"] = {**data.get("set", {}), **SMOKE_SET}
        data["max_concurrent_trials"] = 1  # runs finish one by one, so each report adds one
        if claim == "small-k":
            data["grid"]["contrast.k"] = [4, 8]
    target = out / "configs" / f"{claim}-{budget}.yaml"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(yaml.safe_dump(data, sort_keys=False))
    return target


# ---- the claim's numbers and verdict, from `sami-ray report`'s results.json ----

def _mean(table: dict, method: str, split: str) -> float:
    return table.get(method, {}).get(split, {}).get("mean", float("nan"))


def _welch(welch: list[dict], sa: str, base: str, split: str) -> dict:
    """Welch's test of the pair on the split: its p and detectable difference, NaN where it did not run."""
    test = next((r for r in welch if r["methods"] == [sa, base] and r["split"] == split), {})
    return {key: float("nan") if test.get(key) is None else test[key] for key in ("p", "detectable")}


def _gains(numbers: dict, pairs: list[tuple[str, str]]) -> list[dict]:
    """Per pair and split: the Sa-method's mean minus its base's, Welch's p and the smallest difference
    that test could detect."""
    from sami_ray.eval.stats import label

    digits = 3 if numbers.get("score") == "success" else 1   # a success rate lies in [0, 1]
    return [{"pair": f"{label(sa)} vs {label(base)}", "split": split, **_welch(numbers["welch"], sa, base, split),
             "gain": _mean(numbers["table"], sa, split) - _mean(numbers["table"], base, split), "digits": digits}
            for sa, base in pairs for split in numbers["splits"]]


def too_few_seeds(numbers: dict, pairs: list[tuple[str, str]]) -> str:
    """Why no verdict can be drawn yet (no compared pair evaluated, or a compared method with fewer than
    MIN_SEEDS seeds on a split), else ''."""
    if not pairs:
        return "no pair of compared methods is evaluated yet"
    table = numbers["table"]
    thin = sorted({m for pair in pairs for m in pair if min(v["n"] for v in table[m].values()) < MIN_SEEDS})
    return f"fewer than {MIN_SEEDS} evaluated seeds of {', '.join(thin)}" if thin else ""


def _fmt(row: dict, detectable: bool = False) -> str:
    digits = row["digits"]  # every row comes from _gains
    power = f", detectable {row['detectable']:.{digits}f}" if detectable else ""
    return f"{row['pair']} on {row['split']}: {row['gain']:+.{digits}f} (p = {row['p']:.3f}{power})"


def verdict_generalisation(numbers: dict, pairs: list) -> tuple[str, str]:
    rows = [r for r in _gains(numbers, pairs) if r["split"] in ("moderate", "extreme")]
    if not rows:
        return "not run", "no test split was evaluated"
    significant = [r for r in rows if r["gain"] > 0 and r["p"] < SIGNIFICANT]
    extreme = [r for r in rows if r["split"] == "extreme"]
    why = "; ".join(map(_fmt, rows))
    if all(r["gain"] > 0 for r in rows) and all(r["p"] < SIGNIFICANT for r in extreme):
        return "reproduced", why
    return ("partly" if significant else "not reproduced"), why


def verdict_one_skill(numbers: dict, pairs: list) -> tuple[str, str]:
    rows = _gains(numbers, pairs)
    losses = [r for r in rows if r["gain"] < 0 and r["p"] < SIGNIFICANT]
    if losses:
        return "not reproduced", "; ".join(map(_fmt, losses))
    # no loss seen is evidence of none only as far as the seeds could have shown one
    return "reproduced", "; ".join(_fmt(r, detectable=True) for r in rows) + (
        ". A loss smaller than a split's detectable difference (80% power at p < 0.05) could go unseen")


def _drop(table: dict, method: str, hi: int, lo: int, split: str) -> dict:
    """The change of ``method``'s score from K=hi to K=lo on ``split``, and Welch's p (from the table's
    mean, sample std and seeds)."""
    from sami_ray.eval.stats import MeanStd, welch_from_summaries

    a, b = table.get(f"{method} k={lo}", {}).get(split), table.get(f"{method} k={hi}", {}).get(split)
    if not a or not b:
        return {"change": float("nan"), "p": float("nan")}
    return {"change": a["mean"] - b["mean"], "p": welch_from_summaries(MeanStd(**a), MeanStd(**b)).p}


def verdict_small_k(numbers: dict, pairs: list) -> tuple[str, str]:
    """SaTESAC ahead of CCM at the smallest K, and CCM (not SaTESAC) losing from the largest K to it."""
    table, splits = numbers["table"], numbers["splits"]
    ks = sorted({int(m.split("k=")[1]) for m in table if "k=" in m})
    if len(ks) < 2:
        return "not run", "fewer than two values of K were evaluated"
    lo, hi = ks[0], ks[-1]
    at_lo = _gains(numbers, [(f"satesac k={lo}", f"ccm k={lo}")])
    ahead = all(r["gain"] > 0 for r in at_lo) and any(r["p"] < SIGNIFICANT for r in at_lo)
    drops = {m: {s: _drop(table, m, hi, lo, s) for s in splits} for m in ("satesac", "ccm")}

    def loses(method: str) -> bool:
        return any(d["change"] < 0 and d["p"] < SIGNIFICANT for d in drops[method].values())
    robust = loses("ccm") and not loses("satesac")
    change = "; ".join(f"{m} from K={hi} to K={lo} on {s}: {d['change']:+.1f} (p = {d['p']:.3f})"
                       for m, per in drops.items() for s, d in per.items())
    why = f"at K={lo}: " + "; ".join(map(_fmt, at_lo)) + f". {change}"
    word = "reproduced" if ahead and robust else "partly" if ahead or robust else "not reproduced"
    return word, why


SKILL_SHARE, SKILLS_NEEDED = 0.1, 2  # the skills rule: this many skills, each in this share of episodes


def verdict_skills(numbers: dict, pairs: list, skills: pd.DataFrame) -> tuple[str, str]:
    word, why = verdict_generalisation(numbers, pairs)
    sa = skills[skills["method"] == pairs[0][0]]
    used = sorted(c for c in sa.columns if c not in ("method", "cell") and sa[c].mean() >= SKILL_SHARE)
    why += (f"; {pairs[0][0]} uses {len(used)} skill{'' if len(used) == 1 else 's'} in at least "
            f"{SKILL_SHARE:.0%} of its episodes ({', '.join(used) or 'none'}; the rule asks for {SKILLS_NEEDED})")
    if word == "reproduced" and len(used) < SKILLS_NEEDED:
        word = "partly"
    return word, why


VERDICTS = {"generalisation": verdict_generalisation, "one-skill": verdict_one_skill,
            "small-k": verdict_small_k}


def skill_rates(frame: pd.DataFrame) -> pd.DataFrame:
    """Per method and feature cell: the fraction of episodes of each skill."""
    features = [c for c in frame.columns if c.startswith("feature.")]
    cells = frame[features].astype(str).agg(", ".join, axis=1) if features else frame["task_id"].astype(str)
    counts = frame.assign(cell=cells).groupby(["method", "cell"])["skill"].value_counts(normalize=True)
    return counts.unstack("skill", fill_value=0.0).reset_index()


# ---- one pass: evaluate what finished, rebuild the report, the index and the configs ----

@dataclass
class Reproduction:
    claim: str
    budget: str
    root: Path          # log.root of the sweep's runs
    out: Path
    address: str = ""
    commit: bool = False
    evaluated: set = field(default_factory=set)

    @property
    def name(self) -> str:
        return f"{self.claim}-{self.budget}"

    @property
    def experiment(self) -> Path:
        return self.root / self.name

    def finished_runs(self) -> list[Path]:
        from sami_ray.rundir import is_completed

        return [run for run in sorted(self.experiment.glob("trials/*")) if is_completed(run)]

    def evaluate(self, run: Path) -> bool:
        """``sami-ray eval`` of a finished run's final checkpoint, then of its trend checkpoints, each
        once: on the cluster it joins, else in this machine's one process beside the sweep (no second
        Ray). False if one failed (tried again at the next poll)."""
        from sami_ray.checkpoint import PREFIX
        from sami_ray.rundir import read_summary

        final = Path(read_summary(run)["checkpoint"])  # also of a kept copy
        final_episodes, trend_episodes = CLAIMS[self.claim].evaluation_episodes(self.budget)
        wanted = [(final.name, "latest", final_episodes)] + [
            (f"{PREFIX}{steps:012d}", str(steps), trend_episodes)
            for steps in TREND_STEPS.get(self.budget, ())]
        for name, checkpoint, episodes in wanted:
            if (run / "eval" / name / "per_split.json").is_file():
                continue  # evaluated already (a stop mid-write leaves no per_split.json)
            args = ["eval", str(run), "--checkpoint", checkpoint, "--episodes", str(episodes), "--no-progress"]
            args += ["--address", self.address] if self.address else ["--backend", "inprocess"]
            if run_child(cli(*args)) != 0:
                print(f"reproduce: evaluating {run} ({checkpoint}) failed; trying again at the next poll",
                      file=sys.stderr)
                return False
        self.evaluated.add(run)
        return True

    @property
    def kept(self) -> Path:
        """``out/runs/``: each evaluated run's small files, committed with the report; a later sitting
        (even on another machine, without the run directories) reuses them instead of training again."""
        return self.out / "runs"

    def keep(self, run: Path) -> Path:
        """Copies a run's small result files (config, summary, evaluations, log, the episode returns of
        its TensorBoard scalars; no checkpoint, replay or loss) to ``out/runs/<run>/``; returns the copy."""
        from sami_ray.eval.collect import copy_curves
        from sami_ray.rundir import read_summary
        from sami_ray.runtime.result_storage import RESULT_FILES

        # named as the run that trained it: a run reused in a later sitting keeps its one copy
        copy = self.kept / Path(read_summary(run)["run_dir"]).name
        if (run / "tb").is_dir():
            copy_curves(run / "tb", copy / "tb")
        for name in RESULT_FILES:
            source = run / name
            if source.is_dir():
                shutil.copytree(source, copy / name, dirs_exist_ok=True)
            elif source.is_file():
                copy.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source, copy / name)
        return copy

    def _episodes_text(self) -> str:
        final, trend = CLAIMS[self.claim].evaluation_episodes(self.budget)
        steps = TREND_STEPS.get(self.budget, ())
        at = f" at the final checkpoint, {trend} at {', '.join(f'{s:,}' for s in steps)} env steps" if steps else ""
        return f"{final} deterministic episodes per task{at}"

    def publish(self, total: int) -> str:
        """report.md, index.parquet and configs/ for the runs evaluated so far; returns the verdict."""
        claim = CLAIMS[self.claim]
        runs = sorted(self.keep(run) for run in self.evaluated)
        note = (f"**Claim.** {claim.statement}\n\n**Paper.** {claim.paper}\n\n**Budget.** `{self.budget}`: "
                f"`configs/{self.name}.yaml` ({len(runs)} of {total} runs finished and evaluated, "
                f"{self._episodes_text()}).")
        args = ["report", *map(str, runs), "--out", str(self.out), "--note", note,
                "--bootstrap", str(BOOTSTRAP[self.budget])]
        args += ["--no-embeddings"] if self.budget == "smoke" else []  # UMAP's compile would be most of it
        args += ["--group-by", claim.group_by] if claim.group_by else []
        args += [a for sa, base in claim.pairs for a in ("--pair", f"{sa}:{base}")]
        run_child(cli(*args), check=True)
        if TREND_STEPS.get(self.budget):
            self.publish_trend(runs)
        frame = self.index(runs)
        frame.to_parquet(self.out / "index.parquet", index=False)
        for run in runs:
            shutil.copy(run / "config.yaml", self.out / "configs" / f"{run.name}.yaml")
        word, why = self.verdict(runs)
        self._append_verdict(word, why, len(runs), total)
        return word

    def publish_trend(self, runs: list[Path]) -> None:
        """trend.json, trend.png and the report's headline section: the gap at every evaluated budget."""
        from sami_ray.eval import collect, plots, store, trend

        claim = CLAIMS[self.claim]
        rows = trend.trend(trend.run_scores(collect.find_runs(runs, claim.group_by)), claim.pairs,
                           BOOTSTRAP[self.budget])
        (self.out / "trend.json").write_text(store.dumps(rows))
        if not rows:
            return
        figure = plots.gap_trend(rows, self.out / "trend.png")
        report = self.out / "report.md"
        head, sep, body = report.read_text().partition("\n## ")  # before the first family's section
        section = "\n".join(trend.trend_markdown(rows, figure.name))
        report.write_text(head + "\n" + section + sep + body)

    def index(self, runs: list[Path]) -> pd.DataFrame:
        from sami_ray.config import load_config
        from sami_ray.eval.store import latest_eval_dir, loads
        from sami_ray.rundir import read_summary

        rows = []
        for run in runs:
            cfg = load_config(run / "config.yaml")
            summary = read_summary(run)
            per_split = loads((latest_eval_dir(run) / "per_split.json").read_text())
            row = {"run": run.name, "method": cfg.algo.method, "family": cfg.env.family, "seed": cfg.algo.seed,
                   "k": cfg.contrast.k, "env_steps": summary["counters"]["env_steps"],
                   "updates": summary["counters"]["updates"]}
            row.update({f"eval_{s}": v["mean"] for s, v in per_split.items()})
            row.update({f"success_{s}": v["success_rate"] for s, v in per_split.items() if "success_rate" in v})
            rows.append(row)
        return pd.DataFrame(rows)

    def verdict(self, runs: list[Path]) -> tuple[str, str]:
        from sami_ray.eval.stats import variant_pairs
        from sami_ray.eval.store import loads

        claim = CLAIMS[self.claim]
        numbers = loads((self.out / "results.json").read_text()).get(claim.family)
        if numbers is None:
            return "not run", f"no {claim.family} run was evaluated"
        pairs = variant_pairs(numbers["table"], claim.pairs)
        thin = too_few_seeds(numbers, pairs)
        if thin:
            return "not run", thin
        if self.claim != "skills":
            return VERDICTS[self.claim](numbers, pairs)
        from sami_ray.eval import collect

        episodes, _ = collect.episodes_frame(collect.find_runs(runs))
        rates = skill_rates(episodes)
        rates.to_csv(self.out / "skill_rates.csv", index=False)
        return verdict_skills(numbers, pairs, rates)

    def _append_verdict(self, word: str, why: str, done: int, total: int) -> None:
        report = self.out / "report.md"
        state = "" if done == total else f" (partial: {done} of {total} runs)"
        lines = ["", f"## Verdict{state}: {word}", "", why + ".", "",
                 f"Rule: {VERDICT_RULES[self.claim]} (significance: Welch's p < {SIGNIFICANT}; \"not run\" while a "
                 f"compared method has fewer than {MIN_SEEDS} evaluated seeds).", ""]
        report.write_text(report.read_text() + "\n".join(lines))
        (self.out / "verdict.json").write_text(json.dumps(
            {"claim": self.claim, "budget": self.budget, "verdict": word, "why": why, "runs": done,
             "of": total}, indent=1))


VERDICT_RULES = {
    "generalisation": "reproduced when every Sa-method is ahead of its base on moderate and extreme and "
                      "significantly on extreme; partly when it is significantly ahead on one test split; "
                      "otherwise not reproduced",
    "one-skill": "reproduced when no Sa-method is significantly behind its base on any split; the "
                 "detectable difference says how large a loss these seeds could have shown",
    "small-k": "reproduced when SaTESAC is ahead of CCM at the smallest K on every split (significantly on "
               "one), and CCM's score falls significantly on some split from the largest K to the smallest "
               "while SaTESAC's does not; partly when one of the two holds",
    "skills": "as generalisation on the success rate, and SaCCM uses at least two skills in 10% of its "
              "episodes or more",
}


def _git(args: list[str], repo: Path) -> int:
    """One git command, always let finish: a stop that arrives meanwhile waits for it, since a killed
    git leaves its index locked."""
    child = subprocess.Popen(["git", *args], cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return child.wait()
    finally:
        child.wait()


def git_commit(out: Path, message: str, repo: Path = ROOT) -> None:
    """Commits the output folder alone (retrying while another git command holds the index)."""
    for _ in range(10):
        done = _git(["add", "--", str(out)], repo) == 0 and _git(
            ["commit", "-q", "-m", message, "--", str(out)], repo) in (0, 1)
        if done:
            return
        time.sleep(3)
    print(f"reproduce: could not commit {out} (git index busy)", file=sys.stderr)


def total_trials(grid: Path) -> int:
    from sami_ray.runtime.experiment import grid_combinations, read_sweep_file

    return len(grid_combinations(read_sweep_file(grid)))


def run(rep: Reproduction, poll_s: float = 20.0) -> int:
    grid = sweep_file(rep.claim, rep.budget, rep.out)
    total = total_trials(grid)
    rep.kept.mkdir(parents=True, exist_ok=True)
    command = cli("sweep", "--grid", str(grid), "--name", rep.name, "--set", f"log.root={rep.root}",
                  "--reuse", str(rep.kept), *(["--address", rep.address] if rep.address else []))
    print("reproduce: " + " ".join(command[2:]), flush=True)
    sweep = subprocess.Popen(command, cwd=ROOT, env=_env())
    try:
        failures = follow(rep, sweep, total, poll_s)
    finally:
        if sweep.poll() is None:  # this process failed or was stopped: Tune saves its state, then ends
            sweep.send_signal(signal.SIGTERM)
            sweep.wait()
    if sweep.returncode or failures:
        print(f"reproduce: the sweep exited with {sweep.returncode}, {failures} runs not evaluated; run the same "
              f"command again to continue", file=sys.stderr)
    return sweep.returncode or (1 if failures else 0)


def follow(rep: Reproduction, sweep: subprocess.Popen, total: int, poll_s: float) -> int:
    """Evaluates and publishes each run as it finishes, until the sweep ends; returns the runs left."""
    while True:
        running = sweep.poll() is None   # read first: once it is False, ``finished`` holds every run
        finished = rep.finished_runs()
        new = [r for r in finished if r not in rep.evaluated and rep.evaluate(r)]
        if new:
            word = rep.publish(total)
            so_far = " so far" if len(rep.evaluated) < total else ""  # provisional until every run is in
            print(f"reproduce: {len(rep.evaluated)} of {total} runs evaluated; verdict{so_far}: {word}", flush=True)
            if rep.commit:
                git_commit(rep.out, f"Reproduction of the {rep.claim} claim ({rep.budget} budget): "
                                    f"{len(rep.evaluated)} of {total} runs, verdict{so_far} {word}")
        if not running:
            print_ending(rep)
            return len([r for r in finished if r not in rep.evaluated])
        time.sleep(poll_s)


def print_ending(rep: Reproduction) -> None:
    from sami_ray.command_output import reproduce_ending

    verdict = rep.out / "verdict.json"
    print(reproduce_ending(json.loads(verdict.read_text()) if verdict.is_file() else None, rep.out / "report.md"),
          flush=True)


def main(argv: list[str] | None = None) -> int:
    """SIGTERM (``kill``; a command started in the background ignores SIGINT) and Ctrl-C stop it in any
    phase as the sweep does: what finished is kept, exit code 130."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--claim", required=True, choices=sorted(CLAIMS))
    p.add_argument("--budget", default="small", choices=BUDGETS)
    p.add_argument("--address", default="", help="Ray address to join (e.g. auto); empty = Ray in-process")
    p.add_argument("--root", type=Path, default=ROOT / "runs" / "reproduction",
                   help="where the sweep's runs go (default runs/reproduction)")
    p.add_argument("--out", type=Path, help="default results/reproduction/<claim>/<budget>")
    p.add_argument("--commit", action="store_true", help="git-commit the output folder after each finished run")
    args = p.parse_args(argv)
    out = (args.out or ROOT / "results" / "reproduction" / args.claim / args.budget).resolve()
    stopping.install()
    try:
        code = run(Reproduction(args.claim, args.budget, args.root.resolve(), out, args.address, args.commit),
                   POLL_S[args.budget])
    except KeyboardInterrupt:
        code = stopping.EXIT_CODE
    if stopping.requested():  # also a stop that came while a child was stopping, or after the last run
        print("reproduce: stopped; what finished is in the report; run the same command again to continue",
              file=sys.stderr)
        code = stopping.EXIT_CODE
    return code


if __name__ == "__main__":
    exit_code = main()
    stopping.quiet_exit()  # no late signal turns the exit code decided above into a kill
    sys.exit(exit_code)
