"""One typed, frozen configuration for a run, validated once at load.

A YAML file in ``configs/`` gives any subset of the fields below; ``--set a.b=value`` overrides single
fields. Every field carries its help text and its allowed range in ``metadata``; ``load_config`` rejects
an unknown key, a wrong type, NaN or +-inf, or an out-of-range value with a one-line :class:`ConfigError`
naming the field and what is allowed. The checks that need the task sets, the environment's shapes,
this machine or a checkpoint are :func:`sami_ray.preflight.check_runnable`, called once by whoever starts
a run. The resolved config is saved with every run and checkpoint.

A file builds on another with ``base: other.yaml`` (relative to the file), or on a preset with
``preset: <family>[-<method>][-cpu]`` (``--preset`` on the command line stands for the file's own key):
e.g. ``preset: halfcheetah-satesac-cpu``, HalfCheetah sized for a 2-core machine with
``algo.method=satesac``; ``halfcheetah`` alone is the family's reference scale (:mod:`sami_ray.presets`).
The base's values come first; the file's other keys, then ``--set``, apply on top. A file names one base,
a file or a preset.

This module imports nothing above it (only ``fieldspec``, ``config_choices``, ``presets`` and the task
families). The allowed
choices come from where they are defined: samplers from ``ContrastSampler`` and loss forms from
``LOSS_FORMS`` (``sami_ray.config_choices``, each checked against its implementation by the tests), families
from ``FAMILIES``, methods from ``METHOD_SAMPLER``.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sami_ray.config_choices import LOSS_FORMS, ContextKind, ContrastSampler
from sami_ray.fieldspec import SIZE_MAX, ConfigError, coerce, short
from sami_ray.fieldspec import setting as _f
from sami_ray.presets import preset as _preset


@dataclass(frozen=True)
class MethodParts:
    """What a method is made of: its contrastive sampler, its context kind and what that kind's encoder
    reads per step (``sami_ray.inputs``). The kinds' networks and maths are ``sami_ray.algo.contexts``."""

    sampler: ContrastSampler
    context: ContextKind
    inputs: str = "action_obs"


METHOD_PARTS = {
    "sac": MethodParts(ContrastSampler.NONE, ContextKind.NONE),
    "tesac": MethodParts(ContrastSampler.NONE, ContextKind.SHARED_LSTM),
    "ccm": MethodParts(ContrastSampler.CROSS_TASK, ContextKind.SHARED_LSTM),
    "satesac": MethodParts(ContrastSampler.SANCE, ContextKind.SHARED_LSTM),
    "saccm": MethodParts(ContrastSampler.SA_INFONCE, ContextKind.SHARED_LSTM),
    "rnn_sac": MethodParts(ContrastSampler.NONE, ContextKind.PER_NETWORK_LSTM, "action_reward_obs"),
    "pearl": MethodParts(ContrastSampler.NONE, ContextKind.GAUSSIAN_FACTORS, "transition"),
}
METHOD_SAMPLER = {m: parts.sampler for m, parts in METHOD_PARTS.items()}
METHODS = tuple(METHOD_PARTS)
SAMPLERS = tuple(s.value for s in ContrastSampler)
WEIGHT_RULES = ("return_gap", "constant")
BATCH_MODES = ("window", "full")
PRECISIONS = ("fp32", "bf16")


@dataclass(frozen=True)
class EnvConfig:
    family: str = _f(
        "HalfCheetah",
        "task family: one registered as sami/<family>-v0 (see `sami-ray envs`), mujoco (env.id with "
        "env.features), package.module:factory, or an entry point of the sami_ray.families group",
    )
    id: str = _f("", "env.family=mujoco: the gymnasium MuJoCo environment id", omit_default=True)
    features: tuple[str, ...] = _f(
        (),
        "env.family=mujoco: the randomized features, each [name=]kind[:target+...] with kind mass "
        "(bodies), damping (joints), friction (geoms) or cripple (actuators); no targets = all",
        omit_default=True,
    )
    task_file: str = _f(
        "",
        "the task-set file (relative to the config file that names it, to the working directory in "
        "--set); empty = the family's own",
        omit_default=True,
    )
    train_split: str = _f("train", "task split the agent trains on", nonempty=True)
    eval_splits: tuple[str, ...] = _f(("train", "moderate", "extreme"), "splits evaluated zero-shot")
    max_episode_steps: int = _f(0, "episode length; 0 = the family's default", low=0)
    expose_context: bool = _f(False, "append the true feature values to observations (oracle baseline)")
    early_termination: str = _f(
        "reference",
        "end episodes when a Hopper/Walker/Humanoid/Ant falls: "
        "reference = as the reference (never for Hopper, Walker, SlimHumanoid; "
        "gymnasium's for Ant), enabled, disabled",
        choices=("reference", "enabled", "disabled"),
    )
    crash_probability: float = _f(0.0, "fault injection: probability that an env step raises", low=0.0, high=1.0)
    crash_workers: tuple[int, ...] = _f(
        (), "fault injection: worker ids whose envs crash; empty = all", items={"low": 0}
    )


