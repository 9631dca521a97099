"""Presets (sami_ray.presets): computed from the task families, each resolves to the config its former
generated file gave, and every shipped config still resolves to what it did before.

``data/suite_presets.json`` was recorded from the generated files (``configs/suite/*.yaml``, by stem)
and the shipped configs before the presets replaced them: each run config's resolved fields, and per
sweep or search file the SHA-256 of every trial's resolved config (canonical JSON), sorted."""

import hashlib
import json
from pathlib import Path

import pytest
import yaml
from helpers import exit_and_stderr

from sami_ray.config import METHODS, ConfigError, load_config, preset_values, read_yaml, to_dict
from sami_ray.presets import preset_names
from sami_ray.tasks.families import missing_extra

ROOT = Path(__file__).resolve().parents[1]
RECORDED = json.loads((Path(__file__).parent / "data" / "suite_presets.json").read_text())
# fields added to the config after the record, with the value that keeps what the recorded configs did
ADDED_SINCE = {("runtime", "max_policy_lag"): 0}


def as_recorded(config) -> dict:  # a Config, or one as a dict
    """The resolved config as the record has it: each field added since must hold its old-behaviour
    value (so that a preset or a shipped file still runs what it ran), and is then left out."""
    fields = config if isinstance(config, dict) else to_dict(config)
    for (section, name), value in ADDED_SINCE.items():
        assert fields[section].pop(name) == value, f"{section}.{name}"
    return fields


def _family_missing(name: str) -> str | None:
    return missing_extra(preset_values(name)["env"]["family"])


def test_the_presets_are_the_former_files_one_for_one():
    assert len(RECORDED["presets"]) == 192
    assert sorted(preset_names(METHODS)) == sorted(RECORDED["presets"])


@pytest.mark.parametrize("name", sorted(RECORDED["presets"]))
def test_every_preset_resolves_to_the_config_its_former_file_gave(name):
    if _family_missing(name):
        pytest.skip(_family_missing(name))
    assert as_recorded(load_config(preset=name)) == RECORDED["presets"][name]


@pytest.mark.parametrize("rel", sorted(RECORDED["configs"]))
def test_every_run_config_resolves_as_before(rel):
    assert as_recorded(load_config(ROOT / rel)) == RECORDED["configs"][rel]


def _trial_configs(path: Path) -> list:
    from sami_ray.runtime.experiment import (
        check_all,
        grid_combinations,
        read_search_file,
        read_sweep_file,
        search_combinations,
    )
    from sami_ray.runtime.sweep import load_bases

    search = "space" in yaml.safe_load(path.read_text())
    exp = read_search_file(path) if search else read_sweep_file(path)
    return check_all(load_bases(None, [], exp, None), exp, (search_combinations if search else grid_combinations)(exp))


