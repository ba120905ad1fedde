"""Exact rational verification (certify.exact): known answers on both sides of every boundary.

Every expected value below is analytic (derivation in the comment next to it).
"""
import math
from fractions import Fraction

import numpy as np
import pytest

from certify.exact import (
    Verification,
    is_positive_definite_exact,
    symmetrize_exact,
    to_fraction_matrix,
    verify_cqlf,
)


# ---------------------------------------------------------------------------
# to_fraction_matrix / symmetrize_exact
# ---------------------------------------------------------------------------
def test_to_fraction_matrix_is_exact():
    F = to_fraction_matrix(np.array([[0.1, -2.5], [1e-300, 6.18e12]]))
    # 0.1 is the dyadic rational 3602879701896397 / 2**55 (IEEE 754 round-to-nearest)
    assert F[0][0] == Fraction(3602879701896397, 2**55)
    assert F[0][1] == Fraction(-5, 2)
    assert F[1][1] == Fraction(6180000000000)
    assert float(F[1][0]) == 1e-300 and F[1][0] != 0
    assert all(isinstance(x, Fraction) for row in F for x in row)


@pytest.mark.parametrize("bad, match", [
    (np.array([[1.0, np.nan], [0.0, 1.0]]), r"`M` must be finite, got M\[0, 1\] = nan"),
    (np.array([[1.0, 0.0], [np.inf, 1.0]]), r"`M` must be finite, got M\[1, 0\] = inf"),
    (np.ones(3), r"`M` must be a 2-D array, got 1-D with shape \(3,\)"),
    (np.ones((2, 3)), r"`M` must be square, got shape \(2, 3\)"),
])
def test_to_fraction_matrix_rejects(bad, match):
    with pytest.raises(ValueError, match=match):
        to_fraction_matrix(bad)


def test_to_fraction_matrix_names_the_argument():
    with pytest.raises(ValueError, match=r"`P` must be square"):
        to_fraction_matrix(np.ones((2, 3)), name="P")


def test_symmetrize_exact_mirrors_upper_triangle_without_averaging():
    P = np.array([[1.0, 2.0, 3.0], [99.0, 4.0, 5.0], [-7.0, 0.1, 6.0]])
    S = symmetrize_exact(P)
    np.testing.assert_array_equal(S, [[1.0, 2.0, 3.0], [2.0, 4.0, 5.0], [3.0, 5.0, 6.0]])
    assert np.array_equal(S, S.T)
    # nested Fraction lists keep their type and exact values
    F = symmetrize_exact([[Fraction(1), Fraction(1, 3)], [Fraction(7), Fraction(2)]])
    assert F == [[1, Fraction(1, 3)], [Fraction(1, 3), 2]]


# ---------------------------------------------------------------------------
# is_positive_definite_exact
# ---------------------------------------------------------------------------
def test_psd_but_singular_is_not_pd():
    # [[1, 1], [1, 1]] = v v^T with v = (1, 1): eigenvalues 0 and 2; d_2 = det / d_1 = 0 exactly
    pd, piv = is_positive_definite_exact([[1, 1], [1, 1]])
    assert pd is False
    assert piv == [1, 0]


def test_tridiagonal_laplacian_pivots():
    # tridiag(-1, 2, -1) of order n has leading minors Delta_k = k + 1, so d_k = (k + 1) / k
    pd, piv = is_positive_definite_exact([[2, -1, 0], [-1, 2, -1], [0, -1, 2]])
    assert pd is True
    assert piv == [Fraction(2), Fraction(3, 2), Fraction(4, 3)]


def _superfactorial(n):  # c_n = prod_{i=1}^{n-1} i!
    return math.prod(math.factorial(i) for i in range(1, n))


@pytest.mark.parametrize("n", [1, 5, 12])
def test_hilbert_matrices_are_pd_with_known_determinant(n):
    # Hilbert matrix H_ij = 1/(i+j-1) is PD (Gram matrix of x^k on [0, 1]);
    # det H_n = c_n^4 / c_{2n} with c_n = prod_{i<n} i! (Hilbert 1894; Cauchy determinant).
    H = [[Fraction(1, i + j + 1) for j in range(n)] for i in range(n)]
    pd, piv = is_positive_definite_exact(H)
    assert pd is True and len(piv) == n and all(p > 0 for p in piv)
    assert math.prod(piv) == Fraction(_superfactorial(n) ** 4, _superfactorial(2 * n))


def test_relative_min_eigenvalue_1e_300_is_classified_exactly():
    # [[1, 1], [1, 1 + d]] has det = d and trace 2 + d: min eigenvalue ~ d/2 (d = 1e-300 relative)
    d = Fraction(1, 10**300)
    pd, piv = is_positive_definite_exact([[1, 1], [1, 1 + d]])
    assert pd is True and piv == [1, d]
    pd, piv = is_positive_definite_exact([[1, 1], [1, 1 - d]])
    assert pd is False and piv == [1, -d]


