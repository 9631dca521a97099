"""Contrastive losses on context embeddings: the reference binary NCE and the K-sample InfoNCE.

Queries come from the online encoder on positive trajectories; keys from the momentum encoder on the
positive (k_pos) and negative (k_neg) trajectories. All vectors are L2-normalised (cosine similarity)
and divided by a temperature. Masks *select* valid time steps before any pair is formed, so padding
neither enters the means nor costs compute.

The paper's estimators are these losses over the draws of ``sami_ray.replay.samplers``:

    estimator (method)      draw (contrast.sampler)            loss (contrast.form)
    SaNCE (SaTESAC)         sample_sance (one): one task,      nce_loss (nce, the reference's) or
                            high vs low return                 infonce_loss (infonce, the paper's)
    InfoNCE (CCM)           sample_cross_task (env_diff)       the same two forms
    Sa+InfoNCE (SaCCM)      sample_sa_infonce (half)           the same two forms
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from sami_ray.types import ContrastBatch


def _valid(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """x [..., D] with mask [...] -> the valid vectors [N, D]."""
    x = x.reshape(-1, x.shape[-1])
    return x if mask is None else x[mask.reshape(-1).bool()]


def similarity(q: torch.Tensor, k: torch.Tensor, temperature: float) -> torch.Tensor:
    """Cosine similarity over temperature: q [Nq, D], k [Nk, D] -> [Nq, Nk]."""
    return F.normalize(q, dim=-1) @ F.normalize(k, dim=-1).T / temperature


# Elements of one [rows, Nk] similarity block: ~4 MB of float32, so a block stays in the L2 cache.
BLOCK_ELEMENTS = 1 << 20


class _PairwiseLogSigmoidMean(torch.autograd.Function):
    """mean_{i,j} log sigma(scale * q_i . k_j) for q [Nq, D], k [Nk, D], computed in row blocks.

    Neither pass ever holds more than one [rows, Nk] block: the forward sums log-sigmoids block by
    block, the backward recomputes each block's similarities (a D-deep matmul, cheap) instead of
    keeping the [Nq, Nk] matrix. d/ds log sigma(s) = sigma(-s).
    """

    @staticmethod
    def forward(ctx, q: torch.Tensor, k: torch.Tensor, scale: float) -> torch.Tensor:
        rows = max(1, BLOCK_ELEMENTS // max(k.shape[0], 1))
        # |scale * q.k| <= |scale| |q| |k|: within exp's float range, log sigma(s) = -log1p(exp(-s)) can be
        # computed in place (3 passes, no buffers); otherwise use the stable (allocating) logsigmoid.
        bound = abs(scale) * float(q.norm(dim=1).max()) * float(k.norm(dim=1).max()) if q.numel() else 0.0
        in_place = bound < 60.0
        total = 0.0
        kt = k.T
        for i in range(0, q.shape[0], rows):
            s = torch.mm(q[i : i + rows], kt)  # [rows, Nk] q_i . k_j
            if in_place:
                total -= float(s.mul_(-scale).exp_().log1p_().sum(dtype=torch.float64))
            else:
                total += float(F.logsigmoid(s.mul_(scale)).sum(dtype=torch.float64))
        ctx.save_for_backward(q, k)
        ctx.scale, ctx.rows = scale, rows
        return q.new_tensor(total / (q.shape[0] * k.shape[0]))

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        q, k = ctx.saved_tensors
        scale, rows = ctx.scale, ctx.rows
        coef = grad * (scale / (q.shape[0] * k.shape[0]))
        dq = q.new_empty(q.shape) if ctx.needs_input_grad[0] else None
        dk = torch.zeros_like(k) if ctx.needs_input_grad[1] else None
        kt = k.T
        for i in range(0, q.shape[0], rows):
            qi = q[i : i + rows]
            w = torch.mm(qi, kt).mul_(-scale).sigmoid_().mul_(coef)  # [rows, Nk] dL/d(q_i . k_j)
            if dq is not None:
                torch.mm(w, k, out=dq[i : i + rows])
            if dk is not None:
                dk.addmm_(w.T, qi)
        return dq, dk, None


def pairwise_logsigmoid_mean(q: torch.Tensor, k: torch.Tensor, scale: float) -> torch.Tensor:
    """mean over all pairs (i, j) of log sigma(scale * q_i . k_j): q [Nq, D], k [Nk, D] -> scalar."""
    return _PairwiseLogSigmoidMean.apply(q, k, scale)


def nce_loss(
    q: torch.Tensor,
    k_pos: torch.Tensor,
    k_neg: torch.Tensor,
    temperature: float,
    q_mask: torch.Tensor | None = None,
    pos_mask: torch.Tensor | None = None,
    neg_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Binary (logistic) NCE over all pairs, the reference form:

    L = - mean_{i,j} log sigma(q_i . k+_j / tau) - mean_{i,m} log(1 - sigma(q_i . k-_m / tau)).

    The [Nq, Np] and [Nq, Nn] similarity matrices are never materialised (see
    ``pairwise_logsigmoid_mean``): memory stays O(Nq + Nk) however many pairs there are.
    """
    q, k_pos, k_neg = _valid(q, q_mask), _valid(k_pos, pos_mask), _valid(k_neg, neg_mask)
    qn, kp, kn = F.normalize(q, dim=-1), F.normalize(k_pos, dim=-1), F.normalize(k_neg, dim=-1)
    # log(1 - sigma(s)) = log sigma(-s)
    return -pairwise_logsigmoid_mean(qn, kp, 1.0 / temperature) - pairwise_logsigmoid_mean(qn, kn, -1.0 / temperature)


