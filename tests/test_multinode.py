"""A run on a simulated multi-node Ray cluster (several raylets on this machine) that loses a node.

The head node hosts the driver, the replay and the learner (both pinned there); rollout workers are
SPREAD over the head and two worker nodes. Mid-run, one worker node that hosts a rollout worker is
removed: its raylet and every process on it die. The run must complete, the learner must keep
updating, the loss must be booked as a worker failure, and no acknowledged trajectory may be lost.
"""

import contextlib
import os
import threading
import time
from pathlib import Path

import pytest
import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
from test_faults import assert_complete_and_lossless, tiny

ROOT = Path(__file__).resolve().parents[1]


@ray.remote(num_cpus=0)
def _where():
    import sami_ray

    return sami_ray.__file__, ray.get_runtime_context().get_node_id()


def _node_of_actor(name: str) -> str | None:
    """The node id an alive named actor runs on (read from the GCS, no dashboard needed)."""
    for info in ray._private.state.actors().values():
        if info.get("Name") == name and info.get("State") == "ALIVE":
            return info["Address"]["NodeID"]
    return None


@contextlib.contextmanager
def make_cluster(head_cpus: int):
    """A head (the driver's node) with ``head_cpus`` CPUs and two worker nodes with 1 CPU each."""
    from ray.cluster_utils import Cluster

    had_ray = ray.is_initialized()
    if had_ray:  # the session-wide local Ray (conftest.ray_session): give way, restored below
        ray.shutdown()
    old_path = os.environ.get("PYTHONPATH")
    # raylets (and so every worker process) inherit the driver's environment: make them import this tree
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), old_path) if p)
    small = 150 << 20  # a small object store per node keeps three raylets cheap on this machine
    c = Cluster(
        initialize_head=True,
        connect=False,
        head_node_args={"num_cpus": head_cpus, "include_dashboard": False, "object_store_memory": small},
    )
    try:
        workers = [c.add_node(num_cpus=1, object_store_memory=small) for _ in range(2)]
        c.wait_for_nodes()
        ray.init(address=c.address, log_to_driver=False)
        # every node imports sami_ray from this worktree
        nodes = {n.node_id for n in [c.head_node, *workers]}
        refs = [
            _where.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n, soft=False)).remote() for n in nodes
        ]
        for path, _ in ray.get(refs, timeout=60):
            assert Path(path).resolve().is_relative_to(ROOT), path
        yield c, workers
    finally:
        ray.shutdown()
        c.shutdown()
        marker = Path("/tmp/ray/ray_current_cluster")  # points at this (now dead) cluster
        if marker.exists() and marker.read_text().strip() == c.address:
            marker.unlink()
        if old_path is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old_path
        if had_ray:
            ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)


def remove_node_when_ready(
    c, workers: list, run_name: str, num_workers: int, seen: dict, timeout: float = 400.0
) -> threading.Thread:
    """Once the replay holds >= 10 trajectories, removes a worker node that hosts a rollout worker;
    then watches where (whether) that worker comes back."""
    by_id = {n.node_id: n for n in workers}
    prefix = f"sami-ray/{run_name}/"

    def remove() -> bool:
        replay, learner = ray.get_actor(prefix + "replay"), ray.get_actor(prefix + "learner")
        if ray.get(replay.stats.remote(), timeout=10)["inserted_total"] < 10:
            return False
        for i in range(num_workers):
            node = by_id.get(_node_of_actor(f"{prefix}worker-{i}"))
            if node is not None:
                seen["updates_before"] = ray.get(learner.counters.remote(), timeout=10)["updates"]
                seen.update(worker=i, node=node.node_id)
                c.remove_node(node)
                seen["removed"] = time.monotonic()
                return True
        return False

    def go():
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if "removed" not in seen:
                    remove()
                else:
                    node = _node_of_actor(f"{prefix}worker-{seen['worker']}")
                    if node is not None and node != seen["node"]:
                        seen["restarted_on"] = node
                        return
            except (ValueError, ray.exceptions.RayError):  # not created yet, busy, or already killed
                if "removed" in seen and not ray.is_initialized():
                    return
            time.sleep(0.2)

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    return thread


def run_losing_a_node(tmp_path, head_cpus: int, name: str, steps: int = 4000, workers: int = 3):
    from sami_ray.runtime.driver import run

    with make_cluster(head_cpus) as (c, nodes):
        seen: dict = {}
        thread = remove_node_when_ready(c, nodes, name, workers, seen)
        t0 = time.monotonic()
        summary = run(tiny(tmp_path, name, steps=steps, workers=workers), eval_episodes=0)
        seconds = time.monotonic() - t0
        thread.join(2)
        alive = sum(nd["Alive"] for nd in ray.nodes())
    assert "removed" in seen, (
        "no worker node was removed: none hosted a rollout worker (SPREAD placed none off "
        "the head) or the replay never held 10 trajectories while the run lasted"
    )
    counters, delivery = assert_complete_and_lossless(summary, steps)
    assert alive == 2
    assert counters["worker_failures"] >= 1  # the node's worker was booked as failed
    assert counters["updates"] > seen["updates_before"]  # the learner kept updating after the loss
    assert counters["updates"] == ((counters["env_steps"] - 200) // 50 + 1) * 4  # on schedule to the end
    assert delivery["produced"] >= delivery["acknowledged"] > 0
    assert delivery["recovered_on_restart"] == 0  # the replay (on the head) never restarted
    print(
        f"\n[{name}] run {seconds:.1f} s; node of worker {seen['worker']} removed "
        f"{seen['removed'] - t0:.1f} s in; restarted on another node: {'restarted_on' in seen}; "
        f"worker failures {counters['worker_failures']}; updates {seen['updates_before']} -> "
        f"{counters['updates']}; worker versions {counters['worker_versions']}; delivery {delivery}"
    )
    return summary, seen


@pytest.mark.timeout(600)  # ~30 s idle; several times that beside a CPU burner
def test_worker_of_a_lost_node_is_dropped_when_no_node_has_room(tmp_path, monkeypatch):
    # 2 + 1 + 1 CPUs: learner 1, three workers 1 each. After the loss no node has a free CPU, so the
    # worker cannot be restarted: its calls fail until the dispatcher gives it up and goes on with two.
    # The give-up rule (5 failures over 60 s) shortened to 2 failures over 1 s: a dead worker's calls
    # fail about every 2 s, so it is given up ~4 s after the loss, well inside the run on any machine.
    from sami_ray.runtime import dispatch

    monkeypatch.setattr(dispatch, "MAX_WORKER_FAILURES", 2)
    monkeypatch.setattr(dispatch, "WORKER_GIVE_UP_S", 1.0)
    summary, seen = run_losing_a_node(tmp_path, head_cpus=2, name="nodedrop", steps=16000)
    assert "restarted_on" not in seen
    assert summary["counters"]["worker_failures"] >= dispatch.MAX_WORKER_FAILURES  # then dropped
    assert summary["counters"]["workers_lost"] == 1


@pytest.mark.timeout(600)  # ~30 s idle; several times that beside a CPU burner
def test_worker_of_a_lost_node_restarts_on_another_node(tmp_path):
    # A head with a spare CPU: Ray restarts the lost worker there (max_restarts) and it samples again,
    # acting with weights newer than those of the moment its node died.
    # long enough that the restarted worker samples again before the run ends
    summary, seen = run_losing_a_node(tmp_path, head_cpus=3, name="noderestart", steps=16000)
    assert "restarted_on" in seen
    assert summary["counters"]["worker_versions"][seen["worker"]] > seen["updates_before"]