@dataclass(frozen=True)
class AlgoConfig:
    method: str = _f("satesac", "which method to train", choices=METHODS)
    seed: int = _f(0, "seed of everything: envs, networks, sampling", low=0)
    total_env_steps: int = _f(100_000, "environment steps over all tasks before the run stops", low=1)
    learning_starts: int = _f(2_000, "uniform-random env steps (all tasks together) before learning", low=0)
    train_every: int = _f(128, "env steps between training rounds", low=1)
    gradient_steps: int = _f(16, "gradient steps per training round", low=1)


@dataclass(frozen=True)
class SACConfig:
    gamma: float = _f(0.95, "discount", low=0.0, high=1.0, low_open=True)
    tau: float = _f(0.05, "Polyak rate of the target critics per gradient step", low=0.0, high=1.0, low_open=True)
    lr: float = _f(1e-3, "Adam learning rate of actor, critics and alpha", low=0.0, high=1.0, low_open=True)
    hidden: tuple[int, ...] = _f(
        (512, 512, 512),
        "MLP hidden sizes of the actor and each critic",
        items={"low": 1, "high": SIZE_MAX},
        nonempty=True,
    )
    init_alpha: float = _f(1.0, "initial entropy coefficient", low=0.0, high=1e3, low_open=True)
    target_entropy_scale: float = _f(1.0, "target entropy = -scale * dim(A)", low=0.0, high=100.0)


@dataclass(frozen=True)
class EncoderConfig:
    hidden: int = _f(128, "LSTM hidden size", low=1, high=SIZE_MAX)
    context_dim: int = _f(6, "context embedding size", low=1, high=SIZE_MAX)
    momentum_tau: float = _f(0.05, "Polyak rate of the momentum (key) encoder", low=0.0, high=1.0, low_open=True)
    lr: float = _f(1e-3, "Adam learning rate of the encoder", low=0.0, high=1.0, low_open=True)
    key_projection: bool = _f(False, "bias-free Linear(D, D) on the contrastive keys")


@dataclass(frozen=True)
class PEARLConfig:
    latent_dim: int = _f(5, "algo.method=pearl: size of the latent task variable z", low=1, high=SIZE_MAX)
    hidden: tuple[int, ...] = _f(
        (200, 200, 200),
        "algo.method=pearl: MLP hidden sizes of the factor network",
        items={"low": 1, "high": SIZE_MAX},
        nonempty=True,
    )
    kl_lambda: float = _f(
        0.1, "algo.method=pearl: weight of KL(q(z|c) || N(0, I)) in the encoder's loss", low=0.0, high=1e3
    )


@dataclass(frozen=True)
class ContrastConfig:
    sampler: str = _f("auto", "contrastive sampler; auto = the method's own", choices=("auto",) + SAMPLERS)
    form: str = _f("nce", "estimator: binary NCE (reference) or K-sample softmax InfoNCE", choices=LOSS_FORMS)
    k: int = _f(16, "contrastive batch size in trajectories", low=2, high=SIZE_MAX)
    negative_ratio: float = _f(
        0.5, "fraction of the K trajectories used as negatives", low=0.0, high=1.0, low_open=True
    )
    temperature: float = _f(0.1, "cosine-similarity temperature", low=0.0, high=100.0, low_open=True)
    weight_coef: float = _f(0.1, "loss weight: clip(coef * return gap, 0, 1), or coef for CCM", low=0.0, high=1e3)
    weight_rule: str = _f("auto", "auto = constant for ccm, return_gap otherwise", choices=("auto",) + WEIGHT_RULES)
    window: int = _f(64, "time steps per contrastive trajectory (0 = whole trajectory)", low=0)


