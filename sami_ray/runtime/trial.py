"""One Tune trial = one full run: the driver loop of ``sami-ray train`` inside a Tune function trainable.

The trial's placement group has one bundle for the trial's driver (this function) and one per nested
actor (replay, learner, each rollout worker); :func:`trial_placement` puts every actor into its bundle,
so trials that fill a cluster never starve their own actors. Every checkpoint the run writes is
reported to Tune as that same directory (``tune.report(metrics, checkpoint=...)``). A trial that Tune
restarts with a checkpoint either continues its own run directory, or, when the checkpoint came from
another trial (Population Based Training's exploit step), adopts that trial's learner state with its
own, mutated, hyper-parameters and records the step in ``<run>/exploits.jsonl``.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import ray
from ray import tune
from ray.util.placement_group import get_current_placement_group
from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

from sami_ray.checkpoint import list_checkpoints
from sami_ray.config import (
    Config,
    config_from_dict,
    family_label,
    learner_resources,
    load_config,
    merge_overrides,
    to_dict,
    to_yaml,
)
from sami_ray.preflight import check_runnable
from sami_ray.rundir import is_completed, read_summary
from sami_ray.runtime.driver import Placement, run
from sami_ray.runtime.result_storage import upload_run_results
from sami_ray.stopping import guard_swallowed_stops

ORIGIN_FILE = "trial.json"  # written into each reported checkpoint: which trial and run made it
EXPLOITS_FILE = "exploits.jsonl"  # one line per adopted checkpoint of another trial
ROLES = ("driver", "replay", "learner", "worker")
DEFAULT_RESOURCES = {"driver": {"CPU": 1.0}, "replay": {"CPU": 0.5}, "learner": {"CPU": 1.0}, "worker": {"CPU": 1.0}}


# grid or search axes over whole base configs (resolved on the submitter): config files, or presets by name
BASE_AXIS, PRESET_AXIS = "base", "preset"


def trial_config(bases: dict, fields: dict, runs_root: Path, trial_id: str = "check") -> Config:
    """The run config of one trial: its base config (``bases[fields["base"]]`` or ``bases[fields["preset"]]``,
    else ``bases[""]``) with the trial's field values, writing into
    ``runs_root/<family>-<method>-s<seed>-<trial id>`` inside the Ray cluster it runs in."""
    fields = dict(fields)
    base = bases[fields.pop(BASE_AXIS, None) or fields.pop(PRESET_AXIS, "")]
    data = merge_overrides(base, [f"{k}={json.dumps(v)}" for k, v in fields.items()])
    cfg = config_from_dict(data)
    name = f"{family_label(cfg).lower()}-{cfg.algo.method}-s{cfg.algo.seed}-{trial_id}"
    return config_from_dict(
        merge_overrides(
            data,
            [f"log.root={json.dumps(str(runs_root))}", f"log.name={name}", "log.progress=false", "runtime.address=''"],
        )
    )


def trial_bundles(num_workers: int, resources: dict, learner_extra: dict | None = None) -> list[dict]:
    """Driver, replay, learner, then one bundle per rollout worker (in the order trial_placement uses).
    The learner's bundle is the experiment file's, else its CPU plus ``runtime.learner_resources``."""
    res = {role: dict(resources.get(role, DEFAULT_RESOURCES[role])) for role in ROLES}
    if "learner" not in resources:
        res["learner"].update(learner_extra or {})
    return [res["driver"], res["replay"], res["learner"]] + [dict(res["worker"]) for _ in range(num_workers)]


def trial_resources(cfg: Config, resources: dict, strategy: str = "PACK") -> tune.PlacementGroupFactory:
    bundles = trial_bundles(cfg.runtime.num_workers, resources, learner_resources(cfg))
    return tune.PlacementGroupFactory(bundles, strategy=strategy)


def trial_placement() -> Placement:
    """(role, index) -> Ray actor options that place the actor into its bundle of this trial's group."""
    pg = get_current_placement_group()
    first = {"replay": 1, "learner": 2, "worker": 3}

    def place(role: str, index: int) -> dict:
        bundle_index = first[role] + (index if role == "worker" else 0)
        bundle = dict(pg.bundle_specs[bundle_index])
        return {
            "num_cpus": bundle.pop("CPU", 0),
            "num_gpus": bundle.pop("GPU", 0),
            "resources": bundle,
            "scheduling_strategy": PlacementGroupSchedulingStrategy(
                pg, placement_group_bundle_index=bundle_index, placement_group_capture_child_tasks=True
            ),
        }

    return place


def _metrics(info: dict, run_dir: Path) -> dict:
    """Flat Tune metrics from a periodic checkpoint's info or from the final run summary."""
    c = info["counters"]
    out = {
        "env_steps": c["env_steps"],
        "updates": c["updates"],
        "episodes": c["episodes"],
        "run_dir": str(run_dir),
        "final": "status" in info,
    }
    out["return_recent"] = info.get("return_recent", float("nan"))  # mean of the last 20 episodes' returns
    if "status" in info:
        out["status"] = info["status"]
    for split, result in info.get("eval", {}).items():
        out[f"eval/{split}/return_mean"] = result["mean"]
    return out


