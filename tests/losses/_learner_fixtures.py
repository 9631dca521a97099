"""A tiny Learner and a real LearnerBatch from the synthetic skill data (shared by the loss tests)."""

from __future__ import annotations

import numpy as np
import torch

from sami_ray.algo.learner import Learner
from sami_ray.config import Config, load_config
from sami_ray.eval.synthetic_skills import SkillDataSpec, make_replay, make_skill_data, to_tensors
from sami_ray.losses.sac import actor_loss, alpha_loss
from sami_ray.types import ContrastBatch, EnvSpec, LearnerBatch

DATA = SkillDataSpec(num_tasks=2, per_behaviour=4, length=6)


ENV = EnvSpec(DATA.obs_dim, DATA.act_dim, (-1.0,) * DATA.act_dim, (1.0,) * DATA.act_dim, DATA.num_tasks, DATA.length)


def tiny_config(key_projection: bool = True, form: str = "nce", *overrides: str) -> Config:
    return load_config(
        None,
        [
            "algo.method=satesac",
            "sac.hidden=[16,16]",
            "sac.init_alpha=0.2",
            "encoder.hidden=8",
            "encoder.context_dim=6",
            f"encoder.key_projection={str(key_projection).lower()}",
            f"contrast.form={form}",
            "contrast.weight_coef=1.0",
            *overrides,
        ],
    )


def learner_and_batch(key_projection: bool = True, form: str = "nce"):
    learner = Learner(tiny_config(key_projection, form), ENV)
    replay, _ = make_replay(make_skill_data(DATA), hidden=8, sampler="one", k=4, n_neg=2)
    batch = replay.sample()
    assert batch.contrast is not None
    return learner, batch


def tensors(batch: LearnerBatch):
    return to_tensors(batch.rl), ContrastBatch(*(to_tensors(x) for x in batch.contrast))


def sac_losses(learner: Learner, rl) -> dict[str, torch.Tensor]:
    """The learner's critic, actor and alpha losses before any step, drawing the policy noise in the order
    ``Learner.update`` does (the actor on s_t, then on s_{t+1} inside the TD target)."""
    x, x_next = learner._sac_inputs(rl)
    a_pi, logp = learner.actor(x.detach())
    alpha = learner.log_alpha.detach().exp()
    critic, _ = learner._critic_loss(rl, x, x_next, alpha)
    q_pi = learner.critic(x.detach(), a_pi, frozen=True)
    return {
        "critic": critic,
        "actor": actor_loss(q_pi, logp, alpha),
        "alpha": alpha_loss(learner.log_alpha, logp, learner.target_entropy),
    }


def grads(module: torch.nn.Module) -> dict[str, torch.Tensor | None]:
    return {n: p.grad for n, p in module.named_parameters()}


def zero_grads(*modules: torch.nn.Module) -> None:
    for m in modules:
        for p in m.parameters():
            p.grad = None


def is_zero(g: torch.Tensor | None) -> bool:
    return g is None or bool(torch.all(g == 0))


def snapshot(module: torch.nn.Module) -> dict[str, np.ndarray]:
    return {n: t.detach().clone().numpy() for n, t in module.state_dict().items()}
