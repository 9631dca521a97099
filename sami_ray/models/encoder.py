"""Context encoders with explicit recurrent state: the LSTM on (a_{t-1}, s_t) -> context c_t, and PEARL's
product of per-transition Gaussian factors -> a posterior over z."""

from __future__ import annotations

import torch
from torch import nn

from sami_ray.models.mlp import mlp

State = tuple[torch.Tensor, torch.Tensor]  # (h, c) of the LSTM, PEARL's running sums: each [1, B, H]


class ContextEncoder(nn.Module):
    """One bias-free LSTM layer -> ReLU -> Linear to a D-dimensional context (reference architecture).

    The optional bias-free ``key_projection`` maps contrastive keys (the reference's "bilinear" keys).
    """

    def __init__(self, in_dim: int, hidden: int, context_dim: int, key_projection: bool = False):
        super().__init__()
        self.in_dim, self.hidden_size, self.context_dim = in_dim, hidden, context_dim
        self.lstm = nn.LSTM(in_dim, hidden, num_layers=1, bias=False, batch_first=True)
        self.head = nn.Linear(hidden, context_dim)
        self.key_projection = nn.Linear(context_dim, context_dim, bias=False) if key_projection else None

    def initial_state(self, batch: int, device: torch.device | None = None) -> State:
        z = torch.zeros(1, batch, self.hidden_size, device=device)
        return z, z.clone()

    def forward(self, seq: torch.Tensor, state: State | None = None) -> tuple[torch.Tensor, State]:
        """seq [B, T, in] -> (contexts [B, T, D], final state)."""
        out, state = self.lstm(seq, state)
        return self.head(torch.relu(out)).float(), state  # fp32 contexts, also under bf16 autocast

    def keys(self, contexts: torch.Tensor) -> torch.Tensor:
        return contexts if self.key_projection is None else self.key_projection(contexts).float()


def product_of_gaussians(
    precision_sum: torch.Tensor, weighted_mean_sum: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The N(0, I) prior times the factors N(mu_i, sigma_i^2) whose sums of 1 / sigma_i^2 and
    mu_i / sigma_i^2 are given: (mean, variance) of the normalised product, elementwise per latent unit."""
    var = 1.0 / (1.0 + precision_sum)
    return weighted_mean_sum * var, var


class GaussianFactorEncoder(nn.Module):
    """PEARL's context encoder (Rakelly et al. 2019): an MLP maps each transition (s, a, r, s') to a
    diagonal Gaussian factor over the latent task variable z, and the posterior q(z | c) after the
    transitions seen so far is the product of the N(0, I) prior and their factors (permutation-invariant).
    Online, within an episode, it is two running sums per latent unit (precisions and precision-weighted
    means): the recurrent state, [1, B, L] each, in the place of an LSTM's (h, c).

    The input row is ``sami_ray.inputs``' ``transition``: its last column is 0 where a step has no
    transition yet (an episode's first step), and such a factor does not count.
    """

    def __init__(self, in_dim: int, hidden: tuple[int, ...], latent_dim: int):
        super().__init__()
        self.in_dim, self.hidden_size, self.context_dim = in_dim, latent_dim, latent_dim
        self.net = mlp(in_dim - 1, hidden, 2 * latent_dim)

    def initial_state(self, batch: int, device: torch.device | None = None) -> State:
        z = torch.zeros(1, batch, self.hidden_size, device=device)
        return z, z.clone()

    def factors(self, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """rows [..., in] -> (1 / sigma^2, mu / sigma^2) [..., L] of each row's factor, zero without one."""
        mu, raw_var = self.net(rows[..., :-1]).float().chunk(2, dim=-1)
        # softplus as the reference's, floored where its product would divide by zero
        precision = rows[..., -1:].float() / nn.functional.softplus(raw_var).clamp_min(1e-7)
        return precision, precision * mu

    def forward(self, seq: torch.Tensor, state: State | None = None) -> tuple[torch.Tensor, State]:
        """seq [B, T, in] -> (posterior [B, T, 2L] = (mean, variance) of q(z | transitions up to t),
        final sums)."""
        precision, weighted = self.factors(seq)
        precision, weighted = precision.cumsum(1), weighted.cumsum(1)  # [B, T, L]
        if state is not None:
            precision = precision + state[0].transpose(0, 1)
            weighted = weighted + state[1].transpose(0, 1)
        mean, var = product_of_gaussians(precision, weighted)
        return torch.cat([mean, var], -1), (precision[:, -1][None], weighted[:, -1][None])
