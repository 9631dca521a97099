"""Every split of every family loads from its YAML and holds the spec's values (written out here
independently of the YAML files), and bad input fails with a one-line TaskError naming what is allowed."""

from __future__ import annotations

import itertools

import gymnasium as gym
import pytest

import sami_ray.tasks as T
from sami_ray.tasks import TaskError, get_family, load_task_sets, make_task_env
from sami_ray.tasks.registry import env_id


def grid(**lists):
    names = list(lists)
    return {tuple(sorted(zip(names, combo))) for combo in itertools.product(*lists.values())}


def full(tasks: set, **defaults) -> set:
    out = set()
    for t in tasks:
        d = dict(defaults)
        d.update(dict(t))
        out.add(tuple(sorted(d.items())))
    return out


HC_TRAIN = [0.75, 0.85, 1.0, 1.15, 1.25]
HC_MOD = [0.4, 0.5, 1.5, 1.6]
HC_EXT = [0.2, 0.3, 1.7, 1.8]
HC_LIKE = {
    "train": grid(mass=HC_TRAIN, damping=HC_TRAIN),
    "moderate": grid(mass=HC_MOD, damping=HC_MOD),
    "extreme": grid(mass=HC_EXT, damping=HC_EXT),
}
C = {"mass": 1.0, "damping": 1.0}  # defaults of the crippled families' scale features

EXPECTED = {
    "HalfCheetah": HC_LIKE,
    "Walker": HC_LIKE,
    "HumanoidStandup": HC_LIKE,
    "SlimHumanoid": {
        "train": grid(mass=[0.8, 0.9, 1.0, 1.15, 1.25], damping=[0.8, 0.9, 1.0, 1.15, 1.25]),
        "moderate": grid(mass=[0.6, 0.7, 1.5, 1.6], damping=[0.6, 0.7, 1.5, 1.6]),
        "extreme": grid(mass=[0.4, 0.5, 1.7, 1.8], damping=[0.4, 0.5, 1.7, 1.8]),
    },
    "Hopper": {
        "train": grid(mass=[0.5, 0.75, 1.0, 1.25, 1.5], damping=[0.5, 0.75, 1.0, 1.25, 1.5]),
        "moderate": grid(mass=[0.25, 0.375, 1.75, 2.0], damping=[0.25, 0.375, 1.75, 2.0]),
        "extreme": grid(mass=[0.25, 1.75], damping=[0.25, 1.75]) | grid(mass=[4.0], damping=[0.25, 1.75]),
    },
    "Ant": {
        "train": grid(mass=HC_TRAIN, damping=HC_TRAIN),
        "moderate": full(grid(mass=HC_MOD), damping=1.0),
        "extreme": full(grid(mass=[0.2, 0.3, 0.4, 0.5, 0.6]), damping=1.0),
    },
    "CrippledHalfCheetah": {
        "train": full(grid(cripple=[(3,), (4,), (5,)], mass=HC_TRAIN), damping=1.0),
        "moderate": full(grid(cripple=[(0,), (1,), (2,)]), **C),
        "extreme": full(grid(cripple=[(b, f) for b in (0, 1, 2) for f in (3, 4, 5)]), **C),
    },
    "CrippledAnt": {
        "train": full(grid(cripple=[(0,), (1,), (2,)]), **C),
        "moderate": full(grid(cripple=[(3,)]), **C),
        "extreme": full(grid(cripple=list(itertools.combinations(range(4), 2))), **C),
    },
    "CrippledHopper": {"train": full(grid(cripple=[()]), **C), "extreme": full(grid(cripple=[(0,), (1,), (2,)]), **C)},
    "CrippledWalker": {
        "train": full(grid(cripple=[(0,), (1,), (2,)]), **C),
        "moderate": full(grid(cripple=[(3,), (4,), (5,)]), **C),
        "extreme": full(grid(cripple=[(3, 4, 5)]), **C),
    },
    "Fetch": {
        "train": grid(friction=[0.1], mass=[1.0, 5.0, 10.0]) | grid(friction=[1.0, 5.0, 10.0], mass=[1.0]),
        "moderate": grid(friction=[1.0, 5.0, 10.0], mass=[5.0, 10.0]),
        "extreme": grid(friction=[0.1, 1.0, 5.0, 10.0, 30.0], mass=[30.0])
        | grid(friction=[30.0], mass=[1.0, 5.0, 10.0, 30.0]),
    },
}
OPTIONAL = {"PandaPushOrPick": "Fetch"}  # registered only with its extra; the paper's task sets, as Fetch
EXPECTED.update({f: EXPECTED[like] for f, like in OPTIONAL.items() if f in T.FAMILIES})
EPISODE_STEPS = {
    "HalfCheetah": 1000,
    "SlimHumanoid": 1000,
    "CrippledHalfCheetah": 1000,
    "CrippledHopper": 1000,
    "Ant": 2000,
    "Hopper": 2000,
    "Walker": 2000,
    "HumanoidStandup": 2000,
    "CrippledAnt": 2000,
    "CrippledWalker": 2000,
    "Fetch": 50,
    "PandaPushOrPick": 50,
}
BASE = {
    "HalfCheetah": "HalfCheetah-v5",
    "Ant": "Ant-v5",
    "Hopper": "Hopper-v5",
    "Walker": "Walker2d-v5",
    "SlimHumanoid": "Humanoid-v5",
    "HumanoidStandup": "HumanoidStandup-v5",
    "CrippledHalfCheetah": "HalfCheetah-v5",
    "CrippledAnt": "Ant-v5",
    "CrippledHopper": "Hopper-v5",
    "CrippledWalker": "Walker2d-v5",
    "Fetch": "FetchPickAndPlace-v4",
    "PandaPushOrPick": "PandaPickAndPlace-v3",
}


