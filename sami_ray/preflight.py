"""Checks a valid config must still pass before a run starts: they need the task sets, the environment's
shapes, the file system, this machine or a checkpoint. Every failure is one :class:`ConfigError` line.

Nothing here writes a file or starts Ray, so ``sami-ray train --dry-run`` runs all of it. The entry point
is :func:`check_runnable`, called once at the start of each run by what starts it: the CLI (train,
``--resume``, ``--dry-run``) and a Tune trial (:mod:`sami_ray.runtime.trial`), never by the config or the
run directory below.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import yaml

from sami_ray.config import Config, ConfigError, learner_resources, to_dict

# What a resume may not change: the run's identity (it names the run directory), whatever the shapes.
IDENTITY_FIELDS = (("env", "family"), ("algo", "method"))
# Config fields that decide a network's shape: what a resume may not change either.
SHAPE_FIELDS = (
    ("env", "expose_context"),
    ("sac", "hidden"),
    ("encoder", "hidden"),
    ("encoder", "context_dim"),
    ("encoder", "key_projection"),
)


def check_runnable(cfg: Config, resume: str | Path | None = None, learner_placed: bool = False) -> None:
    """The checks a loaded config must still pass before a run (or a sweep's trial) starts; cheapest first.

    ``load_config`` checks each field and the fields against each other; this adds what needs more
    than the config: ``env.train_split`` and every ``env.eval_splits`` entry exist in the family's task
    sets; the environment builds with a flat Box space; ``replay.capacity_bytes`` holds at least two
    trajectories of ``max_episode_steps`` per task; ``runtime.device=cuda`` has a GPU on a local run;
    ``log.root`` is (or can become) a writable directory; and with ``resume`` (a run directory), it has
    a readable checkpoint whose network shapes match this config. ``learner_placed``: the learner's
    resources are already reserved elsewhere (a Tune trial's placement-group bundle, on whichever node
    holds it), so this machine's GPUs and resources are not asked. Raises a one-line ConfigError (or
    TaskError for a broken task file); writes nothing and starts no Ray, so ``--dry-run`` runs it too.
    """
    _check_splits(cfg)
    env = _probe(cfg)
    _check_replay_fits(cfg, env)
    if not learner_placed:
        _check_device(cfg)
    if resume is None:
        _check_log_root(cfg)
    else:
        from sami_ray.rundir import refuse_if_in_use

        refuse_if_in_use(Path(resume), f"--resume {resume}")
        _check_resume_compatible(cfg, env, Path(resume))


def _check_splits(cfg: Config) -> None:
    from sami_ray.config import task_document, task_family
    from sami_ray.tasks.tasksets import parse_task_sets

    family = task_family(cfg)
    splits = parse_task_sets(family.name, task_document(cfg), family.features(), cfg.env.task_file or family.name)
    allowed = ", ".join(splits)
    if cfg.env.train_split not in splits:
        raise ConfigError(
            f"env.train_split={cfg.env.train_split!r} is not a split of {family.name}: choose one of {allowed}"
        )
    for split in cfg.env.eval_splits:
        if split not in splits:
            raise ConfigError(f"env.eval_splits: {split!r} is not a split of {family.name}: choose from {allowed}")


def _probe(cfg: Config):
    from sami_ray.algo.task_envs import probe_env

    try:
        return probe_env(cfg)
    except ValueError as err:
        raise ConfigError(str(err).splitlines()[0]) from None


def _check_replay_fits(cfg: Config, env) -> None:
    from sami_ray.replay.buffer import effective_capacity

    try:
        effective_capacity(cfg, env)
    except ValueError as err:
        raise ConfigError(
            f"{str(err).splitlines()[0]} (one trajectory is up to {env.max_episode_steps} steps)"
        ) from None


def _check_device(cfg: Config) -> None:
    """A local run's learner can only be scheduled on resources this machine has: a GPU it has, and no
    custom resource (those are declared by a cluster's nodes; a cluster's may be elsewhere)."""
    if cfg.runtime.address:
        return
    extra = learner_resources(cfg)
    custom = sorted(set(extra) - {"GPU"})
    if custom:
        raise ConfigError(
            f"runtime.learner_resources: a local run has no resource {custom[0]!r} (cluster nodes "
            f"declare those): join a cluster with runtime.address or drop it"
        )
    if cfg.runtime.device != "cuda" and "GPU" not in extra:
        return
    import torch

    if torch.cuda.device_count() < extra.get("GPU", 1):
        what = "runtime.device=cuda" if cfg.runtime.device == "cuda" else "runtime.learner_resources GPU"
        raise ConfigError(f"{what} but this machine has no usable CUDA GPU: use cpu or auto")


def _check_log_root(cfg: Config) -> None:
    """The run directory can be made: log.root is (or can become) a writable directory, and the named
    run directory is not a file."""
    root = Path(cfg.log.root)
    existing = next(p for p in [root, *root.absolute().parents] if p.exists())
    if not existing.is_dir():
        raise ConfigError(f"log.root={cfg.log.root}: {existing} is not a directory")
    if not _can_make_dirs_in(existing):
        raise ConfigError(f"log.root={cfg.log.root}: cannot make directories in {existing}")
    if not cfg.log.name:
        return  # a default name is new
    target = root / cfg.log.name
    if target.exists() and not target.is_dir():
        raise ConfigError(f"log.name={cfg.log.name}: {target} exists and is not a directory")
    from sami_ray.rundir import refuse_if_used

    refuse_if_used(target, cfg.log.name)


def _can_make_dirs_in(directory: Path) -> bool:
    """os.access says yes to root everywhere (even /proc): try it, leaving nothing behind."""
    if not os.access(directory, os.W_OK | os.X_OK):
        return False
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".sami-ray-probe-", dir=directory))
    except OSError:
        return False
    return True


def _check_resume_compatible(cfg: Config, env, run_dir: Path) -> None:
    """There is a readable checkpoint, it was written by the same family and method (two methods can
    build the same shapes: TESAC and SaTESAC differ in their losses only), and its network shapes are the
    ones this config builds (else the learner could not load its weights); else a one-line error naming
    the changed fields."""
    from sami_ray.checkpoint import list_checkpoints, network_shapes, newest_readable

    found = newest_readable(run_dir)
    if found is None:
        count = len(list_checkpoints(run_dir))
        raise ConfigError(
            f"--resume {run_dir}: no readable checkpoint to resume from ({count} unreadable)"
            if count
            else f"--resume {run_dir}: no checkpoint yet: the run stopped before its first one; start a new run instead"
        )
    path, (state, _, config_yaml) = found
    saved = to_dict_or_empty(config_yaml)
    now = to_dict(cfg)
    renamed = [
        f"{s}.{f}: {saved[s][f]!r} -> {now[s][f]!r}"
        for s, f in IDENTITY_FIELDS
        if f in saved.get(s, {}) and saved[s][f] != now[s][f]
    ]
    if renamed:
        raise ConfigError(
            f"--resume {run_dir}: {'; '.join(renamed)}: a resume continues the same run; start a "
            f"new run for another family or method"
        )
    if network_shapes(state) == network_shapes(_fresh_learner_state(cfg, env)):
        return
    changed = [
        f"{s}.{f}: {saved.get(s, {}).get(f)!r} -> {now[s][f]!r}"
        for s, f in SHAPE_FIELDS
        if saved.get(s, {}).get(f) != now[s][f]
    ]
    detail = "; ".join(changed) or "the environment's observation or action size changed"
    raise ConfigError(
        f"--resume {run_dir}: checkpoint {path.name} has other network shapes than this "
        f"config ({detail}); a resume keeps the run's network sizes"
    )


def _fresh_learner_state(cfg: Config, env) -> dict:
    import torch

    from sami_ray.algo.learner import Learner

    rng = torch.get_rng_state()
    try:
        return Learner(cfg, env, "cpu").state_dict()
    finally:
        torch.set_rng_state(rng)  # building it seeds torch; the caller's random stream stays as it was


def to_dict_or_empty(config_yaml: str) -> dict:
    try:
        data = yaml.safe_load(config_yaml)
    except yaml.YAMLError:
        return {}
    return data if isinstance(data, dict) else {}