class CheckpointReporter:
    """The driver's ``on_checkpoint``: marks the checkpoint with its trial and reports it to Tune. With
    ``results_uri``, the run's result files go there before the final report (after which a scheduler
    may stop the trial), or, for a run that ends without a checkpoint, by :meth:`upload` afterwards."""

    def __init__(self, trial_id: str, run_dir: Path, results_uri: str = ""):
        self.trial_id, self.run_dir, self.results_uri = trial_id, run_dir, results_uri
        self.uploaded = False

    def upload(self) -> None:
        if self.results_uri and not self.uploaded:
            upload_run_results(self.run_dir, f"{self.results_uri}/{self.run_dir.name}")
            self.uploaded = True

    def __call__(self, path: Path, info: dict) -> None:
        (path / ORIGIN_FILE).write_text(json.dumps({"trial_id": self.trial_id, "run_dir": str(self.run_dir)}))
        if "status" in info:  # the final report: summary.json and the evaluation are written
            self.upload()
        tune.report(_metrics(info, self.run_dir), checkpoint=tune.Checkpoint.from_directory(str(path)))


def _install(checkpoint_dir: Path, run_dir: Path, cfg: Config) -> dict:
    """Makes ``checkpoint_dir`` the run's only checkpoint, with ``cfg`` as its config; its counters."""
    for own in list_checkpoints(run_dir):
        shutil.rmtree(own)
    counters = json.loads((checkpoint_dir / "counters.json").read_text())
    target = run_dir / "checkpoints" / f"ckpt-{counters['env_steps']:012d}"
    shutil.copytree(checkpoint_dir, target)
    (run_dir / "config.yaml").write_text(to_yaml(cfg))
    return counters


def _adopt(checkpoint_dir: Path, origin: dict, run_dir: Path, cfg: Config) -> None:
    """Makes another trial's checkpoint this run's newest; this trial keeps its own replay data."""
    counters = _install(checkpoint_dir, run_dir, cfg)  # the mutated hyper-parameters from now on
    with open(run_dir / EXPLOITS_FILE, "a") as fh:
        fh.write(
            json.dumps(
                {
                    "from_trial": origin["trial_id"],
                    "from_run_dir": origin["run_dir"],
                    "env_steps": counters["env_steps"],
                    "time": time.time(),
                }
            )
            + "\n"
        )


def prepare_run_dir(run_dir: Path, checkpoint: tune.Checkpoint | None, trial_id: str, cfg: Config) -> Path | None:
    """The run directory to resume, or None for a fresh start (a start that never checkpointed is
    discarded, so that its replay log is not replayed into a run whose counters start at zero). A run
    directory without the checkpoint Tune gives back is rebuilt from it."""
    if checkpoint is not None:
        with checkpoint.as_directory() as d:
            origin = json.loads((Path(d) / ORIGIN_FILE).read_text())
            if origin["trial_id"] != trial_id:
                _adopt(Path(d), origin, run_dir, cfg)
            elif not list_checkpoints(run_dir):
                # the run directory is gone (another node, or deleted) and Tune's copy on log.storage
                # stands: the run resumes from it, with an empty replay that fills again
                _install(Path(d), run_dir, cfg)
    if list_checkpoints(run_dir):
        return run_dir
    if run_dir.exists():
        shutil.rmtree(run_dir)
    return None


def _what_runs(cfg: Config) -> dict:
    """The config without the sections that say where and how a run ran (log, runtime), not what."""
    return {k: v for k, v in to_dict(cfg).items() if k not in ("log", "runtime")}


def completed_run_like(cfg: Config, reuse_root: Path) -> Path | None:
    """A completed run directory right under ``reuse_root`` whose config is this trial's in every
    section but log and runtime (a changed default or base file makes it another run)."""
    want = _what_runs(cfg)
    for config_file in sorted(reuse_root.glob("*/config.yaml")):
        if is_completed(config_file.parent) and _what_runs(load_config(config_file)) == want:
            return config_file.parent
    return None


def _wait_for_previous_actors(run_name: str, timeout_s: float = 60.0) -> None:
    """A restarted trial reuses its run's actor names: wait until the stopped trial's actors are gone."""
    deadline = time.monotonic() + timeout_s
    prefix = f"sami-ray/{run_name}/"
    while any(n.startswith(prefix) for n in ray.util.list_named_actors()) and time.monotonic() < deadline:
        time.sleep(0.5)


def train_trial(
    config: dict, bases: dict, runs_root: str, eval_episodes: int = 1, results_uri: str = "", reuse_root: str = ""
) -> None:
    """The Tune function trainable. ``config`` holds the trial's field values (``section.field``);
    ``bases`` the base configs as data, so that no trial reads the submitter's files; ``results_uri``
    (on ``log.storage``) gets a copy of the run's result files when the run ends; a completed run
    under ``reuse_root`` with this trial's config is copied in and reported instead of trained."""
    guard_swallowed_stops()  # Ray ends a finished trial's process with SIGTERM
    trial_id = tune.get_context().get_trial_id()
    cfg = trial_config(bases, config, Path(runs_root), trial_id)
    run_dir = Path(cfg.log.root) / cfg.log.name
    reused = completed_run_like(cfg, Path(reuse_root)) if reuse_root and not list_checkpoints(run_dir) else None
    if reused is not None:
        shutil.copytree(reused, run_dir, dirs_exist_ok=True)
        CheckpointReporter(trial_id, run_dir, results_uri).upload()
        tune.report({**_metrics(read_summary(run_dir), run_dir), "reused_from": str(reused)})
        return
    resume = prepare_run_dir(run_dir, tune.get_checkpoint(), trial_id, cfg)
    _wait_for_previous_actors(cfg.log.name)
    # the trial's one check before its run; its learner's bundle is reserved, so this node's GPUs are not asked
    check_runnable(cfg, resume, learner_placed=True)
    reporter = CheckpointReporter(trial_id, run_dir, results_uri)
    run(cfg, resume=resume, eval_episodes=eval_episodes, placement=trial_placement(), on_checkpoint=reporter)
    reporter.upload()
