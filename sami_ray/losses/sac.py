"""Soft actor-critic losses (Haarnoja et al. 2018, "SAC: Algorithms and Applications", Eqs. 5, 7, 18).

All per-sample tensors are flat over the valid (unpadded) transitions: shape [N].
"""

from __future__ import annotations

import torch


def td_target(
    reward: torch.Tensor,
    terminated: torch.Tensor,
    next_q: torch.Tensor,
    next_log_prob: torch.Tensor,
    alpha: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """y = r + gamma * (1 - terminated) * (min_i Q'_i(s', a') - alpha * log pi(a'|s')), a' ~ pi(s').

    ``next_q`` [E, N] from the target critics. Time-limit truncation is not termination: it bootstraps.
    """
    soft_v = next_q.min(dim=0).values - alpha * next_log_prob
    return reward + gamma * (1.0 - terminated) * soft_v


def critic_loss(q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Sum over the E critics of the mean squared TD error (Eq. 5); q [E, N], target [N]."""
    return 0.5 * (q - target.detach().unsqueeze(0)).pow(2).mean(dim=1).sum()


def actor_loss(q_pi: torch.Tensor, log_prob: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """E[alpha * log pi(a|s) - min_i Q_i(s, a)], a ~ pi(s) reparameterised (Eq. 7); q_pi [E, N]."""
    return (alpha.detach() * log_prob - q_pi.min(dim=0).values).mean()


def alpha_loss(log_alpha: torch.Tensor, log_prob: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """E[-log alpha * (log pi(a|s) + target_entropy)] (Eq. 18), tuning alpha towards the target entropy."""
    return -(log_alpha * (log_prob.detach() + target_entropy)).mean()
