"""Contexts drawn from distributions, sample splits and CARL context sets: on Pendulum's real features
and real environments."""

import numpy as np
import pytest
import yaml

from sami_ray.replay.samplers import sample_sance
from sami_ray.replay.storage import TrajectoryStorage
from sami_ray.tasks import TaskError, get_family
from sami_ray.tasks.env import task_set_env
from sami_ray.tasks.tasksets import DrawnTask, fix_samples, parse_task_sets, split_sizes
from sami_ray.types import Trajectory

FEATURES = get_family("Pendulum").features()
DRAWN = {
    "family": "Pendulum",
    "splits": {
        "train": {"draw": {"mass": {"uniform": [0.5, 2.0]}, "length": {"log_uniform": [0.5, 2.0]}}, "bins": 2},
        "normal": {"draw": {"mass": {"normal": [1.0, 0.5]}, "length": [0.8, 1.2]}, "bins": 3},
        "wide": {"draw": {"mass": {"normal": [1.0, 3.0, 0.5, 2.0]}}, "bins": 1},
        "held_out": {
            "sample": 6,
            "seed": 11,
            "draw": {"mass": {"uniform": [2.0, 3.0]}, "length": {"choice": [0.5, 1.5]}},
        },
    },
}


def _sets():
    return parse_task_sets("Pendulum", DRAWN, FEATURES)


def _draws(task, n=400, seed=0):
    rng = np.random.default_rng(seed)
    return [task.sample(rng) for _ in range(n)]


def test_each_bin_draws_inside_its_bounds_and_the_bins_together_follow_the_distribution():
    sets = _sets()
    assert [len(sets[s]) for s in ("train", "normal", "wide", "held_out")] == [4, 6, 1, 6]
    everything = []
    for task in sets["train"].tasks:
        assert isinstance(task, DrawnTask)
        draws = _draws(task)
        for name in ("mass", "length"):
            lo, hi = task.values[name]
            assert all(lo <= d[name] <= hi for d in draws), (name, lo, hi)
        everything += draws
    mass = np.array([d["mass"] for d in everything])
    length = np.array([d["length"] for d in everything])
    assert abs(mass.mean() - 1.25) < 0.05 and mass.min() >= 0.5 and mass.max() <= 2.0  # uniform
    assert abs(np.log(length).mean()) < 0.05  # log-uniform on [0.5, 2]: log symmetric about 0
    # the truncated normal stays in the feature's range (mass > 0) and its stated bounds
    normal = np.array([d["mass"] for t in sets["normal"].tasks for d in _draws(t, 200)])
    assert normal.min() > 0.0 and abs(np.median(normal) - 1.0) < 0.1
    wide = np.array([d["mass"] for d in _draws(sets["wide"].tasks[0], 500)])
    assert wide.min() >= 0.5 and wide.max() <= 2.0
    assert {d["length"] for t in sets["normal"].tasks for d in _draws(t, 20)} <= {0.8, 1.2}


def test_a_reset_seed_replays_its_context():
    env = task_set_env(get_family("Pendulum"), _sets()["train"])
    first = [env.reset(seed=s)[1]["features"] for s in (5, 6, 5)]
    assert first[0] == first[2] and first[0] != first[1]
    _, info = env.reset(seed=5)
    assert np.allclose(info["context"], (first[0]["mass"], first[0]["length"]))


def test_a_sample_split_is_a_fixed_set_drawn_once_and_saved():
    fixed = fix_samples(DRAWN, FEATURES)
    assert fixed["drawn"]["held_out"] == DRAWN["splits"]["held_out"]
    saved = yaml.safe_load(yaml.safe_dump(fixed))
    again = parse_task_sets("Pendulum", saved, FEATURES)["held_out"]
    tasks = _sets()["held_out"].tasks
    assert [t.values for t in again.tasks] == [t.values for t in tasks]
    assert all(2.0 <= t.values["mass"][0] <= 3.0 and t.values["length"][0] in (0.5, 1.5) for t in tasks)
    other_seed = {**DRAWN["splits"]["held_out"], "seed": 12}
    redrawn = parse_task_sets("Pendulum", {"splits": {"h": other_seed}}, FEATURES)["h"]
    assert [t.values for t in redrawn.tasks] != [t.values for t in tasks]


