"""The reference-scale configs follow the reference schedule (spec section 5), counted over all tasks; the
manipulation families' configs follow the reference's manipulation schedule."""
from pathlib import Path

import pytest

from sami_ray.config import load_config, read_yaml
from sami_ray.tasks import get_family, load_task_sets
from sami_ray.tasks.families import missing_extra

ROOT = Path(__file__).resolve().parents[1]
MANIPULATION = ("fetch", "pandapushorpick")
SUITE = [p for p in sorted((ROOT / "configs" / "suite").glob("*.yaml"))
         if not p.stem.endswith("-cpu") and not missing_extra(read_yaml(p)["env"]["family"])]
REFERENCE = [p for p in SUITE if not p.stem.startswith(MANIPULATION)]


@pytest.mark.parametrize("path", [p for p in SUITE if p.stem.startswith(MANIPULATION)], ids=lambda p: p.stem)
def test_manipulation_configs_use_the_reference_manipulation_schedule(path):
    cfg = load_config(path)
    assert (cfg.algo.train_every, cfg.algo.gradient_steps, cfg.contrast.k, cfg.contrast.weight_coef) == \
        (512, 16, 256, 0.01)
    assert cfg.replay.batch_mode == "full" and cfg.replay.batch_trajectories == 256


@pytest.mark.parametrize("path", REFERENCE + [ROOT / "configs" / "halfcheetah-satesac.yaml"],
                         ids=lambda p: p.stem)
def test_reference_configs_use_the_reference_schedule(path):
    cfg = load_config(path)
    fam = get_family(cfg.env.family)
    n_tasks = len(load_task_sets(fam.name, fam.features())[cfg.env.train_split])
    assert cfg.algo.train_every == 128 * n_tasks       # 16 gradient steps per 128 steps of each task
    assert cfg.algo.gradient_steps == 16
    assert cfg.algo.learning_starts == 2000 * n_tasks
    assert cfg.contrast.window == 0                    # every step of the trajectories is contrasted
    assert cfg.replay.batch_mode == "full" and cfg.replay.batch_trajectories == 16
    assert cfg.sac.hidden == (512, 512, 512) and cfg.encoder.hidden == 128 and cfg.sac.gamma == 0.95
    if "-" not in path.stem or path.parent.name == "configs":  # the files that set total_env_steps
        header = path.read_text().split("\n# Written")[0]
        assert "1.6M" in header and "per task" in header  # the budget is stated against both references