def as_set(task_set) -> set:
    out = set()
    for task in task_set.tasks:
        assert all(len(v) == 1 for v in task.values.values()), "spec tasks are single grid cells"
        out.add(tuple(sorted((k, v[0]) for k, v in task.values.items())))
    assert len(out) == len(task_set.tasks), "duplicate tasks"
    return out


@pytest.mark.parametrize("family", sorted(EXPECTED))
def test_splits_match_spec(family):
    fam = get_family(family)
    sets = load_task_sets(family, fam.features())
    assert set(sets) == set(EXPECTED[family])
    for split, expected in EXPECTED[family].items():
        assert as_set(sets[split]) == expected, f"{family}/{split}"
    assert fam.max_episode_steps == EPISODE_STEPS[family]
    assert fam.base_env_id == BASE[family]


def test_every_family_registered_and_tested():
    assert set(T.FAMILIES) == set(EXPECTED) | {"Pendulum"}
    for name in T.FAMILIES:
        assert env_id(name) in gym.registry


@pytest.mark.parametrize("family,split", [(f, s) for f in sorted(EXPECTED) for s in EXPECTED[f]])
def test_every_split_builds(family, split):
    env = gym.make(env_id(family), split=split)
    try:
        assert env.spec is not None
        assert env.get_wrapper_attr("num_tasks") == len(EXPECTED[family][split])
        assert env.get_wrapper_attr("_max_episode_steps") == EPISODE_STEPS[family]
        _, info = env.reset(seed=0)
        assert {"task_id", "split", "features"} <= set(info) and info["split"] == split
        assert tuple(sorted(info["features"].items())) in EXPECTED[family][split]
    finally:
        env.close()


def test_slim_humanoid_observation_is_slim():
    env = make_task_env("SlimHumanoid")
    assert env.observation_space.shape == (45,)


def test_fetch_is_flat_box():
    env = make_task_env("Fetch")
    assert isinstance(env.observation_space, gym.spaces.Box) and env.observation_space.shape == (31,)


# ---- bad input ---------------------------------------------------------------------------------------
def one_line(err: pytest.ExceptionInfo) -> str:
    msg = str(err.value)
    assert "\n" not in msg and msg
    return msg


def write(tmp_path, text: str):
    p = tmp_path / "t.yaml"
    p.write_text(text)
    return str(p)


def test_unknown_family():
    with pytest.raises(TaskError) as e:
        make_task_env("Cheetah")
    msg = one_line(e)
    assert "'Cheetah'" in msg and "HalfCheetah" in msg and "CrippledAnt" in msg and "Fetch" in msg


