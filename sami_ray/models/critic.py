"""Twin Q-functions as one batched network (both critics in one matmul per layer)."""

from __future__ import annotations

import torch
from torch import nn

from sami_ray.models.mlp import EnsembleLinear


class TwinQ(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], ensemble: int = 2):
        super().__init__()
        dims = (obs_dim + act_dim,) + tuple(hidden)
        self.ensemble = ensemble
        self.hidden = nn.ModuleList(EnsembleLinear(ensemble, i, o) for i, o in zip(dims[:-1], dims[1:]))
        self.out = EnsembleLinear(ensemble, dims[-1], 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor, frozen: bool = False) -> torch.Tensor:
        """obs [N, O] (already with context), action [N, A] -> Q [E, N].

        ``frozen``: the critic as a constant function (the actor's Q): gradients flow to the inputs only,
        and no weight gradient is computed in the backward pass.
        """
        x = torch.cat([obs, action], dim=-1).unsqueeze(0).expand(self.ensemble, -1, -1)  # [E, N, O + A]
        for layer in self.hidden:
            x = layer(x, frozen).relu_()  # [E, N, H]
        return self.out(x, frozen).squeeze(-1).float()  # fp32 for the losses, also under bf16 autocast
