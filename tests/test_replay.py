import numpy as np
import pytest
from helpers import make_replay, make_traj


def test_mean_step_reward_is_the_mean_of_exactly_the_episode_rewards():
    replay = make_replay(max_len=20)
    short = make_traj(0, [1.0, 2.0, 3.0])
    slot = replay.add(make_traj(0, np.full(20, 100.0)))  # fill the ring slot with a long episode first
    for _ in range(replay.storage.capacity - 1):
        replay.add(make_traj(0, [0.0]))
    slot2 = replay.add(short)  # overwrites the long one in the same slot
    assert slot2 == slot
    assert replay.storage.mean_step_reward[slot] == pytest.approx(2.0)
    assert replay.storage.length[slot] == 3
    assert short.mean_step_reward == pytest.approx(2.0)


def test_one_sampler_splits_a_single_task_by_return():
    replay = make_replay(sampler="one", k=6)
    for i, r in enumerate([5.0, -1.0, 3.0, 0.5, 9.0, -4.0]):
        replay.add(make_traj(1, [r] * 5, seed=i))
    replay.add(make_traj(2, [100.0] * 5))  # a single trajectory: its task cannot serve the sampler
    for _ in range(20):
        cb = replay.sample_contrast()
        pos, neg = cb.positives.returns, cb.negatives.returns
        assert len(pos) == 3 and len(neg) == 3
        assert set(cb.positives.task_ids.tolist()) == {1} and set(cb.negatives.task_ids.tolist()) == {1}
        assert pos.min() >= neg.max()


def test_one_sampler_waits_until_a_task_has_two_trajectories():
    replay = make_replay(sampler="one")
    replay.add(make_traj(0, [1.0] * 5))
    replay.add(make_traj(1, [1.0] * 5))
    assert replay.sample_contrast() is None
    replay.add(make_traj(1, [2.0] * 5))
    assert replay.sample_contrast() is not None


def test_window_batch_aligns_observations_actions_and_encoder_inputs():
    replay = make_replay(max_len=20, window=4, burn_in=4, stride=4)
    replay.add(make_traj(0, np.arange(10, dtype=np.float32), terminated=True))
    b = replay.sample_rl()
    for i in range(len(b.offset)):
        start = int(b.obs[i, 0, 0])  # obs[t] == t by construction
        assert start % 4 == 0
        t = start + np.arange(4)
        valid = t < 10
        np.testing.assert_array_equal(b.mask[i], valid)
        np.testing.assert_allclose(b.rewards[i][valid], t[valid])
        np.testing.assert_allclose(b.actions[i, :, 0][valid], t[valid] + 0.5)
        np.testing.assert_array_equal(b.terminated[i] > 0, t == 9)
        # encoder inputs: (a_{t-1}, s_t), a_{-1} = 0, starting burn-in steps before the window
        seq_start = start - int(b.offset[i])
        assert seq_start == max(start - 4, 0)
        p = seq_start + np.arange(b.inputs.shape[1])
        inside = p <= 10
        np.testing.assert_allclose(b.inputs[i, inside, 2], p[inside])  # s_t
        prev = np.where((p - 1 >= 0) & (p - 1 < 10), p - 1 + 0.5, 0.0)
        np.testing.assert_allclose(b.inputs[i, :, 0], prev)  # a_{t-1}
        np.testing.assert_allclose(b.init_h[0, i], replay.storage.states[0, seq_start // 4, 0])


def test_full_batch_covers_whole_episodes_and_masks_padding():
    replay = make_replay(max_len=20, batch_mode="full")
    replay.add(make_traj(0, [1.0] * 7))
    replay.add(make_traj(1, [1.0] * 12))
    b = replay.sample_rl()
    assert b.actions.shape[1] == 12
    assert set(b.mask.sum(1).tolist()) <= {7, 12}


def test_replay_copies_incoming_arrays():
    replay = make_replay()
    traj = make_traj(0, [1.0, 2.0])
    slot = replay.add(traj)
    traj.obs[:] = -99.0
    assert replay.storage.obs[slot, 0, 0] == 0.0


def test_capacity_is_bounded_in_bytes_too():
    from dataclasses import replace

    from sami_ray.replay.buffer import TrajectoryReplay, effective_capacity

    replay = make_replay(max_len=1000, capacity=100)
    cfg, env = replay.cfg, replay.env
    per_traj_bytes = 4 * (1001 * 3 + 1000 * 3 + (1000 // 4 + 1) * 2 * 4)  # obs, actions+rewards, states

    def with_bytes(n):  # below the config's 1 MiB floor: built around the validator, for this unit test
        return replace(cfg, replay=replace(cfg.replay, capacity_bytes=n))

    small = with_bytes(per_traj_bytes * 3 * 10)  # room for 10 per task, 3 tasks
    assert effective_capacity(small, env) == 10
    assert TrajectoryReplay(small, env).storage.capacity == 10
    with pytest.raises(ValueError, match="replay.capacity_bytes"):
        effective_capacity(with_bytes(per_traj_bytes), env)
