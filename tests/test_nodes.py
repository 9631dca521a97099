"""Several machines, tested as one: a head and a worker node, each in its own network namespace with its
own address and its own /tmp (tests/ns_cluster.py). The commands are docs/clusters.md's ("Running on
several machines"), sent from a third namespace outside the cluster where the docs say so."""

import json
import subprocess
from pathlib import Path

import pandas as pd
import pytest
import yaml
from ns_cluster import HEAD_IP, ns_cluster_fixture

from sami_ray.runtime.jobs import upload_excludes

pytestmark = pytest.mark.timeout(600)
ns_cluster = ns_cluster_fixture(workers=1, head_cpus=2, worker_cpus=2)
ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "sweeps" / "smoke.yaml"


def test_storage_that_a_node_cannot_see_is_refused_before_any_trial_starts(ns_cluster):
    """Without log.storage, the experiment directory is on the head's own /tmp: node 2 cannot see it."""
    sweep = ["sami-ray", "sweep", "--config", "configs/quickstart.yaml", "--grid", "configs/sweeps/smoke.yaml"]
    done = ns_cluster.run("head", *sweep, "--address", ns_cluster.gcs, "--set", "log.root=/tmp/sweeps", timeout=300)
    assert done.returncode == 2, done.stdout[-2000:] + done.stderr[-3000:]
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith(
        "sami-ray: error: log.storage is not set, and the experiment directory /tmp/sweeps/smoke is not visible "
        f"from node {ns_cluster.workers[0].ip} (1 of 2 nodes;"
    ), line
    assert not (ns_cluster.head.tmp() / "sweeps" / "smoke" / "trials").exists()  # no trial started


def _grid(ns_cluster, **fixed) -> str:
    """The smoke sweep with bundles that fit one trial per node (1.5 of each node's 2 CPUs); ``fixed``:
    fields set for every trial, over the smoke sweep's."""
    data = yaml.safe_load(SMOKE.read_text())
    data["set"] = {**data["set"], **fixed}
    data["resources"] = {
        "driver": {"CPU": 0.5},
        "replay": {"CPU": 0.25},
        "learner": {"CPU": 0.5},
        "worker": {"CPU": 0.25},
    }
    path = ns_cluster.base / "smoke.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_a_sweep_sent_as_a_job_from_outside_the_cluster_runs_trials_on_both_nodes_onto_s3(ns_cluster):
    """The sweep's lasting part goes to an S3-protocol server on the head's address (moto's), reached
    from both nodes through the job's environment; `sami-ray fetch` on the client brings it back."""
    from s3_server import S3Server

    def on_head(command, **kw):
        return ns_cluster.popen("head", *command, **kw)

    s3 = S3Server(HEAD_IP, 9000, "sami-results", ns_cluster.base, popen=on_head)
    try:
        storage = "s3://sami-results/nodes"
        env_vars = {"SAMI_RAY_RESULTS": "/tmp/sami-ray-results", **s3.env}
        env = {"env_vars": env_vars, "excludes": upload_excludes(ROOT)}
        submit = ["ray", "job", "submit", "--address", ns_cluster.dashboard, "--working-dir", "."]
        sweep = ["sami-ray", "sweep", "--config", "configs/quickstart.yaml", "--grid", _grid(ns_cluster)]
        done = ns_cluster.run(
            "client", *submit, "--runtime-env-json", json.dumps(env), "--", *sweep, "--set", f"log.storage={storage}"
        )
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
        assert f"sami-ray: experiment results: {storage}/smoke" in done.stdout
        fetched = ns_cluster.base / "fetched"
        got = ns_cluster.run("client", "sami-ray", "fetch", f"{storage}/smoke", "--to", str(fetched), env=s3.env)
        assert got.returncode == 0, got.stderr[-2000:]
    finally:
        s3.stop()
    index = pd.read_parquet(fetched / "index.parquet")
    assert sorted(index["seed"]) == [100, 101] and set(index["status"]) == {"TERMINATED"}, index
    for run in index["run_dir"]:
        summary = json.loads((fetched / "trials" / run.rsplit("/", 1)[1] / "summary.json").read_text())
        assert summary["status"] == "completed"
    # each trial's run directory is on the node its driver ran on: one on each node's own /tmp
    per_node = [
        sorted(p.name for p in (n.tmp() / "sami-ray-results" / "runs" / "smoke" / "trials").glob("*"))
        for n in (ns_cluster.head, ns_cluster.workers[0])
    ]
    assert [len(runs) for runs in per_node] == [1, 1], per_node


