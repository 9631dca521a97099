"""Task families from outside the package, and the mujoco family with its features named in the config:
real MuJoCo models, real runs (the example's from a working directory outside the repository)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import TINY_MODEL

from sami_ray import cli, load_agent
from sami_ray.tasks.env import task_set_env
from sami_ray.tasks.mujoco_any import mujoco_family
from sami_ray.tasks.tasksets import parse_task_sets

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "custom_family"
SAMI_RAY = Path(sys.executable).with_name("sami-ray")
TINY = [
    "algo.total_env_steps=600",
    "algo.learning_starts=300",
    "algo.train_every=100",
    "algo.gradient_steps=2",
    *TINY_MODEL,
    "encoder.context_dim=4",
    "runtime.envs_per_worker=2",
    "eval.episodes=1",
    "log.progress=false",
]
IDP = ["env.family=mujoco", "env.id=InvertedDoublePendulum-v5", "env.max_episode_steps=60"]


def _sets(items: list[str]) -> list[str]:
    return [arg for item in items for arg in ("--set", item)]


def _command(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    # Only the package on the path: the family's module is found in the working directory.
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([str(SAMI_RAY), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def example_run(tmp_path_factory):
    """The example, copied out of the repository, trained on Ray actors and reported by its README's commands."""
    work = tmp_path_factory.mktemp("outside") / "custom_family"
    shutil.copytree(EXAMPLE, work, ignore=shutil.ignore_patterns("runs", "report", "__pycache__"))
    train = _command(["train", "--config", "config.yaml", "--json", *_sets(TINY)], work)
    assert train.returncode == 0, train.stderr[-3000:]
    report = _command(["report", "runs/mountaincar-satesac", "--out", "report", "--no-embeddings"], work)
    assert report.returncode == 0, report.stderr[-3000:]
    return work, json.loads(train.stdout)


def test_the_example_family_trains_evaluates_and_reports_from_outside_the_repository(example_run):
    work, summary = example_run
    assert summary["status"] == "completed" and summary["counters"]["env_steps"] >= 600
    (per_split,) = (work / "runs" / "mountaincar-satesac" / "eval").glob("*/per_split.json")
    splits = json.loads(per_split.read_text())
    assert set(splits) == {"train", "moderate", "extreme"}
    assert all("success_rate" in row for row in splits.values())  # the family's info["is_success"]
    assert "## MountainCarPower" in (work / "report" / "report.md").read_text()


def test_every_actor_imports_the_family_by_name(example_run):
    work, summary = example_run
    config = (work / "runs" / "mountaincar-satesac" / "config.yaml").read_text()
    assert "family: mountain_car_family:make_family" in config
    assert summary["counters"]["episodes"] >= 1 and summary["counters"]["updates"] >= 1


def test_a_tune_trial_imports_the_family_by_name(example_run):
    """A one-trial sweep of the example, run by the console script in the copied directory."""
    import yaml

    work, _ = example_run
    grid = yaml.safe_load((ROOT / "configs" / "sweeps" / "smoke.yaml").read_text())
    grid.update(grid={"algo.seed": [100]}, eval_episodes=1)
    grid["set"]["env.eval_splits"] = ["extreme"]
    (work / "grid.yaml").write_text(yaml.safe_dump(grid))
    done = _command(
        ["sweep", "--config", "config.yaml", "--grid", "grid.yaml", "--set", "log.root=sweep", "--json"], work
    )
    assert done.returncode == 0, done.stderr[-3000:]
    (row,) = json.loads(done.stdout)
    assert row["run_status"] == "completed" and row["family"] == "MountainCarPower", row
    assert Path(row["run_dir"]).name.startswith("mountaincarpower-satesac-s100-")


# ---- the mujoco family: features by name, read back from the model after reset -----------------------
# env id -> (env.features, the bodies, joints and geoms (None: all) and the actuator ids they touch, tasks);
# Reacher's actuators have no names: they go by the joints they drive
READ_BACK = {
    "InvertedDoublePendulum-v5": (
        ["tip=mass:pole2", "damping:hinge", "friction", "cripple:slide"],
        (["pole2"], ["hinge"], None, [0]),
        [{"tip": 3.0, "damping": 0.5, "friction": 2.0, "cripple": [[0]]}, {"tip": 0.5, "damping": 4.0}],
    ),
    "Reacher-v5": (
        ["mass", "damping:joint0+joint1", "friction:link0+link1", "cripple:joint0+joint1"],
        (None, ["joint0", "joint1"], ["link0", "link1"], [0, 1]),
        [{"mass": 1.5, "damping": 2.0, "friction": 0.25, "cripple": [[1]]}, {"mass": 0.5, "damping": 0.1}],
    ),
}
KIND_VALUE = ("mass", "damping", "friction", "cripple")


