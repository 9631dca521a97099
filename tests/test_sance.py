"""The reference SaNCE "nce" form against hand-computed values, and masking of padded steps."""

import math

import torch

from sami_ray.losses.contrastive import contrastive_weight, nce_loss


def _sig(x):
    return 1.0 / (1.0 + math.exp(-x))


def test_nce_matches_a_hand_computed_value():
    # unit vectors, so cosine = dot product; tau = 0.5
    q = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    k_pos = torch.tensor([[1.0, 0.0]])
    k_neg = torch.tensor([[0.0, 1.0]])
    # pos logits: q0.k+ = 1 -> 2, q1.k+ = 0 -> 0 ; neg logits: q0.k- = 0 -> 0, q1.k- = 1 -> 2
    expected = (
        -(math.log(_sig(2.0)) + math.log(_sig(0.0))) / 2 - (math.log(1 - _sig(0.0)) + math.log(1 - _sig(2.0))) / 2
    )
    got = nce_loss(q, k_pos, k_neg, temperature=0.5)
    assert abs(float(got) - expected) < 1e-6


def test_padded_steps_do_not_enter_the_loss():
    g = torch.Generator().manual_seed(0)
    q = torch.randn(3, 5, 6, generator=g)  # [K, T, D]
    kp = torch.randn(3, 5, 6, generator=g)
    kn = torch.randn(2, 5, 6, generator=g)
    qmask = torch.tensor([[1, 1, 1, 0, 0], [1, 1, 1, 1, 1], [1, 0, 0, 0, 0]], dtype=torch.bool)
    nmask = torch.tensor([[1, 1, 0, 0, 0], [1, 1, 1, 1, 0]], dtype=torch.bool)
    masked = nce_loss(q, kp, kn, 0.1, qmask, qmask, nmask)
    # garbage in the padding must change nothing
    q2, kp2, kn2 = q.clone(), kp.clone(), kn.clone()
    q2[~qmask] = 1e3
    kp2[~qmask] = -7.0
    kn2[~nmask] = 42.0
    assert torch.allclose(masked, nce_loss(q2, kp2, kn2, 0.1, qmask, qmask, nmask))
    # and equals the loss over only the valid vectors
    flat = nce_loss(q[qmask], kp[qmask], kn[nmask], 0.1)
    assert torch.allclose(masked, flat)
    # while counting padding would give a different value
    assert not torch.allclose(masked, nce_loss(q, kp, kn, 0.1))


def test_return_gap_weight_is_clipped():
    assert contrastive_weight("return_gap", 0.1, torch.tensor([3.0, 5.0]), torch.tensor([1.0])) == 0.1 * 3.0
    assert contrastive_weight("return_gap", 0.1, torch.tensor([1.0]), torch.tensor([2.0])) == 0.0
    assert contrastive_weight("return_gap", 1.0, torch.tensor([30.0]), torch.tensor([0.0])) == 1.0
    assert contrastive_weight("constant", 0.25, torch.tensor([0.0]), torch.tensor([9.0])) == 0.25
