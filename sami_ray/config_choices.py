"""Names a config field chooses among whose code lives above the config: the replay's contrastive
samplers and the contrastive loss forms. They are defined here, below both, so that ``sami_ray.config``
imports nothing above it; ``tests/test_config.py`` checks that every name has its implementation."""
from __future__ import annotations

from enum import Enum


class ContrastSampler(str, Enum):
    """Which trajectories a contrastive draw takes (implemented in ``sami_ray.replay.samplers``)."""
    NONE = "none"
    ENV_DIFF = "env_diff"
    ONE = "one"
    HALF = "half"


LOSS_FORMS = ("nce", "infonce")  # each a function in sami_ray.losses.contrastive.LOSS_FORMS