@dataclass(frozen=True)
class ReplayConfig:
    capacity_per_task: int = _f(100, "trajectories kept per task (ring)", low=1)
    capacity_bytes: int = _f(4 << 30, "upper bound of stored trajectory bytes over all tasks", low=1 << 20)
    batch_mode: str = _f("window", "RL batch: sequence windows (+burn-in) or whole trajectories", choices=BATCH_MODES)
    batch_trajectories: int = _f(16, "trajectories (windows) per RL batch", low=1, high=SIZE_MAX)
    window: int = _f(32, "time steps per RL window (batch_mode=window)", low=1)
    burn_in: int = _f(16, "LSTM burn-in steps before each window, from the stored state", low=0)
    state_stride: int = _f(16, "acting-time LSTM state stored every N steps", low=1)
    durable: bool = _f(
        True, "log every acknowledged trajectory to <run>/replay (Arrow) and reload it on restart or resume"
    )
    fsync: bool = _f(False, "fsync the replay log before each acknowledgement (survives power loss, slower)")
    snapshot_every: int = _f(0, "inserts between replay snapshots that bound the log; 0 = one ring's worth", low=0)


@dataclass(frozen=True)
class RuntimeConfig:
    backend: str = _f(
        "ray",
        "ray = actors on Ray; inprocess = the same parts in one process, no Ray "
        "(debugging, fast tests; one worker at a time)",
        choices=("ray", "inprocess"),
    )
    address: str = _f("", "Ray address to join; empty = start Ray in-process")
    num_cpus: int = _f(0, "CPUs for the in-process Ray; 0 = all of this machine's", low=0)
    num_workers: int = _f(1, "rollout worker actors", low=1, high=SIZE_MAX)
    envs_per_worker: int = _f(4, "environments stepped together per worker (batched inference)", low=1, high=SIZE_MAX)
    chunk_steps: int = _f(200, "env steps per worker call between weight pick-ups", low=1)
    max_policy_lag: int = _f(
        0,
        "most learner updates the acting weights may trail the learner by, at every env step: "
        "workers switch to new weights at once (mid-episode), calls shrink to fit and the learner "
        "waits for them; 0 = no bound (weights change between episodes)",
        low=0,
    )
    max_inflight_inserts: int = _f(4, "trajectory inserts a worker may have unacknowledged", low=1)
    max_actor_restarts: int = _f(-1, "restarts Ray may make of a crashed actor; -1 = unlimited", low=-1)
    max_consecutive_skips: int = _f(100, "non-finite updates in a row that stop the run", low=1)
    learner_threads: int = _f(1, "torch threads of the learner actor", low=1, high=SIZE_MAX)
    device: str = _f("cpu", "torch device of the learner", choices=("cpu", "cuda", "auto"))
    learner_resources: tuple[str, ...] = _f(
        (),
        "Ray resources the learner actor (and its bundle in a Tune "
        "trial) asks for beside its CPUs, as NAME=AMOUNT: e.g. "
        "[GPU=1] or a custom [learner=1] that only learner nodes have",
    )
    learner_precision: str = _f(
        "fp32",
        "learner arithmetic: fp32, or bf16 mixed precision (bf16 matmuls, "
        "fp32 weights, optimisers and losses; ~2.5x on CPUs with AMX)",
        choices=PRECISIONS,
    )


EVAL_WIDTH_MAX = 1024


@dataclass(frozen=True)
class EvalConfig:
    episodes: int = _f(
        100, "episodes per task in the run's final zero-shot evaluation (the paper's 100); 0 = none", low=0
    )
    workers: int = _f(0, "evaluation worker actors; 0 = one per CPU of the cluster", low=0)
    width: int = _f(
        16,
        "episodes each evaluation worker runs in lockstep, one policy call per step for "
        "all (speed only: an episode's result does not depend on it)",
        low=1,
        high=EVAL_WIDTH_MAX,
    )


@dataclass(frozen=True)
class LogConfig:
    root: str = _f(
        "runs",
        "directory under which run directories are made; inside a Ray job a relative "
        "root is taken under $SAMI_RAY_RESULTS (default ~/sami-ray-results)",
        nonempty=True,
    )
    storage: str = _f(
        "",
        "sweeps and searches: an absolute path every node shares or a URI (s3://, gs://, "
        "file://) where Tune keeps the experiment (its checkpoints, index.parquet, each "
        "trial's results); empty = log.root",
    )
    name: str = _f("", "run directory name, relative to log.root; empty = <family>-<method>-<time>-<random>")
    log_every_s: float = _f(
        10.0, "seconds between TensorBoard flushes of scalars", low=0.0, high=86400.0, low_open=True
    )
    checkpoint_every: int = _f(0, "env steps between checkpoints; 0 = only at the end", low=0)
    keep_checkpoints: int = _f(3, "newest checkpoints kept", low=1)
    progress: bool = _f(True, "show a progress bar")


