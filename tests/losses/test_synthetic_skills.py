"""SaNCE (sampler `one`, nce, return-gap weight) separates behaviours inside a task; CCM (env_diff, InfoNCE,
constant weight) separates tasks. Real losses, real replay samplers, momentum encoder with tau 0.05.
Pairs are formed on the last valid step of each trajectory (``final_step_only``): on these 12-step episodes
the all-steps reference form spends most pairs on early, uninformative contexts and separates far less
(seed 0: behaviour silhouette 0.41 vs CCM's 0.38; CCM task silhouette 0.48).

Measured on this data (seed 0, 600 steps, K = 16): SaNCE within-task behaviour silhouette 0.42 (init 0.32,
CCM 0.33); CCM task silhouette 0.62 (init 0.20, SaNCE 0.16). Thresholds leave a margin of ~0.05-0.1.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from sami_ray.eval.synthetic import (ContrastiveTrainer, SkillDataSpec, make_replay, make_skill_data,
                                     nearest_centroid_accuracy, silhouette, train, within_group_silhouette)


@pytest.fixture(scope="module")
def trained():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        data = make_skill_data(SkillDataSpec())
        out = {}
        for name, sampler, form, rule in (("sance", "one", "nce", "return_gap"),
                                          ("ccm", "env_diff", "infonce", "constant")):
            replay, slots = make_replay(data, 32, sampler, 16, 8, seed=0)
            tr = ContrastiveTrainer(data.spec.obs_dim + data.spec.act_dim, 32, 6, form=form,
                                    weight_rule=rule, weight_coef=1.0, seed=0,
                                    final_step_only=True)
            init = tr.embed(replay, slots)
            log = train(tr, replay, 600)
            out[name] = dict(init=init, final=tr.embed(replay, slots), log=log)
        return data, out
    finally:
        torch.set_num_threads(threads)


def test_sance_separates_behaviours_within_a_task(trained):
    data, out = trained
    beh = {k: within_group_silhouette(v["final"], data.behaviour, data.task) for k, v in out.items()}
    init = within_group_silhouette(out["sance"]["init"], data.behaviour, data.task)
    assert beh["sance"] > 0.36
    assert beh["sance"] > init + 0.05
    assert beh["sance"] > beh["ccm"] + 0.04
    assert np.mean([s["weight"] for s in out["sance"]["log"]]) > 0.5     # return gap ~ 1 -> w ~ 0.9


def test_ccm_separates_tasks(trained):
    data, out = trained
    task = {k: silhouette(v["final"], data.task) for k, v in out.items()}
    assert task["ccm"] > 0.5
    assert task["ccm"] > silhouette(out["ccm"]["init"], data.task) + 0.25
    assert task["ccm"] > task["sance"] + 0.3
    assert nearest_centroid_accuracy(out["ccm"]["final"], data.task) > 0.85


def test_clustering_scores_on_known_clusters():
    rng = np.random.default_rng(0)
    labels = np.repeat([0, 1, 2], 20)
    centres = np.eye(3)
    tight = centres[labels] + 0.05 * rng.standard_normal((60, 3))
    mixed = rng.standard_normal((60, 3))
    assert silhouette(tight, labels) > 0.8 and abs(silhouette(mixed, labels)) < 0.15
    assert nearest_centroid_accuracy(tight, labels) == 1.0
    assert nearest_centroid_accuracy(mixed, labels) < 0.7
