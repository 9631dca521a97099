"""Evaluation episodes in lockstep: one policy call per step for all of them, and an episode's numbers
independent of its batch-mates, of the width and of torch's thread count (real MuJoCo simulators)."""

import numpy as np
import pytest
import torch

from sami_ray.algo.policy import Policy
from sami_ray.algo.task_envs import probe_env
from sami_ray.config import load_config
from sami_ray.eval.evaluate import ACT_BLOCK, EpisodeRunner, episode_jobs, run_lockstep
from sami_ray.eval.targets import make_target_env, run_splits

# Hopper ends an episode when it falls, so the episodes of a lockstep end at different steps
HOPPER = [
    "env.family=Hopper",
    "env.early_termination=enabled",
    "env.max_episode_steps=400",
    "algo.method=satesac",
    "sac.hidden=[32,32]",
    "encoder.hidden=8",
    "encoder.context_dim=4",
]


def _setup(overrides, gain=4.0):
    cfg = load_config(None, overrides)
    torch.manual_seed(0)  # untrained weights: what is tested is the arithmetic, not the skill
    policy = Policy(cfg, probe_env(cfg))
    # an untrained actor's actions are near 0, and a Hopper that does nothing never falls: larger
    # weights make it flail and fall, each episode at its own step
    policy.load_weights(
        0,
        {
            "actor": {k: v.numpy() * gain for k, v in policy.actor.state_dict().items()},
            **(
                {"encoder": {k: v.numpy() for k, v in policy.encoder.state_dict().items()}}
                if policy.encoder is not None
                else {}
            ),
        },
    )
    task_sets = run_splits(cfg, ["train", "extreme"])
    jobs = episode_jobs({s: len(t) for s, t in task_sets.items()}, 2, base_seed=7)
    return cfg, policy, task_sets, jobs


def _episodes(cfg, policy, task_sets, jobs, width):
    runner = EpisodeRunner(policy, lambda split: make_target_env(cfg, task_sets[split]), width)
    try:
        return [(r.split, r.task_id, r.episode, r.episode_return, r.length, r.context) for r in runner.run(jobs)]
    finally:
        runner.close()


def test_an_episode_gives_the_same_numbers_at_any_width():
    cfg, policy, task_sets, jobs = _setup(HOPPER)
    narrow = _episodes(cfg, policy, task_sets, jobs, 1)
    assert len({length for *_, length, _ in narrow}) > 3  # episodes of many lengths ran side by side
    assert len({ret for _, _, _, ret, _, _ in narrow}) == len(jobs)  # ... and differ (seeds, tasks)
    for width in (7, 32):
        assert _episodes(cfg, policy, task_sets, jobs, width) == narrow, f"width {width}"


def test_an_episode_keeps_its_row_position_whatever_the_width(monkeypatch):
    # A product's rounding may depend on the row position within the block (OpenBLAS tiles 16 rows
    # into kernels of several widths on some CPUs); here the policy's actions do so on purpose, by far
    # more than rounding would, and an episode's numbers must still not depend on the width.
    cfg, policy, task_sets, jobs = _setup(HOPPER)
    act = policy.act

    def act_by_position(obs, *args):
        action, state = act(obs, *args)
        return action + 1e-3 * (np.arange(len(obs)) % ACT_BLOCK)[:, None], state

    monkeypatch.setattr(policy, "act", act_by_position)
    narrow = _episodes(cfg, policy, task_sets, jobs, 1)
    assert len({job.row for job in jobs}) == ACT_BLOCK  # the jobs take every position
    for width in (7, 32):
        assert _episodes(cfg, policy, task_sets, jobs, width) == narrow, f"width {width}"


def test_the_numbers_do_not_depend_on_torchs_threads():
    cfg, policy, task_sets, jobs = _setup(HOPPER)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        on_two = _episodes(cfg, policy, task_sets, jobs[:8], 8)
        assert torch.get_num_threads() == 2  # the caller's setting is restored
    finally:
        torch.set_num_threads(threads)
    assert on_two == _episodes(cfg, policy, task_sets, jobs[:8], 3)


def test_one_policy_call_per_step_for_every_episode_in_the_lockstep(monkeypatch):
    cfg, policy, task_sets, _ = _setup(["env.family=Pendulum", "algo.method=satesac"])
    calls = []
    act = policy.act
    monkeypatch.setattr(policy, "act", lambda obs, *a: calls.append(len(obs)) or act(obs, *a))
    jobs = episode_jobs({"train": 3}, 3, base_seed=1)  # 9 Pendulum episodes, all 200 steps long
    env_list = [make_target_env(cfg, task_sets["train"]) for _ in range(9)]
    finished = []
    results = run_lockstep(policy, env_list, jobs, on_result=finished.append)
    assert len(results) == 9 and [r.length for r in results] == [200] * 9 and finished == results
    assert calls == [ACT_BLOCK] * 200  # 9 episodes in one padded block of rows, one call per step
    # more episodes than environments: a finished episode's environment takes the next one
    calls.clear()
    assert len(run_lockstep(policy, env_list[:4], jobs)) == 9 and calls == [ACT_BLOCK] * 600


def test_a_crashing_simulator_fails_the_evaluation(monkeypatch):
    cfg, policy, task_sets, jobs = _setup(["env.family=Pendulum", "algo.method=tesac"])
    env = make_target_env(cfg, task_sets["train"])
    monkeypatch.setattr(env, "step", lambda action: (_ for _ in ()).throw(RuntimeError("simulator diverged")))
    with pytest.raises(RuntimeError, match="simulator diverged"):
        run_lockstep(policy, [env], jobs[:1])


def test_a_lockstep_of_training_width_calls_the_policy_on_exactly_its_rows():
    from sami_ray.algo.rollout import Lockstep

    cfg, policy, task_sets, _ = _setup(["env.family=Pendulum", "algo.method=tesac"])
    envs = [make_target_env(cfg, task_sets["train"]) for _ in range(3)]
    training, padded = Lockstep(policy, envs), Lockstep(policy, envs, block=ACT_BLOCK)
    assert (training.rows, padded.rows) == (3, ACT_BLOCK)
    for acting in (training, padded):
        for i, env in enumerate(envs):
            acting.begin(i, np.asarray(env.reset(seed=i)[0], np.float32))
    np.testing.assert_allclose(training.act(True), padded.act(True)[:3], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("rule, ends", [("enabled", True), ("disabled", False)])
def test_evaluation_envs_end_episodes_as_the_runs_own_envs_do(rule, ends):
    from sami_ray.algo.task_envs import make_env

    cfg = load_config(None, ["env.family=Hopper", f"env.early_termination={rule}", "env.max_episode_steps=300"])
    target = make_target_env(cfg, run_splits(cfg, ["train"])["train"])
    for env in (make_env(cfg), target):
        env.reset(seed=0, options={"task_id": 0})
        env.unwrapped.set_state(
            env.unwrapped.init_qpos + np.r_[0.0, -0.6, 0.0, 0.0, 0.0, 0.0], env.unwrapped.init_qvel
        )  # the torso down: unhealthy
        assert env.step(np.zeros(3))[2] is ends