def test_numpy_integer_input_does_not_overflow():
    # [[a, a-1], [a-1, a]] with a = 2^62: det = 2a - 1 > 0 (PD), but a^2 overflows int64
    a = 2**62
    pd, piv = is_positive_definite_exact(np.array([[a, a - 1], [a - 1, a]], dtype=np.int64))
    assert pd is True and piv == [a, Fraction(2 * a - 1, a)]


def test_negative_leading_pivot_stops_early():
    pd, piv = is_positive_definite_exact([[1, 0, 0], [0, -3, 0], [0, 0, 5]])
    assert pd is False and piv == [1, -3]


@pytest.mark.parametrize("M, match", [
    ([[1, 2], [3, 4]], r"must be exactly symmetric, got M\[0\]\[1\] = 2 != M\[1\]\[0\] = 3"),
    ([[1.0, 0], [0, 1]], r"entries must be Fraction or int \(exact\), got float at \[0\]\[0\]"),
    ([[1, 0]], r"must be a non-empty square matrix"),
    ([], r"must be a non-empty square matrix"),
])
def test_is_positive_definite_exact_rejects(M, match):
    with pytest.raises(ValueError, match=match):
        is_positive_definite_exact(M)


# ---------------------------------------------------------------------------
# verify_cqlf: boundaries with analytic answers
# ---------------------------------------------------------------------------
def _A(a):
    return np.array([[[-1.0, a], [0.0, -1.0]]])


def test_vertex_boundary_is_exact():
    # A = [[-1, a], [0, -1]], P = I: -(A^T P + P A) = [[2, -a], [-a, 2]] is PD iff |a| < 2
    inside = verify_cqlf(np.eye(2), _A(2.0 - 2.0**-50))
    assert inside.ok and inside.reason == "" and inside.vertex_ok == [True]
    on = verify_cqlf(np.eye(2), _A(2.0))
    assert not on.ok and on.vertex_ok == [False]
    assert on.reason == "vertex 0 (rho = 1): A^T P + P A is not negative definite (pivot 2 = 0 (exactly))"
    past = verify_cqlf(np.eye(2), _A(2.0 + 2.0**-50))
    assert not past.ok and "pivot 2 = -" in past.reason


def test_decay_rate_boundary_is_exact():
    # a = 1: -(A^T + A + 2 alpha I) = [[2 - 2 alpha, -1], [-1, 2 - 2 alpha]] is PD iff alpha < 1/2
    below = verify_cqlf(np.eye(2), _A(1.0), decay_rate=0.5 - 2.0**-40)
    assert below.ok and below.decay_rate_verified and below.reason == ""
    at = verify_cqlf(np.eye(2), _A(1.0), decay_rate=0.5)
    assert at.ok and not at.decay_rate_verified           # Eq. 32 holds, the rate 1/2 does not
    assert at.reason.startswith("decay rate not verified: vertex 0 (rho = 1)")
    assert "pivot 2 = 0 (exactly)" in at.reason
    zero = verify_cqlf(np.eye(2), _A(1.0))
    assert zero.decay_rate == 0.0 and zero.decay_rate_verified == zero.ok is True


def test_P_perturbed_past_its_min_eigenvalue_fails():
    # P = [[2, 1], [1, 1]]: eigenvalues (3 -+ sqrt 5)/2, lambda_min = 0.381966...
    # With A = -I, -(A^T P + P A) = 2 P, so P - c I certifies A iff c < lambda_min.
    A = -np.eye(2)[None]
    P = np.array([[2.0, 1.0], [1.0, 1.0]])
    assert verify_cqlf(P, A).ok
    lam = (3 - math.sqrt(5)) / 2
    assert verify_cqlf(P - 0.3819 * np.eye(2), A).ok                       # 0.3819 < lambda_min
    bad = verify_cqlf(P - 0.382 * np.eye(2), A)                            # 0.382 > lambda_min
    assert 0.3819 < lam < 0.382
    assert not bad.ok and bad.reason.startswith("P is not positive definite (pivot 2 = -")
    assert bad.min_eig_P < 0


def test_off_diagonal_scaled_until_a_vertex_fails():
    # A = diag(-1, -3), P = [[1, b], [b, 1]]: A^T P + P A = [[-2, -4b], [-4b, -6]] is ND iff
    # 16 b^2 < 12, i.e. |b| < sqrt(3)/2 = 0.8660254...; P itself stays PD for |b| < 1.
    A = np.array([[[-1.0, 0.0], [0.0, -3.0]]])
    ok = verify_cqlf(np.array([[1.0, 0.866], [0.866, 1.0]]), A)
    assert ok.ok
    bad = verify_cqlf(np.array([[1.0, 0.8661], [0.8661, 1.0]]), A)
    assert not bad.ok and bad.reason.startswith("vertex 0 (rho = 1): A^T P + P A is not negative definite")
    assert bad.min_eig_P > 0 and bad.max_vertex_eig >= 0


