"""A short TESAC run, and one of each baseline (PEARL, the recurrent SAC), on the cheap randomized-Pendulum
family beats a uniformly random policy. (The bf16 learner's updates are checked against fp32 ones in
tests/test_learner.py: a bf16 run here would only re-prove that, at five times the cost on a CPU without
native bf16.)"""

import gymnasium as gym
import numpy as np
import pytest

import sami_ray.tasks  # noqa: F401
from sami_ray.config import load_config

QUICK_TESAC = [
    "env.family=Pendulum",
    "env.eval_splits=[train]",
    "algo.method=tesac",
    "algo.seed=1",
    "algo.total_env_steps=6000",
    "algo.learning_starts=800",
    "algo.train_every=16",
    "algo.gradient_steps=16",
    "sac.gamma=0.99",
    "sac.hidden=[64,64]",
    "encoder.hidden=16",
    "replay.batch_trajectories=16",
    "replay.window=16",
    "replay.burn_in=16",
    "runtime.num_workers=1",
    "runtime.envs_per_worker=4",
    "log.progress=false",
]


def random_policy_return(split: str, seed: int = 100) -> float:
    env = gym.make("sami/Pendulum-v0", split=split)
    env.action_space.seed(seed)
    totals = []
    for task_id in range(env.get_wrapper_attr("num_tasks")):
        env.reset(seed=seed + task_id, options={"task_id": task_id})
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            total, done = total + r, term or trunc
        totals.append(total)
    return float(np.mean(totals))


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("precision", ["fp32"])
def test_tesac_beats_random_on_pendulum_tasks(ray_session, tmp_path, precision):
    from sami_ray.runtime.driver import run

    baseline = random_policy_return("train")
    cfg = load_config(
        None, QUICK_TESAC + [f"log.root={tmp_path}", "log.name=learn", f"runtime.learner_precision={precision}"]
    )
    summary = run(cfg, eval_episodes=2)
    trained = summary["eval"]["train"]["mean"]
    print(f"{precision}: random {baseline:.1f}  trained {trained:.1f}")
    assert baseline < -900  # sanity: the random baseline does not swing the pole up
    assert trained > baseline + 400  # a clear margin: the trained policy swings up and balances


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("method, env_steps", [("pearl", 6000), ("rnn_sac", 4000)])
def test_the_baselines_beat_random_on_pendulum_tasks(tmp_path, method, env_steps):
    """PEARL and the recurrent SAC in process (the Ray runtime is the same session, the test above), each
    at a budget where seeds 1, 2 and 3 all clear the margin (the run is deterministic; seed 1 is the
    test), PEARL's factor network at the size of the other networks here. Measured against the random
    policy's -1324: PEARL -394, -368, -427 at 6000 env steps (with the reference's 200x3 factor network
    -1105, -948, -744, and -221, -349, -647 at 9000, at twice the time); the recurrent SAC -467, -774,
    -589 at 4000."""
    from sami_ray.runtime.driver import run

    baseline = random_policy_return("train")
    cfg = load_config(
        None,
        QUICK_TESAC
        + [
            "pearl.hidden=[64,64]",
            f"algo.method={method}",
            "runtime.backend=inprocess",
            f"algo.total_env_steps={env_steps}",
            f"log.root={tmp_path}",
            f"log.name={method}",
        ],
    )
    summary = run(cfg, eval_episodes=2)
    trained = summary["eval"]["train"]["mean"]
    print(f"{method}: random {baseline:.1f}  trained {trained:.1f}")
    assert summary["status"] == "completed" and ("kl" in summary["learner"]) == (method == "pearl")
    assert trained > baseline + 400
