r"""Exact rational verification of common quadratic Lyapunov functions.

This module is the only place in the project that may produce the word
"certified". It decides, in exact rational arithmetic, the conditions of
Eq. 32 of the paper (Boyd, El Ghaoui, Feron & Balakrishnan 1994, *Linear
Matrix Inequalities in System and Control Theory*, SIAM, Sec. 5.1),

.. math::

    P = P^T \succ 0, \qquad -(A_\rho^T P + P A_\rho) \succ 0
    \quad (\rho = 1, \dots, r),

and, optionally, the decay-rate condition
:math:`-(A_\rho^T P + P A_\rho + 2 \alpha P) \succ 0`, which gives
:math:`V(e) = e^T P e` with :math:`\dot V \le -2 \alpha V` and hence
:math:`|e(t)| \le \sqrt{\kappa(P)}\, e^{-\alpha t} |e(0)|` for every convex
combination of the vertices.

Why an exact check
------------------
An SDP solver returns a floating-point matrix that satisfies the LMIs only up
to its tolerances. As the YALMIP note "Strict inequalities"
(https://yalmip.github.io/inside/strictinequalities/) puts it, solvers only
promise solutions that are numerically close to feasible (tolerances ~1e-8),
they use infeasible interior-point methods that need not approach the optimum
from inside the feasible set, and a strict inequality has to be replaced by an
explicit margin. A "feasible" floating-point solution can therefore violate
Eq. 32, and an inaccurate solve may look fine in floating point. Float
eigenvalues do not settle the question either: ``numpy.linalg.eigvalsh`` is
only normwise backward stable, so an eigenvalue near zero of a matrix whose
entries span 1e-6 .. 1e13 has no reliable sign. Here every float is converted
*exactly* (a float64 is a dyadic rational ``m * 2**e``), the matrices
:math:`A^T P + P A` are formed without rounding, and positive definiteness is
decided by Sylvester's criterion on exactly computed leading principal minors.

Algorithm
---------
A symmetric matrix :math:`M` is positive definite iff every pivot of its
:math:`L D L^T` factorization (without pivoting) is positive, and these pivots
are :math:`d_k = \Delta_k / \Delta_{k-1}` with :math:`\Delta_k` the leading
principal minors (:math:`\Delta_0 = 1`). For dyadic input the matrix is
multiplied by a common power of two to become an integer matrix, and the minors
are computed with fraction-free Bareiss elimination (every division is exact),
so only Python integers are involved; they grow to a few thousand bits for
8 x 8 matrices with entries spanning 1e-6 .. 1e13, which is cheap.

Conventions
-----------
Pivots are numbered from 1 (``pivot k`` is :math:`d_k`); vertices are numbered
from 0 like Python indices, and messages also give the paper's
:math:`\rho = \text{index} + 1`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import scipy.linalg

from certify.exact.dyadic import (as_float_square, ceil_float, dyadic, dyadic_matrix, floor_float, pow2,
                                   to_fraction_matrix)
from certify.exact.linalg import bareiss_minors, is_positive_definite_exact, pivots_from_minors

__all__ = [
    "floor_float",
    "ceil_float",
    "rounding_margins",
    "to_fraction_matrix",
    "symmetrize_exact",
    "is_positive_definite_exact",
    "verify_cqlf",
    "Verification",
]


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------


def _as_vertices(vertices, n):
    """Float64 (r, n, n) array of finite vertex matrices matching an n x n P."""
    try:
        V = np.array(vertices, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"`vertices` must be a real array of shape (r, {n}, {n}), got {type(vertices).__name__}") from None
    if V.ndim == 3 and V.shape[0] == 0:
        raise ValueError(f"`vertices` must contain at least one vertex matrix, got shape {V.shape}")
    if V.ndim != 3 or V.shape[1:] != (n, n):
        raise ValueError(
            f"`vertices` must have shape (r, n, n) matching P ({n}, {n}), got {V.shape}")
    bad = ~np.isfinite(V)
    if bad.any():
        p, i, j = map(int, np.argwhere(bad)[0])
        raise ValueError(f"`vertices` must be finite, got vertices[{p}, {i}, {j}] = {float(V[p, i, j])!r}")
    return V


def _check_decay_rate(decay_rate):
    try:
        a = float(decay_rate)
    except (TypeError, ValueError):
        raise ValueError(f"`decay_rate` must be a real number [1/s], got {decay_rate!r}") from None
    if not math.isfinite(a) or a < 0.0:
        raise ValueError(f"`decay_rate` must be finite and >= 0 [1/s], got {decay_rate!r}")
    return a


# ---------------------------------------------------------------------------
# exact conversions
# ---------------------------------------------------------------------------






def symmetrize_exact(P):
    """Mirror the upper triangle of `P` onto the lower triangle.

    No averaging and no rounding: ``S[i, j] = S[j, i] = P[i, j]`` for ``i <= j``,
    so the result is exactly symmetric and its upper triangle is bit-identical to
    that of `P`.

    Parameters
    ----------
    P : array_like, shape (n, n) or nested list of Fraction
        Square matrix. A NumPy array (float64) or a nested list (e.g. of Fractions).

    Returns
    -------
    ndarray or list of list
        Same kind as the input (float64 array for array input, nested list otherwise).
    """
    if isinstance(P, list):
        n = len(P)
        if any(len(row) != n for row in P):
            raise ValueError(f"`P` must be square, got row lengths {[len(row) for row in P]}")
        return [[P[min(i, j)][max(i, j)] for j in range(n)] for i in range(n)]
    arr = as_float_square("P", P)
    return np.triu(arr) + np.triu(arr, 1).T






# ---------------------------------------------------------------------------
# exact positive definiteness
# ---------------------------------------------------------------------------






# ---------------------------------------------------------------------------
# CQLF verification
# ---------------------------------------------------------------------------
@dataclass
class Verification:
    """Outcome of :func:`verify_cqlf`.

    Attributes
    ----------
    ok : bool
        True iff, exactly, ``P = P^T > 0`` and ``-(A^T P + P A) > 0`` for every vertex.
    reason : str
        Empty if everything requested was verified; otherwise names the first
        failing item, e.g. ``"vertex 16 (rho = 17): A^T P + P A is not negative
        definite (pivot 5 = -3.1e-07)"``.
    min_eig_P : float
        Smallest eigenvalue of P, float estimate for reporting (not a proof). For an
        exactly PD P it is ``1 / lambda_max(P^{-1})`` (NumPy ``eigvalsh`` after an
        exact power-of-two equilibration), which keeps relative accuracy for the
        graded SI matrices where plain ``eigvalsh`` returns noise of either sign;
        otherwise ``min(eigvalsh(P)[0], 0)``.
    max_vertex_eig : float
        Max over vertices of the largest eigenvalue of ``A^T P + P A`` [same units
        as P times 1/s], float estimate computed the same way (negative for vertices
        proven negative definite, clamped to >= 0 for vertices that failed).
    worst_vertex : int
        Index of the first vertex failing the exact test if any fails, otherwise
        the vertex attaining `max_vertex_eig`.
    vertex_ok : list of bool
        Exact result per vertex for ``-(A^T P + P A) > 0`` (all False, i.e. not
        established, when P itself fails and the vertices are not tested).
    decay_rate : float
        Decay rate that was checked [1/s] (0 if none).
    decay_rate_verified : bool
        True iff ``P > 0`` and ``-(A^T P + P A + 2 decay_rate P) > 0`` exactly for
        every vertex (for ``decay_rate == 0`` this equals `ok`).
    seconds : float
        Wall-clock time of the verification [s].
    symmetrized : bool
        True if the input P was not exactly symmetric and its upper triangle was
        mirrored (only possible with ``symmetrize=True``).
    n : int
        State dimension.
    n_vertices : int
        Number of vertices r.
    complete : bool
        True: the proof covers the whole claimed set (a common P covers its whole box).
    rounding_margin : bool
        True if the tests carried the exact margins of a vertex radius (:func:`rounding_margins`).
    """

    ok: bool
    reason: str
    min_eig_P: float
    max_vertex_eig: float
    worst_vertex: int
    vertex_ok: list = field(default_factory=list)
    decay_rate: float = 0.0
    decay_rate_verified: bool = False
    seconds: float = 0.0
    symmetrized: bool = False
    n: int = 0
    n_vertices: int = 0
    complete: bool = True
    rounding_margin: bool = False

    def to_dict(self) -> dict:
        """JSON-serializable summary."""
        return {
            "ok": bool(self.ok), "reason": self.reason, "min_eig_P": float(self.min_eig_P),
            "max_vertex_eig": float(self.max_vertex_eig), "worst_vertex": int(self.worst_vertex),
            "vertex_ok": [bool(v) for v in self.vertex_ok], "decay_rate": float(self.decay_rate),
            "decay_rate_verified": bool(self.decay_rate_verified), "seconds": float(self.seconds),
            "symmetrized": bool(self.symmetrized), "n": int(self.n), "n_vertices": int(self.n_vertices),
            "complete": bool(self.complete), "rounding_margin": bool(self.rounding_margin),
        }


def _lambda_min_pd(M):
    """Float estimate of the smallest eigenvalue of a symmetric matrix known to be PD.

    ``eigvalsh`` has absolute error ~ 1e-16 ||M||, which is noise for the smallest
    eigenvalue of a graded matrix (SI Lyapunov matrices have entries from ~1e-18 to
    ~1e11). The largest eigenvalue, in contrast, is computed to high relative
    accuracy, so lambda_min(M) = 1 / lambda_max(M^{-1}) with the inverse formed after
    an exact power-of-two diagonal equilibration (Cholesky is accurate for
    equilibrated PD matrices). Falls back to ``eigvalsh`` if Cholesky fails in floats.
    """
    d = np.diag(M)
    if np.any(d <= 0.0):
        return float(np.linalg.eigvalsh(M)[0])
    s = np.ldexp(1.0, -np.round(0.5 * np.log2(d)).astype(int))
    H = M * s[:, None] * s[None, :]
    try:
        c = scipy.linalg.cho_factor(H, lower=True, check_finite=False)
        Hinv = scipy.linalg.cho_solve(c, np.eye(M.shape[0]), check_finite=False)
    except (np.linalg.LinAlgError, ValueError):
        return float(np.linalg.eigvalsh(M)[0])
    Minv = Hinv * s[:, None] * s[None, :]
    top = float(np.linalg.eigvalsh(0.5 * (Minv + Minv.T))[-1])
    if not (math.isfinite(top) and top > 0.0):
        return float(np.linalg.eigvalsh(M)[0])
    return 1.0 / top


def _float_diagnostics(Ps, V, P_pd, vertex_ok):
    """Reporting numbers ``(min_eig_P, lam_max per vertex)`` consistent with the exact signs.

    Where the exact test proved definiteness, the graded-accurate estimate
    :func:`_lambda_min_pd` is used; elsewhere ``eigvalsh``, clamped to the sign that
    the exact test established (lambda_min(P) <= 0 if P is not PD, lambda_max >= 0
    for a vertex whose A^T P + P A is not negative definite). If P is not PD the
    vertices were not tested and their plain ``eigvalsh`` values are reported.
    """
    S = np.einsum("pji,jk->pik", V, Ps)
    S = S + np.swapaxes(S, 1, 2)
    if P_pd:
        min_eig = _lambda_min_pd(Ps)
    else:
        min_eig = min(float(np.linalg.eigvalsh(Ps)[0]), 0.0)
    lam = np.empty(V.shape[0])
    for p in range(V.shape[0]):
        if not P_pd:                      # vertices were not tested exactly
            lam[p] = float(np.linalg.eigvalsh(S[p])[-1])
        elif vertex_ok[p]:
            lam[p] = -_lambda_min_pd(-S[p])
        else:
            lam[p] = max(float(np.linalg.eigvalsh(S[p])[-1]), 0.0)
    return min_eig, lam


def _fmt_pivot(pivots):
    k = len(pivots)
    return f"pivot {k} = {float(pivots[-1]):.3g}" if pivots[-1] != 0 else f"pivot {k} = 0 (exactly)"


def _vertex_label(p):
    return f"vertex {p} (rho = {p + 1})"


def rounding_margins(P, radius, M_float=None, *, exp_scale: int = 0):
    r"""Exact diagonal margins that cover every perturbation of the vertices within `radius`.

    For ``|A_true - A| <= R`` entrywise, ``E = dA^T P + P dA`` satisfies ``|E| <= B``
    entrywise with ``B = R^T |P| + |P| R`` (symmetric, nonnegative), and for every
    diagonal ``D = diag(d) > 0``, ``x^T E x <= sum_ij B_ij |x_i| |x_j|
    <= sum_i x_i^2 sum_j B_ij d_j / d_i`` (from ``2|ab| <= a^2 d_j/d_i + b^2 d_i/d_j``).
    So ``A_true^T P + P A_true <= A^T P + P A + diag(m)`` with
    ``m_i = sum_j B_ij d_j / d_i``: if ``-(A^T P + P A + 2 alpha P) - diag(m) > 0``
    exactly, the true vertex satisfies the LMI too. ``d_i`` are powers of two near
    ``|M_ii|^(-1/2)`` (``M`` the float Lyapunov matrix; any positive choice is valid,
    this one keeps the margin relative to each state's scale).

    Parameters
    ----------
    P : (n, n) float array (exactly symmetric)
    radius : (n, n) float array, ``>= 0``
    M_float : (n, n) float array, optional
        Float estimate of ``A^T P + P A`` (chooses ``d``); default ``d = 1``.

    Returns
    -------
    list of Fraction
        ``m_i`` (exact).
    """
    R = np.asarray(radius, dtype=np.float64)
    n = R.shape[0]
    if R.shape != (n, n) or not np.all(np.isfinite(R)) or np.any(R < 0):
        raise ValueError(f"`radius` must be a finite nonnegative ({n}, {n}) array")
    if not np.any(R):
        return [Fraction(0)] * n
    Pa, pexp = dyadic_matrix(np.abs(np.asarray(P, dtype=np.float64)))
    Ri, rexp = dyadic_matrix(R)
    return margins_int(Pa, pexp, Ri, rexp, M_float)




def margins_int(Pa, pexp: int, Ri, rexp: int, M_float=None) -> list:
    """:func:`rounding_margins` on exact data: ``|P| = Pa 2^pexp``, ``R = Ri 2^rexp`` (object int arrays >= 0)."""
    n = Pa.shape[0]
    Bi = Ri.T.dot(Pa) + Pa.dot(Ri)            # B = Bi 2^(pexp + rexp), exact integers
    if M_float is None:
        k = [0] * n
    else:
        dg = np.abs(np.diag(np.asarray(M_float, dtype=np.float64)))
        k = [int(-round(0.5 * math.log2(v))) if v > 0 and math.isfinite(v) else 0 for v in dg]
    kmin = min(k)
    out = []
    for i in range(n):
        S = sum(int(Bi[i, j]) << (k[j] - kmin) for j in range(n))
        out.append(S * pow2(kmin - k[i] + pexp + rexp))
    return out


def subtract_diagonal(N, e: int, m):
    """``(N2, den)``: the integer matrix ``N2 = den (N - diag(m) 2^-e)``, i.e. ``den 2^-e (N 2^e - diag(m))``.

    ``N`` is an object array of Python ints, ``m`` a list of nonnegative Fractions with
    power-of-two denominators (as :func:`margins_int` returns); ``den`` is a power of two.
    ``N2`` has the definiteness of ``N 2^e - diag(m)``.
    """
    mm = [x * pow2(-e) for x in m]               # N - diag(m 2^-e), then clear the denominators
    den = max(x.denominator for x in mm)
    out = N * den
    for i, x in enumerate(mm):
        out[i, i] -= x.numerator * (den // x.denominator)
    return out, den


def verify_cqlf(P, vertices, *, decay_rate=0.0, symmetrize=True, radius=None):
    """Verify a common quadratic Lyapunov function exactly (Eq. 32).

    Checks, in exact rational arithmetic on the given float64 data,

    * ``P = P^T > 0``;
    * ``-(A^T P + P A) > 0`` for every vertex ``A`` (Eq. 32), and
    * if ``decay_rate > 0``: ``-(A^T P + P A + 2 decay_rate P) > 0`` for every
      vertex, with `decay_rate` converted exactly.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Candidate Lyapunov matrix in the coordinates of `vertices` (SI error
        coordinates for the T-S models).
    vertices : array_like, shape (r, n, n)
        Vertex matrices ``A_rho`` [1/s and mixed SI units].
    decay_rate : float, optional
        Decay rate alpha to check [1/s], ``>= 0``. Default 0 (Eq. 32 only).
    symmetrize : bool, optional
        If True (default) the upper triangle of `P` is mirrored onto the lower one
        (:func:`symmetrize_exact`) and the mirrored matrix is what is verified; the
        flag ``symmetrized`` of the result records whether that changed `P`. If
        False, a `P` that is not exactly symmetric fails (use this to re-check a
        stored certificate, where the stored matrix is the claim).
    radius : array_like, shape (r, n, n), optional
        Entrywise bound ``|A_true - A_rho| <= radius[rho]`` of the difference between
        the stored vertices and the exact ones (from :mod:`certify.exact.rigorous`). With it,
        every test is made with the exact margin of :func:`rounding_margins`, so a
        pass proves the LMIs for every matrix within the radius. Default: none (the
        stored vertices are the claim).

    Returns
    -------
    Verification

    Raises
    ------
    ValueError
        For a non-square, empty or non-finite `P`, `vertices` not of shape
        (r, n, n) with r >= 1 matching `P`, non-finite vertices, or a negative or
        non-finite `decay_rate`.
    """
    t0 = time.perf_counter()
    Pf = as_float_square("P", P)
    n = Pf.shape[0]
    V = _as_vertices(vertices, n)
    alpha = _check_decay_rate(decay_rate)
    r = V.shape[0]

    Ps = np.triu(Pf) + np.triu(Pf, 1).T
    asym = not np.array_equal(Ps, Pf)
    if asym and not symmetrize:
        i, j = map(int, np.argwhere(Ps != Pf)[0])
        return Verification(
            ok=False, reason=f"P is not exactly symmetric (P[{i}, {j}] = {float(Pf[i, j])!r} != P[{j}, {i}] = {float(Pf[j, i])!r})",
            min_eig_P=float(np.linalg.eigvalsh(Ps)[0]), max_vertex_eig=float("nan"), worst_vertex=-1,
            vertex_ok=[False] * r, decay_rate=alpha, decay_rate_verified=False,
            seconds=time.perf_counter() - t0, symmetrized=False, n=n, n_vertices=r)

    # exact integer data: P = Pi 2^-ep, A_p = Ai_p 2^-ea, alpha = ai 2^-eal
    Pi, ep = dyadic_matrix(Ps)
    Ai, ea = dyadic_matrix(V)
    ai, eal = dyadic(alpha)
    ep, ea, eal = -ep, -ea, -eal
    margins = None
    if radius is not None:
        Rad = np.asarray(radius, dtype=np.float64)
        if Rad.shape != V.shape or not np.all(np.isfinite(Rad)) or np.any(Rad < 0):
            raise ValueError(f"`radius` must be a finite nonnegative array of shape {V.shape}, got shape {Rad.shape}")
        if np.any(Rad):
            S_f = np.einsum("pji,jk->pik", V, Ps)
            S_f = S_f + np.swapaxes(S_f, 1, 2)
            margins = [rounding_margins(Ps, Rad[p], S_f[p]) if np.any(Rad[p]) else None for p in range(r)]

    minors = bareiss_minors(Pi.tolist())
    if len(minors) < n or minors[-1] <= 0:
        piv = pivots_from_minors(minors, ep)
        min_eig, lam_max = _float_diagnostics(Ps, V, False, [False] * r)
        return Verification(
            ok=False, reason=f"P is not positive definite ({_fmt_pivot(piv)})", min_eig_P=min_eig,
            max_vertex_eig=float(lam_max.max()), worst_vertex=int(np.argmax(lam_max)), vertex_ok=[False] * r,
            decay_rate=alpha, decay_rate_verified=False, seconds=time.perf_counter() - t0,
            symmetrized=asym, n=n, n_vertices=r)

    # N_p = -2^(ea+ep+eal) (A^T P + P A + 2 alpha P) as an integer matrix:
    #     -( 2^eal (Ai^T Pi + Pi Ai) + 2^(1+ea) ai Pi )
    scale_exp = ea + ep + eal  # N_p = 2^scale_exp * M_p
    decay_term = (Pi * (ai << (1 + ea))) if alpha > 0.0 else None
    plain_exp = ea + ep          # plain matrices: N = -2^(ea+ep) (A^T P + P A)

    def minors_for(p, with_decay):
        PA = Pi.dot(Ai[p])           # exact integer products (object arrays)
        Sym = PA + PA.T
        if with_decay:
            N = -((Sym << eal) + decay_term) if eal else -(Sym + decay_term)
            e_n = scale_exp
        else:
            N = -Sym
            e_n = plain_exp
        if margins is not None and margins[p] is not None:
            # N = 2^e_n (-(M + ...)): test N 2^-e_n - diag(m), scaled back to integers
            N, pivot_den[p] = subtract_diagonal(N, -e_n, margins[p])
        return bareiss_minors(N.tolist())

    pivot_den = {}

    def pivots(m, p, e):
        return [x / pivot_den.get(p, 1) for x in pivots_from_minors(m, e)]

    def is_pd(minors_):
        return len(minors_) == n and minors_[-1] > 0

    vertex_ok = [True] * r
    decay_ok = alpha == 0.0
    decay_reason = ""
    if alpha > 0.0:
        # -(A^T P + P A) = -(A^T P + P A + 2 alpha P) + 2 alpha P with P > 0, so a vertex
        # passing the decay test passes the plain test too (exact implication).
        decay_fail = []
        for p in range(r):
            m = minors_for(p, True)
            if not is_pd(m):
                decay_fail.append(p)
                if not decay_reason:
                    piv = pivots(m, p, scale_exp)
                    decay_reason = (f"{_vertex_label(p)}: A^T P + P A + 2*alpha*P with alpha = {alpha!r} [1/s] "
                                    f"is not negative definite ({_fmt_pivot(piv)})")
        decay_ok = not decay_fail
        check_plain = decay_fail
    else:
        check_plain = range(r)

    first_reason = ""
    first_bad = -1
    for p in check_plain:
        m = minors_for(p, False)
        if not is_pd(m):
            vertex_ok[p] = False
            if first_bad < 0:
                first_bad = p
                piv = pivots(m, p, plain_exp)
                first_reason = f"{_vertex_label(p)}: A^T P + P A is not negative definite ({_fmt_pivot(piv)})"

    ok = first_bad < 0
    reason = first_reason if not ok else ("" if decay_ok else f"decay rate not verified: {decay_reason}")
    min_eig, lam_max = _float_diagnostics(Ps, V, True, vertex_ok)
    return Verification(
        ok=ok, reason=reason, min_eig_P=min_eig, max_vertex_eig=float(lam_max.max()),
        worst_vertex=first_bad if not ok else int(np.argmax(lam_max)), vertex_ok=vertex_ok, decay_rate=alpha,
        decay_rate_verified=bool(ok and decay_ok), seconds=time.perf_counter() - t0,
        symmetrized=asym, n=n, n_vertices=r, rounding_margin=margins is not None)
