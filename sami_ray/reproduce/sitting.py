"""One reproduction's state in this sitting: where its runs and output are, which finished runs are
evaluated, and the small files of each that the output folder keeps."""

from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from sami_ray.reproduce.children import cli, run_child
from sami_ray.reproduce.claims import CLAIMS, TREND_STEPS


@dataclass
class Reproduction:
    claim: str
    budget: str
    root: Path  # log.root of the sweep's runs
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

    @property
    def kept(self) -> Path:
        """``out/runs/``: each evaluated run's small files, committed with the report; a later sitting
        (even on another machine, without the run directories) reuses them instead of training again."""
        return self.out / "runs"

    def finished_runs(self) -> list[Path]:
        from sami_ray.rundir import is_completed

        return [run for run in sorted(self.experiment.glob("trials/*")) if is_completed(run)]

    def wanted_checkpoints(self, run: Path) -> list[tuple[str, str, int]]:
        """(checkpoint directory name, ``--checkpoint`` value, episodes per task) of every evaluation a
        finished run gets: its final checkpoint, then the budget's trend checkpoints."""
        from sami_ray.checkpoint import PREFIX
        from sami_ray.rundir import read_summary

        final = Path(read_summary(run)["checkpoint"])  # also of a kept copy
        final_episodes, trend_episodes = CLAIMS[self.claim].evaluation_episodes(self.budget)
        return [(final.name, "latest", final_episodes)] + [
            (f"{PREFIX}{steps:012d}", str(steps), trend_episodes) for steps in TREND_STEPS.get(self.budget, ())
        ]

    def evaluate(self, run: Path) -> bool:
        """``sami-ray eval`` of each of a finished run's wanted checkpoints, once: on the cluster it
        joins, else in this machine's one process beside the sweep (no second Ray). False if one failed
        (tried again at the next poll)."""
        for name, checkpoint, episodes in self.wanted_checkpoints(run):
            if (run / "eval" / name / "per_split.json").is_file():
                continue  # evaluated already (a stop mid-write leaves no per_split.json)
            args = ["eval", str(run), "--checkpoint", checkpoint, "--episodes", str(episodes), "--no-progress"]
            args += ["--address", self.address] if self.address else ["--backend", "inprocess"]
            if run_child(cli(*args)) != 0:
                print(
                    f"sami-ray reproduce: evaluating {run} ({checkpoint}) failed; trying again at the next poll",
                    file=sys.stderr,
                )
                return False
        self.evaluated.add(run)
        return True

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
