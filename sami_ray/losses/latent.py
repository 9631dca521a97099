"""PEARL's latent task variable: sampling z from q(z | c) and its KL to the N(0, I) prior (Rakelly et al.
2019, Eq. 3's information bottleneck)."""

from __future__ import annotations

import torch


def split_posterior(posterior: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """[..., 2L] -> (mean, variance) [..., L]."""
    return posterior.chunk(2, dim=-1)


def sample_latent(posterior: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
    """z ~ q(z | c) reparameterised (the critic's gradient reaches the encoder through it); the mean if
    ``deterministic``."""
    mean, var = split_posterior(posterior)
    return mean if deterministic else mean + var.sqrt() * torch.randn_like(mean)


def kl_to_standard_normal(posterior: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, diag var) || N(0, I)) per row [...]: 0.5 * sum(var + mean^2 - 1 - log var)."""
    mean, var = split_posterior(posterior)
    return 0.5 * (var + mean.pow(2) - 1.0 - var.log()).sum(-1)