@dataclass(frozen=True)
class Config:
    env: EnvConfig = field(default_factory=EnvConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    contrast: ContrastConfig = field(default_factory=ContrastConfig)
    pearl: PEARLConfig = field(default_factory=PEARLConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    log: LogConfig = field(default_factory=LogConfig)


# ---- what a method is made of ---------------------------------------------------------------------
def method_parts(cfg: Config) -> MethodParts:
    return METHOD_PARTS[cfg.algo.method]


def uses_encoder(cfg: Config) -> bool:
    return method_parts(cfg).context is not ContextKind.NONE


def contrast_sampler(cfg: Config) -> str:
    return METHOD_SAMPLER[cfg.algo.method].value if cfg.contrast.sampler == "auto" else cfg.contrast.sampler


def encoder_hidden(cfg: Config) -> int:
    """The width of the acting encoder's recurrent state, stored with every trajectory: the LSTM's hidden
    size, or PEARL's latent size (its running sums); 0 = no encoder (plain SAC)."""
    return _context_sizes(cfg)[0]


def context_dim(cfg: Config) -> int:
    """The size of the context the actor and critic read beside s_t: c_t, or PEARL's z; 0 = none."""
    return _context_sizes(cfg)[1]


def _context_sizes(cfg: Config) -> tuple[int, int]:
    """(state width, context size) of the method's context kind: they size the replay's rings, which
    sit below the kinds' classes, so the config that both read states them."""
    kind, e, latent = method_parts(cfg).context, cfg.encoder, cfg.pearl.latent_dim
    return {ContextKind.NONE: (0, 0), ContextKind.GAUSSIAN_FACTORS: (latent, latent)}.get(
        kind, (e.hidden, e.context_dim)
    )


def contrast_negatives(cfg: Config) -> int:
    """Negative trajectories per contrastive draw of K."""
    return round(cfg.contrast.k * cfg.contrast.negative_ratio)


def contrast_weight_rule(cfg: Config) -> str:
    if cfg.contrast.weight_rule != "auto":
        return cfg.contrast.weight_rule
    return "constant" if contrast_sampler(cfg) == "env_diff" else "return_gap"


def terminate_when_unhealthy(cfg: Config) -> bool | None:
    """The env's ``terminate_when_unhealthy`` override; None = the family's reference choice."""
    return {"reference": None, "enabled": True, "disabled": False}[cfg.env.early_termination]


# ---- loading and validation -------------------------------------------------------------------------
def _build(cls: type, data: dict, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a mapping of fields, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"{prefix}." if prefix else ""
        raise ConfigError(f"unknown key {where}{unknown[0]}: allowed keys are {', '.join(fields)}")
    kwargs = {}
    for name, value in data.items():
        path = f"{prefix}.{name}" if prefix else name
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _build(tp, value, path)
        else:
            kwargs[name] = coerce(path, tp, value, dict(fields[name].metadata))
    return cls(**kwargs)


def _parse_override(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected section.field=value, e.g. algo.seed=3")
    key, raw = item.split("=", 1)
    try:
        return key.strip().split("."), yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as err:
        problem = str(err).splitlines()[0]
        raise ConfigError(f"--set {key.strip()}={short(raw)[1:-1]}: the value is not valid YAML ({problem})") from None


def merge_overrides(data: dict, overrides: list[str]) -> dict:
    """Applies ``section.field=value`` strings (values parsed as YAML) to a nested dict."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for item in overrides:
        keys, value = _parse_override(item)
        node = data
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {k} is not a section")
        node[keys[-1]] = value
    return data


def task_family(cfg: Config):
    """The run's TaskFamily: a package family, the mujoco family of ``env.id`` and ``env.features``, or
    one from outside the package (imported here, in whichever process asks)."""
    from sami_ray.tasks.families import get_family
    from sami_ray.tasks.mujoco_any import MUJOCO_FAMILY, mujoco_family

    if cfg.env.family == MUJOCO_FAMILY:
        return mujoco_family(cfg.env.id, cfg.env.features)
    return get_family(cfg.env.family)


def family_label(cfg: Config) -> str:
    """The family as run directories and reports name it: the mujoco family with its id, a family from
    outside the package by its own name (not its import path)."""
    if cfg.env.family == "mujoco":
        return f"mujoco-{cfg.env.id}"
    return task_family(cfg).name


def registered_env_id(cfg: Config) -> str:
    """The run's family as a gymnasium id (``gymnasium.make`` builds it with the run's keyword arguments)."""
    from sami_ray.tasks.registry import family_env_id

    return family_env_id(cfg.env.family, cfg.env.id, cfg.env.features)


def task_document(cfg: Config) -> dict:
    """The run's task-set document as plain data: ``env.task_file``, else the family's own."""
    from sami_ray.tasks.families import family_task_document
    from sami_ray.tasks.tasksets import fix_samples

    family = task_family(cfg)
    return fix_samples(family_task_document(family, cfg.env.task_file or None), family.features())


def _resolve_family(cfg: Config):
    from sami_ray.tasks.features import TaskError

    for name, value in (("id", cfg.env.id), ("features", cfg.env.features)):
        if value and cfg.env.family != "mujoco":
            raise ConfigError(f"env.{name} is for env.family=mujoco, not env.family={cfg.env.family}")
    try:
        return task_family(cfg)
    except TaskError as err:
        raise ConfigError(str(err)) from None


def _validate_cross_fields(cfg: Config) -> None:
    family = _resolve_family(cfg)
    if cfg.env.early_termination != "reference" and family.terminate_when_unhealthy is None:
        raise ConfigError(
            f"env.early_termination={cfg.env.early_termination}: env.family="
            f"{cfg.env.family} has no health check; use reference"
        )
    if cfg.replay.batch_mode == "window" and cfg.replay.burn_in % cfg.replay.state_stride:
        raise ConfigError(
            f"replay.burn_in={cfg.replay.burn_in} must be a multiple of replay.state_stride="
            f"{cfg.replay.state_stride} (windows start where an LSTM state is stored)"
        )
    if cfg.replay.batch_mode == "window" and cfg.replay.window % cfg.replay.state_stride and cfg.replay.window > 1:
        raise ConfigError(
            f"replay.window={cfg.replay.window} must be 1 or a multiple of replay.state_stride="
            f"{cfg.replay.state_stride}"
        )
    n_neg = round(cfg.contrast.k * cfg.contrast.negative_ratio)
    if contrast_sampler(cfg) != "none" and not 1 <= n_neg <= cfg.contrast.k - 1:
        raise ConfigError(
            f"contrast.k={cfg.contrast.k} with contrast.negative_ratio="
            f"{cfg.contrast.negative_ratio} leaves no positives or no negatives"
        )
    if contrast_sampler(cfg) != "none" and method_parts(cfg).context is not ContextKind.SHARED_LSTM:
        raise ConfigError(
            f"contrast.sampler needs the LSTM context encoder: algo.method={cfg.algo.method} has "
            f"none (use tesac, or contrast.sampler=none)"
        )
    _check_log_paths(cfg.log)
    _check_address(cfg.runtime.address)
    learner_resources(cfg)


_RESOURCE = re.compile(r"([A-Za-z_][A-Za-z0-9_.:\-]{0,63})=([0-9]+(\.[0-9]*)?)")


def learner_resources(cfg: Config) -> dict[str, float]:
    """``runtime.learner_resources`` as a mapping, e.g. {"GPU": 1.0}; a one-line error for a bad item."""
    out: dict[str, float] = {}
    for item in cfg.runtime.learner_resources:
        m = _RESOURCE.fullmatch(item)
        if not m or m.group(1) == "CPU" or float(m.group(2)) <= 0 or m.group(1) in out:
            raise ConfigError(
                f"runtime.learner_resources: {short(item)} is not allowed: expected NAME=AMOUNT "
                f"with a positive amount, each name once, e.g. GPU=1 or learner=1 (the CPUs "
                f"come from runtime.learner_threads)"
            )
        out[m.group(1)] = float(m.group(2))
    return out


def _check_log_paths(log: LogConfig) -> None:
    """A run directory stays inside log.root: log.name is relative, without '..', each part a file name."""
    name = Path(log.name)
    if name.is_absolute() or ".." in name.parts:
        raise ConfigError(f"log.name={log.name!r} must be relative to log.root and contain no '..'")
    if any(len(part.encode()) > 255 for part in Path(log.root, log.name).parts):
        raise ConfigError(f"log.root/log.name: a path component is over 255 bytes ({short(log.name)})")
    _check_storage(log.storage)


_URI = re.compile(r"[a-z][a-z0-9+.\-]*://\S+")


def _check_storage(storage: str) -> None:
    """A relative path would mean a different place on every node, and inside a Ray job Ray's copy of
    the working directory, which goes with the cluster."""
    if storage and not (storage.startswith("/") or _URI.fullmatch(storage)) or len(storage) > 4096:
        raise ConfigError(
            f"log.storage={short(storage)} is not allowed: expected empty, an absolute path or "
            f"a URI such as s3://bucket/dir or file:///abs/dir"
        )


_ADDRESS = re.compile(r"(auto|local|(ray://)?[A-Za-z0-9_.\-]{1,253}:[0-9]{1,5})")


def _check_address(address: str) -> None:
    if address and not _ADDRESS.fullmatch(address):
        raise ConfigError(
            f"runtime.address={short(address)} is not allowed: expected empty, auto, local, "
            f"host:port or ray://host:port"
        )


def config_from_dict(data: dict) -> Config:
    cfg = _build(Config, data or {}, "")
    _validate_cross_fields(cfg)
    return cfg


def _deep_merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_yaml_mapping(path: Path, label: str, expected: str = "a mapping") -> dict:
    """A YAML file that must hold a mapping, or a one-line ConfigError that starts with ``label``."""
    if not path.is_file():
        raise ConfigError(f"{label} does not exist")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"{label} is not valid YAML: {str(err).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{label}: expected {expected}, got {type(data).__name__}")
    return data


def preset_values(name: Any) -> dict:
    """The config data ``preset: <name>`` stands for (:mod:`sami_ray.presets`)."""
    return _preset(name, METHODS)


def _task_file_beside(data: dict, path: Path) -> dict:
    """A relative ``env.task_file`` is the config file's neighbour, wherever the command runs."""
    env = data.get("env")
    if isinstance(env, dict) and isinstance(env.get("task_file"), str) and env["task_file"]:
        if not Path(env["task_file"]).is_absolute():
            data["env"] = {**env, "task_file": str((path.parent / env["task_file"]).resolve())}
    return data


def read_yaml(path: str | Path, _chain: tuple = (), preset: str | None = None) -> dict:
    """A config file as a dict; its ``base: other.yaml`` (relative to the file) or ``preset: <name>`` is
    read first and overlaid; ``preset`` given here replaces the file's own."""
    path = Path(path)
    if path.resolve() in _chain:
        raise ConfigError(f"config file {path}: 'base' chain loops back to itself")
    data = _task_file_beside(read_yaml_mapping(path, f"config file {path}", "a mapping of sections"), path)
    if preset is not None:
        data["preset"] = preset
    if "base" in data and "preset" in data:
        raise ConfigError(f"config file {path}: base and preset both name what it builds on: keep one")
    if "preset" in data:
        try:
            values = preset_values(data.pop("preset"))
        except ConfigError as err:  # the file's own preset is named with the file; --preset's alone
            raise ConfigError(str(err) if preset is not None else f"config file {path}: {err}") from None
        return _deep_merge(values, data)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"config file {path}: base must be a path string, got {base!r}")
    return _deep_merge(read_yaml(path.parent / base, _chain + (path.resolve(),)), data)


def read_config_data(path: str | Path | None, preset: str | None = None) -> dict:
    """The data of ``--config`` and ``--preset``: the file's (the preset replacing its own), or the preset's
    alone, or nothing (the defaults)."""
    if path is not None:
        return read_yaml(path, preset=preset)
    return preset_values(preset) if preset is not None else {}


def load_config(
    path: str | Path | None = None, overrides: list[str] | None = None, preset: str | None = None
) -> Config:
    """Reads a YAML config and/or a preset (or the defaults), applies overrides and validates everything once."""
    data = read_config_data(path, preset)
    return config_from_dict(merge_overrides(data, overrides or []))


def to_dict(cfg: Config) -> dict:
    def plain(v: Any) -> Any:
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    def written(section: Any) -> dict:
        return {
            f.name: plain(getattr(section, f.name))
            for f in dataclasses.fields(section)
            if not (f.metadata.get("omit_default") and getattr(section, f.name) == f.default)
        }

    return {sec.name: written(getattr(cfg, sec.name)) for sec in dataclasses.fields(cfg)}


def to_yaml(cfg: Config) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def field_help(cfg_cls: type = Config) -> list[tuple[str, str]]:
    """(dotted name, help) for every field, for `sami-ray fields`."""
    rows = []
    for sec in dataclasses.fields(cfg_cls):
        for f in dataclasses.fields(typing.get_type_hints(cfg_cls)[sec.name]):
            rows.append((f"{sec.name}.{f.name}", f.metadata.get("help", "")))
    return rows