def _ids(model, obj, names):
    import mujoco

    count = {"BODY": model.nbody, "JOINT": model.njnt, "GEOM": model.ngeom}[obj]
    enum = getattr(mujoco.mjtObj, f"mjOBJ_{obj}")
    return list(range(count)) if names is None else [mujoco.mj_name2id(model, enum, n) for n in names]


@pytest.mark.parametrize("env_id", sorted(READ_BACK))
def test_the_named_features_are_what_the_model_holds_after_reset(env_id):
    features, (bodies, joints, geoms, actuators), tasks = READ_BACK[env_id]
    family = mujoco_family(env_id, tuple(features))
    names = list(family.features())
    sets = parse_task_sets(family.name, {"splits": {"t": {"tasks": tasks}}}, family.features())
    env = task_set_env(family, sets["t"])
    model = env.unwrapped.model
    fields = ("body_mass", "dof_damping", "geom_friction", "actuator_gainprm")
    pristine = {f: getattr(model, f).copy() for f in fields}
    body_ids, geom_ids = _ids(model, "BODY", bodies), _ids(model, "GEOM", geoms)
    dof_ids = [int(model.jnt_dofadr[j]) for j in _ids(model, "JOINT", joints)]
    act_ids = actuators
    for episode, task in enumerate(tasks * 2):  # again after the other task: values never compound
        env.reset(seed=episode, options={"task_id": episode % len(tasks)})
        value = dict(zip(KIND_VALUE, (task.get(n, f.default) for n, f in family.features().items())))
        value["cripple"] = task.get(names[3], [()])[0]
        mass, damping, friction, gain = (pristine[f].copy() for f in fields)
        mass[body_ids] *= value["mass"]
        damping[dof_ids] *= value["damping"]
        friction[geom_ids, 0] *= value["friction"]
        gain[[act_ids[i] for i in value["cripple"]], 0] = 0.0
        np.testing.assert_allclose(model.body_mass, mass)
        np.testing.assert_allclose(model.dof_damping, damping)
        np.testing.assert_allclose(model.geom_friction, friction)
        np.testing.assert_allclose(model.actuator_gainprm, gain)
        assert (model.body_mass != pristine["body_mass"]).any()
    env.close()


def test_a_mujoco_env_the_package_does_not_wrap_trains_evaluates_and_reports(tmp_path, monkeypatch):
    """``env: {family: mujoco, id: ..., features: [...]}`` and nothing else written: the default splits."""
    monkeypatch.chdir(tmp_path)
    features = "env.features=[mass:pole+pole2, damping, cripple:slide]"
    args = ["--set", "runtime.backend=inprocess", "--set", "log.name=idp", "--set", "env.eval_splits=[train,extreme]"]
    assert cli.main(["train", *_sets(IDP + TINY + [features]), *args]) == 0
    run = tmp_path / "runs" / "idp"
    tasks = (run / "tasks.yaml").read_text()
    assert "family: mujoco" in tasks and "pole" not in tasks  # the default grid over the scale features
    (per_split,) = (run / "eval").glob("*/per_split.json")
    assert json.loads(per_split.read_text())["extreme"]["tasks"] == 4  # 2 values x 2 scale features
    assert cli.main(["report", str(run), "--out", str(tmp_path / "report"), "--no-embeddings"]) == 0
    assert "## mujoco-InvertedDoublePendulum-v5" in (tmp_path / "report" / "report.md").read_text()
    agent = load_agent(run)  # the trained agent outside the runtime, on the env gymnasium makes for it
    env = agent.make_env("extreme")
    obs, info = env.reset(seed=0)
    agent.reset()
    for _ in range(3):
        obs, _, _, _, info = env.step(agent.act(obs))
    assert agent.env_id == "sami/mujoco-InvertedDoublePendulum-v5-v0" and agent.feature_names == (
        "mass",
        "damping",
        "cripple",
    )
    assert info["features"]["cripple"] == () and info["task_id"] in range(4)
    env.close()


