"""The schedule as arithmetic, and the in-process runner: the same session without Ray, checked against
the Ray runtime, and ending cleanly on a fault the driver does not expect (a full disk)."""

import json
import subprocess
import sys

import pytest
from helpers import TINY_MODEL, poison_critic

from sami_ray.config import load_config
from sami_ray.runtime.schedule import MAX_UPDATES_PER_CALL, Schedule

PENDULUM = [
    "env.family=Pendulum",
    "env.eval_splits=[]",
    "algo.method=satesac",
    "algo.learning_starts=400",
    "algo.train_every=100",
    "algo.gradient_steps=8",
    *TINY_MODEL,
    "contrast.window=16",
    "runtime.num_workers=1",
    "runtime.envs_per_worker=2",
    "runtime.chunk_steps=200",
    "log.progress=false",
]
COUNTS = ("env_steps", "episodes", "updates", "version", "acknowledged")


def pendulum(tmp_path, name, steps=2000, extra=()):
    return load_config(
        None, PENDULUM + [f"algo.total_env_steps={steps}", f"log.root={tmp_path}", f"log.name={name}", *extra]
    )


def test_schedule_owes_updates_per_round_and_holds_sampling_within_the_lag_limit():
    algo = load_config(
        None, ["algo.learning_starts=400", "algo.train_every=100", "algo.gradient_steps=8", "algo.total_env_steps=1000"]
    ).algo
    s = Schedule(algo, chunk=200, num_workers=2)
    assert [s.updates_due(n) for n in (0, 399, 400, 499, 500, 1000)] == [0, 0, 8, 8, 16, 56]
    assert s.lag_limit == (4 + 1) * 8
    assert s.next_chunk(0, 0, can_learn=False) == 200 and s.random_actions(0) and not s.random_actions(400)
    assert s.next_chunk(900, 56, True) == 100 and s.next_chunk(1000, 56, True) == 0  # the last, short one
    assert s.next_chunk(600, 0, True) == 200 and s.next_chunk(700, 0, True) == 0  # 48 owed > 40: wait
    assert s.next_chunk(700, 0, can_learn=False) == 200  # nothing to learn from yet: go on
    assert s.updates_to_request(1000, 0) == min(56, MAX_UPDATES_PER_CALL) and s.updates_to_request(1000, 56) == 0
    assert not s.caught_up(1000, 0) and s.caught_up(1000, 16) and not s.caught_up(1000, 15)


