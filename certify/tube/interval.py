"""Outward-rounded interval arithmetic in numba: the floating point that decides a tube.

An interval is a pair ``(lo, hi)`` of float64 with ``lo <= hi``; every operation returns an interval
that contains the exact result for every pair of reals in its arguments. The proof of the pad: IEEE 754
binary64 ``+ - * /`` and ``sqrt`` are correctly rounded (round to nearest), so the exact result of one
operation lies in ``[nextafter(r, -inf), nextafter(r, +inf)]`` around the computed ``r``; each bound is
moved one ulp outward after every operation. No transcendental function is used (``exp`` is bounded by
polynomials in :func:`exp_upper`). The kernels are compiled without ``fastmath`` (no reassociation; a
fused multiply-add, if the compiler formed one, is itself correctly rounded).

Vectors and matrices are pairs of arrays ``lo``, ``hi`` of the same shape. Functions named ``i*``
take and return scalars; ``v*`` / ``m*`` write into output arrays.

Every function of ``certify.tube`` is a plain ``njit`` function, not ``inline="always"``: numba's own
inlining copies the IR of each primitive into every call site before type inference, which made the tube
kernels' first compilation 2-4x longer (the reduced model's kernel and Jacobian 70 s against 18 s, the
full model's 95 s against 29 s), while LLVM still inlines the small primitives; the tubes are bit for bit
the same and the tube loop as fast (``scripts/bench/steps_box.py``: 13.2-13.3 s against 12.4-13.8 s,
alternating runs, 2026-12-24).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["down", "up", "iadd", "isub", "imul", "idiv", "isqrt", "isq", "hull", "mag", "exp_upper",
           "mat_vec", "mat_mat", "cholesky_pd", "N_INF", "P_INF"]

N_INF = -np.inf
P_INF = np.inf


@njit(cache=True)
def down(x):
    return np.nextafter(x, N_INF)


@njit(cache=True)
def up(x):
    return np.nextafter(x, P_INF)


@njit(cache=True)
def iadd(al, ah, bl, bh):
    return down(al + bl), up(ah + bh)


@njit(cache=True)
def isub(al, ah, bl, bh):
    return down(al - bh), up(ah - bl)


@njit(cache=True)
def imul(al, ah, bl, bh):
    if al == ah and bl == bh:
        p = al * bl
        return down(p), up(p)
    p1 = al * bl
    p2 = al * bh
    p3 = ah * bl
    p4 = ah * bh
    return down(min(min(p1, p2), min(p3, p4))), up(max(max(p1, p2), max(p3, p4)))


@njit(cache=True)
def idiv(al, ah, bl, bh):
    """a / b for an interval b that does not contain 0 (else (-inf, inf))."""
    if bl <= 0.0 <= bh:
        return N_INF, P_INF
    q1 = al / bl
    q2 = al / bh
    q3 = ah / bl
    q4 = ah / bh
    return down(min(min(q1, q2), min(q3, q4))), up(max(max(q1, q2), max(q3, q4)))


@njit(cache=True)
def isqrt(al, ah):
    """sqrt(a) for a >= 0 (a negative lower end gives NaN: callers check the domain first)."""
    if al < 0.0:
        return np.nan, np.nan
    return max(0.0, down(math.sqrt(al))), up(math.sqrt(ah))


@njit(cache=True)
def isq(al, ah):
    """a^2 (tighter than a * a when a contains 0)."""
    if al >= 0.0:
        return max(0.0, down(al * al)), up(ah * ah)
    if ah <= 0.0:
        return max(0.0, down(ah * ah)), up(al * al)
    return 0.0, up(max(al * al, ah * ah))


@njit(cache=True)
def hull(al, ah, bl, bh):
    return min(al, bl), max(ah, bh)


@njit(cache=True)
def mag(al, ah):
    return max(abs(al), abs(ah))


@njit(cache=True)
def exp_upper(x):
    """An upper bound of exp(x) for |x| <= 1/2 (polynomial / rational bounds, outward-rounded).

    x <= 0: exp(x) <= 1 + x + x^2/2 (the Taylor remainder -x^3 exp(xi)/6 is <= 0);
    0 < x <= 1/2: exp(x) <= 1 / (1 - x) (the geometric series dominates the exponential series term by term).
    """
    if not abs(x) <= 0.5:
        return np.nan
    if x <= 0.0:
        s = up(up(x * x) * 0.5)
        return up(up(1.0 + x) + s)
    d = down(1.0 - x)
    return up(1.0 / d)


@njit(cache=True)
def mat_vec(Al, Ah, xl, xh, yl, yh):
    """y = A x (interval matrix times interval vector)."""
    n, m = Al.shape
    for i in range(n):
        sl = 0.0
        sh = 0.0
        for j in range(m):
            pl, ph = imul(Al[i, j], Ah[i, j], xl[j], xh[j])
            sl, sh = iadd(sl, sh, pl, ph)
        yl[i] = sl
        yh[i] = sh


@njit(cache=True)
def mat_mat(Al, Ah, Bl, Bh, Cl, Ch):
    """C = A B (interval matrices)."""
    n, k = Al.shape
    m = Bl.shape[1]
    for i in range(n):
        for j in range(m):
            sl = 0.0
            sh = 0.0
            for r in range(k):
                pl, ph = imul(Al[i, r], Ah[i, r], Bl[r, j], Bh[r, j])
                sl, sh = iadd(sl, sh, pl, ph)
            Cl[i, j] = sl
            Ch[i, j] = sh


@njit(cache=True)
def cholesky_pd(Al, Ah):
    """True if interval Cholesky succeeds on the symmetric interval matrix [Al, Ah]: then every
    symmetric matrix in it is positive definite (Alefeld & Mayer, Linear Algebra Appl. 1993; Rump).
    Only the lower triangle is read."""
    n = Al.shape[0]
    Ll = np.zeros((n, n))
    Lh = np.zeros((n, n))
    for j in range(n):
        dl = Al[j, j]
        dh = Ah[j, j]
        for k in range(j):
            sl, sh = isq(Ll[j, k], Lh[j, k])
            dl, dh = isub(dl, dh, sl, sh)
        if not dl > 0.0:
            return False
        rl, rh = isqrt(dl, dh)
        Ll[j, j] = rl
        Lh[j, j] = rh
        for i in range(j + 1, n):
            sl = Al[i, j]
            sh = Ah[i, j]
            for k in range(j):
                pl, ph = imul(Ll[i, k], Lh[i, k], Ll[j, k], Lh[j, k])
                sl, sh = isub(sl, sh, pl, ph)
            ql, qh = idiv(sl, sh, rl, rh)
            Ll[i, j] = ql
            Lh[i, j] = qh
    return True
