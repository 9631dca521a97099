"""SaNCE (sampler `one`, nce, return-gap weight) against CCM (env_diff, InfoNCE, constant weight) on synthetic
skill data, over several data and network seeds. Real losses, real replay samplers, momentum encoder, tau 0.05,
600 steps, K = 16; embeddings are the online encoder's context at each trajectory's last step.

Measured (seeds 0-4; silhouettes; "init" = the untrained encoder):

| pairs formed on      | metric                          | SaNCE                        | CCM                          |
|----------------------|---------------------------------|------------------------------|------------------------------|
| every step (the      | task silhouette                 | 0.16 0.13 -0.02 0.00 -0.09   | 0.48 0.88 0.68 0.79 0.83     |
| reference form)      | within-task behaviour           | 0.41 0.33 0.26 0.32 0.22     | 0.38 0.29 0.38 0.29 0.20     |
| the last step only   | within-task behaviour           | 0.42 0.36 0.34 0.36 0.24     | 0.33 0.22 0.20 0.19 0.24     |

init: task 0.20 0.15 0.08 0.24 0.11; behaviour 0.32 0.45 0.25 0.33 0.28.

What holds at every seed: CCM separates tasks far better than SaNCE with every step in the loss (smallest
margin 0.32, asserted > 0.25). SaNCE separates behaviours inside a task better than CCM when pairs are formed
on the last step (mean margin 0.11 over the seeds, asserted > 0.05; smallest -0.002, asserted > -0.03). With
every step in the loss the early, uninformative contexts dominate the pairs on these 12-step episodes and the
behaviour gap is not reliable (mean 0.00, from -0.12 to +0.04): no test claims it.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sami_ray.eval.synthetic_skills import (
    ContrastiveTrainer,
    SkillDataSpec,
    make_replay,
    make_skill_data,
    nearest_centroid_accuracy,
    silhouette,
    train,
    within_group_silhouette,
)

METHODS = {"sance": ("one", "nce", "return_gap"), "ccm": ("env_diff", "infonce", "constant")}


def run(seed: int, final_step_only: bool) -> tuple:
    data = make_skill_data(SkillDataSpec(seed=seed))
    out = {}
    for name, (sampler, form, rule) in METHODS.items():
        replay, slots = make_replay(data, 32, sampler, 16, 8, seed=seed)
        tr = ContrastiveTrainer(
            data.spec.obs_dim + data.spec.act_dim,
            32,
            6,
            form=form,
            weight_rule=rule,
            weight_coef=1.0,
            seed=seed,
            final_step_only=final_step_only,
        )
        init = tr.embed(replay, slots)
        log = train(tr, replay, 600)
        out[name] = dict(init=init, final=tr.embed(replay, slots), log=log)
    return data, out


@pytest.fixture(scope="module")
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def every_step(one_thread):
    return [run(seed, final_step_only=False) for seed in (0, 1, 2)]


@pytest.fixture(scope="module")
def last_step(one_thread):
    return [run(seed, final_step_only=True) for seed in range(5)]


def test_ccm_separates_tasks_over_every_step(every_step):
    for seed, (data, out) in enumerate(every_step):
        task = {k: silhouette(v["final"], data.task) for k, v in out.items()}
        margin = task["ccm"] - task["sance"]
        assert margin > 0.25, (seed, task)
        assert task["ccm"] > silhouette(out["ccm"]["init"], data.task) + 0.2, (seed, task)
        assert nearest_centroid_accuracy(out["ccm"]["final"], data.task) > 0.8, seed


def test_sance_separates_behaviours_within_a_task_better_than_ccm(last_step):
    gaps = []
    for data, out in last_step:
        beh = {k: within_group_silhouette(v["final"], data.behaviour, data.task) for k, v in out.items()}
        gaps.append(beh["sance"] - beh["ccm"])
        assert np.mean([s["weight"] for s in out["sance"]["log"]]) > 0.5  # return gap ~ 1 -> w ~ 0.9
    assert np.mean(gaps) > 0.05, gaps
    assert min(gaps) > -0.03, gaps


def test_clustering_scores_on_known_clusters():
    rng = np.random.default_rng(0)
    labels = np.repeat([0, 1, 2], 20)
    centres = np.eye(3)
    tight = centres[labels] + 0.05 * rng.standard_normal((60, 3))
    mixed = rng.standard_normal((60, 3))
    assert silhouette(tight, labels) > 0.8 and abs(silhouette(mixed, labels)) < 0.15
    assert nearest_centroid_accuracy(tight, labels) == 1.0
    assert nearest_centroid_accuracy(mixed, labels) < 0.7
