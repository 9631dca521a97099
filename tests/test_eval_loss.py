"""The final evaluation loses a worker (its node died, or its process): the worker's episodes run again
on another, with the same seeds, so the rows are the ones an undisturbed evaluation gives; what no
worker is left to run is counted as missing."""

import pytest
import ray
from tqdm import tqdm


@pytest.fixture(scope="module")
def setup(pendulum_run):
    from sami_ray.eval.evaluate import episode_jobs, eval_seed
    from sami_ray.eval.protocol import run_in_process
    from sami_ray.eval.runs import acting_weights, open_run, resolve_checkpoint, run_env
    from sami_ray.eval.targets import run_splits

    run = open_run(pendulum_run[0])
    ckpt, splits = resolve_checkpoint(run), run_splits(run.cfg, ["train", "extreme"])
    jobs = episode_jobs({s: len(t) for s, t in splits.items()}, 1, eval_seed(run.seed))
    args = (run.cfg, run_env(run), acting_weights(ckpt), splits)
    return args, jobs, _rows(run_in_process(*args, jobs, False))


def _rows(results):
    return sorted((r.split, r.task_id, r.episode, r.episode_return, r.length) for r in results)


def _worker(args, dead: bool = False):
    from sami_ray.runtime.evaluation import EvalWorker

    cfg, env, weights, task_sets = args
    actor = EvalWorker.options(num_cpus=0).remote(cfg, env, task_sets, weights)
    if dead:  # its process gone, as a lost node takes it: every call to it fails
        ray.kill(actor, no_restart=True)
    return actor


def test_a_lost_workers_episodes_rerun_on_the_other_worker_with_the_same_rows(setup):
    from sami_ray.runtime.evaluation import _chunks, _drain

    args, jobs, expected = setup
    with tqdm(disable=True) as bar:
        results = _drain([_worker(args, dead=True), _worker(args)], _chunks(args[0], jobs, 2), bar)
    assert _rows(results) == expected  # every episode, as an undisturbed evaluation runs it


def test_with_every_worker_lost_a_replacement_runs_their_episodes(setup):
    from sami_ray.runtime.evaluation import _chunks, _drain

    args, jobs, expected = setup
    spawned = []

    def spawn():
        spawned.append(_worker(args))
        return spawned[-1]

    with tqdm(disable=True) as bar:
        results = _drain([_worker(args, dead=True), _worker(args, dead=True)], _chunks(args[0], jobs, 2), bar, spawn, 2)
    assert len(spawned) == 2 and _rows(results) == expected  # one replacement per lost worker


def test_what_no_worker_is_left_to_run_is_missing_not_an_actor_error(setup):
    from sami_ray.runtime.evaluation import _chunks, _drain

    args, jobs, _ = setup
    spawned = []
    with tqdm(disable=True) as bar:
        results = _drain(
            [_worker(args, dead=True)],
            _chunks(args[0], jobs, 1),
            bar,
            lambda: spawned.append(_worker(args, True)) or spawned[-1],
            1,
        )
    assert results == [] and len(spawned) == 1


def test_workers_that_ask_for_no_cpus_follow_the_live_nodes_cpus():
    from sami_ray.runtime.evaluation import spread_over

    def node(name, cpus, alive=True):
        return {"NodeID": name, "Alive": alive, "Resources": {"CPU": cpus} if cpus else {}}

    # a dead node and a head that keeps no CPUs take none; a node with 1.5 CPUs takes two turns
    nodes = [node("head", 0), node("lost", 4, alive=False), node("a", 2), node("b", 1.5), node("c", 1)]
    assert spread_over(nodes, 6) == ["a", "b", "c", "a", "b", "a"]
    assert spread_over(nodes, 2) == ["a", "b"]
    assert spread_over([node("head", 0), node("lost", 2, alive=False)], 3) == []
