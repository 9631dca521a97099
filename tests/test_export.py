"""`sami-ray export --format onnx` and `sami-ray dataset --format minari` on every method's tiny run:
the ONNX step in onnxruntime beside the agent, the README's snippet as written, the dataset read back by
Minari against the replay log, and the bad inputs (one line, exit 2, nothing written)."""

import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

import sami_ray
from sami_ray.cli import main
from sami_ray.config import METHODS, load_config, to_yaml
from sami_ray.replay.replay_files import read_log, to_record_batch

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def exported(method_run, tmp_path_factory):
    """method -> the ONNX file `sami-ray export` wrote for its run (once per module)."""
    root, done = tmp_path_factory.mktemp("onnx"), {}

    def get(method: str) -> Path:
        if method not in done:
            out = root / f"{method}.onnx"
            assert main(["export", str(method_run(method)), "--format", "onnx", "--out", str(out)]) == 0
            done[method] = out
        return done[method]

    return get


def onnx_step(session, feed: dict) -> tuple[np.ndarray, np.ndarray | None]:
    names = {i.name for i in session.get_inputs()}
    outs = session.run(None, {k: v for k, v in feed.items() if k in names})
    return outs[0], (outs[1] if len(outs) > 1 else None)


@pytest.mark.parametrize("method", METHODS)
def test_the_onnx_step_acts_as_the_agent_over_whole_episodes(method, exported, method_run):
    agent = sami_ray.load_agent(method_run(method))
    session = ort.InferenceSession(str(exported(method)), providers=["CPUExecutionProvider"])
    env = agent.make_env("extreme")
    for seed, task_id in ((11, 0), (12, 3)):
        agent.reset()
        obs, _ = env.reset(seed=seed, options={"task_id": task_id})
        feed = {i.name: np.zeros([1, *i.shape[1:]], np.float32) for i in session.get_inputs()}
        reward, done, steps = None, False, 0
        while not done:
            action = agent.act(obs, reward=reward)
            feed["obs"] = np.asarray(obs, np.float32)[None]
            onnx_action, state = onnx_step(session, feed)
            np.testing.assert_allclose(onnx_action[0], action, rtol=0, atol=1e-5)
            feed.update(prev_action=onnx_action, prev_obs=feed["obs"], has_transition=np.ones(1, np.float32))
            if state is not None:
                feed["state"] = state
            obs, reward, terminated, truncated, _ = env.step(action)
            feed["prev_reward"] = np.float32([reward])
            done, steps = terminated or truncated, steps + 1
        assert steps == 200


def test_the_onnx_file_says_what_it_is(exported, method_run):
    model = onnx.load(str(exported("pearl")))
    meta = {p.key: p.value for p in model.metadata_props}
    ckpt = sorted((method_run("pearl") / "checkpoints").iterdir())[-1]
    digest = hashlib.sha256(to_yaml(load_config(ckpt / "config.yaml")).encode()).hexdigest()
    assert (meta["sami_ray.method"], meta["sami_ray.family"], meta["sami_ray.env_id"]) == (
        "pearl",
        "Pendulum",
        "sami/Pendulum-v0",
    )
    assert json.loads(meta["sami_ray.feature_names"]) == ["mass", "length"]
    assert json.loads(meta["sami_ray.observation_space"])["shape"] == [3]
    assert json.loads(meta["sami_ray.action_space"]) == {"shape": [1], "low": [-2.0], "high": [2.0]}
    assert meta["sami_ray.config_sha256"] == digest
    assert [i.name for i in model.graph.input] == json.loads(meta["sami_ray.inputs"])
    assert json.loads(meta["sami_ray.inputs"]) == [
        "obs",
        "prev_action",
        "prev_reward",
        "prev_obs",
        "has_transition",
        "state",
    ]
    assert {o.domain: o.version for o in model.opset_import}[""] == 18 == int(meta["sami_ray.opset"])


