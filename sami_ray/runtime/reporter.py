"""What a run reports while it trains: TensorBoard scalars, the progress bar and the rates. No Ray.

Rates: ``rates`` covers the whole session; ``steady`` one window for env steps *and* updates, from the
first moment the learner has caught up with the schedule (it owes no more than the lag limit) to the
last result that brought env steps. Updates in that window differ from the schedule's share of its env
steps by at most the lag limit (it owes at most that at both ends), so the two rates agree with the
update-to-data ratio (the random warm-up, a learner catching up after workers raced ahead before the
first episode ended, and the final drain of owed updates are all outside it).
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path

from tqdm import tqdm

from sami_ray import metrics as M
from sami_ray.config import Config


class Reporter:
    def __init__(self, cfg: Config, run_path: Path, env_steps: int, updates: int):
        self.tb = M.ScalarLog(run_path)
        self.log_every_s = cfg.log.log_every_s
        self.bar = tqdm(
            total=cfg.algo.total_env_steps,
            initial=env_steps,
            unit="step",
            dynamic_ncols=True,
            disable=not cfg.log.progress,
            desc=f"{cfg.env.family}/{cfg.algo.method}",
        )
        self.t0, self.steps0, self.updates0 = time.monotonic(), env_steps, updates
        self.window: tuple[float, int, int] | None = None  # (time, env steps, updates) at its start
        self.last: tuple[float, int, int] = (self.t0, env_steps, updates)
        self.recent_returns: deque = deque(maxlen=20)  # for the progress bar: tasks differ a lot
        self.lag_steps = self.lag_sum = self.lag_max = 0

    def episode(self, task_id: int, ret: float, length: int, policy_lag: int, env_steps: int) -> None:
        self.recent_returns.append(ret)
        self.tb.scalars(
            {
                M.RETURN_TASK.format(task=task_id): ret,
                M.RETURN_MEAN: ret,
                M.EPISODE_LENGTH: length,
                M.POLICY_LAG: policy_lag,
            },
            env_steps,
        )

    def acting(self, steps_by_version: list, learner_version: int, env_steps: int) -> None:
        """The lag of each env step a worker call took with its policy (random warm-up steps have none):
        the learner's version as the driver holds it when it books the call, minus the version acted with."""
        lags = [(max(0, learner_version - version), steps) for version, steps in steps_by_version]
        steps = sum(n for _, n in lags)
        total, worst = sum(lag * n for lag, n in lags), max(lag for lag, _ in lags)
        self.lag_steps, self.lag_sum = self.lag_steps + steps, self.lag_sum + total
        self.lag_max = max(self.lag_max, worst)
        self.tb.scalars({M.POLICY_LAG_STEP_MEAN: total / steps, M.POLICY_LAG_STEP_MAX: worst}, env_steps)

    def policy_lag(self) -> dict:
        """This session's lag per acting env step: mean, max and the steps it covers."""
        mean = self.lag_sum / self.lag_steps if self.lag_steps else None
        return {"mean": mean, "max": self.lag_max if self.lag_steps else None, "steps": self.lag_steps}

    def learner(self, metrics: dict, env_steps: int) -> None:
        self.tb.learner_metrics(metrics, env_steps)

    def booked(self, env_steps: int, updates: int, caught_up: bool) -> None:
        """Called after every booked result: starts the steady window once, and moves its end to each
        booking that brings env steps (the final drain of owed updates, after sampling has ended, is not
        the steady regime: in a short run it would count a chunk's updates against no env steps)."""
        now = time.monotonic()
        if self.window is None:
            if caught_up:
                self.window = self.last = (now, env_steps, updates)
        elif env_steps > self.last[1]:
            self.last = (now, env_steps, updates)

    def recent_return(self) -> float:
        """The mean return of the last 20 episodes (nan before the first)."""
        return sum(self.recent_returns) / len(self.recent_returns) if self.recent_returns else float("nan")

    def progress(self, new_steps: int, env_steps: int, updates: int, skipped: int) -> None:
        self.bar.update(new_steps)
        rates = self.rates(env_steps, updates, skipped)
        self.bar.set_postfix(
            sps=f"{rates[M.ENV_STEPS_PER_S]:.0f}", ret20=f"{self.recent_return():.1f}", upd=updates, refresh=False
        )

    def rates(self, env_steps: int, updates: int, skipped: int) -> dict:
        dt = max(time.monotonic() - self.t0, 1e-9)
        rates = {
            M.ENV_STEPS_PER_S: (env_steps - self.steps0) / dt,
            M.UPDATES_PER_S: (updates - self.updates0) / dt,
            M.UPDATES: updates,
            M.SKIPPED_UPDATES: skipped,
        }
        self.tb.scalars(rates, env_steps)
        return rates

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def steady(self) -> dict:
        """The rates between the first caught-up booking and the last one that brought env steps; empty
        where the run never got that far or no env steps came after it (a run too short to measure)."""
        if self.window is None or self.last[1] <= self.window[1]:
            return {}
        (t0, steps0, updates0), (t1, steps1, updates1) = self.window, self.last
        dt = max(t1 - t0, 1e-9)
        return {
            "env_steps_per_s": (steps1 - steps0) / dt,
            "updates_per_s": (updates1 - updates0) / dt,
            "seconds": dt,
            "env_steps": steps1 - steps0,
            "updates": updates1 - updates0,
            "from_env_steps": steps0,
        }

    def replay(self, stats: dict, env_steps: int) -> None:
        self.tb.scalars({M.REPLAY_SIZE: stats["trajectories"], M.REPLAY_TRANSITIONS: stats["transitions"]}, env_steps)

    def evaluation(self, split: str, mean: float, env_steps: int) -> None:
        self.tb.scalars({M.EVAL_RETURN.format(split=split): mean}, env_steps)

    def flush_due(self) -> bool:
        return self.tb.flush_every(self.log_every_s)

    def close(self) -> None:
        self.bar.close()
        self.tb.close()
