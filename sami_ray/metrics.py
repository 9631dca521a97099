"""Metric names and the TensorBoard writer. The x-axis of every scalar is environment steps."""

from __future__ import annotations

import time
from pathlib import Path

RETURN_TASK = "return/task_{task}"
RETURN_MEAN = "return/mean"
EPISODE_LENGTH = "episode/length"
LOSS = "losses/{name}"  # critic, actor, alpha, encoder_td, contrastive
ALPHA = "charts/alpha"
CONTRAST_WEIGHT = "charts/contrastive_weight"
Q_MEAN = "charts/q_mean"
ENTROPY = "charts/entropy"
REPLAY_SIZE = "replay/trajectories"
REPLAY_TRANSITIONS = "replay/transitions"
ENV_STEPS_PER_S = "perf/env_steps_per_s"
UPDATES_PER_S = "perf/updates_per_s"
UPDATES = "perf/updates"
POLICY_LAG = "perf/policy_lag_versions"
POLICY_LAG_STEP_MEAN = "perf/policy_lag_per_step_mean"  # of one worker call's acting steps
POLICY_LAG_STEP_MAX = "perf/policy_lag_per_step_max"
SKIPPED_UPDATES = "perf/skipped_updates"
EVAL_RETURN = "eval/{split}/return_mean"

LEARNER_LOSSES = ("critic", "actor", "alpha", "encoder_td", "contrastive")


class ScalarLog:
    """TensorBoard scalars under ``<run>/tb``; created lazily so a dry run writes nothing."""

    def __init__(self, run_dir: Path):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(Path(run_dir) / "tb"))
        self.last_flush = time.monotonic()

    def scalars(self, values: dict[str, float], step: int) -> None:
        for key, value in values.items():
            self.writer.add_scalar(key, value, step)

    def learner_metrics(self, metrics: dict[str, float], step: int) -> None:
        out = {LOSS.format(name=k): v for k, v in metrics.items() if k in LEARNER_LOSSES}
        for key, name in (
            ("alpha_value", ALPHA),
            ("contrastive_weight", CONTRAST_WEIGHT),
            ("q", Q_MEAN),
            ("entropy", ENTROPY),
        ):
            if key in metrics:
                out[name] = metrics[key]
        self.scalars(out, step)

    def flush_every(self, seconds: float) -> bool:
        if time.monotonic() - self.last_flush < seconds:
            return False
        self.writer.flush()
        self.last_flush = time.monotonic()
        return True

    def close(self) -> None:
        self.writer.close()
