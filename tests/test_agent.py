"""sami_ray.load_agent: a trained agent in a plain gymnasium loop, with the evaluation's numbers.

Every method's tiny run (conftest's ``method_run``) is played through the agent with the evaluation's
reset seed and row position, and must give exactly the return its final evaluation recorded; one
method's is also checked against what ``sami-ray eval`` itself writes. No Ray."""

import json
import re
import shutil
from pathlib import Path

import gymnasium
import numpy as np
import pandas as pd
import pytest

import sami_ray
from sami_ray.checkpoint import CheckpointError
from sami_ray.cli import main
from sami_ray.config import METHODS
from sami_ray.eval.evaluate import episode_row


def play(agent, env, seed: int, task_id: int, row: int) -> tuple[float, int]:
    """One episode in a plain loop: (return, length)."""
    agent.reset(row=row)
    obs, _ = env.reset(seed=seed, options={"task_id": task_id})
    total, length, reward = 0.0, 0, None
    while True:
        action = agent.act(obs, reward=reward)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, length = total + float(reward), length + 1
        if terminated or truncated:
            return total, length


def recorded(agent) -> pd.DataFrame:
    return pd.read_parquet(agent.run_dir / "eval" / agent.checkpoint.name / "episodes.parquet")


@pytest.mark.parametrize("method", METHODS)
def test_an_agent_plays_the_evaluations_episodes_to_the_same_return(method, method_run):
    agent = sami_ray.load_agent(method_run(method))
    rows = recorded(agent)
    episodes = int(rows.groupby(["split", "task_id"]).size().max())
    # the first and last task of each split: row positions 0, 1, 6, 7, 16 and 17 of the evaluation's blocks
    picks = rows[rows.groupby("split").task_id.transform(lambda t: t.isin([t.min(), t.max()]))]
    for split, group in picks.groupby("split"):
        env = gymnasium.make(f"sami/{agent.family}-v0", **agent.env_kwargs(split))
        for r in group.to_dict("records"):
            total, length = play(agent, env, r["seed"], r["task_id"], episode_row(r["task_id"], r["episode"], episodes))
            assert (total, length) == (r["return"], r["length"]), (split, r["task_id"], r["episode"])
        env.close()


@pytest.mark.parametrize("method", METHODS)
def test_an_agent_told_a_torch_device_acts_as_the_numpy_agent(method, method_run):
    """``device=``: the export's graph on that device (the CPU here; a GPU where there is one) takes the
    same actions as the default numpy agent, to 1e-5, over whole episodes, its state kept alike."""
    numpy_agent, torch_agent = (sami_ray.load_agent(method_run(method), device=d) for d in (None, "cpu"))
    env = gymnasium.make(f"sami/{numpy_agent.family}-v0", **numpy_agent.env_kwargs("extreme"))
    for seed in (0, 1):
        numpy_agent.reset(), torch_agent.reset()
        obs, _ = env.reset(seed=seed)
        reward, done = None, False
        while not done:
            action = numpy_agent.act(obs, reward=reward)
            np.testing.assert_allclose(torch_agent.act(obs, reward=reward), action, rtol=0, atol=1e-5)
            # PEARL's running sums grow with the episode: float32 agreement is relative there
            np.testing.assert_allclose(torch_agent.state, numpy_agent.state, rtol=1e-5, atol=1e-5)
            obs, reward, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    env.close()
    with pytest.raises(ValueError, match="deterministic=False"):
        torch_agent.act(obs, deterministic=False, reward=reward)


def test_the_agent_matches_what_sami_ray_eval_records(method_run, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(method_run("satesac"), run_dir)
    assert main(["eval", str(run_dir), "--backend", "inprocess", "--split", "moderate", "--episodes", "3"]) == 0
    agent = sami_ray.load_agent(run_dir)
    rows = recorded(agent)
    rows = rows[rows.split == "moderate"]
    env = agent.make_env("moderate")
    picked = rows[rows.task_id == rows.task_id.max()].to_dict("records")
    assert len(picked) == 3
    for r in picked:
        total, _ = play(agent, env, r["seed"], r["task_id"], episode_row(r["task_id"], r["episode"], 3))
        assert total == r["return"]


def test_an_agent_says_what_it_is_and_keeps_its_context_state(method_run):
    ckpt = sorted((method_run("pearl") / "checkpoints").iterdir())[-1]
    agent = sami_ray.load_agent(ckpt)  # a checkpoint directory serves as well as its run
    assert (agent.method, agent.family, agent.env_id) == ("pearl", "Pendulum", "sami/Pendulum-v0")
    assert agent.feature_names == ("mass", "length")
    assert agent.observation_space.shape == (3,) and agent.action_space.shape == (1,)
    env = agent.make_env("train")
    obs, _ = env.reset(seed=0, options={"task_id": 0})
    action = agent.act(obs)
    assert action.shape == (1,) and agent.state.shape == (2, agent.policy.hidden)
    assert np.all(agent.state == 0.0)  # an episode's first step has no transition: its factor does not count
    obs, reward, *_ = env.step(action)
    agent.act(obs, reward=reward)
    assert np.all(agent.state[0] > 0.0)  # the posterior's precision sums grew
    mean = agent.state[1] / (1 + agent.state[0])
    np.testing.assert_allclose(agent.context, mean, rtol=1e-6)
    agent.reset()
    assert np.all(agent.state == 0.0)


def test_a_method_that_reads_the_reward_asks_for_it(method_run):
    agent = sami_ray.load_agent(method_run("rnn_sac"))
    env = agent.make_env()
    obs, _ = env.reset(seed=1)
    obs, *_ = env.step(agent.act(obs))
    with pytest.raises(ValueError, match="rnn_sac reads the previous reward"):
        agent.act(obs)


def test_a_checkpoint_of_another_format_or_a_run_without_one_is_refused(method_run, tmp_path, capsys):
    run_dir = tmp_path / "run"
    shutil.copytree(method_run("sac"), run_dir)
    ckpt = sorted((run_dir / "checkpoints").iterdir())[-1]
    meta = json.loads((ckpt / "metadata.json").read_text())
    (ckpt / "metadata.json").write_text(json.dumps({**meta, "format_version": 99}))
    with pytest.raises(CheckpointError, match="format version 99: this sami-ray reads format version 1"):
        sami_ray.load_agent(run_dir)
    assert main(["export", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "format version 99" in err
    shutil.rmtree(run_dir / "checkpoints")
    assert main(["export", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the run has no checkpoints" in err
    assert not (run_dir / "export").exists()


def test_the_docs_agent_loop_runs_as_written(method_run, capsys):
    text = (Path(__file__).resolve().parents[1] / "docs" / "agent.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.DOTALL).group(1)
    shown = "runs/pendulum-satesac-20261218-104704-208519"
    assert shown in code
    exec(code.replace(shown, str(method_run("satesac"))), {})
    method, family, *_ = capsys.readouterr().out.split()
    assert (method, family) == ("satesac", "Pendulum")
