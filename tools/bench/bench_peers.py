"""Throughput benchmarks of peer SAC implementations on HalfCheetah-v5.

Measures steady-state environment steps per second and gradient updates per
second of Stable-Baselines3 SAC and RLlib SAC, configured like sami-ray's SAC:
MLP 256x256 for the actor and for each (twin) critic, batch 256, gamma 0.99,
Adam lr 3e-4, tau 0.005, uniform replay, automatic entropy tuning.

Two schedules:

* ``utd1``      -- one gradient update per environment step (train_freq 1).
* ``reference`` -- 16 gradient updates every 128 environment steps.

Only the phase after ``learning_starts`` is timed: the warm-up (random or
policy sampling without updates) runs first and is excluded.

Usage::

    python -m tools.bench.bench_peers      # quick check, prints JSON rows
    python -c "from tools.bench import bench_peers as b; \
print(b.bench_sb3('utd1', 2000, 1000))"

Stable-Baselines3 is an optional benchmark dependency (``pip install
stable-baselines3==2.9.2``); RLlib ships with ray[rllib].
"""

from __future__ import annotations

import os

# Thread settings must be fixed before torch / numpy are imported.
_DEFAULT_THREADS = int(os.environ.get("BENCH_THREADS", "2"))
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, str(_DEFAULT_THREADS))

import json  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

ENV_ID = "HalfCheetah-v5"
HIDDEN = [256, 256]
BATCH_SIZE = 256
GAMMA = 0.99
LR = 3e-4
TAU = 0.005

# schedule name -> (env steps per collection, gradient updates per collection)
SCHEDULES: dict[str, tuple[int, int]] = {
    "utd1": (1, 1),
    "reference": (128, 16),
}
DEFAULT_STEPS = {"utd1": 2000, "reference": 8192}


def _check_schedule(schedule: str) -> tuple[int, int]:
    if schedule not in SCHEDULES:
        raise ValueError(f"unknown schedule {schedule!r}; expected one of {sorted(SCHEDULES)}")
    return SCHEDULES[schedule]


def _load_note(load0: tuple[float, float, float]) -> str:
    """1-min load average before/after the timed phase (other processes skew timings)."""
    load1 = os.getloadavg()
    return f"loadavg1 {load0[0]:.2f}->{load1[0]:.2f} on {os.cpu_count()} cpus"


def _row(system: str, schedule: str, env_steps: int, updates: int, seconds: float, notes: str) -> dict[str, Any]:
    return {
        "system": system,
        "schedule": schedule,
        "env_steps_per_s": env_steps / seconds if seconds > 0 else float("nan"),
        "updates_per_s": updates / seconds if seconds > 0 else float("nan"),
        "env_steps": int(env_steps),
        "updates": int(updates),
        "seconds": float(seconds),
        "notes": notes,
    }


# --------------------------------------------------------------------------- SB3


def bench_sb3(
    schedule: str = "utd1", steps: int | None = None, learning_starts: int = 1000, threads: int = 2, seed: int = 0
) -> dict[str, Any]:
    """Stable-Baselines3 SAC throughput after ``learning_starts``.

    ``steps`` env steps are timed (default 2000 for utd1, 8192 for reference;
    for ``reference`` it is rounded up to a multiple of 128).  ``learn()`` is
    called twice: once for the warm-up (no updates, since SB3 trains only when
    ``num_timesteps > learning_starts``), then for the timed phase, continuing
    the same env and replay buffer.
    """
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3 import __version__ as sb3_version

    every, grads = _check_schedule(schedule)
    steps = DEFAULT_STEPS[schedule] if steps is None else int(steps)
    steps = -(-steps // every) * every
    torch.set_num_threads(threads)

    env = gym.make(ENV_ID)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=LR,
        buffer_size=1_000_000,
        learning_starts=learning_starts,
        batch_size=BATCH_SIZE,
        tau=TAU,
        gamma=GAMMA,
        train_freq=(every, "step"),
        gradient_steps=grads,
        ent_coef="auto",
        policy_kwargs={"net_arch": list(HIDDEN)},
        device="cpu",
        seed=seed,
        verbose=0,
    )
    if learning_starts > 0:
        model.learn(total_timesteps=learning_starts, progress_bar=False)
    n0, u0 = model.num_timesteps, model._n_updates
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)
    seconds = time.perf_counter() - t0
    env_steps = model.num_timesteps - n0
    updates = model._n_updates - u0
    env.close()
    notes = (
        f"stable-baselines3 {sb3_version}, torch {torch.__version__}, "
        f"threads {threads}, learning_starts {learning_starts}, "
        f"train_freq {every} gradient_steps {grads}, net_arch {HIDDEN}, "
        f"batch {BATCH_SIZE}, gamma {GAMMA}; timed learn() call after warm-up; "
        f"{_load_note(load0)}"
    )
    return _row("sb3-sac", schedule, env_steps, updates, seconds, notes)


