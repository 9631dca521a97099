"""The paper's claims, the budgets they are tested at, and the sweep file each budget runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

# the checkout the package sits in: its configs/reproduction/ holds the sweeps, and the sweep runs there
# (base config files are named relative to it)
ROOT = Path(__file__).resolve().parents[2]
SWEEPS = ROOT / "configs" / "reproduction"
# the smoke budget: the small grid, one seed, runs of seconds (episodes of 50 steps), each trial in its
# own process (Ray's actor start-up would be most of a run this short)
SMOKE_SET = {
    "algo.total_env_steps": 1200,
    "algo.learning_starts": 400,
    "algo.train_every": 200,
    "algo.gradient_steps": 2,
    "env.max_episode_steps": 50,
    "sac.hidden": [16, 16],
    "encoder.hidden": 8,
    "contrast.window": 16,
    "replay.batch_trajectories": 4,
    "replay.window": 8,
    "replay.burn_in": 8,
    "replay.state_stride": 8,
    "runtime.envs_per_worker": 2,
    "runtime.chunk_steps": 200,
    "log.checkpoint_every": 600,
    "runtime.backend": "inprocess",
}
BUDGETS = ("smoke", "small", "medium", "large", "paper")
EPISODES = {"smoke": 1, "small": 10, "medium": 100, "large": 100, "paper": 100}  # evaluation episodes per task
# earlier checkpoints evaluated too (env steps), with fewer episodes: the gap's trend over training
TREND_STEPS = {"smoke": (600,), "medium": (100_000, 200_000), "large": (100_000, 200_000, 400_000, 800_000)}
TREND_EPISODES = {"smoke": 1, "medium": 20, "large": 20}
# how often finished runs are looked for
POLL_S = {"smoke": 1.0, "small": 20.0, "medium": 60.0, "large": 60.0, "paper": 60.0}
# replications of the report's CIs
BOOTSTRAP = {"smoke": 200, "small": 2000, "medium": 2000, "large": 2000, "paper": 2000}


@dataclass(frozen=True)
class Claim:
    statement: str
    family: str  # the family the verdict reads
    paper: str  # the paper's finding, with its numbers
    pairs: tuple = (("satesac", "tesac"), ("saccm", "ccm"))
    group_by: str = ""  # a config field that tells variants of one method apart
    # budget -> (final, trend) episodes per task where this claim's evaluation would not fit the sitting
    episodes: dict = field(default_factory=dict)
    # split -> the paper's Sa-method minus base gap of the first pair: the report gives each test's power
    # against it, so that "not reproduced" says whether the paper's effect would have shown
    paper_gaps: dict = field(default_factory=dict)

    def evaluation_episodes(self, budget: str) -> tuple[int, int]:
        """(episodes per task at the final checkpoint, at each trend checkpoint) for ``budget``."""
        return self.episodes.get(budget, (EPISODES[budget], TREND_EPISODES.get(budget, 0)))


CLAIMS = {
    "generalisation": Claim(
        "The Sa-methods generalise better zero-shot than their bases, most on the extreme split.",
        "CrippledHalfCheetah",
        "Crippled HalfCheetah test return (train / moderate / extreme): TESAC 4042 / 1050 / 782, SaTESAC "
        "4385 / 2442 / 1599; HalfCheetah: TESAC 6298 / 3173 / 1159, CCM 6955 / 3963 / 1325, SaTESAC "
        "7430 / 4058 / 1780, SaCCM 7154 / 3849 / 1926 (1.6M env steps, 5 seeds).",
        paper_gaps={"moderate": 2442.0 - 1050.0, "extreme": 1599.0 - 782.0},  # Crippled HalfCheetah
    ),
    "one-skill": Claim(
        "Where one skill suffices (Hopper), the Sa-methods lose nothing against their bases.",
        "Hopper",
        "Hopper shows no gain from the Sa-methods (one skill suffices there).",
        # 47 tasks of 2,000-step episodes (no early end): the protocol's 100 would be 9.4M env steps a run
        episodes={"medium": (20, 10)},
    ),
    "small-k": Claim(
        "SaTESAC keeps its zero-shot return with few contrastive samples K, where CCM (InfoNCE over tasks) degrades.",
        "CrippledHalfCheetah",
        "SaNCE needs a small K (its negatives come from the same task); InfoNCE-style CCM needs a large K "
        "(the log-K bound).",
        pairs=(("satesac", "ccm"),),
        group_by="contrast.k",
    ),
    "skills": Claim(
        "SaCCM learns distinct skills (push as against pick and place) as cube mass and table friction "
        "change, and succeeds more often than TESAC.",
        "Fetch",
        "Panda-gym success rate (train / moderate / extreme): TESAC 0.50 / 0.31 / 0.22, SaCCM 0.93 / 0.57 / "
        "0.36; skills change with cube mass and friction.",
        pairs=(("saccm", "tesac"),),
    ),
}


def source_sweep(claim: str, budget: str) -> Path:
    """The committed sweep file of ``claim`` at ``budget`` (smoke derives its own from the small one)."""
    return SWEEPS / f"{claim}-{'small' if budget == 'smoke' else budget}.yaml"


def budgets_of(claim: str) -> list[str]:
    """The budgets ``claim`` has a sweep file for (smoke runs the small one)."""
    return [b for b in BUDGETS if source_sweep(claim, b).is_file()]


def sweep_file(claim: str, budget: str, out: Path) -> Path:
    """The sweep file this budget runs, copied to ``out/configs/`` (the smoke budget's is derived)."""
    data = yaml.safe_load(source_sweep(claim, budget).read_text())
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


def total_trials(grid: Path) -> int:
    from sami_ray.runtime.experiment import grid_combinations, read_sweep_file

    return len(grid_combinations(read_sweep_file(grid)))
