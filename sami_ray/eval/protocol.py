"""The evaluation protocol of one checkpoint: every (split, task, episode) of its task sets, run by a
job runner (in this process, or on Ray actors: :mod:`sami_ray.runtime.evaluation`), then the episode
rows and summaries in ``<run>/eval/<checkpoint>/``. ``sami-ray eval`` and a training run's final
evaluation both come here."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from sami_ray.algo.policy import Policy
from sami_ray.config import Config
from sami_ray.eval import store
from sami_ray.eval.evaluate import EpisodeJob, EpisodeResult, EpisodeRunner, episode_jobs, eval_seed
from sami_ray.eval.runs import Run, Weights, acting_weights, checkpoint_steps, run_env
from sami_ray.eval.targets import make_target_env, run_splits
from sami_ray.tasks.tasksets import TaskSet
from sami_ray.types import EnvSpec

# (config, env shapes, (version, weights), task sets, jobs, progress) -> results in any order
JobRunner = Callable[
    [Config, EnvSpec, tuple[int, Weights], dict[str, TaskSet], list[EpisodeJob], bool], list[EpisodeResult]
]


class EvalIncomplete(RuntimeError):
    """Episodes that no evaluation worker could run (their workers were lost, and so were the
    replacements): ``missing`` of ``total`` episodes; nothing of the evaluation is written."""

    def __init__(self, missing: int, total: int, reason: str):
        super().__init__(f"{missing} of {total} evaluation episodes not run: {reason}")
        self.missing, self.total, self.reason = missing, total, reason


def run_in_process(
    cfg: Config,
    env: EnvSpec,
    weights: tuple[int, Weights],
    task_sets: dict[str, TaskSet],
    jobs: list[EpisodeJob],
    progress: bool,
) -> list[EpisodeResult]:
    """Every job here, ``eval.width`` at a time (no Ray: the in-process backend's final evaluation)."""
    policy = Policy(cfg, env)
    policy.load_weights(*weights)
    runner = EpisodeRunner(policy, lambda split: make_target_env(cfg, task_sets[split]), cfg.eval.width)
    with tqdm(total=len(jobs), desc="eval", unit="episode", disable=not progress, dynamic_ncols=True) as bar:
        try:
            return runner.run(jobs, on_result=lambda _: bar.update())
        finally:
            runner.close()


def evaluate_checkpoint(
    run: Run,
    ckpt: Path,
    task_sets: dict[str, TaskSet],
    episodes: int,
    run_jobs: JobRunner = run_in_process,
    weights: tuple[int, Weights] | None = None,
    progress: bool = True,
) -> dict:
    """Evaluates ``ckpt`` of ``run`` on ``task_sets``; writes ``<run>/eval/<ckpt>/``; returns per split
    ``{"mean", "tasks", "episodes", ..., "per_task" (task id -> mean return)}`` of the splits evaluated now."""
    jobs = episode_jobs({s: len(ts) for s, ts in task_sets.items()}, episodes, eval_seed(run.seed))
    if not jobs:
        return {}
    results = run_jobs(run.cfg, run_env(run), weights or acting_weights(ckpt), task_sets, jobs, progress)
    results.sort(key=lambda r: (r.split, r.task_id, r.episode))
    meta = {
        "method": run.method,
        "family": run.family,
        "run_seed": run.seed,
        "checkpoint": ckpt.name,
        "env_steps": checkpoint_steps(ckpt),
    }
    rows = store.to_rows(results, meta)
    table = store.write_episodes(run.path / "eval" / ckpt.name, rows)
    per_split = store.write_summaries(run.path / "eval" / ckpt.name, table)
    per_task, _ = store.summarize(rows)
    return {s: {**per_split[s], "per_task": {t: v["return_mean"] for t, v in per_task[s].items()}} for s in task_sets}


def evaluate_final(
    cfg: Config, ckpt: Path, weights: tuple[int, Weights], episodes: int, run_jobs: JobRunner | None = None
) -> dict:
    """A training run's final evaluation: ``cfg.env.eval_splits`` of its last checkpoint ``ckpt``."""
    run = Run(Path(ckpt).parent.parent, cfg)
    splits = run_splits(cfg, None, run.path)
    return evaluate_checkpoint(
        run, Path(ckpt), splits, episodes, run_jobs or run_in_process, weights, progress=cfg.log.progress
    )
