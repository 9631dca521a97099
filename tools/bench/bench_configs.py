"""The configs the benchmarks in tools/bench/ measure: schedules, method presets and the manipulation batch."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import yaml

from sami_ray.config import Config, load_config
from tools.common import ROOT

# HalfCheetah: the same network sizes and batch for every system: MLP 256x256, 256 transitions per batch.
SCHEDULES = {
    "utd1": ["algo.train_every=1", "algo.gradient_steps=1"],
    "reference": ["algo.train_every=128", "algo.gradient_steps=16"],
    "reference-manipulation": ["algo.train_every=512", "algo.gradient_steps=16"],
}
COMMON = ["env.family=HalfCheetah", "sac.hidden=[256,256]", "sac.gamma=0.99", "log.progress=false"]
METHOD_PRESETS = {
    # plain SAC: 256 independent transitions
    "sac": ["algo.method=sac", "replay.batch_trajectories=256", "replay.window=1", "replay.burn_in=0"],
    # CPU preset of the encoder methods: 16 windows x 16 steps = 256 transitions, LSTM 64
    "tesac": [
        "algo.method=tesac",
        "encoder.hidden=64",
        "replay.batch_trajectories=16",
        "replay.window=16",
        "replay.burn_in=16",
    ],
    "satesac": [
        "algo.method=satesac",
        "encoder.hidden=64",
        "replay.batch_trajectories=16",
        "replay.window=16",
        "replay.burn_in=16",
        "contrast.k=16",
        "contrast.window=32",
    ],
    # the baselines on TESAC's batch: PEARL's factor MLP at its reference size, the two LSTMs at 64
    "pearl": ["algo.method=pearl", "replay.batch_trajectories=16", "replay.window=16", "replay.burn_in=16"],
    "rnn_sac": [
        "algo.method=rnn_sac",
        "encoder.hidden=64",
        "replay.batch_trajectories=16",
        "replay.window=16",
        "replay.burn_in=16",
    ],
}
# Random-action env steps put in a replay before a learner is timed on its batches: enough for the
# HalfCheetah SAC batch (8 episodes of 1000 steps) and the manipulation one (60 episodes of 50 steps).
SAC_DATA_STEPS = 8000
MANIPULATION_DATA_STEPS = 3000
# The reference code's manipulation batch, on our Fetch task restricted to 4 training tasks.
MANIPULATION = [
    "env.family=Fetch",
    f"env.train_split={'train4'}",
    "sac.hidden=[512,512,512]",
    "encoder.hidden=128",
    "replay.batch_mode=full",
    "replay.batch_trajectories=256",
    "contrast.k=256",
    "contrast.window=0",
    "log.progress=false",
]


def manipulation_tasks_dir() -> str:
    """A copy of configs/tasks whose Fetch file has a 4-task training split ``train4`` (configs untouched)."""
    tmp = Path(tempfile.mkdtemp(prefix="sami-bench-tasks-"))
    for f in (ROOT / "configs" / "tasks").glob("*.yaml"):
        shutil.copy(f, tmp / f.name)
    fetch = yaml.safe_load((tmp / "fetch.yaml").read_text())
    fetch["splits"]["train4"] = {"tasks": fetch["splits"]["train"]["tasks"][:4]}
    (tmp / "fetch.yaml").write_text(yaml.safe_dump(fetch, sort_keys=False))
    return str(tmp)


def config(method: str, schedule: str = "reference", extra: list[str] | None = None, precision: str = "fp32") -> Config:
    extra = (extra or []) + [f"runtime.learner_precision={precision}"]
    if schedule == "reference-manipulation":
        return load_config(None, MANIPULATION + [f"algo.method={method}"] + SCHEDULES[schedule] + extra)
    return load_config(None, COMMON + METHOD_PRESETS[method] + SCHEDULES[schedule] + extra)


def shape_of(method: str) -> str:
    """The batch shape a learner row is measured at: HalfCheetah presets ('-') or the manipulation batch."""
    return "-" if method == "sac" else "reference-manipulation"


def learner_config(method: str, precision: str = "fp32") -> tuple[str, Config]:
    """(batch shape, config) of a learner row: the SAC batch of the reference schedule, or the manipulation one."""
    shape = shape_of(method)
    return shape, config(method, "reference" if shape == "-" else shape, precision=precision)
