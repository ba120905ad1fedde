"""Rodas5P coefficients: order conditions, consistency, L-stability (Steinebach, BIT 63, 2023)."""
import math

import numpy as np
import pytest

from hsim.ode.tableau import RODAS5P, _size, order_residuals, rooted_trees


def test_tree_counts():
    # number of rooted trees with q vertices, OEIS A000081: 1, 1, 2, 4, 9, 20
    assert [len(rooted_trees(q)) for q in range(1, 7)] == [1, 1, 2, 4, 9, 20]


def test_order_conditions_main_method_order_5():
    alpha, Gamma, b, _ = RODAS5P.classical()
    res = order_residuals(alpha, Gamma, b, 6)
    upto5 = [abs(v) for t, v in res.items() if _size(t) <= 5]
    order6 = [abs(v) for t, v in res.items() if _size(t) == 6]
    assert len(upto5) == 17 and max(upto5) < 1e-13
    assert max(order6) > 1e-3  # exactly order 5, not 6


def test_order_conditions_embedded_order_4():
    alpha, Gamma, _, b_hat = RODAS5P.classical()
    res = order_residuals(alpha, Gamma, b_hat, 5)
    assert max(abs(v) for t, v in res.items() if _size(t) <= 4) < 1e-13
    assert max(abs(v) for t, v in res.items() if _size(t) == 5) > 1e-5


def test_stage_times_and_time_coefficients():
    alpha, Gamma, _, _ = RODAS5P.classical()
    np.testing.assert_allclose(alpha.sum(axis=1), RODAS5P.c, atol=1e-13)   # c_i = sum_j alpha_ij
    np.testing.assert_allclose(Gamma.sum(axis=1), RODAS5P.d, atol=1e-13)   # d_i = sum_j gamma_ij
    np.testing.assert_allclose(np.diag(Gamma), RODAS5P.gamma, rtol=1e-13)


def _R(z):
    """Stability function R(z) = 1 + z b^T (I - z beta)^{-1} 1 (Hairer & Wanner IV.7)."""
    alpha, Gamma, b, _ = RODAS5P.classical()
    beta = alpha + Gamma
    return 1 + z * b @ np.linalg.solve(np.eye(8) - z * beta, np.ones(8))


def test_l_stability():
    assert abs(_R(-1e12)) < 1e-9
    for y in np.logspace(-2, 4, 50):
        assert abs(_R(1j * y)) <= 1 + 1e-12  # A-stable on the imaginary axis
    # stability function agrees with exp(z) to O(z^7): the method is order 6 on linear
    # constant-coefficient problems (used by the convergence test in test_solve.py)
    alpha, Gamma, b, _ = RODAS5P.classical()
    beta = alpha + Gamma
    for k in range(6):
        assert b @ np.linalg.matrix_power(beta, k) @ np.ones(8) == pytest.approx(1 / math.factorial(k + 1), abs=1e-13)
    assert abs(b @ np.linalg.matrix_power(beta, 6) @ np.ones(8) - 1 / math.factorial(7)) > 1e-6
