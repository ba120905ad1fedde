"""Exact linear algebra on integers and rationals: Bareiss minors, LDL^T pivots, definiteness,
exact inverse, characteristic polynomial and the Routh-Hurwitz test.

Symmetric matrices are scaled to integer matrices (:mod:`certify.exact.dyadic`) and their
leading principal minors computed by fraction-free Bareiss elimination (every division
exact); Sylvester's criterion then decides positive definiteness.
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np

from certify.exact.dyadic import int_matrix, to_fraction_matrix

__all__ = ["bareiss_minors", "pivots_from_minors", "is_positive_definite_exact", "pd_int", "is_psd_exact",
           "psd_int", "det_pd", "exact_inverse", "pd_and_inv_diag", "pd_and_inv_diag_int", "quad",
           "charpoly_exact", "hurwitz_exact"]


def bareiss_minors(N):
    """Leading principal minors of an exactly symmetric integer matrix, Bareiss style.

    Returns the list ``[Delta_1, ..., Delta_k]`` up to and including the first
    non-positive minor (all ``n`` of them if the matrix is positive definite).
    `N` (nested lists of Python ints) is not modified.
    """
    n = len(N)
    a = [list(row) for row in N]
    minors = []
    prev = 1
    for k in range(n):
        piv = a[k][k]
        minors.append(piv)
        if piv <= 0:
            break
        rowk = a[k]
        for i in range(k + 1, n):
            ai = a[i]
            aik = ai[k]
            # symmetric: only the upper part j >= i is needed; mirror afterwards
            for j in range(i, n):
                v = (ai[j] * piv - aik * rowk[j]) // prev
                ai[j] = v
                a[j][i] = v
        prev = piv
    return minors


def pivots_from_minors(minors, scale_exp=0):
    """LDL^T pivots ``d_k = Delta_k / Delta_{k-1} / 2**scale_exp`` as Fractions."""
    out = []
    prev = 1
    den = 1 << scale_exp
    for m in minors:
        out.append(Fraction(m, prev * den))
        prev = m
    return out


def is_positive_definite_exact(M_fractions):
    """Decide positive definiteness of a symmetric rational matrix exactly.

    The matrix is scaled by the least common multiple of its denominators to an
    integer matrix, the leading principal minors are computed by fraction-free
    Bareiss elimination and returned as the :math:`L D L^T` pivots
    :math:`d_k = \\Delta_k / \\Delta_{k-1}` of the *unscaled* matrix. By
    Sylvester's criterion the matrix is positive definite iff every pivot is > 0.

    Parameters
    ----------
    M_fractions : sequence of sequences of Fraction or int
        Exactly symmetric square matrix (e.g. from :func:`to_fraction_matrix`).

    Returns
    -------
    pd : bool
        True iff the matrix is positive definite.
    pivots : list of Fraction
        Pivots ``d_1, d_2, ...``: all ``n`` of them if `pd`, otherwise up to and
        including the first non-positive one (elimination cannot proceed past a
        zero pivot, and one non-positive pivot already decides the answer).

    Raises
    ------
    ValueError
        If the matrix is empty, not square, has non-rational entries, or is not
        exactly symmetric.
    """
    try:
        rows = [list(r) for r in M_fractions]
    except TypeError:
        raise ValueError(f"`M_fractions` must be a square nested sequence, got {type(M_fractions).__name__}") from None
    n = len(rows)
    if n == 0 or any(len(r) != n for r in rows):
        raise ValueError(f"`M_fractions` must be a non-empty square matrix, got row lengths {[len(r) for r in rows]}")
    F = []
    for i, r in enumerate(rows):
        out = []
        for j, x in enumerate(r):
            if isinstance(x, (bool, np.bool_)) or not isinstance(x, (Fraction, int, np.integer)):
                raise ValueError(
                    f"`M_fractions` entries must be Fraction or int (exact), got {type(x).__name__} at [{i}][{j}]")
            # normalize to Python ints (NumPy integers would overflow inside the elimination)
            out.append(Fraction(int(x.numerator), int(x.denominator)) if isinstance(x, Fraction) else Fraction(int(x)))
        F.append(out)
    for i in range(n):
        for j in range(i + 1, n):
            if F[i][j] != F[j][i]:
                raise ValueError(
                    f"`M_fractions` must be exactly symmetric, got M[{i}][{j}] = {F[i][j]} != "
                    f"M[{j}][{i}] = {F[j][i]}")
    N, den = int_matrix(F)
    minors = bareiss_minors(N)
    pivots = []
    prev = 1
    for m in minors:
        pivots.append(Fraction(m, prev * den))
        prev = m
    pd = bool(len(minors) == n and minors[-1] > 0)
    return pd, pivots


def pd_int(N) -> tuple[bool, list]:
    """Exact PD test of a symmetric integer matrix (Sylvester via Bareiss)."""
    minors = bareiss_minors(N.tolist())
    return bool(len(minors) == N.shape[0] and minors[-1] > 0), minors


def is_psd_exact(M) -> bool:
    """Exact positive semidefiniteness of a symmetric rational matrix.

    Symmetric Gaussian elimination without pivoting: a PSD matrix with a zero
    diagonal entry has a zero row, and a pivot > 0 leaves a PSD Schur complement iff
    the matrix is PSD. Hence: a negative pivot -> not PSD; a zero pivot with a
    non-zero entry in its row -> not PSD; a zero pivot with a zero row -> drop it.

    Parameters
    ----------
    M : sequence of sequences of int or Fraction (or an object ndarray of them)
    """
    a = [[Fraction(x) for x in row] for row in (M.tolist() if isinstance(M, np.ndarray) else M)]
    n = len(a)
    for i in range(n):
        for j in range(i + 1, n):
            if a[i][j] != a[j][i]:
                raise ValueError(f"`M` must be exactly symmetric, got M[{i}][{j}] != M[{j}][{i}]")
    active = list(range(n))
    while active:
        k = active.pop(0)
        piv = a[k][k]
        if piv < 0:
            return False
        if piv == 0:
            if any(a[k][j] != 0 for j in active):
                return False
            continue
        for i in active:
            f = a[i][k] / piv
            if f:
                for j in active:
                    a[i][j] -= f * a[k][j]
    return True


def psd_int(N) -> bool:
    """PSD test: fast PD first, the exact PSD procedure only if that fails."""
    ok, _ = pd_int(N)
    return ok or is_psd_exact(N)


def det_pd(N):
    """``(pd, det)`` of a symmetric integer matrix (nested lists): ``pd`` is True iff every leading
    principal minor is positive (Sylvester, :func:`bareiss_minors`); ``det`` is then the determinant
    (otherwise None)."""
    minors = bareiss_minors(N)
    pd = len(minors) == len(N) and minors[-1] > 0
    return pd, (minors[-1] if pd else None)


def exact_inverse(M) -> list:
    """Exact inverse of a nonsingular rational matrix (Gauss-Jordan in :class:`fractions.Fraction`).

    Parameters
    ----------
    M : (n, n) array_like of float, or nested list of Fraction
        Floats are converted exactly (every float64 is a dyadic rational).

    Returns
    -------
    list of list of Fraction

    Raises
    ------
    ValueError
        If the matrix is singular (exactly).
    """
    if isinstance(M, list) and M and isinstance(M[0], list) and isinstance(M[0][0], Fraction):
        F = [list(r) for r in M]
    else:
        F = to_fraction_matrix(M, name="P")
    n = len(F)
    aug = [F[i] + [Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    for c in range(n):
        piv = next((r for r in range(c, n) if aug[r][c] != 0), None)
        if piv is None:
            raise ValueError("matrix is singular (exactly): no exact inverse")
        aug[c], aug[piv] = aug[piv], aug[c]
        p = aug[c][c]
        rowc = [v / p for v in aug[c]]
        aug[c] = rowc
        for r in range(n):
            if r != c and aug[r][c] != 0:
                fr = aug[r][c]
                aug[r] = [a - fr * b for a, b in zip(aug[r], rowc)]
    return [row[n:] for row in aug]


def pd_and_inv_diag(F, idx):
    """Exact PD test of a symmetric rational matrix and the diagonal entries of its inverse at ``idx``.

    ``(P^{-1})_ii = det(P without row/column i) / det(P)`` (Cramer), computed by
    fraction-free elimination on the common-denominator integer matrix.
    Returns ``(pd, {i: Fraction})`` (empty dict if not PD).
    """
    N, den = int_matrix(F)
    return pd_and_inv_diag_int(N, den, idx)


def pd_and_inv_diag_int(N, den, idx):
    """:func:`pd_and_inv_diag` for ``P = N / den`` (N symmetric integer matrix, den > 0)."""
    pd, det = det_pd(N)
    if not pd:
        return False, {}
    out = {}
    n = len(N)
    for i in idx:
        keep = [j for j in range(n) if j != i]
        sub = [[N[r][c] for c in keep] for r in keep]
        ok, dsub = det_pd(sub)   # a principal submatrix of a PD matrix is PD
        if not ok:  # pragma: no cover - impossible for PD N
            raise RuntimeError("internal: principal submatrix of a PD matrix is not PD")
        # P = N / den  =>  P^{-1} = den N^{-1},  (N^{-1})_ii = dsub / det
        out[i] = Fraction(dsub * den, det)
    return True, out


def quad(F, u):
    """Exact ``u^T F u`` for a nested-Fraction matrix and a sparse dict ``{index: Fraction}``."""
    s = Fraction(0)
    for i, ui in u.items():
        for j, uj in u.items():
            s += ui * F[i][j] * uj
    return s


def charpoly_exact(A) -> list:
    """Characteristic polynomial ``det(sI - A)`` of a rational matrix, coefficients high to low.

    Faddeev-LeVerrier in exact fractions: ``M_0 = 0, c_n = 1``,
    ``M_k = A M_{k-1} + c_{n-k+1} I``, ``c_{n-k} = -tr(A M_k) / k``.
    """
    n = len(A)
    I = [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    Mk = [[Fraction(0)] * n for _ in range(n)]
    coeffs = [Fraction(1)]
    c_prev = Fraction(1)
    for k in range(1, n + 1):
        AM = [[sum(A[i][l] * Mk[l][j] for l in range(n)) for j in range(n)] for i in range(n)]
        Mk = [[AM[i][j] + c_prev * I[i][j] for j in range(n)] for i in range(n)]
        AMk = [[sum(A[i][l] * Mk[l][j] for l in range(n)) for j in range(n)] for i in range(n)]
        c = -sum(AMk[i][i] for i in range(n)) / k
        coeffs.append(c)
        c_prev = c
    return coeffs


def hurwitz_exact(A) -> bool:
    """Exact decision whether every eigenvalue of a rational matrix has a negative real part.

    Routh array of the exact characteristic polynomial (monic): the polynomial is
    Hurwitz iff every entry of the first column is > 0 (a zero entry already means a
    root on or to the right of the imaginary axis).

    Parameters
    ----------
    A : array_like of float (converted exactly) or nested lists of Fraction
    """
    if isinstance(A, np.ndarray) or not isinstance(A[0][0], Fraction):
        A = [[Fraction(float(x)) for x in row] for row in np.asarray(A, dtype=np.float64)]
    c = charpoly_exact(A)
    n = len(c) - 1
    r0 = c[0::2]
    r1 = c[1::2]
    rows = [r0, r1 + [Fraction(0)] * (len(r0) - len(r1))]
    for _ in range(n - 1):
        a, b = rows[-2], rows[-1]
        if b[0] <= 0:
            return False
        new = [(b[0] * a[j + 1] - a[0] * b[j + 1]) / b[0] if j + 1 < len(a) else Fraction(0)
               for j in range(len(a) - 1)]
        new = new + [Fraction(0)] * (len(a) - len(new))
        rows.append(new)
    return all(r[0] > 0 for r in rows[: n + 1])