def readme_snippet() -> str:
    """The python block of the README's "Using a trained agent" section."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Using a trained agent", 1)[1].split("\n## ", 1)[0]
    return re.search(r"```python\n(.*?)```", section, re.DOTALL).group(1)


@pytest.mark.parametrize("method", ["pearl", "sac"])
def test_the_readme_runs_an_exported_file_with_onnxruntime_and_numpy_alone(method, exported, method_run, tmp_path):
    shutil.copy(exported(method), tmp_path / "agent.onnx")
    check = "\nimport sys\nassert not {'torch', 'sami_ray', 'gymnasium'} & set(sys.modules), sorted(sys.modules)\n"
    out = subprocess.run(
        [sys.executable, "-c", readme_snippet() + check], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    name, printed = out.stdout.strip().split(" ", 1)
    # the same stand-in environment, driven by the agent
    agent = sami_ray.load_agent(method_run(method))
    obs, reward = np.zeros(3, np.float32), None
    for _ in range(200):
        action = agent.act(obs, reward=reward)
        obs, reward = np.sin(obs + action.sum()).astype(np.float32), -float(np.square(action).sum())
    assert name == method
    np.testing.assert_allclose(json.loads(printed), action, rtol=0, atol=1e-5)


@pytest.mark.parametrize("method", METHODS)
def test_the_dataset_holds_the_replay_logs_episodes(method, method_run, tmp_path, monkeypatch):
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    run_dir = method_run(method)
    assert main(["dataset", str(run_dir), "--format", "minari"]) == 0
    data = minari.load_dataset(f"sami/{method}-v0")
    logged = read_log(run_dir / "replay").records
    assert data.total_episodes == len(logged) >= 4
    assert [len(e) for e in data.iterate_episodes()] == [t.length for _, t in logged]
    episode, (_, traj) = data[1], logged[1]
    np.testing.assert_array_equal(episode.observations, traj.obs)
    np.testing.assert_array_equal(episode.actions, traj.actions)
    np.testing.assert_array_equal(episode.rewards, traj.rewards)
    assert not episode.terminations.any() and episode.truncations[-1] and not episode.truncations[:-1].any()
    assert set(episode.infos["task_id"]) == {traj.task_id} and set(episode.infos["split"]) == {"train"}
    grid = [(m, n) for m in (0.8, 1.0, 1.2) for n in (0.8, 1.0, 1.2)]  # the train split's tasks, in order
    assert (episode.infos["feature.mass"][0], episode.infos["feature.length"][0]) == grid[traj.task_id]
    # the numbers the episode ran with, as the replay recorded them
    np.testing.assert_array_equal(episode.infos["context"], np.tile(np.float32(traj.context), (len(traj.obs), 1)))
    assert tuple(episode.infos["context"][0]) == pytest.approx(grid[traj.task_id])
    meta = data.storage.metadata
    assert data.spec.env_spec.id == "sami/Pendulum-v0" and meta["algorithm_name"] == method
    assert meta["dataset_id"] == f"sami/{method}-v0" and "tasks.yaml" in meta["description"]
    env = data.recover_environment()
    assert env.reset(seed=0)[1]["split"] == "train"


def test_the_dataset_goes_where_out_says(method_run, tmp_path, monkeypatch):
    import minari

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "data" / "pendulum"
    assert main(["dataset", str(method_run("sac")), "--out", "data/pendulum"]) == 0  # relative to here
    assert minari.MinariDataset(out / "data").total_episodes == len(read_log(method_run("sac") / "replay").records)
    assert sorted(p.name for p in out.parent.iterdir()) == ["pendulum"]


def one_line_error(capsys, *needles: str) -> None:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sami-ray: error: "), err
    for needle in needles:
        assert needle in err, err


def test_bad_inputs_are_one_line_errors_that_write_nothing(method_run, tmp_path, capsys):
    run_dir = str(method_run("satesac"))
    assert main(["export", run_dir, "--format", "tflite", "--out", str(tmp_path / "a.onnx")]) == 2
    one_line_error(capsys, "--format 'tflite'", "allowed formats are onnx")
    assert main(["dataset", run_dir, "--format", "d4rl", "--out", str(tmp_path / "d")]) == 2
    one_line_error(capsys, "--format 'd4rl'", "allowed formats are minari")
    assert main(["export", run_dir, "--checkpoint", "5", "--out", str(tmp_path / "a.onnx")]) == 2
    one_line_error(capsys, "--checkpoint 5", "has checkpoints at env steps 800 (or latest)")
    (tmp_path / "taken.onnx").write_text("mine")
    assert main(["export", run_dir, "--out", str(tmp_path / "taken.onnx")]) == 2
    one_line_error(capsys, "already exists (--force replaces it)")
    (tmp_path / "taken").mkdir()
    assert main(["dataset", run_dir, "--out", str(tmp_path / "taken")]) == 2
    one_line_error(capsys, "already exists (--force replaces it)")
    assert (tmp_path / "taken.onnx").read_text() == "mine" and not any((tmp_path / "taken").iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken", "taken.onnx"]
    assert main(["export", run_dir, "--out", str(tmp_path / "taken.onnx"), "--force"]) == 0
    onnx.checker.check_model(str(tmp_path / "taken.onnx"))


def test_a_torn_replay_log_is_refused_unless_allowed(method_run, tmp_path, capsys):
    import minari

    run_dir = tmp_path / "run"
    shutil.copytree(method_run("tesac"), run_dir)
    segment = sorted((run_dir / "replay").glob("log-*.arrow"))[-1]
    records = read_log(run_dir / "replay").records
    message = to_record_batch(records[:1]).serialize().to_pybytes()
    with open(segment, "ab") as fh:
        fh.write(message[: len(message) // 2])  # a crash mid-append: half a record
    assert main(["dataset", str(run_dir), "--out", str(tmp_path / "d")]) == 2
    one_line_error(capsys, "skipped 1 torn record(s)", "nothing written", "--allow-torn")
    assert not (tmp_path / "d").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert main(["dataset", str(run_dir), "--out", str(tmp_path / "d"), "--allow-torn"]) == 0
    assert "warning: skipped 1 torn record(s)" in capsys.readouterr().err
    assert minari.MinariDataset(tmp_path / "d" / "data").total_episodes == len(records)
    shutil.rmtree(run_dir / "replay")
    assert main(["dataset", str(run_dir), "--out", str(tmp_path / "e")]) == 2
    one_line_error(capsys, "no replay log")