# ------------------------------------------------------------------------- RLlib


def _concat_q_catalog():
    """SACCatalog whose Q encoder is a plain MLP on concat(obs, action).

    RLlib's default continuous Q network is a multi-stream encoder (separate
    obs and action MLPs, then a fusion MLP), several times larger than the
    usual 256x256 critic.  This catalog builds concat(obs, act) -> 256 -> 256
    (relu) as encoder and a linear head -> 1, i.e. the standard SAC critic.
    """
    import torch
    from ray.rllib.algorithms.sac.sac_catalog import SACCatalog
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.models.base import ENCODER_OUT
    from ray.rllib.core.models.configs import MLPEncoderConfig
    from ray.rllib.core.models.torch.encoder import TorchMLPEncoder

    class _ConcatQEncoder(TorchMLPEncoder):
        def _forward(self, inputs: dict, **kwargs) -> dict:
            x = torch.cat([inputs[Columns.OBS], inputs[Columns.ACTIONS]], dim=-1)
            return {ENCODER_OUT: self.net(x)}

    class _ConcatQEncoderConfig(MLPEncoderConfig):
        def build(self, framework: str = "torch"):
            self._validate(framework)
            return _ConcatQEncoder(self)

    class ConcatQSACCatalog(SACCatalog):
        def _build_qf_encoder_continuous(self, framework: str):
            mc = self._model_config_dict
            in_dim = self.observation_space.shape[0] + self.action_space.shape[0]
            self.qf_encoder_config = _ConcatQEncoderConfig(
                input_dims=(in_dim,),
                hidden_layer_dims=mc["fcnet_hiddens"][:-1],
                hidden_layer_activation=mc["fcnet_activation"],
                output_layer_dim=mc["fcnet_hiddens"][-1],
                output_layer_activation=mc["fcnet_activation"],
            )
            return self.qf_encoder_config.build(framework=framework)

    return ConcatQSACCatalog


def _nested_get(d: dict, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _rllib_counters(result: dict) -> tuple[int, int]:
    """(env steps sampled lifetime, gradient updates lifetime) from a result."""
    from ray.rllib.utils.metrics import (
        ALL_MODULES,
        ENV_RUNNER_RESULTS,
        LEARNER_RESULTS,
        NUM_ENV_STEPS_SAMPLED_LIFETIME,
        NUM_ENV_STEPS_TRAINED_LIFETIME,
    )

    sampled = _nested_get(result, ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME, default=None)
    if sampled is None:
        sampled = result.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0)
    trained = _nested_get(result, LEARNER_RESULTS, ALL_MODULES, NUM_ENV_STEPS_TRAINED_LIFETIME, default=None)
    if trained is None:
        trained = result.get(NUM_ENV_STEPS_TRAINED_LIFETIME, 0)
    # Each learner update consumes exactly one train batch of BATCH_SIZE rows.
    return int(sampled), int(round(trained / BATCH_SIZE))


def _rllib_config(schedule: str, learning_starts: int, q_net: str, seed: int):
    from ray.rllib.algorithms.sac import SACConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    every, grads = _check_schedule(schedule)
    # Native ratio (DQN.calculate_rr_weights) = batch / (fragment * envs * 1)
    # -> training_intensity = grads * batch / every gives `grads` updates per
    # sampled fragment of `every` env steps.
    training_intensity = grads * BATCH_SIZE / every

    model_config = DefaultModelConfig(
        fcnet_hiddens=list(HIDDEN),
        fcnet_activation="relu",
        head_fcnet_hiddens=[],
        fusionnet_hiddens=[],
    )
    spec_kwargs: dict[str, Any] = {}
    if q_net == "concat":
        spec_kwargs["catalog_class"] = _concat_q_catalog()
    elif q_net != "multistream":
        raise ValueError("q_net must be 'concat' or 'multistream'")

    config = (
        SACConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment(ENV_ID)
        .framework("torch")
        .env_runners(num_env_runners=0, num_envs_per_env_runner=1, rollout_fragment_length=every)
        .learners(num_learners=0)
        .rl_module(model_config=model_config, rl_module_spec=RLModuleSpec(**spec_kwargs))
        .training(
            gamma=GAMMA,
            actor_lr=LR,
            critic_lr=LR,
            alpha_lr=LR,
            tau=TAU,
            initial_alpha=1.0,
            target_entropy="auto",
            n_step=1,
            twin_q=True,
            train_batch_size_per_learner=BATCH_SIZE,
            training_intensity=training_intensity,
            num_steps_sampled_before_learning_starts=learning_starts,
            replay_buffer_config={"type": "EpisodeReplayBuffer", "capacity": 1_000_000},
        )
        .reporting(min_time_s_per_iteration=1, min_sample_timesteps_per_iteration=100)
        .debugging(seed=seed, log_level="ERROR")
    )
    return config, training_intensity


