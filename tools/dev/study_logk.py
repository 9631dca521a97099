"""The log-K curse: InfoNCE estimates against K, for the Gaussian optimal critic and for encoders trained
on synthetic skill data with CCM's InfoNCE (cross-task negatives) and with SaNCE (same-task negatives).

K is the number of samples in each softmax row: 1 positive + (K - 1) negative trajectories, one embedding per
trajectory (the last valid step's context), so log K is the exact ceiling of every estimate below.

Rows (results/study_logk.json):
- ``infonce-gaussian-optimal-critic``: log K - InfoNCE loss with critic log p(y|x)/p(y) on correlated
  Gaussians; ``true_mi_nats`` = -d/2 log(1 - rho^2). ``separation`` null.
- ``infonce-ccm``: encoder trained with ``infonce_loss`` on ``env_diff`` draws (K - 1 positives of task i,
  K - 1 negatives of one task j != i, constant weight). ``estimate_nats`` = log K - infonce_loss on fresh
  env_diff draws; ``estimate_marginal_nats`` = the same with the K - 1 negatives drawn uniformly from all
  tasks (the textbook bound on I(c_q; c_k) for same-task pairs, <= log(num_tasks) = ``mi_ceiling_nats``).
  ``separation`` = task silhouette.
- ``sance``: encoder trained with ``nce_loss`` on ``one`` draws (2(K - 1) trajectories of one task sorted by
  return, bottom K - 1 negatives, return-gap weight). ``estimate_nats`` = log K - infonce_loss on fresh
  ``one`` draws (the InfoNCE form on the same-task draws, comparable with the CCM row); the marginal
  estimate draws the negatives uniformly from the same task (ceiling log 2: two behaviours per task).
  ``separation`` = within-task behaviour silhouette.
``true_mi_nats`` is null for the learned rows (the MI of the learned embedding is unknown).
Run: python -m tools.dev.study_logk  (about 2-5 minutes on 2 cores).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from sami_ray.eval.synthetic_skills import (
    ContrastiveTrainer,
    SkillDataSpec,
    make_replay,
    make_skill_data,
    silhouette,
    to_tensors,
    train,
    within_group_silhouette,
)
from sami_ray.losses.estimators import gaussian_mi, gaussian_optimal_scores, infonce_bound
from sami_ray.types import ContrastBatch
from tools.common import ROOT

KS = (2, 4, 8, 16, 32, 64, 128, 256)
STEPS, EVAL_DRAWS = 300, 16
OUT = ROOT / "results"


def _batch(replay, pos, neg):
    def f(s):
        return to_tensors(replay.sequences(s, np.zeros(len(s), np.int64), int(replay.storage.length[s].max()), 0))

    return ContrastBatch(f(pos), f(neg))


def learned_rows(data, k: int) -> list[dict]:
    rows = []
    rng = np.random.default_rng(k)
    tasks = np.arange(data.spec.num_tasks)
    for name, sampler, form, rule, ceiling in (
        ("infonce-ccm", "env_diff", "infonce", "constant", math.log(len(tasks))),
        ("sance", "one", "nce", "return_gap", math.log(2)),
    ):
        replay, slots = make_replay(data, 32, sampler, 2 * (k - 1), k - 1, seed=k)
        tr = ContrastiveTrainer(
            data.spec.obs_dim + data.spec.act_dim,
            32,
            6,
            form=form,
            weight_rule=rule,
            weight_coef=1.0,
            final_step_only=True,
            seed=0,
        )
        t0 = time.time()
        log = train(tr, replay, STEPS)
        est = [
            tr.infonce_estimate(ContrastBatch(*(to_tensors(x) for x in replay.sample_contrast())))[0]
            for _ in range(EVAL_DRAWS)
        ]
        marg = []
        for _ in range(EVAL_DRAWS):
            t = int(rng.choice(tasks))
            pos = rng.choice(slots[data.task == t], k - 1)
            pool = slots if sampler == "env_diff" else slots[data.task == t]
            if sampler == "one":  # positives: the top-return half of a same-task draw, as in training
                draw = rng.choice(slots[data.task == t], 2 * (k - 1))
                pos = draw[np.argsort(replay.storage.mean_step_reward[draw])][k - 1 :]
            marg.append(tr.infonce_estimate(_batch(replay, pos, rng.choice(pool, k - 1)))[0])
        x = tr.embed(replay, slots)
        sep = (
            silhouette(x, data.task) if sampler == "env_diff" else within_group_silhouette(x, data.behaviour, data.task)
        )
        rows.append(
            dict(
                K=k,
                estimator=name,
                estimate_nats=float(np.mean(est)),
                log_k=math.log(k),
                true_mi_nats=None,
                separation=sep,
                estimate_marginal_nats=float(np.mean(marg)),
                mi_ceiling_nats=ceiling,
                final_train_loss=float(np.mean([l["loss"] for l in log[-20:]])),
                seconds=round(time.time() - t0, 1),
            )
        )
        print(rows[-1], flush=True)
    return rows


def gaussian_rows(k: int) -> list[dict]:
    rng = np.random.default_rng(100 + k)
    rows = []
    for rho, dim in ((0.5, 1), (0.95, 10)):
        est = infonce_bound(gaussian_optimal_scores(rng, 4000, k, rho, dim))
        rows.append(
            dict(
                K=k,
                estimator="infonce-gaussian-optimal-critic",
                estimate_nats=est,
                log_k=math.log(k),
                true_mi_nats=gaussian_mi(rho, dim),
                separation=None,
                setting=f"rho={rho}, d={dim}",
            )
        )
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    ks = np.array(KS)
    for ax in (a, b):
        ax.plot(ks, np.log(ks), "k--", label="log K")
        ax.set_xscale("log", base=2)
        ax.set_xlabel("K (samples per softmax row)")
        ax.set_ylabel("nats")
    for setting, c in (("rho=0.5, d=1", "C0"), ("rho=0.95, d=10", "C1")):
        r = [x for x in rows if x.get("setting") == setting]
        a.plot(ks, [x["estimate_nats"] for x in r], "o-", color=c, label=f"optimal critic, {setting}")
        a.axhline(r[0]["true_mi_nats"], color=c, lw=0.8, ls=":", label=f"true MI {r[0]['true_mi_nats']:.2f}")
    a.set_ylim(0, 8)
    a.set_title("Gaussian: estimate <= log K")
    a.legend(fontsize=7)
    for name, c in (("infonce-ccm", "C2"), ("sance", "C3")):
        r = [x for x in rows if x["estimator"] == name]
        b.plot(ks, [x["estimate_nats"] for x in r], "o-", color=c, label=f"{name}: training draws")
        b.plot(ks, [x["estimate_marginal_nats"] for x in r], "s:", color=c, label=f"{name}: marginal negatives")
        b.axhline(
            r[0]["mi_ceiling_nats"], color=c, lw=0.8, ls="-.", label=f"{name} ceiling {r[0]['mi_ceiling_nats']:.2f}"
        )
    b.set_title("Synthetic skills: log K - InfoNCE loss")
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    torch.set_num_threads(1)
    data = make_skill_data(SkillDataSpec())
    rows = []
    for k in KS:
        rows += gaussian_rows(k) + learned_rows(data, k)
    OUT.mkdir(exist_ok=True)
    (OUT / "study_logk.json").write_text(json.dumps(rows, indent=1))
    plot(rows, OUT / "study_logk.png")


if __name__ == "__main__":
    main()