BAD = {
    "a body the model lacks": (
        IDP + ["env.features=[mass:pole+pole3]"],
        "has no body 'pole3': its bodies are world, cart, pole, pole2",
    ),
    "an actuator the model lacks": (IDP + ["env.features=[cripple:hinge]"], "its actuators are slide"),
    "a kind that does not exist": (IDP + ["env.features=[gravity]"], "kind one of mass, damping, friction, cripple"),
    "a feature named twice": (IDP + ["env.features=[mass:pole, mass:pole2]"], "feature 'mass' is named twice"),
    "env.id without mujoco": (["env.family=Pendulum", "env.id=Hopper-v5"], "env.id is for env.family=mujoco"),
    "an unknown id": (["env.family=mujoco", "env.id=NoSuchEnv-v9"], "env.id='NoSuchEnv-v9'"),
    "a module that does not import": (
        ["env.family=no_such_module:make"],
        "env.family=no_such_module:make: cannot import",
    ),
    "a factory that is missing": (["env.family=json:no_factory"], "module json has no attribute 'no_factory'"),
    "a factory that returns no family": (
        ["env.family=user_families:nothing"],
        "env.family=user_families:nothing: the factory returned NoneType, not a sami_ray.tasks.TaskFamily",
    ),
    "a factory that fails": (["env.family=user_families:broken"], "the factory raised RuntimeError: no simulator"),
    "a module that fails to import": (
        ["env.family=user_broken:make"],
        "cannot import 'user_broken' (ZeroDivisionError",
    ),
    "a name no entry point has": (["env.family=NoSuchFamily"], "env.family='NoSuchFamily' is not allowed"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_family_or_feature_is_one_line_exit_2_writing_nothing(case, tmp_path, monkeypatch, capsys):
    # modules in the working directory, found there as the console script finds them
    (tmp_path / "user_families.py").write_text(
        "def nothing():\n    return None\n\n\ndef broken():\n    raise RuntimeError('no simulator')\n"
    )
    (tmp_path / "user_broken.py").write_text("1 / 0\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    before = sorted(p for p in tmp_path.iterdir() if p.name != "__pycache__")
    overrides, message = BAD[case]
    assert cli.main(["train", "--dry-run", *_sets(overrides)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "env." in lines[0], lines
    assert sorted(p for p in tmp_path.iterdir() if p.name != "__pycache__") == before


def test_an_installed_package_names_its_family_by_entry_point(tmp_path):
    """A distribution's real metadata (what ``pip install`` of the example writes) declares the entry point."""
    site = tmp_path / "site"
    shutil.copytree(EXAMPLE, site, ignore=shutil.ignore_patterns("runs", "report", "__pycache__"))
    info = site / "mountain_car_family-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mountain-car-family\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[sami_ray.families]\nMountainCarPower = mountain_car_family:make_family\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{site}"}
    args = ["train", "--dry-run", "--set", "env.family=MountainCarPower", "--set", "env.eval_splits=[extreme]"]
    done = subprocess.run([str(SAMI_RAY), *args], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "family: MountainCarPower" in done.stdout
    assert list(elsewhere.iterdir()) == []


def _family(kind, monkeypatch):
    from sami_ray.tasks.families import get_family

    if kind == "mujoco":
        return mujoco_family("Reacher-v5", ("mass:body0+body1", "damping", "friction:link0", "cripple:joint1"))
    monkeypatch.syspath_prepend(str(EXAMPLE))
    return get_family("mountain_car_family:make_family")


@pytest.mark.parametrize("kind", ["mujoco", "example"])
def test_gymnasiums_env_checker_passes_on_the_task_env(kind, monkeypatch):
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from sami_ray.tasks.families import family_task_document

    family = _family(kind, monkeypatch)
    sets = parse_task_sets(family.name, family_task_document(family), family.features())
    # made through gymnasium, as the package's own families are checked (the checker reads the spec)
    name = f"custom/{kind}-v0"
    if name not in gym.registry:
        gym.register(name, entry_point=lambda: task_set_env(family, sets["extreme"]), disable_env_checker=True)
    env = gym.make(name)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and set(info["features"]) == set(family.features())
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs, again)
    env.close()