def test_split_sizes_count_drawn_splits_without_the_features(tmp_path, monkeypatch):
    (tmp_path / "pendulum.yaml").write_text(yaml.safe_dump(DRAWN))
    monkeypatch.setenv("SAMI_TASKS_DIR", str(tmp_path))
    assert split_sizes("Pendulum") == {name: len(ts) for name, ts in _sets().items()}


def test_sance_positives_and_negatives_come_from_one_bin():
    """Real episodes of a drawn split, stored by task (bin) as the replay stores them: every SaNCE draw's
    trajectories carry contexts of one bin."""
    task_set = _sets()["train"]
    env = task_set_env(get_family("Pendulum"), task_set, max_episode_steps=5)
    storage = TrajectoryStorage(len(task_set), 8, 5, 3, 1, 0, 4)
    rng = np.random.default_rng(0)
    for episode in range(40):
        obs, info = env.reset(seed=episode)
        observations, rewards = [obs], []
        for _ in range(5):
            obs, reward, *_ = env.step(rng.uniform(-2, 2, 1).astype(np.float32))
            observations.append(obs)
            rewards.append(reward)
        actions = np.zeros((5, 1), np.float32)
        traj = Trajectory(
            np.stack(observations),
            actions,
            np.asarray(rewards, np.float32),
            False,
            info["task_id"],
            0,
            np.zeros((0, 2, 0), np.float32),
            context=info["context"],
        )
        storage.add(traj)
    for _ in range(50):
        positives, negatives = sample_sance(storage, rng, 4, 2)
        slots = np.concatenate([positives, negatives])
        (task,) = {int(storage.task[s]) for s in slots}
        bounds = task_set.tasks[task].values
        for s in slots:
            mass, length = storage.get(s).context
            assert (
                bounds["mass"][0] <= mass <= bounds["mass"][1] and bounds["length"][0] <= length <= bounds["length"][1]
            )


CARL = {0: {"mass": 1.0, "length": 1.0}, 1: {"mass": 2.5, "length": 0.8}, 2: {"mass": 0.4, "length": 1.6}}


def test_a_carl_context_set_is_a_task_file(tmp_path):
    """CARL's ``{id: {feature: value}}``, pasted as it is: one fixed split, train, a task per context."""
    sets = parse_task_sets("Pendulum", yaml.safe_load(yaml.safe_dump(CARL)), FEATURES)
    assert list(sets) == ["train"]
    assert [t.values for t in sets["train"].tasks] == [{n: (v,) for n, v in c.items()} for c in CARL.values()]
    inside = parse_task_sets("Pendulum", {"splits": {"extreme": {"contexts": CARL}}}, FEATURES)["extreme"]
    assert len(inside) == 3
    with pytest.raises(TaskError, match="unknown feature 'gravity'; allowed features are mass, length"):
        parse_task_sets("Pendulum", {0: {"gravity": 9.8}}, FEATURES)


BAD = {
    "an unknown kind": ({"draw": {"mass": {"beta": [1, 2]}}}, "expected one of uniform, log_uniform, normal, choice"),
    "bounds out of the range": ({"draw": {"mass": {"uniform": [0.0, 2.0]}}}, "feature mass=0.0"),
    "reversed bounds": ({"draw": {"mass": {"uniform": [2.0, 1.0]}}}, "needs low < high"),
    "a log-uniform at 0": ({"draw": {"mass": {"log_uniform": [0.0, 1.0]}}}, "feature mass=0.0"),
    "a normal without spread": ({"draw": {"mass": {"normal": [1.0, 0.0]}}}, "needs std > 0"),
    "too many bins": ({"draw": {"mass": {"uniform": [1, 2]}}, "bins": 1000}, "bins=1000"),
    "a sample without a seed": ({"sample": 3, "draw": {"mass": {"uniform": [1, 2]}}}, "seed=None"),
    "an unknown feature": ({"draw": {"gravity": {"uniform": [1, 2]}}}, "unknown feature 'gravity'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_distribution_is_a_one_line_error_naming_the_split(case):
    spec, message = BAD[case]
    with pytest.raises(TaskError) as err:
        parse_task_sets("Pendulum", {"splits": {"train": spec}}, FEATURES)
    assert message in str(err.value) and "split train" in str(err.value) and "\n" not in str(err.value)