def _count_params(module) -> dict[str, int]:
    out = {}
    for name in ("pi_encoder", "pi", "qf_encoder", "qf"):
        m = getattr(module, name, None)
        if m is not None:
            out[name] = sum(p.numel() for p in m.parameters())
    return out


def bench_rllib(
    schedule: str = "utd1",
    steps: int | None = None,
    learning_starts: int = 1000,
    threads: int = 2,
    q_net: str = "concat",
    seed: int = 0,
    max_seconds: float | None = None,
) -> dict[str, Any]:
    """RLlib SAC (new API stack) throughput after ``learning_starts``.

    Single process: ``num_env_runners=0`` (local env runner) and
    ``num_learners=0`` (local learner) on a 2-CPU Ray instance.
    ``algo.train()`` is called until the learner has started updating, one
    more iteration is discarded, then iterations are timed until ``steps``
    more env steps have been sampled (or ``max_seconds`` elapsed).  Rates are
    deltas of ``num_env_steps_sampled_lifetime`` and of the learner's
    ``num_env_steps_trained_lifetime / 256`` over wall time.

    ``q_net="concat"`` builds the standard concat(obs, act) 256x256 critic;
    ``q_net="multistream"`` keeps RLlib's multi-stream Q encoder (obs MLP
    256x256, action MLP 256x256, fusion 512->256, head) -- larger.
    """
    import ray
    import torch
    from ray.rllib.core import DEFAULT_MODULE_ID

    _check_schedule(schedule)
    steps = DEFAULT_STEPS[schedule] if steps is None else int(steps)
    torch.set_num_threads(threads)
    started_here = False
    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
        started_here = True
    algo = None
    try:
        config, intensity = _rllib_config(schedule, learning_starts, q_net, seed)
        algo = config.build_algo() if hasattr(config, "build_algo") else config.build()
        learner = getattr(algo.learner_group, "_learner", None)
        module = learner.module[DEFAULT_MODULE_ID] if learner is not None else algo.get_module()
        params = _count_params(module)

        # Warm-up: until updates have begun, then one more (discarded) iteration.
        t_warm = time.perf_counter()
        while True:
            res = algo.train()
            sampled, updates = _rllib_counters(res)
            if updates > 0:
                break
        res = algo.train()
        warm_s = time.perf_counter() - t_warm
        s0, u0 = _rllib_counters(res)

        load0 = os.getloadavg()
        t0 = time.perf_counter()
        iters = 0
        while True:
            res = algo.train()
            iters += 1
            s1, u1 = _rllib_counters(res)
            elapsed = time.perf_counter() - t0
            if s1 - s0 >= steps or (max_seconds is not None and elapsed >= max_seconds):
                break
        seconds = time.perf_counter() - t0
        notes = (
            f"ray {ray.__version__} RLlib SAC, new API stack (RLModule/Learner + "
            f"EnvRunner/ConnectorV2), torch {torch.__version__}, threads {threads}, "
            f"num_env_runners=0, num_learners=0, rollout_fragment_length="
            f"{SCHEDULES[schedule][0]}, training_intensity={intensity:g}, "
            f"train_batch_size_per_learner={BATCH_SIZE}, gamma={GAMMA}, "
            f"EpisodeReplayBuffer (uniform), q_net={q_net}, params={params}, "
            f"learning_starts={learning_starts}, warm-up {warm_s:.1f}s incl. one "
            f"discarded learning iteration (measure starts at {s0} env steps), "
            f"{iters} timed train() iterations; {_load_note(load0)}"
        )
        return _row("rllib-sac", schedule, s1 - s0, u1 - u0, seconds, notes)
    finally:
        if algo is not None:
            algo.stop()
        if started_here:
            ray.shutdown()


# -------------------------------------------------------------------------- main


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--systems", default="sb3,rllib")
    p.add_argument("--schedules", default="utd1,reference")
    p.add_argument("--learning-starts", type=int, default=256)
    p.add_argument("--sb3-steps", type=int, nargs=2, default=[200, 1024], metavar=("UTD1", "REFERENCE"))
    p.add_argument("--rllib-steps", type=int, nargs=2, default=[100, 256], metavar=("UTD1", "REFERENCE"))
    p.add_argument("--threads", type=int, default=_DEFAULT_THREADS)
    args = p.parse_args()

    from tools.common import cpu_model

    print(json.dumps({"cpu": cpu_model(), "cpus": os.cpu_count()}), flush=True)
    for system in args.systems.split(","):
        for schedule in args.schedules.split(","):
            i = 0 if schedule == "utd1" else 1
            if system == "sb3":
                row = bench_sb3(schedule, args.sb3_steps[i], args.learning_starts, threads=args.threads)
            elif system == "rllib":
                row = bench_rllib(schedule, args.rllib_steps[i], args.learning_starts, threads=args.threads)
            else:
                raise SystemExit(f"unknown system {system}")
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