@pytest.mark.parametrize("rel", sorted(RECORDED["experiments"]))
def test_every_sweep_and_search_runs_the_trials_it_ran_before(rel, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    digests = sorted(
        hashlib.sha256(json.dumps(as_recorded(c), sort_keys=True).encode()).hexdigest()
        for c in _trial_configs(ROOT / rel)
    )
    assert digests == RECORDED["experiments"][rel]


def test_every_yaml_config_is_recorded_and_none_names_a_generated_file():
    shipped = {str(p.relative_to(ROOT)) for p in (ROOT / "configs").rglob("*.yaml") if p.parent.name != "tasks"}
    assert shipped == set(RECORDED["configs"]) | set(RECORDED["experiments"])
    for rel in shipped:
        assert "suite/" not in (ROOT / rel).read_text(), rel


def test_the_kept_reproduction_runs_are_still_trials_of_their_sweeps(monkeypatch):
    """A later sitting copies a kept run in (``sami-ray sweep --reuse``) where its config is a trial's in
    every section but log and runtime: each committed run must still be one."""
    from sami_ray.runtime.trial import _what_runs

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    kept = sorted((ROOT / "results" / "reproduction").glob("*/*/runs/*/config.yaml"))
    assert len(kept) >= 60
    for budget in sorted({p.parents[2] for p in kept}):
        trials = [
            _what_runs(c)
            for c in _trial_configs(ROOT / "configs" / "reproduction" / f"{budget.parent.name}-{budget.name}.yaml")
        ]
        for config_file in sorted(budget.glob("runs/*/config.yaml")):
            assert _what_runs(load_config(config_file)) in trials, config_file


def test_a_preset_follows_its_family_task_file(tmp_path, monkeypatch):
    """Computed, not generated: the schedule counts the training tasks the task file has now."""
    doc = yaml.safe_load((ROOT / "configs" / "tasks" / "hopper.yaml").read_text())
    doc["splits"] = {"train": {"tasks": [{"mass": 1.0}, {"mass": 1.5}]}, "far": {"tasks": [{"mass": 3.0}]}}
    (tmp_path / "hopper.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    monkeypatch.setenv("SAMI_TASKS_DIR", str(tmp_path))
    cfg = load_config(preset="hopper-tesac")
    assert (cfg.algo.total_env_steps, cfg.algo.learning_starts, cfg.algo.train_every) == (1_000_000, 4000, 256)
    assert cfg.env.eval_splits == ("train", "far") and cfg.algo.method == "tesac"


def test_a_file_builds_on_its_preset_and_the_command_line_on_both(tmp_path):
    (tmp_path / "run.yaml").write_text("preset: ant-cpu\nalgo: {method: ccm, seed: 4}\n")
    cfg = load_config(tmp_path / "run.yaml", ["algo.seed=9"])
    assert (cfg.env.family, cfg.algo.method, cfg.algo.seed) == ("Ant", "ccm", 9)
    assert cfg.sac.hidden == (256, 256) and cfg.encoder.key_projection  # the preset's, kept
    # --preset stands for the file's own key
    other = load_config(tmp_path / "run.yaml", preset="walker")
    assert (other.env.family, other.algo.method, other.sac.hidden) == ("Walker", "ccm", (512, 512, 512))
    (tmp_path / "both.yaml").write_text("base: run.yaml\npreset: ant\n")
    with pytest.raises(ConfigError, match="base and preset both"):
        read_yaml(tmp_path / "both.yaml")


@pytest.mark.parametrize(
    "args",
    [
        ["--preset", "halfcheetah-sac-gpu"],
        ["--preset", "HalfCheetah"],
        ["--preset", "pendulum"],
        ["--config", "bad.yaml"],
    ],
)
def test_a_bad_preset_is_one_line_exit_2_naming_preset_and_the_allowed_names(args, tmp_path, capsys):
    (tmp_path / "bad.yaml").write_text("preset: [ant]\n")
    args = [str(tmp_path / a) if a == "bad.yaml" else a for a in args]
    code, err = exit_and_stderr(
        ["train", *args, "--set", f"log.root={tmp_path}/runs", "--dry-run"],
        tmp_path,
        capsys,
        as_process=args[1] == "pendulum",
    )
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    where = f"config file {args[1]}: " if args[0] == "--config" else ""  # a file's own preset is named with it
    assert lines[0].startswith(f"sami-ray: error: {where}preset=") and "<family>[-<method>][-cpu]" in lines[0], lines[0]
    assert "halfcheetah" in lines[0] and "rnn_sac" in lines[0] and not (tmp_path / "runs").exists()


def test_a_preset_of_a_family_whose_extra_is_missing_names_the_extra(tmp_path, monkeypatch, capsys):
    from sami_ray.tasks import families

    monkeypatch.delitem(families.FAMILIES, "PandaPushOrPick", raising=False)
    code, err = exit_and_stderr(
        ["train", "--preset", "pandapushorpick-cpu", "--dry-run"], tmp_path, capsys, as_process=False
    )
    assert code == 2 and "env.family=PandaPushOrPick needs the panda extra" in err, err


def test_the_train_command_takes_a_preset(tmp_path, capsys):
    from sami_ray.cli import main

    argv = [
        "train",
        "--preset",
        "crippledhopper-saccm-cpu",
        "--set",
        "algo.seed=2",
        "--set",
        f"log.root={tmp_path}/runs",
        "--dry-run",
    ]
    assert main(argv) == 0
    want = json.loads(json.dumps(RECORDED["presets"]["crippledhopper-saccm-cpu"]))
    want["algo"]["seed"], want["log"]["root"] = 2, f"{tmp_path}/runs"
    assert as_recorded(yaml.safe_load(capsys.readouterr().out)) == want


def _trials(text: str, tmp_path: Path, preset: str | None = None) -> list:
    from sami_ray.runtime.experiment import (
        check_all,
        grid_combinations,
        read_search_file,
        read_sweep_file,
        search_combinations,
    )
    from sami_ray.runtime.sweep import load_bases

    path = tmp_path / "experiment.yaml"
    path.write_text(text)
    search = "space" in yaml.safe_load(text)
    exp = read_search_file(path) if search else read_sweep_file(path)
    combos = (search_combinations if search else grid_combinations)(exp)
    return [
        (c.env.family, c.algo.seed, c.sac.hidden[0])
        for c in check_all(load_bases(None, [], exp, None, preset), exp, combos)
    ]


def test_a_sweep_or_search_takes_its_base_from_a_preset_key_axis_or_option(tmp_path, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    key = "preset: hopper-cpu\ngrid: {algo.seed: [1, 2]}\n"
    assert _trials(key, tmp_path) == [("Hopper", 1, 256), ("Hopper", 2, 256)]
    assert _trials(key, tmp_path, preset="walker") == [("Walker", 1, 512), ("Walker", 2, 512)]  # --preset wins
    axis = "grid: {preset: [hopper, walker-cpu], algo.seed: [3]}\n"
    assert _trials(axis, tmp_path) == [("Hopper", 3, 512), ("Walker", 3, 256)]
    search = "space: {preset: {choice: [ant-cpu, fetch]}}\nset: {algo.seed: 5}\n"
    assert _trials(search, tmp_path) == [("Ant", 5, 256), ("Fetch", 5, 512)]
    with pytest.raises(ConfigError, match="base is named twice"):
        _trials("preset: hopper\ngrid: {preset: [walker]}\n", tmp_path)
    with pytest.raises(ConfigError, match=r"experiment.yaml: preset='nope' is not allowed: expected <family>"):
        _trials("grid: {preset: [nope]}\n", tmp_path)


def test_a_bad_preset_of_a_sweep_is_one_line_exit_2_before_ray_starts(tmp_path, capsys):
    (tmp_path / "grid.yaml").write_text("grid: {algo.seed: [1]}\n")
    code, err = exit_and_stderr(
        ["sweep", "--grid", str(tmp_path / "grid.yaml"), "--preset", "nope-cpu", "--set", f"log.root={tmp_path}/runs"],
        tmp_path,
        capsys,
        as_process=False,
    )
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("sami-ray: error: preset='nope-cpu'"), err
    assert not (tmp_path / "runs").exists()
