"""The reference-scale configs follow the reference code's schedule (2000 steps per task before learning,
16 updates per 128 steps per task; sami_ray/presets.py), counted over all tasks; the manipulation
families' configs follow the reference's manipulation schedule."""

from pathlib import Path

import pytest

from sami_ray.config import METHODS, load_config, preset_values
from sami_ray.presets import preset_names
from sami_ray.tasks import get_family, load_task_sets
from sami_ray.tasks.families import missing_extra

ROOT = Path(__file__).resolve().parents[1]
MANIPULATION = ("fetch", "pandapushorpick")
SUITE = [
    name
    for name in preset_names(METHODS)  # the reference-scale presets
    if not name.endswith("-cpu") and not missing_extra(preset_values(name)["env"]["family"])
]
REFERENCE = [name for name in SUITE if not name.startswith(MANIPULATION)]
HALFCHEETAH_SATESAC = ROOT / "configs" / "halfcheetah-satesac.yaml"


def _load(preset_or_path):
    return load_config(preset_or_path) if isinstance(preset_or_path, Path) else load_config(preset=preset_or_path)


@pytest.mark.parametrize("name", [n for n in SUITE if n.startswith(MANIPULATION)])
def test_manipulation_configs_use_the_reference_manipulation_schedule(name):
    cfg = load_config(preset=name)
    assert (cfg.algo.train_every, cfg.algo.gradient_steps, cfg.contrast.k, cfg.contrast.weight_coef) == (
        512,
        16,
        256,
        0.01,
    )
    assert cfg.replay.batch_mode == "full" and cfg.replay.batch_trajectories == 256


@pytest.mark.parametrize("config", REFERENCE + [HALFCHEETAH_SATESAC], ids=lambda c: getattr(c, "stem", c))
def test_reference_configs_use_the_reference_schedule(config):
    cfg = _load(config)
    fam = get_family(cfg.env.family)
    n_tasks = len(load_task_sets(fam.name, fam.features())[cfg.env.train_split])
    assert cfg.algo.train_every == 128 * n_tasks  # 16 gradient steps per 128 steps of each task
    assert cfg.algo.gradient_steps == 16
    assert cfg.algo.learning_starts == 2000 * n_tasks
    assert cfg.contrast.window == 0  # every step of the trajectories is contrasted
    assert cfg.replay.batch_mode == "full" and cfg.replay.batch_trajectories == 16
    assert cfg.sac.hidden == (512, 512, 512) and cfg.encoder.hidden == 128 and cfg.sac.gamma == 0.95
    if config == HALFCHEETAH_SATESAC:  # a file that sets total_env_steps
        assert cfg.algo.total_env_steps == 1_600_000
        header = config.read_text().split("\npreset:")[0]
        assert "1.6M" in header and "per task" in header  # the budget is stated against both references
    else:
        assert cfg.algo.total_env_steps == 500_000 * n_tasks