def infonce_loss(
    q: torch.Tensor,
    k_pos: torch.Tensor,
    k_neg: torch.Tensor,
    temperature: float,
    q_mask: torch.Tensor | None = None,
    pos_mask: torch.Tensor | None = None,
    neg_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """K-sample softmax InfoNCE: every (query, positive key) pair against all negatives of that query.

    L = - mean_{i,j} log( exp(s_ij) / (exp(s_ij) + sum_m exp(s_im)) ), with K = 1 + N_neg samples.
    The log-sum-exp over negatives is computed once per query, so no [Nq, Np, Nn] tensor is formed.
    """
    q, k_pos, k_neg = _valid(q, q_mask), _valid(k_pos, pos_mask), _valid(k_neg, neg_mask)
    s_pos = similarity(q, k_pos, temperature)  # [Nq, Np]
    lse_neg = torch.logsumexp(similarity(q, k_neg, temperature), dim=1, keepdim=True)  # [Nq, 1]
    return (torch.logaddexp(s_pos, lse_neg) - s_pos).mean()


def infonce_estimate(loss: torch.Tensor | float, num_negatives: int) -> float:
    """The InfoNCE lower bound on mutual information in nats: log K - L, K = 1 + negatives (<= log K)."""
    return math.log(1 + num_negatives) - float(loss)


LOSS_FORMS = {"nce": nce_loss, "infonce": infonce_loss}


def contrastive_embeddings(
    encoder: nn.Module, momentum_encoder: nn.Module, batch: ContrastBatch
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Queries [Kp, W, D] from the online encoder on the positives; positive and negative keys from the
    momentum encoder (no gradient), through ``encoder.keys``. Step t reads (a_{t-1}, s_t)."""
    pos, neg = batch.positives, batch.negatives
    queries, _ = encoder(pos.inputs, (pos.init_h, pos.init_c))
    with torch.no_grad():
        pos_keys, _ = momentum_encoder(pos.inputs, (pos.init_h, pos.init_c))
        neg_keys, _ = momentum_encoder(neg.inputs, (neg.init_h, neg.init_c))
    return queries[:, :-1], encoder.keys(pos_keys[:, :-1]), encoder.keys(neg_keys[:, :-1])


def encoder_contrastive_loss(
    encoder: nn.Module,
    momentum_encoder: nn.Module,
    batch: ContrastBatch,
    form: str,
    temperature: float,
    step_mask: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> torch.Tensor:
    """The encoder's contrastive loss (``form`` = nce | infonce) over every valid step of the draw, or
    over the steps ``step_mask`` keeps of each side's valid mask. The similarities are computed in fp32
    even inside a bf16 autocast region (their cost is small next to the encoder passes)."""
    q, k_pos, k_neg = contrastive_embeddings(encoder, momentum_encoder, batch)
    pos_mask, neg_mask = batch.positives.mask, batch.negatives.mask
    if step_mask is not None:
        pos_mask, neg_mask = step_mask(pos_mask), step_mask(neg_mask)
    with torch.autocast(q.device.type, enabled=False):
        return LOSS_FORMS[form](q.float(), k_pos.float(), k_neg.float(), temperature, pos_mask, pos_mask, neg_mask)


def contrastive_weight(rule: str, coef: float, pos_return: torch.Tensor, neg_return: torch.Tensor) -> float:
    """w = clip(coef * (mean return of positives - mean return of negatives), 0, 1); CCM: w = coef.

    Returns are the mean per-step rewards the replay tags each trajectory with.
    """
    if rule == "constant":
        return float(coef)
    gap = float(pos_return.float().mean() - neg_return.float().mean())
    return min(max(coef * gap, 0.0), 1.0)