def test_unknown_split():
    with pytest.raises(TaskError) as e:
        make_task_env("CrippledHopper", "moderate")
    msg = one_line(e)
    assert "'moderate'" in msg and "train" in msg and "extreme" in msg


def test_unknown_feature(tmp_path):
    f = write(tmp_path, "family: Ant\nsplits:\n  s:\n    grid: {mass: [1.0], frition: [1.0]}\n")
    with pytest.raises(TaskError) as e:
        make_task_env("Ant", "s", task_file=f)
    msg = one_line(e)
    assert "'frition'" in msg and "mass" in msg and "damping" in msg


@pytest.mark.parametrize(
    "family,body",
    [
        ("HalfCheetah", "{mass: [0.0]}"),
        ("HalfCheetah", "{mass: [-1.0]}"),
        ("Ant", "{mass: [0]}"),
        ("Fetch", "{mass: [0.0]}"),
        ("Fetch", "{friction: [-0.5]}"),
        ("Hopper", "{damping: [-0.1]}"),
        ("HalfCheetah", "{mass: [.nan]}"),
        ("HalfCheetah", "{mass: [heavy]}"),
    ],
)
def test_value_out_of_range(tmp_path, family, body):
    f = write(tmp_path, f"family: {family}\nsplits:\n  s:\n    grid: {body}\n")
    with pytest.raises(TaskError) as e:
        make_task_env(family, "s", task_file=f)
    msg = one_line(e)
    assert body.split(":")[0].strip("{") in msg


@pytest.mark.parametrize(
    "family,value,allowed",
    [
        ("CrippledHalfCheetah", "[[6]]", "0..5"),
        ("CrippledHalfCheetah", "[[-1]]", "0..5"),
        ("CrippledHopper", "[[3]]", "0..2"),
        ("CrippledWalker", "[[0, 9]]", "0..5"),
        ("CrippledAnt", "[[4]]", "leg indices 0..3"),
        ("CrippledAnt", "[[1.5]]", "leg indices 0..3"),
        ("CrippledAnt", "[3]", "leg indices 0..3"),
        ("CrippledWalker", "[[1, 1]]", "repeated"),
    ],
)
def test_bad_joint_index(tmp_path, family, value, allowed):
    f = write(tmp_path, f"family: {family}\nsplits:\n  s:\n    grid: {{cripple: {value}}}\n")
    with pytest.raises(TaskError) as e:
        make_task_env(family, "s", task_file=f)
    msg = one_line(e)
    assert "cripple" in msg and allowed in msg


@pytest.mark.parametrize(
    "text",
    [
        "family: Ant\nsplits: [1, 2\n",  # not YAML
        "family: Ant\n",  # no splits
        "family: Ant\nsplits:\n  s: {grid: {mass: [1.0]}, tasks: []}\n",  # both forms
        "family: Ant\nsplits:\n  s: {grid: {mass: []}}\n",  # empty list
        "family: Ant\nsplits:\n  s: {tasks: [1, 2]}\n",  # tasks not mappings
        "family: Hopper\nsplits:\n  s: {grid: {mass: [1.0]}}\n",  # wrong family
    ],
)
def test_malformed_yaml(tmp_path, text):
    with pytest.raises(TaskError) as e:
        make_task_env("Ant", "s", task_file=write(tmp_path, text))
    one_line(e)


def test_missing_task_file(tmp_path):
    with pytest.raises(TaskError) as e:
        make_task_env("Ant", task_file=str(tmp_path / "nope.yaml"))
    assert "nope.yaml" in one_line(e)


def test_task_id_out_of_range():
    env = make_task_env("CrippledWalker", "extreme")
    with pytest.raises(TaskError) as e:
        env.reset(options={"task_id": 1})
    assert "0..0" in one_line(e)


def test_cripple_checked_against_env_action_dim():
    """A crippling feature declared for 6 actuators refuses an env with 3 (one line, naming both)."""
    from sami_ray.tasks.env import TaskEnv

    fam = get_family("CrippledHalfCheetah")
    sets = load_task_sets(fam.name, fam.features())
    with pytest.raises(TaskError) as e:
        TaskEnv(get_family("Hopper").make_base(), fam, sets["extreme"])
    msg = one_line(e)
    assert "6" in msg and "3" in msg