def test_in_process_run_keeps_the_schedule_and_its_steady_rates_agree(tmp_path):
    """Updates are due from step 100 on, but the first 200-step episodes (4 envs) end only at 800 steps:
    the worker races ahead and the learner then catches up. The steady window starts once it has:
    its updates are its env steps' share, within the lag limit."""
    from sami_ray.runtime.local import run

    race = [
        "runtime.backend=inprocess",
        "algo.learning_starts=100",
        "algo.train_every=10",
        "algo.gradient_steps=2",
        "runtime.envs_per_worker=4",
    ]
    cfg = pendulum(tmp_path, "local", extra=race)
    summary = run(cfg, eval_episodes=0)
    c, steady = summary["counters"], summary["steady"]
    assert summary["status"] == "completed"
    assert c["env_steps"] == 2000 and c["episodes"] == c["acknowledged"] == 4 * (500 // 200)  # 4 envs
    assert c["updates"] == c["version"] == ((2000 - 100) // 10 + 1) * 2
    assert summary["delivery"]["lost_acknowledged"] == 0
    lag = Schedule(cfg.algo, 200, 1).lag_limit
    assert steady["from_env_steps"] >= 800 and steady["env_steps"] > 0
    assert steady["from_env_steps"] + steady["env_steps"] == c["env_steps"]  # it ends at the last env steps
    assert abs(steady["updates"] - steady["env_steps"] * 2 / 10) <= lag
    ratio = steady["updates_per_s"] / steady["env_steps_per_s"]
    assert ratio == pytest.approx(steady["updates"] / steady["env_steps"])


def test_a_steady_window_without_env_steps_is_no_steady_rate(tmp_path):
    """A run that catches up at its last sampled chunk has a window of zero env steps: it reports no
    steady rates (the whole run's stand in), not a rate of 0."""
    from sami_ray.runtime.reporter import Reporter

    reporter = Reporter(pendulum(tmp_path, "steady"), tmp_path, 0, 0)
    try:
        reporter.booked(400, 0, caught_up=False)
        assert reporter.steady() == {}
        reporter.booked(800, 40, caught_up=True)
        reporter.booked(800, 80, caught_up=True)  # the final drain: updates, no env steps
        assert reporter.steady() == {}
        reporter.booked(1000, 100, caught_up=True)
        assert reporter.steady()["env_steps"] == 200 and reporter.steady()["updates"] == 60
    finally:
        reporter.close()


def test_the_driver_keeps_at_most_a_ring_of_acknowledged_uids():
    from sami_ray.runtime.dispatch import Counters, Dispatcher

    class NoCalls:  # the dispatcher's bookkeeping alone: no call is made
        num_workers = 1

        def weights(self):
            return None

    d = Dispatcher(Schedule(load_config().algo, 200, 1), NoCalls(), Counters(), None, 5, uid_limit=5)
    d._on_acked(list(range(5)))
    assert d.acked_uids == set(range(5))
    d._on_acked([7, 8])  # more than the replay holds: eviction makes the loss check moot; count only
    assert d.acked_uids is None and d.c.acknowledged == 7


def test_an_env_that_cannot_be_rebuilt_ends_the_run_as_failed_with_a_checkpoint(tmp_path, monkeypatch):
    from sami_ray.algo import task_envs
    from sami_ray.runtime.local import run

    made, real = [], task_envs.make_task_env

    def make_task_env(*args, **kwargs):
        made.append(1)
        if len(made) > 4:  # pre-flight, probe and the worker's two envs; then every rebuild fails
            raise RuntimeError("simulator would not start")
        return real(*args, **kwargs)

    monkeypatch.setattr(task_envs, "make_task_env", make_task_env)
    cfg = pendulum(tmp_path, "rebuild", extra=["runtime.backend=inprocess", "env.crash_probability=0.05"])
    summary = run(cfg, eval_episodes=0)
    assert summary["status"] == "failed: RuntimeError: simulator would not start"
    assert summary["checkpoint"] and (tmp_path / "rebuild" / "summary.json").is_file()


def test_a_worker_restarted_between_calls_asks_for_weights_and_is_booked_once(tmp_path):
    """Ray restarts a killed worker whether or not a call of it was in flight; with none in flight no
    call fails, and the driver, believing the worker has the newest weights, sends none. The restarted
    worker (a fresh part: new incarnation, initial weights) samples nothing until it has them."""
    from sami_ray.runtime.local import InProcessBackend
    from sami_ray.runtime.session import run_session

    sent = []

    class RestartsWorkerBetweenCalls(InProcessBackend):
        def sample(self, i, chunk, random_actions, weights):
            sent.append(weights is not None)
            if len(sent) == 2:  # between the first two calls, as Ray re-runs the constructor
                self.workers[i] = self.make_worker(i)
            return super().sample(i, chunk, random_actions, weights)

    summary = run_session(pendulum(tmp_path, "restart"), None, 0, RestartsWorkerBetweenCalls)
    c = summary["counters"]
    assert summary["status"] == "completed" and c["env_steps"] == 2000 and c["worker_failures"] == 1
    # the 2nd call carried no weights (no update yet: the worker had version 0) and was declined; the
    # same chunk went out again with them, so the run took one call more than its 10 chunks
    assert sent[:3] == [True, False, True] and len(sent) == 2000 // 200 + 1
    assert summary["delivery"]["lost_acknowledged"] == 0


def test_a_learner_restarted_between_calls_is_booked_and_its_checkpoint_taken(tmp_path):
    """As a worker: Ray restarted the learner while no train call was in flight. Its next result comes
    from a learner that reloaded the newest checkpoint; the session takes its counters and redoes the
    updates the checkpoint lacks."""
    from sami_ray.checkpoint import list_checkpoints
    from sami_ray.runtime.local import InProcessBackend
    from sami_ray.runtime.session import run_session

    class RestartsLearnerBetweenCalls(InProcessBackend):
        restarted = False

        def train(self, num_updates):
            if not self.restarted and list_checkpoints(self.run_path):
                self.restarted = True  # as Ray re-runs the actor's constructor
                self.learner = self.make_learner()
            return super().train(num_updates)

    cfg = pendulum(tmp_path, "lrestart", extra=["log.checkpoint_every=1000"])
    summary = run_session(cfg, None, 0, RestartsLearnerBetweenCalls)
    c = summary["counters"]
    assert summary["status"] == "completed" and c["learner_restarts"] == 1
    ckpt = tmp_path / "lrestart" / "checkpoints" / "ckpt-000000001000"
    assert c["learner_restored"]["from"] == str(ckpt)
    assert c["learner_restored"]["updates"] == json.loads((ckpt / "counters.json").read_text())["updates"] > 0
    assert c["updates"] == c["version"] == ((2000 - 400) // 100 + 1) * 8  # every due update was made


def test_a_restart_is_booked_once_and_the_restarted_worker_is_sent_the_weights():
    from sami_ray.runtime.dispatch import Counters, Dispatcher

    class NoCalls:
        num_workers = 1

        def weights(self):
            return None

    def result(incarnation, needs_weights=False):
        return {
            "needs_weights": needs_weights,
            "incarnation": incarnation,
            "env_steps": 10,
            "env_crashes": 0,
            "version": 3,
            "acting_steps": [],  # random warm-up steps: no lag to book
            "acked": [],
            "episodes": [],
        }

    d = Dispatcher(Schedule(load_config().algo, 200, 1), NoCalls(), Counters(), None, 5, uid_limit=5)
    d.submitted_steps, d.sent_version[0] = 30, 3
    d._on_sample(0, 10, result("a"))
    d._on_sample(0, 10, result("a"))
    assert d.c.worker_failures == 0 and d.sent_version[0] == 3 and d.c.env_steps == 20
    d._on_sample(0, 10, result("b", needs_weights=True))  # died and came back between two calls
    assert d.c.worker_failures == 1 and d.sent_version[0] == -1
    assert d.submitted_steps == 20 and d.c.env_steps == 20  # its chunk is owed again
    d._on_worker_failure(0, 10, RuntimeError("killed"))  # died with a call in flight ...
    d._on_sample(0, 10, result("c"))  # ... and its restarted self's result is not a second failure
    assert d.c.worker_failures == 2 and d.submitted_steps == 10


@pytest.mark.timeout(300)
def test_ray_runtime_matches_its_in_process_twin(ray_session, tmp_path):
    from sami_ray.runtime.driver import run

    local = run(pendulum(tmp_path, "twin-local", extra=["runtime.backend=inprocess"]), eval_episodes=0)
    on_ray = run(pendulum(tmp_path, "twin-ray"), eval_episodes=0)
    for key in COUNTS:
        assert on_ray["counters"][key] == local["counters"][key], key
    assert on_ray["replay"]["inserted_total"] == local["replay"]["inserted_total"] == 10


def test_a_full_disk_in_the_replay_ends_the_run_with_a_checkpoint_and_one_line(tmp_path):
    """A patched replay writer raises ENOSPC after 4 records: the run ends as failed (exit code 4) with a
    final checkpoint, and every acknowledged trajectory is in the replay's log."""
    overrides = PENDULUM + ["runtime.backend=inprocess", "algo.total_env_steps=2000", f"log.root={tmp_path}"]
    script = f"""
import errno, sys
from sami_ray.replay import replay_files
original, calls = replay_files.TrajectoryLog.append, [0]
def append(self, traj, seq):
    calls[0] += 1
    if calls[0] > 4:
        raise OSError(errno.ENOSPC, "No space left on device")
    original(self, traj, seq)
replay_files.TrajectoryLog.append = append
from sami_ray.cli import main
sys.exit(main(["train", *sum((["--set", o] for o in {overrides + ["log.name=full"]!r}), [])]))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 4, out.stderr[-2000:]
    errors = [line for line in out.stderr.splitlines() if line.startswith("sami-ray: error:")]
    assert len(errors) == 1 and "No space left on device" in errors[0] and "Traceback" not in out.stderr
    summary = json.loads((tmp_path / "full" / "summary.json").read_text())
    assert summary["status"].startswith("failed: OSError") and summary["checkpoint"]
    from sami_ray.checkpoint import load_checkpoint

    _, counters, _ = load_checkpoint(tmp_path / "full")
    from sami_ray.replay.replay_files import TrajectoryLog

    logged = [t.uid for _, t in TrajectoryLog(tmp_path / "full" / "replay").recover()]
    assert counters["acknowledged"] == summary["counters"]["acknowledged"] == len(logged) == 4


@pytest.mark.timeout(300)
def test_non_finite_updates_end_the_command_with_exit_code_3_and_one_line(tmp_path, capsys):
    """A resumed run whose critic is all inf cannot make a finite update: `sami-ray train` stops it
    (exit code 3, one error line naming NaN/Inf) with the weights it had."""
    from sami_ray.cli import main
    from sami_ray.runtime.local import run

    run(pendulum(tmp_path, "nan", steps=600, extra=["runtime.backend=inprocess"]), eval_episodes=0)
    poison_critic(tmp_path / "nan")
    capsys.readouterr()
    code = main(
        [
            "train",
            "--resume",
            str(tmp_path / "nan"),
            "--eval-episodes",
            "0",
            "--set",
            "algo.total_env_steps=1400",
            "--set",
            "runtime.max_consecutive_skips=3",
        ]
    )
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("sami-ray: error:")]
    assert code == 3
    assert len(errors) == 1 and "stopped:" in errors[0] and "NaN/Inf" in errors[0]
