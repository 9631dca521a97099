"""Names a config field chooses among whose code lives above the config: the context kinds, the replay's
contrastive samplers and the contrastive loss forms. They are defined here, below both, so that ``sami_ray.config``
imports nothing above it; ``tests/test_config.py`` checks that every name has its implementation."""

from __future__ import annotations

from enum import Enum


class ContextKind(str, Enum):
    """What the actor and critic read beside s_t (one class each in ``sami_ray.algo.contexts``)."""

    NONE = "none"  # plain SAC
    SHARED_LSTM = "lstm"  # one LSTM context encoder for both networks
    PER_NETWORK_LSTM = "lstm_per_network"  # the recurrent SAC: an LSTM of each network's own
    GAUSSIAN_FACTORS = "gaussian"  # PEARL's product of per-transition Gaussian factors


class ContrastSampler(str, Enum):
    """Which trajectories a contrastive draw takes (implemented in ``sami_ray.replay.samplers``), named
    for the paper's estimators; the config keeps its short values (``contrast.sampler``)."""

    NONE = "none"  # no contrastive term (SAC, TESAC)
    CROSS_TASK = "env_diff"  # CCM's InfoNCE: positives from task i, negatives from another task
    SANCE = "one"  # SaTESAC's SaNCE: one task's draw split by return
    SA_INFONCE = "half"  # SaCCM's Sa+InfoNCE: negatives the low-return part of a cross-task draw
    ENV_DIFF, ONE, HALF = CROSS_TASK, SANCE, SA_INFONCE  # the config values' own names, as aliases


LOSS_FORMS = ("nce", "infonce")  # each a function in sami_ray.losses.contrastive.LOSS_FORMS
