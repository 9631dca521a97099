"""Task sets resolved on the driver travel with the run as data; task ids work after `import sami_ray`."""

import subprocess
import sys

import yaml

from sami_ray.algo.task_envs import env_factory, probe_env
from sami_ray.config import load_config
from sami_ray.tasks.tasksets import RUN_TASKS_FILE, freeze_task_sets


def test_a_run_keeps_its_task_sets_and_its_envs_need_no_task_files(tmp_path, monkeypatch):
    own = tmp_path / "mine"
    own.mkdir()
    (own / "pendulum.yaml").write_text(
        yaml.safe_dump({"family": "Pendulum", "splits": {"train": {"grid": {"mass": [0.7, 1.3]}}}})
    )
    monkeypatch.setenv("SAMI_TASKS_DIR", str(own))
    doc = freeze_task_sets("Pendulum", tmp_path)
    assert yaml.safe_load((tmp_path / RUN_TASKS_FILE).read_text()) == doc
    # a process elsewhere: the submitter's task directory does not exist there
    monkeypatch.setenv("SAMI_TASKS_DIR", str(tmp_path / "nowhere"))
    cfg = load_config(None, ["env.family=Pendulum"])
    assert probe_env(cfg, doc).num_tasks == 2
    env = env_factory(cfg, worker_id=0, tasks=doc)(0)
    _, info = env.reset(seed=0, options={"task_id": 1})
    assert info["features"]["mass"] == 1.3
    assert freeze_task_sets("Pendulum", tmp_path) == doc  # a resumed run reads its own copy


def test_import_sami_ray_registers_the_task_ids_in_a_fresh_process():
    code = (
        "import gymnasium as gym, sami_ray; gym.make('sami/Pendulum-v0');"
        "gym.make('sami_ray:sami/HalfCheetah-v0', split='extreme'); print('ok')"
    )
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "ok"
    fresh = "import gymnasium as gym; gym.make('sami_ray:sami/Pendulum-v0'); print('ok')"
    assert subprocess.run([sys.executable, "-c", fresh], capture_output=True, text=True).stdout.strip() == "ok"
