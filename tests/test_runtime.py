"""Real Ray actors, real MuJoCo: trajectories reach the replay, the learner updates, workers get weights."""

import json

import pytest
from helpers import TINY_MODEL

from sami_ray.config import load_config

TINY_HALFCHEETAH = [
    "env.family=HalfCheetah",
    "env.max_episode_steps=100",
    "env.eval_splits=[extreme]",
    "algo.method=satesac",
    "algo.total_env_steps=2400",
    "algo.learning_starts=400",
    "algo.train_every=100",
    "algo.gradient_steps=8",
    "sac.hidden=[32,32]",
    "encoder.hidden=16",
    "contrast.k=4",
    "contrast.window=16",
    "replay.batch_trajectories=4",
    "replay.window=16",
    "replay.burn_in=16",
    "runtime.num_workers=2",
    "runtime.envs_per_worker=2",
    "runtime.chunk_steps=200",
    "log.progress=false",
]


@pytest.mark.timeout(300)
def test_actor_learner_run_end_to_end(ray_session, tmp_path):
    from sami_ray.runtime.driver import run

    cfg = load_config(None, TINY_HALFCHEETAH + [f"log.root={tmp_path}", "log.name=run"])
    summary = run(cfg, eval_episodes=1)
    c = summary["counters"]
    assert c["env_steps"] >= 2400
    # every finished episode reached the replay actor as one trajectory
    assert summary["replay"]["inserted"] == c["episodes"] == c["env_steps"] // 100
    assert summary["replay"]["transitions"] == summary["replay"]["inserted"] * 100
    # the learner kept to the schedule: 8 updates per 100 env steps after learning starts
    assert c["updates"] == ((c["env_steps"] - 400) // 100 + 1) * 8
    assert c["version"] == c["updates"]
    # workers picked up new weights between episodes (how many chunks each got after the first
    # weights were published depends on timing; at least one always did)
    assert len(c["worker_versions"]) == 2 and max(c["worker_versions"]) > 0
    run_dir = tmp_path / "run"
    assert (run_dir / "config.yaml").is_file()
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))
    ckpt = run_dir / "checkpoints" / f"ckpt-{c['env_steps']:012d}"
    assert (ckpt / "learner.pt").is_file()
    assert json.loads((ckpt / "counters.json").read_text())["updates"] == c["updates"]
    assert set(summary["eval"]) == {"extreme"} and len(summary["eval"]["extreme"]["per_task"]) == 16


@pytest.mark.timeout(300)
def test_learning_may_start_before_the_first_episode_ends(ray_session, tmp_path):
    """Updates fall due after 100 steps, but no 200-step episode has reached the replay yet: the
    learner waits for data instead of failing."""
    from sami_ray.runtime.driver import run

    cfg = load_config(
        None,
        [
            "env.family=Pendulum",
            "env.eval_splits=[]",
            "algo.method=satesac",
            "algo.total_env_steps=1200",
            "algo.learning_starts=100",
            "algo.train_every=100",
            "algo.gradient_steps=4",
            *TINY_MODEL,
            "runtime.envs_per_worker=4",
            "runtime.chunk_steps=200",
            "log.progress=false",
            f"log.root={tmp_path}",
            "log.name=early",
        ],
    )
    summary = run(cfg, eval_episodes=0)
    assert summary["status"] == "completed"
    assert summary["counters"]["updates"] == ((1200 - 100) // 100 + 1) * 4


def test_the_actors_ask_for_what_is_free_so_that_they_all_fit():
    """Sized from the CPUs free when the run starts (a job's entrypoint may hold one of a 2-CPU head):
    the learner and the workers together never ask for more, and a machine with all CPUs free keeps the
    sizes it always had."""
    from sami_ray.runtime.driver import actor_cpus

    assert actor_cpus(2.0, 1, 1) == (1.0, 1.0) and actor_cpus(2.0, 1, 2) == (1.0, 0.5)
    assert actor_cpus(16.0, 4, 4) == (4.0, 1.0)
    for free, threads, workers in [(1.0, 1, 1), (1.0, 2, 3), (1.5, 1, 2), (0.5, 1, 1), (3.0, 8, 1)]:
        learner, worker = actor_cpus(free, threads, workers)
        assert 0 < learner <= threads and 0 < worker <= 1 and learner + workers * worker <= free + 1e-9
    assert actor_cpus(0.2, 1, 1) == (0.0, 0.0)  # nothing to reserve: they share what there is
