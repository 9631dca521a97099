"""The log-K curse on correlated Gaussians with a known MI and the optimal critic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sami_ray.losses.estimators import gaussian_mi, gaussian_optimal_scores, infonce_bound, infonce_terms

KS = (2, 4, 16, 64, 256)


def test_infonce_bound_hand_values():
    assert infonce_bound(np.array([[0.0, 0.0]])) == pytest.approx(0.0)  # chance: log 2 - log 2
    assert infonce_bound(np.array([[50.0, 0.0, 0.0, 0.0]])) == pytest.approx(math.log(4))  # saturates at log K
    s = np.array([[1.0, 0.0], [0.0, 1.0]])
    assert infonce_bound(s) == pytest.approx(math.log(2) - 0.5 * (math.log1p(math.e**-1) + math.log1p(math.e)))


def test_gaussian_mi_formula():
    assert gaussian_mi(0.0, 3) == 0.0
    assert gaussian_mi(0.5, 2) == pytest.approx(-math.log(0.75))


@pytest.mark.parametrize("rho,dim", [(0.5, 1), (0.95, 10)])
def test_estimate_never_exceeds_log_k(rho, dim):
    rng = np.random.default_rng(0)
    for k in KS:
        terms = infonce_terms(gaussian_optimal_scores(rng, 2000, k, rho, dim))
        assert terms.max() <= math.log(k) + 1e-12  # every single row, not just the mean
        assert terms.mean() <= min(math.log(k), gaussian_mi(rho, dim)) + 4 * terms.std() / math.sqrt(len(terms))


def test_large_true_mi_is_capped_by_log_k():
    """True MI 11.6 nats: the estimate hugs log K (within 3%) and stays far below the truth."""
    rng = np.random.default_rng(1)
    true = gaussian_mi(0.95, 10)
    for k in KS:
        est = infonce_bound(gaussian_optimal_scores(rng, 2000, k, 0.95, 10))
        assert 0.97 * math.log(k) < est <= math.log(k)
        assert est < true - 5.0


def test_small_true_mi_is_recovered_at_large_k():
    """True MI 0.144 nats: the K = 256 estimate is within 0.03 nats; K = 2 is clearly lower (bias ~ MI/2)."""
    rng = np.random.default_rng(2)
    true = gaussian_mi(0.5, 1)
    big = infonce_terms(gaussian_optimal_scores(rng, 20000, 256, 0.5, 1))
    assert abs(big.mean() - true) < 0.03
    small = infonce_bound(gaussian_optimal_scores(rng, 20000, 2, 0.5, 1))
    assert small < true - 0.04
