"""LSTM context encoder: (a_{t-1}, s_t) -> context c_t, with explicit recurrent state."""
from __future__ import annotations

import torch
from torch import nn

State = tuple[torch.Tensor, torch.Tensor]  # (h, c), each [1, B, H]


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

    def acting_views(self) -> tuple:
        """(W_ih, W_hh, head bias, head weight^T): the operands of ``step``, views of the parameters (kept
        current by in-place updates; take them again after moving the module)."""
        return (self.lstm.weight_ih_l0.detach(), self.lstm.weight_hh_l0.detach(), self.head.bias.detach(),
                self.head.weight.detach().t())

    def step(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor], views: tuple | None = None
             ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """One step of ``forward`` for n environments at once: x [n, in], (h, c) [n, H] each -> (c_t [n, D],
        (h, c)). The same maths as fused ops -- the cell ``nn.LSTM`` runs, with its bias-free weights
        (gates i, f, g, o) -- because acting calls it once per env step, where dispatch dominates; a caller
        that acts often passes ``acting_views()`` taken once."""
        w_ih, w_hh, b_head, w_head_t = views or self.acting_views()
        h, c = torch.lstm_cell(x, state, w_ih, w_hh)
        return torch.addmm(b_head, h.relu(), w_head_t), (h, c)

    def keys(self, contexts: torch.Tensor) -> torch.Tensor:
        return contexts if self.key_projection is None else self.key_projection(contexts).float()