def test_unstable_vertex_fails_and_is_named():
    # an anti-Hurwitz vertex (eigenvalues +1, +1) can never satisfy A^T P + P A < 0 with P > 0
    V = np.array([[[-1.0, 0.0], [0.0, -1.0]], [[-1.0, 0.0], [0.0, -2.0]], [[1.0, 0.0], [0.0, 1.0]]])
    v = verify_cqlf(np.eye(2), V)
    assert not v.ok and v.vertex_ok == [True, True, False] and v.worst_vertex == 2
    assert v.reason.startswith("vertex 2 (rho = 3): A^T P + P A is not negative definite (pivot 1 = -2)")


def test_graded_matrices_beyond_float_resolution():
    # P = diag(1, 2^-80) with an off-diagonal 2^-41: det = 2^-80 - 2^-82 > 0, but float eigvalsh
    # of P has absolute error ~1e-16 and cannot resolve lambda_min ~ 2^-80 ~ 8e-25.
    P = np.array([[1.0, 2.0**-41], [2.0**-41, 2.0**-80]])
    A = np.array([[[-1.0, 0.0], [0.0, -1.0]]])        # A^T P + P A = -2 P
    v = verify_cqlf(P, A)
    assert v.ok
    assert 0.0 < v.min_eig_P < 1e-24                 # graded-accurate estimate, consistent with exact sign
    P_bad = np.array([[1.0, 2.0**-40], [2.0**-40, 2.0**-80]])   # det = 2^-80 - 2^-80 = 0 exactly
    b = verify_cqlf(P_bad, A)
    assert not b.ok and b.reason == "P is not positive definite (pivot 2 = 0 (exactly))"


def test_symmetrize_flag():
    A = np.array([[[-1.0, 0.0], [0.0, -1.0]]])
    P = np.array([[1.0, 0.0], [0.5, 1.0]])          # upper triangle is the identity
    v = verify_cqlf(P, A)
    assert v.ok and v.symmetrized
    strict = verify_cqlf(P, A, symmetrize=False)
    assert not strict.ok
    assert strict.reason == "P is not exactly symmetric (P[1, 0] = 0.5 != P[0, 1] = 0.0)"


def test_verification_fields_and_dict():
    V = np.array([[[-1.0, 0.0], [0.0, -3.0]], [[-2.0, 0.0], [0.0, -1.0]]])
    v = verify_cqlf(np.eye(2), V, decay_rate=0.25)
    assert isinstance(v, Verification)
    assert v.ok and v.decay_rate_verified and v.n == 2 and v.n_vertices == 2
    # A^T + A = diag(-2, -6), diag(-4, -2): largest eigenvalues -2 and -2
    assert v.max_vertex_eig == pytest.approx(-2.0, rel=1e-12)
    assert v.min_eig_P == pytest.approx(1.0, rel=1e-12)
    assert v.seconds >= 0.0
    d = v.to_dict()
    assert d["ok"] is True and d["vertex_ok"] == [True, True] and d["decay_rate"] == 0.25


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------
def test_vertices_shape_message():
    with pytest.raises(ValueError, match=r"^`vertices` must have shape \(r, n, n\) matching P \(8, 8\), "
                                         r"got \(64, 7, 7\)$"):
        verify_cqlf(np.eye(8), np.zeros((64, 7, 7)))


@pytest.mark.parametrize("P, V, kw, match", [
    (np.eye(2), np.zeros((0, 2, 2)), {}, r"`vertices` must contain at least one vertex matrix, got shape \(0, 2, 2\)"),
    (np.eye(2), np.full((1, 2, 2), np.nan), {}, r"`vertices` must be finite, got vertices\[0, 0, 0\] = nan"),
    (np.ones((2, 3)), np.zeros((1, 2, 2)), {}, r"`P` must be square, got shape \(2, 3\)"),
    (np.array([[1.0, np.inf], [0.0, 1.0]]), np.zeros((1, 2, 2)), {}, r"`P` must be finite"),
    (np.eye(2), -np.eye(2)[None], {"decay_rate": -1.0}, r"`decay_rate` must be finite and >= 0 \[1/s\], got -1.0"),
    (np.eye(2), -np.eye(2)[None], {"decay_rate": float("nan")}, r"`decay_rate` must be finite and >= 0"),
])
def test_verify_cqlf_rejects(P, V, kw, match):
    with pytest.raises(ValueError, match=match):
        verify_cqlf(P, V, **kw)