def _on_node(node, title: str) -> bool:
    """Whether a process titled ``title`` (Ray names an actor's process ``ray::<class>...``) runs on ``node``."""
    import psutil

    for p in psutil.Process(node.init_pid()).children(recursive=True):
        try:
            if title in " ".join(p.cmdline()):
                return True
        except psutil.Error:
            pass
    return False


def _run_and_lose(ns_cluster, node, command: list[str], name: str, ready, what: str) -> tuple[int, str]:
    """``command`` on the head, its output in ``<name>.out``; ``node`` is lost once ``ready()`` holds
    (and if it never does, lost all the same, so that the next test does not find it). Returns the
    command's exit code and output."""
    from helpers import wait_for

    log = ns_cluster.base / f"{name}.out"
    with log.open("w") as out:
        proc = ns_cluster.popen("head", *command, stdout=out, stderr=subprocess.STDOUT)
    try:
        wait_for(ready, 400, proc, what, seen=lambda: log.read_text()[-3000:])
        node.lose()
        proc.wait(timeout=500)
    finally:
        node.lose()
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, log.read_text()


def _train_and_lose(ns_cluster, node, name: str, overrides: dict, ready, what: str) -> Path:
    """`sami-ray train` on the head (the smoke sweep's fixed fields, then ``overrides``); ``node`` is lost
    once ``ready(run_dir)`` holds. The command must exit 0; returns the run directory."""
    run_dir = ns_cluster.base / "runs" / name
    fixed = yaml.safe_load(SMOKE.read_text())["set"]
    settings = {**fixed, **overrides, "log.root": str(run_dir.parent), "log.name": name, "log.progress": False}
    sets = [a for k, v in settings.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    train = ["sami-ray", "train", "--config", "configs/quickstart.yaml", "--address", ns_cluster.gcs, *sets]
    returncode, log = _run_and_lose(ns_cluster, node, train, name, lambda: ready(run_dir), what)
    assert returncode == 0, log[-3000:]
    return run_dir


def test_a_node_lost_during_training_costs_its_worker_and_nothing_acknowledged(ns_cluster):
    """It loses node 2 (a test after it adds a node of its own). A run on the head whose rollout workers spread over both
    nodes; node 2 is lost (its link first, then its processes) once the run has checkpointed. The run
    completes on the head, its final evaluation included (whose workers Ray may still place on the lost
    node until it marks it dead), and no acknowledged trajectory is lost."""
    node = ns_cluster.workers[0]
    overrides = {
        "algo.total_env_steps": 12000,
        "log.checkpoint_every": 400,
        "eval.episodes": 1,
        "runtime.num_workers": 2,
    }
    run_dir = _train_and_lose(
        ns_cluster,
        node,
        "lost",
        overrides,
        lambda run: list((run / "checkpoints").glob("ckpt-*")) and _on_node(node, "RolloutWorker"),
        "a checkpoint, with a rollout worker on node 2",
    )
    summary = json.loads((run_dir / "summary.json").read_text())
    c, d = summary["counters"], summary["delivery"]
    assert summary["status"] == "completed" and c["env_steps"] >= 12000, summary
    assert d["lost_acknowledged"] == 0 and d["acknowledged"] > 0, d
    assert c["worker_failures"] >= 1, c  # node 2's worker, booked as failed
    assert set(summary["eval"]) == {"train", "extreme"} and "eval_missing" not in summary, summary.get("eval_missing")


def test_a_node_lost_during_the_final_evaluation_costs_time_only(ns_cluster):
    """After the node lost above: a new machine joins, and is lost as soon as an evaluation worker is
    placed on it. Its episodes run again elsewhere, with the same seeds: the run completes with every
    episode."""
    node = ns_cluster.add_worker(cpus=2)
    # the evaluation's workers ask for no CPUs and are spread by the nodes' CPUs: two on the new node.
    # The GCS says where one is placed before it starts: a fast box's evaluation may end within seconds
    watcher = ns_cluster.watch_actor(node, "EvalWorker")
    per_task = 160
    try:
        run_dir = _train_and_lose(
            ns_cluster,
            node,
            "lost-in-eval",
            {"algo.total_env_steps": 1200, "eval.episodes": per_task, "eval.width": 4},
            lambda run: watcher.poll() == 0,
            "an evaluation worker placed on the new node",
        )
    finally:
        watcher.kill()
    assert "evaluation worker lost" in (run_dir / "train.log").read_text()  # lost while it ran
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "completed" and "eval_missing" not in summary, summary.get("eval_missing")
    (episodes,) = (run_dir / "eval").glob("*/episodes.parquet")
    rows = pd.read_parquet(episodes)
    tasks = rows.groupby("split")["task_id"].nunique().sum()
    assert len(rows) == tasks * per_task and not rows.duplicated(["split", "task_id", "episode"]).any()


def _sweep_and_lose(ns_cluster, name: str, watch, what: str) -> tuple[Path, int]:
    """The smoke sweep (longer trials, one per node: the head and a node that joins for it; the nodes
    before it were lost by the tests above, in this module's order) on the head, onto a `log.storage`
    every node sees, run directories on each node's own /tmp; ``watch(node)``, called before the sweep
    starts, gives the test after which the new node is lost. Tune books the lost node's trial errored
    (the sweep exits 1) unless Ray moved it before it had started; the same command again, which needs
    no lost node, exits 0. Returns the experiment on the storage and the first command's exit code."""
    node = ns_cluster.add_worker(cpus=2)
    storage = ns_cluster.base / "storage"
    sweep = ["sami-ray", "sweep", "--config", "configs/quickstart.yaml", "--name", name, "--address", ns_cluster.gcs]
    sweep += ["--grid", _grid(ns_cluster, **{"algo.total_env_steps": 3000, "log.checkpoint_every": 400})]
    sweep += ["--set", "log.root=/tmp/sweeps", "--set", f"log.storage=file://{storage}"]
    returncode, log = _run_and_lose(ns_cluster, node, sweep, name, watch(node), what)
    ending = {0: "2 finished, 0 errored (of 2)", 1: "1 finished, 1 errored (of 2)"}
    assert ending.get(returncode, "no such ending") in log, log[-3000:]
    again = ns_cluster.run("head", *sweep, timeout=500)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    return storage / name, returncode


def _finished_trials(experiment: Path) -> dict[int, dict]:
    """seed -> the summary of its run, from the experiment on the storage (each run's small files)."""
    index = pd.read_parquet(experiment / "index.parquet")
    assert sorted(index["seed"]) == [100, 101] and set(index["status"]) == {"TERMINATED"}, index
    summaries = {}
    for seed, run in zip(index["seed"], index["run_dir"]):
        summary = json.loads((experiment / "trials" / run.rsplit("/", 1)[1] / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["delivery"]["lost_acknowledged"] == 0, summary
        summaries[int(seed)] = summary
    return summaries


def _run_dirs(node) -> list[Path]:
    return sorted((node.tmp() / "sweeps").glob("*/trials/*"))


def test_a_node_lost_during_a_sweep_costs_its_trial_after_the_newest_checkpoint(ns_cluster):
    """A trial's driver on a node that is lost once it has checkpointed: Tune books it errored, the sweep
    exits 1, and the same command again resumes it from its checkpoint on the storage (its run directory
    went with the node), on the head, where it completes."""
    experiment, returncode = _sweep_and_lose(
        ns_cluster,
        "lost-in-sweep",
        lambda node: lambda: any(list((run / "checkpoints").glob("ckpt-*")) for run in _run_dirs(node)),
        "a checkpoint of the trial on the new node",
    )
    summaries = _finished_trials(experiment)
    assert returncode == 1 and sum(bool(s["learner"]["restored_from"]) for s in summaries.values()) == 1, summaries


def test_a_node_lost_while_tune_creates_a_trial_on_it_costs_that_trial_a_rerun(ns_cluster):
    """The node is lost as soon as Tune has reserved a trial's resources on it (its placement group's
    bundles), when the trial's process is about to start there. Either Ray moves the reservation to a live
    node before the process started, and the trial runs there, or Tune books it errored and the same
    command again runs it on the head, from its checkpoint on the storage if it had made one."""
    watchers = []

    def watch(node):
        watchers.append(ns_cluster.watch_placement(node))
        return lambda: watchers[-1].poll() == 0

    try:
        experiment, _ = _sweep_and_lose(ns_cluster, "lost-in-creation", watch, "a trial's bundles on the new node")
    finally:
        for watcher in watchers:
            watcher.kill()
    summaries = _finished_trials(experiment)
    assert sum(bool(s["learner"]["restored_from"]) for s in summaries.values()) <= 1, summaries
