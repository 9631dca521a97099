"""What a run's faults leave in its run directory, as docs/debugging.md describes it: the lines in
train.log and the counters in summary.json. In-process runs of the cheap family (no Ray), with the
faults the in-process tests of the runtime make (tests/test_local.py)."""

import json

from test_local import pendulum


def _log(run_dir) -> str:
    return (run_dir / "train.log").read_text()


def test_a_failed_run_leaves_its_traceback_in_train_log(tmp_path, monkeypatch):
    from sami_ray.algo import task_envs
    from sami_ray.runtime.local import run

    made, real = [], task_envs.make_task_env

    def make_task_env(*args, **kwargs):
        made.append(1)
        if len(made) > 4:  # pre-flight, probe and the worker's two envs; then every rebuild fails
            raise RuntimeError("simulator would not start")
        return real(*args, **kwargs)

    monkeypatch.setattr(task_envs, "make_task_env", make_task_env)
    summary = run(
        pendulum(tmp_path, "failed", extra=["runtime.backend=inprocess", "env.crash_probability=0.05"]), eval_episodes=0
    )
    assert summary["status"] == "failed: RuntimeError: simulator would not start"
    log = _log(tmp_path / "failed")
    assert "ERROR unexpected error: RuntimeError: simulator would not start\nTraceback" in log
    saved = json.loads((tmp_path / "failed" / "summary.json").read_text())
    assert saved["status"] == summary["status"]
    # the crash that asked for the rebuild came first, with its cost
    assert "crashed (EnvCrash: injected crash (probability 0.05)); rebuilding it, its episode is lost" in log


def test_a_restarted_worker_and_learner_leave_a_line_in_train_log_and_their_counters(tmp_path):
    """Ray restarts a worker and the learner (as it does after a kill): each restart is one warning in
    train.log and one count in summary.json; the learner's says which checkpoint it reloaded."""
    from sami_ray.checkpoint import list_checkpoints
    from sami_ray.runtime.local import InProcessBackend
    from sami_ray.runtime.session import run_session

    class Restarts(InProcessBackend):
        calls, restarted = 0, False

        def sample(self, i, chunk, random_actions, weights):
            self.calls += 1
            if self.calls == 2:  # between two calls, as Ray re-runs the constructor
                self.workers[i] = self.make_worker(i)
            return super().sample(i, chunk, random_actions, weights)

        def train(self, num_updates):
            if not self.restarted and list_checkpoints(self.run_path):
                self.restarted = True
                self.learner = self.make_learner()
            return super().train(num_updates)

    run_session(pendulum(tmp_path, "restarts", extra=["log.checkpoint_every=1000"]), None, 0, Restarts)
    log = _log(tmp_path / "restarts")
    assert "WARNING rollout worker 0 was restarted between calls; its in-flight episodes are lost" in log
    assert "WARNING learner was restarted between calls, from the newest checkpoint" in log
    summary = json.loads((tmp_path / "restarts" / "summary.json").read_text())
    c = summary["counters"]
    assert summary["status"] == "completed" and c["worker_failures"] == 1 and c["learner_restarts"] == 1
    assert c["learner_restored"]["from"] == str(tmp_path / "restarts" / "checkpoints" / "ckpt-000000001000")
    assert c["workers_lost"] == 0 and summary["delivery"]["lost_acknowledged"] == 0
