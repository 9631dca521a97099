"""The acting policy's lag behind the learner, per env step: measured in every run, and bounded by
``runtime.max_policy_lag`` (workers switch weights at once, calls shrink, the learner waits)."""

import json

import numpy as np
import pytest
from helpers import TINY_MODEL

from sami_ray.algo.task_envs import probe_env
from sami_ray.config import load_config
from sami_ray.runtime.actor_logic import LearnerPart, RolloutPart
from sami_ray.runtime.local import run
from sami_ray.runtime.schedule import MAX_UPDATES_PER_CALL, Schedule, chunk_for_lag

# one update per env step (SB3's schedule): the setting where the unbounded lag is large
ONE_PER_STEP = [
    "env.family=Pendulum",
    "env.eval_splits=[]",
    "algo.method=tesac",
    "algo.total_env_steps=1600",
    "algo.learning_starts=400",
    "algo.train_every=1",
    "algo.gradient_steps=1",
    *TINY_MODEL,
    "runtime.num_workers=1",
    "runtime.envs_per_worker=1",
    "runtime.chunk_steps=50",  # an episode (200 steps) spans calls
    "log.progress=false",
]


def _algo(*items):
    return load_config(None, ["algo.total_env_steps=10000", *items]).algo


def test_a_bound_shrinks_the_calls_to_half_of_it_and_caps_each_train_call():
    one = _algo("algo.learning_starts=100", "algo.train_every=1", "algo.gradient_steps=1")
    paper = _algo("algo.train_every=128", "algo.gradient_steps=16")
    assert chunk_for_lag(200, 0, one, 1) == 200  # no bound: the configured chunk
    assert chunk_for_lag(200, 16, one, 1) == 8 and chunk_for_lag(200, 16, one, 2) == 4
    assert chunk_for_lag(200, 1, one, 1) == 1  # never below one step
    assert chunk_for_lag(200, 64, paper, 1) == 200  # 64 updates cover 256 steps of the paper's schedule
    s = Schedule(one, chunk=8, num_workers=1, max_policy_lag=16)
    assert s.updates_to_request(5000, 0, version=0) == 16  # at most the bound per call
    assert s.updates_to_request(5000, 100, version=100, oldest_acting=90) == 6  # a busy worker acts with 90
    assert s.updates_to_request(5000, 100, version=100, oldest_acting=84) == 0  # the learner waits
    unbounded = Schedule(one, chunk=8, num_workers=1)
    assert unbounded.updates_to_request(5000, 100, version=100, oldest_acting=0) == MAX_UPDATES_PER_CALL


def _worker_and_learner(cfg):
    env = probe_env(cfg, None)
    return RolloutPart(cfg, env, 0), LearnerPart(cfg, env, "cpu")


@pytest.mark.parametrize("bound", [0, 8])
def test_a_worker_counts_the_steps_of_each_version_and_switches_mid_episode_only_under_a_bound(bound):
    cfg = load_config(None, [*ONE_PER_STEP, f"runtime.max_policy_lag={bound}"])
    worker, learner = _worker_and_learner(cfg)
    version, weights = learner.weights()
    _, first = worker.collect(50, False, (version, weights))
    assert first["acting_steps"] == [(0, 50)]
    _, random = worker.collect(10, True, None)
    assert random["acting_steps"] == [] and random["env_steps"] == 10  # random actions act with no policy
    newer = {module: {name: a + 0.01 for name, a in params.items()} for module, params in weights.items()}
    _, second = worker.collect(20, False, (7, newer))  # mid-episode: a Pendulum episode is 200 steps
    assert second["acting_steps"] == ([(7, 20)] if bound else [(0, 20)])
    assert second["version"] == (7 if bound else 0)
    trajs, third = worker.collect(200, False, None)  # the episode ends: the unbounded worker switches then
    assert len(trajs) == 1 and third["version"] == 7
    assert sum(n for _, n in third["acting_steps"]) == 200
    if not bound:
        assert third["acting_steps"] == [(0, 120), (7, 80)]


def _run(tmp_path, name, *extra):
    cfg = load_config(None, [*ONE_PER_STEP, f"log.root={tmp_path}", f"log.name={name}", *extra])
    summary = run(cfg, eval_episodes=0)
    assert summary["status"] == "completed", summary["status"]
    return summary


def test_every_run_reports_the_lag_per_step_and_a_bound_holds_it(tmp_path):
    free = _run(tmp_path, "free")
    bounded = _run(tmp_path, "bounded", "runtime.max_policy_lag=8")
    for summary in (free, bounded):
        lag = summary["policy_lag"]
        assert lag["steps"] == 1600 - 400  # every step after the random warm-up, once
        assert lag["mean"] <= lag["max"]
        saved = json.loads((tmp_path / summary["run_dir"].split("/")[-1] / "summary.json").read_text())
        assert saved["policy_lag"] == lag
    assert free["policy_lag"]["bound"] is None and free["policy_lag"]["max"] > 8  # whole episodes behind
    assert bounded["policy_lag"]["bound"] == 8 and bounded["policy_lag"]["max"] <= 8
    # the bound changes when weights are taken, never the update-to-data ratio
    assert bounded["counters"]["updates"] == free["counters"]["updates"] == 1600 - 400 + 1


def test_the_lag_per_step_is_a_tensorboard_scalar(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    summary = _run(tmp_path, "scalars", "runtime.max_policy_lag=8")
    events = EventAccumulator(str(tmp_path / "scalars" / "tb"))
    events.Reload()
    means = [e.value for e in events.Scalars("perf/policy_lag_per_step_mean")]
    maxima = [e.value for e in events.Scalars("perf/policy_lag_per_step_max")]
    assert len(means) == len(maxima) > 10 and max(maxima) == summary["policy_lag"]["max"]
    assert np.all(np.array(means) <= np.array(maxima))


def test_on_ray_actors_a_bound_holds_while_the_learner_trains_beside_the_worker(ray_session, tmp_path):
    """On Ray the learner trains while the worker samples: the unbounded lag grows by a whole call's
    updates and more, the bound holds at every step."""
    from sami_ray.runtime.driver import run as run_on_ray

    runs = {}
    for name, bound in (("ray-free", 0), ("ray-bounded", 8)):
        cfg = load_config(
            None, [*ONE_PER_STEP, f"log.root={tmp_path}", f"log.name={name}", f"runtime.max_policy_lag={bound}"]
        )
        runs[name] = run_on_ray(cfg, eval_episodes=0)
        assert runs[name]["status"] == "completed"
    assert runs["ray-free"]["policy_lag"]["max"] > 8
    assert runs["ray-bounded"]["policy_lag"]["max"] <= 8
    assert runs["ray-bounded"]["counters"]["updates"] == runs["ray-free"]["counters"]["updates"]
