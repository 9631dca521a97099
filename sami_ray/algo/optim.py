"""Optimiser steps and target averaging, shared by the learner and the contrastive-only trainer."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn


def adam(params: Iterable[torch.Tensor], lr: float) -> torch.optim.Adam:
    # fused: one kernel per step over all parameters (CPU and CUDA), ~4x cheaper than foreach here
    return torch.optim.Adam(params, lr=lr, fused=True)


def optimiser_step(loss: torch.Tensor, *opts: torch.optim.Optimizer) -> None:
    """One backward pass of ``loss`` and a step of each optimiser (each owns disjoint parameters)."""
    for opt in opts:
        opt.zero_grad(set_to_none=True)
    loss.backward()
    for opt in opts:
        opt.step()


@torch.no_grad()
def polyak_(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau online, in place."""
    torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), tau)
