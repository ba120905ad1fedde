"""The rigorous tube loop (numba): a first-order parameter family plus a contraction bound.

Given a *center* — float data, never trusted: nodes ``x_k``, their derivatives ``F_k``, sensitivities
``S_k`` (d x / d theta) and their derivatives ``Sd_k`` at times ``t_k``, joined per segment by cubic
Hermite interpolation — the family ``xh(t, theta) = x(t) + S(t) (theta - theta_c)`` is compared with the
true solution ``x(t, theta)`` of ``x' = f(x, theta)``, ``x(0) = xh(0, theta)``, for every constant theta in
the box. With ``y = x - xh`` and the metric ``|y|_M = |L^T y|_2`` (M = L L^T)::

    D+ |y|_M <= mu_M(J) |y|_M + |delta|_M,      delta = xh' - f(xh, theta)  (the defect of the family)

(Lohmiller & Slotine 1998; the comparison lemma of Fan & Mitra, ATVA 2015, with the matrix measure
``mu_M(J) = lambda_max(sym(L^T J L^-T))`` bounded over the interval Jacobian of the box that holds the tube
on the segment). Per segment (``tau = t - t_mid`` in ``[-H, H]``, the center ``c(tau) = a + tau b + tau^2 e
+ tau^3 g``, the sensitivity ``S(tau) = S_A + tau S_B + tau^2 S_C + tau^3 S_D``, ``dth = theta - theta_c``),
the mean-value form around ``(a, theta_c)`` keeps the first-order cancellation that a plain interval
evaluation would lose::

    delta in  (b - f(a)) + tau (2 e - [J] b) + tau^2 (3 g - [J] e) - tau^3 [J] g
            + [ (S_B - [J] S_A - [J_th]) + tau (2 S_C - [J] S_B) + tau^2 (3 S_D - [J] S_C) - tau^3 [J] S_D ] dth

with ``[J] = [J_x], [J_th]`` interval Jacobians over the hull of the family on the segment: the defect is
second order in the box width and in the segment length (plus, across the kink of the model, a first-order
term that no linear family avoids: docs/steps.md). With a parameter grid (``pieces``) the same form is taken on
every sub-box around its own center, the tau terms of G with the whole box's ``[J]`` (an enclosure of each
sub-box's), and the largest bound kept. The radius obeys
``r(t_k+1) <= r_k exp(lam h) + eps h max(1, exp(lam h))`` (``lam``, ``eps`` the segment's bounds).

Every bound is computed in the outward-rounded arithmetic of :mod:`certify.tube.interval`; float
results (the midpoint eigenvalue that proposes ``lam``) are only proposals, each checked by an interval
Cholesky factorization. The loop works in scaled coordinates ``z = x / d`` (``d`` powers of two: exact).

The model enters through three ``njit`` functions bound at compile time (``hsim.ode.specialize.bind``):
``F_BOX(xl, xh, tl, th, p, ol, oh)``, ``JAC_BOX(xl, xh, tl, th, p, branch, Jl, Jh, Tl, Th)``,
``DOMAIN(xl, xh, tl, th, p) -> bool``, and ``KINK``: the index of a state across whose zero J_x jumps
(-1: none); when the box straddles it, mu_M is bounded on each closed side separately (``branch`` 1, 2)
and the larger bound taken: the Clarke Jacobian is the convex hull of the one-sided ones and mu_M is convex.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from certify.tube.interval import cholesky_pd, down, exp_upper, iadd, idiv, imul, isub, mag, mat_vec, up

__all__ = ["FAIL", "OK", "metric_data", "template", "corner_table"]

#: Status codes of the loop.
OK = 0
FAIL_DOMAIN = 1        # the tube's box leaves the model's domain
FAIL_CONTRACTION = 2   # no certified matrix-measure bound (the interval Cholesky never succeeded)
FAIL_STEP = 3          # |lam h| > 1/2 (the exp bound's range) or a non-finite bound
FAIL_RADIUS = 4        # the a-priori radius did not close in the allowed enlargements
FAIL = {FAIL_DOMAIN: "the tube leaves the model's domain (stroke, chamber volumes, square-root arguments)",
        FAIL_CONTRACTION: "no certified contraction bound (interval Cholesky failed)",
        FAIL_STEP: "segment too long for the bound (|lam h| > 1/2) or a non-finite bound",
        FAIL_RADIUS: "the a-priori tube radius did not close"}


@njit(cache=True)
def _norm_ub(zl, zh, L):
    """Upper bound of |z|_M = |L^T z|_2 over the interval vector z (M = L L^T exactly, L float lower triangular)."""
    n = zl.shape[0]
    s = 0.0
    for i in range(n):  # (L^T z)_i = sum_{j >= i} L[j, i] z_j
        vl = 0.0
        vh = 0.0
        for j in range(i, n):
            pl, ph = imul(L[j, i], L[j, i], zl[j], zh[j])
            vl, vh = iadd(vl, vh, pl, ph)
        m = mag(vl, vh)
        s = up(s + up(m * m))
    return up(math.sqrt(s))


@njit(cache=True)
def _measure_ub(Jl, Jh, L, Lil, Lih, Hl, Hh, W):
    """Certified upper bound of mu_M(J) = lambda_max(sym(L^T J L^-T)) for every J in [Jl, Jh].

    ``[Lil, Lih]`` encloses L^-1. The interval matrix H = sym(L^T [J] [L^-T]) is split into its
    float midpoint Hc and radius Hr: lambda_max(H) <= lambda_max(Hc) + |Hr|_inf (Weyl; Hr >= 0 symmetric),
    and lambda_max(Hc) <= l is certified by an interval Cholesky factorization of l I - Hc.
    """
    n = L.shape[0]
    # W = L^T [J]  (interval), stored in Hl/Hh temporarily is not possible: use W (2, n, n)
    for i in range(n):
        for j in range(n):
            sl = 0.0
            sh = 0.0
            for k in range(i, n):
                pl, ph = imul(L[k, i], L[k, i], Jl[k, j], Jh[k, j])
                sl, sh = iadd(sl, sh, pl, ph)
            W[0, i, j] = sl
            W[1, i, j] = sh
    # G = W [L^-T]:  G_ij = sum_k W_ik (L^-1)_jk, k <= j
    for i in range(n):
        for j in range(n):
            sl = 0.0
            sh = 0.0
            for k in range(j + 1):
                pl, ph = imul(W[0, i, k], W[1, i, k], Lil[j, k], Lih[j, k])
                sl, sh = iadd(sl, sh, pl, ph)
            W[2, i, j] = sl
            W[3, i, j] = sh
    for i in range(n):
        for j in range(n):
            sl, sh = iadd(W[2, i, j], W[3, i, j], W[2, j, i], W[3, j, i])
            Hl[i, j] = 0.5 * sl
            Hh[i, j] = 0.5 * sh
            if not (math.isfinite(Hl[i, j]) and math.isfinite(Hh[i, j])):
                return np.nan
    Hc = 0.5 * (Hl + Hh)
    Hc = 0.5 * (Hc + Hc.T)
    rinf = 0.0
    for i in range(n):
        s = 0.0
        for j in range(n):
            s = up(s + max(up(Hh[i, j] - Hc[i, j]), up(Hc[i, j] - Hl[i, j])))
        rinf = max(rinf, s)
    lam_hat = np.max(np.linalg.eigvalsh(Hc))
    if not math.isfinite(lam_hat):
        return np.nan
    pad = 1e-12 * (abs(lam_hat) + np.max(np.abs(Hc))) + 1e-280   # (+ tiny: a zero block, e.g. a neutral state)
    for attempt in range(12):
        ell = up(lam_hat + pad)
        for i in range(n):
            for j in range(n):
                Hl[i, j] = -Hc[i, j]
                Hh[i, j] = -Hc[i, j]
            Hl[i, i], Hh[i, i] = isub(ell, ell, Hc[i, i], Hc[i, i])
        if cholesky_pd(Hl, Hh):
            return up(ell + rinf)
        pad = 16.0 * pad
    return np.nan


@njit(cache=True)
def _cross_ub(Al, Ah, La, Lbil, Lbih):
    """Upper bound of |La^T A Lb^-T|_2 for every A in [Al, Ah] (p x q), by the Frobenius norm: the coupling
    of one block of the metric into another (``La`` lower triangular, ``[Lbil, Lbih]`` encloses Lb^-1)."""
    p, q = Al.shape
    s = 0.0
    for i in range(p):
        for j in range(q):
            gl = 0.0
            gh = 0.0
            for k in range(j + 1):          # (Lb^-T)_kj = (Lb^-1)_jk, k <= j
                wl = 0.0
                wh = 0.0
                for m in range(i, p):       # (La^T A)_ik = sum_{m >= i} La[m, i] A[m, k]
                    pl, ph = imul(La[m, i], La[m, i], Al[m, k], Ah[m, k])
                    wl, wh = iadd(wl, wh, pl, ph)
                pl, ph = imul(wl, wh, Lbil[j, k], Lbih[j, k])
                gl, gh = iadd(gl, gh, pl, ph)
            g = mag(gl, gh)
            s = up(s + up(g * g))
    return up(math.sqrt(s))


@njit(cache=True)
def _hermite(x0, x1, f0, f1, Hl, Hh, H2l, H2h, H3l, H3h):
    """Interval coefficients (a, b, e, g) of the cubic a + b tau + e tau^2 + g tau^3 on tau in [-H, H] with
    values x0, x1 and derivatives f0, f1 at tau = -H, +H (H = [Hl, Hh] encloses h / 2)."""
    dxl, dxh = isub(x1, x1, x0, x0)
    sfl, sfh = iadd(f0, f0, f1, f1)
    dfl, dfh = isub(f1, f1, f0, f0)
    Cl, Ch = imul(Hl, Hh, dfl, dfh)
    Cl, Ch = 0.25 * Cl, 0.25 * Ch              # C = H (f1 - f0) / 4
    Dl, Dh = imul(Hl, Hh, sfl, sfh)
    Dl, Dh = isub(Dl, Dh, dxl, dxh)
    Dl, Dh = 0.25 * Dl, 0.25 * Dh              # D = (H (f0 + f1) - (x1 - x0)) / 4
    ml, mh = iadd(x0, x0, x1, x1)
    a_l, a_h = isub(0.5 * ml, 0.5 * mh, Cl, Ch)  # A = (x0 + x1) / 2 - C
    Bl, Bh = isub(0.5 * dxl, 0.5 * dxh, Dl, Dh)  # B = (x1 - x0) / 2 - D
    b_l, b_h = idiv(Bl, Bh, Hl, Hh)
    e_l, e_h = idiv(Cl, Ch, H2l, H2h)
    g_l, g_h = idiv(Dl, Dh, H3l, H3h)
    return a_l, a_h, b_l, b_h, e_l, e_h, g_l, g_h


@njit(cache=True)
def _coeffs(X, F, S, Sd, k, Hl_, Hh_, H2l, H2h, H3l, H3h, al, ah, sl, sh, el, eh, ggl, ggh, SA, SB, SC, SD):
    """The cubic Hermite coefficients of segment k of one center (X, F) and its sensitivity (S, Sd)."""
    n, q = S.shape[1], S.shape[2]
    for i in range(n):
        al[i], ah[i], sl[i], sh[i], el[i], eh[i], ggl[i], ggh[i] = _hermite(
            X[k, i], X[k + 1, i], F[k, i], F[k + 1, i], Hl_, Hh_, H2l, H2h, H3l, H3h)
        for j in range(q):
            (SA[0, i, j], SA[1, i, j], SB[0, i, j], SB[1, i, j], SC[0, i, j], SC[1, i, j], SD[0, i, j],
             SD[1, i, j]) = _hermite(S[k, i, j], S[k + 1, i, j], Sd[k, i, j], Sd[k + 1, i, j], Hl_, Hh_, H2l, H2h,
                                     H3l, H3h)


@njit(cache=True)
def _poly3(al, ah, bl, bh, el, eh, gl, gh, taul, tauh, t2l, t2h, t3l, t3h):
    """a + tau b + tau^2 e + tau^3 g with tau, tau^2, tau^3 given as intervals."""
    xl, xh = imul(taul, tauh, bl, bh)
    xl, xh = iadd(al, ah, xl, xh)
    cl, ch = imul(t2l, t2h, el, eh)
    xl, xh = iadd(xl, xh, cl, ch)
    cl, ch = imul(t3l, t3h, gl, gh)
    return iadd(xl, xh, cl, ch)


@njit(cache=True)
def _tail(vl, vh, el, eh, gl, gh, jbl, jbh, jel, jeh, jgl, jgh, taul, tauh, t2l, t2h, t3l, t3h):
    """v + tau (2 e - Jb) + tau^2 (3 g - Je) - tau^3 Jg (the defect of a cubic against its linearization)."""
    cl, ch = isub(2.0 * el, 2.0 * eh, jbl, jbh)
    cl, ch = imul(taul, tauh, cl, ch)
    vl, vh = iadd(vl, vh, cl, ch)
    g3l, g3h = imul(3.0, 3.0, gl, gh)
    cl, ch = isub(g3l, g3h, jel, jeh)
    cl, ch = imul(t2l, t2h, cl, ch)
    vl, vh = iadd(vl, vh, cl, ch)
    cl, ch = imul(t3l, t3h, jgl, jgh)
    return isub(vl, vh, cl, ch)


def template(t, X, F, S, Sd, thc, dtl, dth, ctl, cth, tl, th, corners, pieces, p, d, L, Lil, Lih, sd, r_init, r2_init,
             box_lo, box_hi, r_out, lam_out, eps_out, cpl_out):
    """The loop over segments (bound per model: F_BOX, JAC_BOX, DOMAIN, N, Q).

    Arrays (SI unless scaled): t (K+1,); per **cell** c of the parameter box (C cells that tile it; one cell:
    the whole box): X (C, K+1, N) center nodes, F (C, K+1, N) their derivatives (the center is the cubic
    Hermite interpolant of (X, F)), S (C, K+1, N, Q) sensitivities and Sd their derivatives (the sensitivity is
    the Hermite interpolant of (S, Sd)), thc (C, Q) the cell's expansion point, dtl/dth (C, Q) enclosures of
    theta - thc over the cell, ctl/cth (C, Q) the cell's bounds; tl/th (Q,) the whole box; corners
    (C', Q) parameter boxes (lo, hi interleaved: corners[c, j] is 0 for lo, 1 for hi, 2 for the whole
    interval) whose union of Jacobian hulls bounds the matrix measure (see :func:`corner_table`), pieces
    (Q,) int >= 1: the defect is bounded on each of the prod(pieces) sub-boxes of a uniform grid of each
    cell, each by the mean-value form around its own center (all ones: one box, around the cell's
    theta_c), and the largest bound over all cells and sub-boxes taken (each cell's family is compared with
    the solutions of its own parameters; one radius bounds them all, and the tube is the union of the
    cells' families plus that ball), p (model
    floats), d (N,) scale (powers of two), L (N, N) the metric M = L L^T of the scaled coordinates
    (float lower triangular: M is exact), [Lil, Lih] an enclosure of L^-1, sd (N,) (|y_i| <= r sd_i for
    |y|_M <= r, scaled), r_init (radius at t_0). Outputs: box_lo/box_hi (K, N) the
    enclosure per segment, r_out (K+1, 2), lam_out (K, 2), eps_out (K, 2), cpl_out (K, 2) (column 1 and
    the couplings: the second block's, below; single block: column 0 only).

    **Two blocks** (bound ``NB < N``): the metric is block diagonal, ``L = diag(L_1, L_2)`` on the states
    ``[0, NB)`` and ``[NB, N)``, with one radius per block, ``|y_1|_{M_1} <= r_1``, ``|y_2|_{M_2} <= r_2``.
    The error obeys ``y_1' = J_11 y_1 + J_12 y_2 - delta_1`` (and 2 alike) with J in the hull of the segment's
    Jacobians, so ``D+ r_1 <= mu_1 r_1 + c_12 r_2 + eps_1`` with ``mu_1 = mu_{M_1}(J_11)``, ``c_12 >= |L_1^T J_12
    L_2^-T|_2`` (both convex in J: bounded at the corners like mu) and ``eps_1 = |delta_1|_{M_1}``; with the
    a-priori radii ``(g_1, g_2)`` on the segment, each block is a scalar comparison with the forcing
    ``eps_1 + c_12 g_2``, and the bounds close when both stay strictly below their a-priori radii (the same
    continuity argument). A block that does not contract (the full model's sigma: ``mu_2 <= 0``, not < 0) then
    only accumulates its forcing, and the other block still contracts.
    Returns (status, segment index of a failure or K).
    """
    K = t.shape[0] - 1
    n = N  # noqa: F821 (bound)
    q = Q  # noqa: F821 (bound)
    al = np.empty(n)
    ah = np.empty(n)
    sl = np.empty(n)
    sh = np.empty(n)
    SA = np.empty((2, n, q))
    SB = np.empty((2, n, q))
    SC = np.empty((2, n, q))
    SD = np.empty((2, n, q))
    xhl = np.empty(n)
    xhh = np.empty(n)
    bl = np.empty(n)
    bh = np.empty(n)
    f0l = np.empty(n)
    f0h = np.empty(n)
    Jl = np.empty((n, n))
    Jh = np.empty((n, n))
    Tl = np.empty((n, q))
    Th = np.empty((n, q))
    vl = np.empty(n)
    vh = np.empty(n)
    tmpl = np.empty(n)
    tmph = np.empty(n)
    tm2l = np.empty(n)
    tm2h = np.empty(n)
    tm3l = np.empty(n)
    tm3h = np.empty(n)
    el = np.empty(n)
    eh = np.empty(n)
    ggl = np.empty(n)
    ggh = np.empty(n)
    Jsl = np.empty((n, n))
    Jsh = np.empty((n, n))
    Hl = np.empty((n, n))
    Hh = np.empty((n, n))
    W = np.empty((4, n, n))
    cl_ = np.empty(q)
    ch_ = np.empty(q)
    xcl = np.empty(n)
    xch = np.empty(n)
    CSl = np.empty((n, q))
    CSh = np.empty((n, q))
    GTl = np.empty((n, q))
    GTh = np.empty((n, q))
    asl = np.empty(n)
    ash = np.empty(n)
    bsl = np.empty(n)
    bsh = np.empty(n)
    esl = np.empty(n)
    esh = np.empty(n)
    gsl = np.empty(n)
    gsh = np.empty(n)
    ysl = np.empty(n)
    ysh = np.empty(n)
    sgl = np.empty(q)
    sgh = np.empty(q)
    ths = np.empty(q)
    dsl = np.empty(q)
    dsh = np.empty(q)
    etl = np.empty(q)
    eth = np.empty(q)
    hul = np.empty(q)
    huh = np.empty(q)
    ncell = X.shape[0]
    cxl = np.empty((ncell, n))
    cxh = np.empty((ncell, n))
    chl = np.empty(n)
    chh = np.empty(n)
    cbl = np.empty(q)
    cbh = np.empty(q)
    nsub = 1
    for j in range(q):
        nsub *= pieces[j]
    scale = np.empty((n, n))      # d_j / d_i: powers of two, exact
    for i in range(n):
        for j in range(n):
            scale[i, j] = d[j] / d[i]
    nb = NB  # noqa: F821 (bound: size of the first block; N = one block)
    two = nb < n
    m2 = n - nb
    L1 = np.ascontiguousarray(L[:nb, :nb])
    L1il = np.ascontiguousarray(Lil[:nb, :nb])
    L1ih = np.ascontiguousarray(Lih[:nb, :nb])
    L2 = np.ascontiguousarray(L[nb:, nb:])
    L2il = np.ascontiguousarray(Lil[nb:, nb:])
    L2ih = np.ascontiguousarray(Lih[nb:, nb:])
    H1l = np.empty((nb, nb))
    H1h = np.empty((nb, nb))
    Q2l = np.empty((m2, m2))
    Q2h = np.empty((m2, m2))
    J11l = np.empty((nb, nb))
    J11h = np.empty((nb, nb))
    J22l = np.empty((m2, m2))
    J22h = np.empty((m2, m2))
    J12l = np.empty((nb, m2))
    J12h = np.empty((nb, m2))
    J21l = np.empty((m2, nb))
    J21h = np.empty((m2, nb))
    v1l = np.empty(nb)
    v1h = np.empty(nb)
    v2l = np.empty(m2)
    v2h = np.empty(m2)
    r = r_init
    r2 = r2_init
    r_out[0, 0] = r
    r_out[0, 1] = r2
    for k in range(K):
        hl, hh = isub(t[k + 1], t[k + 1], t[k], t[k])
        if not hl > 0.0:
            return FAIL_STEP, k
        Hl_, Hh_ = 0.5 * hl, 0.5 * hh
        taul = -Hh_
        tauh = Hh_
        t2l, t2h = 0.0, up(Hh_ * Hh_)
        t3l, t3h = imul(taul, tauh, t2l, t2h)
        H2l, H2h = imul(Hl_, Hh_, Hl_, Hh_)
        H3l, H3h = imul(H2l, H2h, Hl_, Hh_)
        # the family's hull on the segment, cell by cell: c(tau) + S(tau) dth over the cell; the union over the cells
        for i in range(n):
            xhl[i] = np.inf
            xhh[i] = -np.inf
        for c in range(ncell):
            _coeffs(X[c], F[c], S[c], Sd[c], k, Hl_, Hh_, H2l, H2h, H3l, H3h, al, ah, sl, sh, el, eh, ggl, ggh,
                    SA, SB, SC, SD)
            for i in range(n):
                xl_, xh_ = _poly3(al[i], ah[i], sl[i], sh[i], el[i], eh[i], ggl[i], ggh[i], taul, tauh, t2l, t2h, t3l,
                                  t3h)
                for j in range(q):
                    cl, ch = _poly3(SA[0, i, j], SA[1, i, j], SB[0, i, j], SB[1, i, j], SC[0, i, j], SC[1, i, j],
                                    SD[0, i, j], SD[1, i, j], taul, tauh, t2l, t2h, t3l, t3h)
                    cl, ch = imul(cl, ch, dtl[c, j], dth[c, j])
                    xl_, xh_ = iadd(xl_, xh_, cl, ch)
                cxl[c, i] = xl_
                cxh[c, i] = xh_
                xhl[i] = min(xhl[i], xl_)
                xhh[i] = max(xhh[i], xh_)
        if not DOMAIN(xhl, xhh, tl, th, p):  # noqa: F821 (bound)
            return FAIL_DOMAIN, k
        eps = 0.0
        eps2 = 0.0
        for c in range(ncell):
            if ncell > 1:   # (one cell: its coefficients are still those of the hull above)
                _coeffs(X[c], F[c], S[c], Sd[c], k, Hl_, Hh_, H2l, H2h, H3l, H3h, al, ah, sl, sh, el, eh, ggl, ggh,
                        SA, SB, SC, SD)
            for j in range(q):     # this cell's parameter box
                cbl[j] = ctl[c, j]
                cbh[j] = cth[c, j]
            for i in range(n):     # its family's hull and its center's range on the segment
                chl[i] = cxl[c, i]
                chh[i] = cxh[c, i]
                xcl[i], xch[i] = _poly3(al[i], ah[i], sl[i], sh[i], el[i], eh[i], ggl[i], ggh[i], taul, tauh, t2l, t2h,
                                        t3l, t3h)
            # defect: on each sub-box sigma of the parameter grid, the mean-value form around (a_s, theta_s),
            # a_s = a + S_A ds (ds = theta_s - theta_c): the expansion of the module docstring with
            # b, e, g shifted by S_B ds, S_C ds, S_D ds and dth replaced by eta = theta - theta_s on the sub-box
            for i in range(n):
                for j in range(q):
                    CSl[i, j], CSh[i, j] = _poly3(SA[0, i, j], SA[1, i, j], SB[0, i, j], SB[1, i, j], SC[0, i, j],
                                                  SC[1, i, j], SD[0, i, j], SD[1, i, j], taul, tauh, t2l, t2h, t3l, t3h)
            if nsub > 1:    # tau (2 S_C - [J] S_B) + tau^2 (3 S_D - [J] S_C) - tau^3 [J] S_D over the whole cell
                JAC_BOX(chl, chh, cbl, cbh, p, 0, Jl, Jh, Tl, Th)  # noqa: F821 (bound)
                for j in range(q):
                    for i in range(n):
                        pb_l = pb_h = pc_l = pc_h = pd_l = pd_h = 0.0
                        for r_ in range(n):
                            a1, a2 = imul(Jl[i, r_], Jh[i, r_], SB[0, r_, j], SB[1, r_, j])
                            pb_l, pb_h = iadd(pb_l, pb_h, a1, a2)
                            a1, a2 = imul(Jl[i, r_], Jh[i, r_], SC[0, r_, j], SC[1, r_, j])
                            pc_l, pc_h = iadd(pc_l, pc_h, a1, a2)
                            a1, a2 = imul(Jl[i, r_], Jh[i, r_], SD[0, r_, j], SD[1, r_, j])
                            pd_l, pd_h = iadd(pd_l, pd_h, a1, a2)
                        GTl[i, j], GTh[i, j] = _tail(0.0, 0.0, SC[0, i, j], SC[1, i, j], SD[0, i, j], SD[1, i, j], pb_l,
                                                     pb_h, pc_l, pc_h, pd_l, pd_h, taul, tauh, t2l, t2h, t3l, t3h)
            eps = 0.0
            eps2 = 0.0
            for sb in range(nsub):
                idx = sb
                for j in range(q):
                    m = pieces[j]
                    ij = idx % m
                    idx = idx // m
                    if m == 1:
                        sgl[j], sgh[j] = cbl[j], cbh[j]
                        ths[j] = thc[c, j]
                        dsl[j], dsh[j] = 0.0, 0.0
                        etl[j], eth[j] = dtl[c, j], dth[c, j]
                        hul[j], huh[j] = dtl[c, j], dth[c, j]
                    else:
                        sgl[j] = cbl[j] if ij == 0 else cbl[j] + (cbh[j] - cbl[j]) * (ij / m)
                        sgh[j] = cbh[j] if ij == m - 1 else cbl[j] + (cbh[j] - cbl[j]) * ((ij + 1) / m)
                        ths[j] = 0.5 * (sgl[j] + sgh[j])
                        dsl[j], dsh[j] = isub(ths[j], ths[j], thc[c, j], thc[c, j])
                        etl[j], eth[j] = down(sgl[j] - ths[j]), up(sgh[j] - ths[j])
                        hul[j], huh[j] = down(sgl[j] - thc[c, j]), up(sgh[j] - thc[c, j])
                for i in range(n):
                    asl[i], ash[i] = al[i], ah[i]
                    bsl[i], bsh[i] = sl[i], sh[i]
                    esl[i], esh[i] = el[i], eh[i]
                    gsl[i], gsh[i] = ggl[i], ggh[i]
                    hxl, hxh = xcl[i], xch[i]
                    for j in range(q):
                        if pieces[j] > 1:
                            c1, c2 = imul(SA[0, i, j], SA[1, i, j], dsl[j], dsh[j])
                            asl[i], ash[i] = iadd(asl[i], ash[i], c1, c2)
                            c1, c2 = imul(SB[0, i, j], SB[1, i, j], dsl[j], dsh[j])
                            bsl[i], bsh[i] = iadd(bsl[i], bsh[i], c1, c2)
                            c1, c2 = imul(SC[0, i, j], SC[1, i, j], dsl[j], dsh[j])
                            esl[i], esh[i] = iadd(esl[i], esh[i], c1, c2)
                            c1, c2 = imul(SD[0, i, j], SD[1, i, j], dsl[j], dsh[j])
                            gsl[i], gsh[i] = iadd(gsl[i], gsh[i], c1, c2)
                        c1, c2 = imul(CSl[i, j], CSh[i, j], hul[j], huh[j])
                        hxl, hxh = iadd(hxl, hxh, c1, c2)
                    ysl[i], ysh[i] = hxl, hxh
                F_BOX(asl, ash, ths, ths, p, f0l, f0h)  # noqa: F821 (bound)
                JAC_BOX(ysl, ysh, sgl, sgh, p, 0, Jl, Jh, Tl, Th)  # noqa: F821 (bound)
                # time part: (b - f(a)) + tau (2 e - [J] b) + tau^2 (3 g - [J] e) - tau^3 [J] g
                mat_vec(Jl, Jh, bsl, bsh, tmpl, tmph)
                mat_vec(Jl, Jh, esl, esh, tm2l, tm2h)
                mat_vec(Jl, Jh, gsl, gsh, tm3l, tm3h)
                for i in range(n):
                    vl_, vh_ = isub(bsl[i], bsh[i], f0l[i], f0h[i])
                    vl[i], vh[i] = _tail(vl_, vh_, esl[i], esh[i], gsl[i], gsh[i], tmpl[i], tmph[i], tm2l[i], tm2h[i],
                                         tm3l[i], tm3h[i], taul, tauh, t2l, t2h, t3l, t3h)
                # parameter part: G(tau) eta, G = (S_B - [J] S_A - [J_th]) + tau (2 S_C - [J] S_B)
                #                                  + tau^2 (3 S_D - [J] S_C) - tau^3 [J] S_D
                if nsub == 1:
                    for j in range(q):
                        for i in range(n):
                            pa_l = pa_h = pb_l = pb_h = pc_l = pc_h = pd_l = pd_h = 0.0
                            for r_ in range(n):
                                a1, a2 = imul(Jl[i, r_], Jh[i, r_], SA[0, r_, j], SA[1, r_, j])
                                pa_l, pa_h = iadd(pa_l, pa_h, a1, a2)
                                a1, a2 = imul(Jl[i, r_], Jh[i, r_], SB[0, r_, j], SB[1, r_, j])
                                pb_l, pb_h = iadd(pb_l, pb_h, a1, a2)
                                a1, a2 = imul(Jl[i, r_], Jh[i, r_], SC[0, r_, j], SC[1, r_, j])
                                pc_l, pc_h = iadd(pc_l, pc_h, a1, a2)
                                a1, a2 = imul(Jl[i, r_], Jh[i, r_], SD[0, r_, j], SD[1, r_, j])
                                pd_l, pd_h = iadd(pd_l, pd_h, a1, a2)
                            cl, ch = isub(SB[0, i, j], SB[1, i, j], pa_l, pa_h)
                            cl, ch = isub(cl, ch, Tl[i, j], Th[i, j])
                            cl, ch = _tail(cl, ch, SC[0, i, j], SC[1, i, j], SD[0, i, j], SD[1, i, j], pb_l, pb_h, pc_l,
                                           pc_h, pd_l, pd_h, taul, tauh, t2l, t2h, t3l, t3h)
                            a1, a2 = imul(cl, ch, etl[j], eth[j])
                            vl[i], vh[i] = iadd(vl[i], vh[i], a1, a2)
                else:   # the tau terms with the whole cell's [J] (it encloses every sub-box's): computed once above
                    for j in range(q):
                        for i in range(n):
                            pa_l = pa_h = 0.0
                            for r_ in range(n):
                                a1, a2 = imul(Jl[i, r_], Jh[i, r_], SA[0, r_, j], SA[1, r_, j])
                                pa_l, pa_h = iadd(pa_l, pa_h, a1, a2)
                            cl, ch = isub(SB[0, i, j], SB[1, i, j], pa_l, pa_h)
                            cl, ch = isub(cl, ch, Tl[i, j], Th[i, j])
                            cl, ch = iadd(cl, ch, GTl[i, j], GTh[i, j])
                            a1, a2 = imul(cl, ch, etl[j], eth[j])
                            vl[i], vh[i] = iadd(vl[i], vh[i], a1, a2)
                for i in range(n):  # scaled defect
                    vl[i] = vl[i] / d[i]
                    vh[i] = vh[i] / d[i]
                if two:
                    for i in range(nb):
                        v1l[i] = vl[i]
                        v1h[i] = vh[i]
                    for i in range(m2):
                        v2l[i] = vl[nb + i]
                        v2h[i] = vh[nb + i]
                    es = _norm_ub(v1l, v1h, L1)
                    es2 = _norm_ub(v2l, v2h, L2)
                    if not math.isfinite(es2):
                        return FAIL_STEP, k
                    eps2 = max(eps2, es2)
                else:
                    es = _norm_ub(vl, vh, L)
                if not math.isfinite(es):
                    return FAIL_STEP, k
                eps = max(eps, es)
        if not (math.isfinite(eps) and math.isfinite(eps2)):
            return FAIL_STEP, k
        # contraction over the family's hull plus the ball of the a-priori radius rg (block 2: rg2)
        rg = up(1.25 * up(r + up(2.0 * up(hh * eps)))) + 1e-300
        rg2 = up(1.25 * up(r2 + up(2.0 * up(hh * eps2)))) + 1e-300
        done = False
        lam = 0.0
        lam2 = 0.0
        c12 = 0.0
        c21 = 0.0
        rmax = 0.0
        rend = 0.0
        rmax2 = 0.0
        rend2 = 0.0
        for attempt in range(8):
            for i in range(n):
                w = up(up((rg if i < nb else rg2) * sd[i]) * d[i])
                bl[i] = down(xhl[i] - w)
                bh[i] = up(xhh[i] + w)
            if not DOMAIN(bl, bh, tl, th, p):  # noqa: F821 (bound)
                return FAIL_DOMAIN, k
            lam = -np.inf
            lam2 = -np.inf
            c12 = 0.0
            c21 = 0.0
            kink = KINK  # noqa: F821 (bound; -1: no kink)
            split = kink >= 0 and bl[kink] <= 0.0 <= bh[kink]
            for c in range(corners.shape[0] * (2 if split else 1)):
                cc = c % corners.shape[0]
                branch = 0 if not split else (1 if c < corners.shape[0] else 2)
                for j in range(q):
                    sel = corners[cc, j]
                    cl_[j] = th[j] if sel == 1 else tl[j]
                    ch_[j] = tl[j] if sel == 0 else th[j]
                JAC_BOX(bl, bh, cl_, ch_, p, branch, Jsl, Jsh, Tl, Th)  # noqa: F821 (bound)
                for i in range(n):
                    for j in range(n):
                        Jsl[i, j] = Jsl[i, j] * scale[i, j]
                        Jsh[i, j] = Jsh[i, j] * scale[i, j]
                if two:
                    for i in range(n):
                        for j in range(n):
                            if i < nb and j < nb:
                                J11l[i, j], J11h[i, j] = Jsl[i, j], Jsh[i, j]
                            elif i < nb:
                                J12l[i, j - nb], J12h[i, j - nb] = Jsl[i, j], Jsh[i, j]
                            elif j < nb:
                                J21l[i - nb, j], J21h[i - nb, j] = Jsl[i, j], Jsh[i, j]
                            else:
                                J22l[i - nb, j - nb], J22h[i - nb, j - nb] = Jsl[i, j], Jsh[i, j]
                    lc = _measure_ub(J11l, J11h, L1, L1il, L1ih, H1l, H1h, W)
                    lc2 = _measure_ub(J22l, J22h, L2, L2il, L2ih, Q2l, Q2h, W)
                    if not math.isfinite(lc2):
                        return FAIL_CONTRACTION, k
                    lam2 = max(lam2, lc2)
                    c12 = max(c12, _cross_ub(J12l, J12h, L1, L2il, L2ih))
                    c21 = max(c21, _cross_ub(J21l, J21h, L2, L1il, L1ih))
                else:
                    lc = _measure_ub(Jsl, Jsh, L, Lil, Lih, Hl, Hh, W)
                if not math.isfinite(lc):
                    return FAIL_CONTRACTION, k
                lam = max(lam, lc)
            x = up(lam * hh) if lam >= 0.0 else up(lam * hl)   # exp(lam h) is largest at h_hi / h_lo
            E = exp_upper(x)
            if not math.isfinite(E):
                return FAIL_STEP, k
            if two:
                x2 = up(lam2 * hh) if lam2 >= 0.0 else up(lam2 * hl)
                E2 = exp_upper(x2)
                if not (math.isfinite(E2) and math.isfinite(c12) and math.isfinite(c21)):
                    return FAIL_STEP, k
                inc = up(up(up(eps + up(c12 * rg2)) * hh) * max(1.0, E))
                inc2 = up(up(up(eps2 + up(c21 * rg)) * hh) * max(1.0, E2))
                rend2 = up(up(r2 * E2) + inc2)
                rmax2 = up(max(r2, up(r2 * E2)) + inc2)
            else:
                inc = up(up(eps * hh) * max(1.0, E))
            rend = up(up(r * E) + inc)
            rmax = up(max(r, up(r * E)) + inc)
            if rmax < rg and (not two or rmax2 < rg2):    # strict: the continuation argument
                done = True
                break
            if not rmax < rg:
                rg = up(2.0 * rmax)
            if two and not rmax2 < rg2:
                rg2 = up(2.0 * rmax2)
        if not done:
            return FAIL_RADIUS, k
        for i in range(n):
            w = up(up((rmax if i < nb else rmax2) * sd[i]) * d[i])
            box_lo[k, i] = down(xhl[i] - w)
            box_hi[k, i] = up(xhh[i] + w)
        r = rend
        r2 = rend2
        r_out[k + 1, 0] = r
        r_out[k + 1, 1] = r2
        lam_out[k, 0] = lam
        lam_out[k, 1] = lam2
        eps_out[k, 0] = eps
        eps_out[k, 1] = eps2
        cpl_out[k, 0] = c12
        cpl_out[k, 1] = c21
    return OK, K


@njit(cache=True)
def metric_data(L):
    """For a float lower-triangular L with positive diagonal: an enclosure [Lil, Lih] of L^-1 (interval
    forward substitution) and sd with sd_i >= |L^-1 e_i|_2 = sqrt((M^-1)_ii), M = L L^T."""
    n = L.shape[0]
    Lil = np.zeros((n, n))
    Lih = np.zeros((n, n))
    for j in range(n):        # column j of L^-1: solve L y = e_j
        for i in range(j, n):
            sl = 1.0 if i == j else 0.0
            sh = sl
            for k in range(j, i):
                pl, ph = imul(L[i, k], L[i, k], Lil[k, j], Lih[k, j])
                sl, sh = isub(sl, sh, pl, ph)
            Lil[i, j], Lih[i, j] = idiv(sl, sh, L[i, i], L[i, i])
    sd = np.empty(n)
    for i in range(n):
        s = 0.0
        for k in range(n):
            m = mag(Lil[k, i], Lih[k, i])
            s = up(s + up(m * m))
        sd[i] = up(math.sqrt(s))
    return Lil, Lih, sd


def corner_table(q: int, affine, box_lo, box_hi) -> np.ndarray:
    """Parameter boxes whose Jacobian hulls together bound mu_M over the whole box.

    For a fixed state, the model's J_x is multi-affine in the parameters listed in ``affine`` (after a
    monotone change of variable, e.g. 1/m); on a box it is then a convex combination of its values at
    the corners in those parameters, and mu_M is convex in J, so the maximum over those corners bounds
    it (the others stay intervals). Degenerate sides give one corner. Returns (C, q) int8: 0 lo, 1 hi, 2 interval.
    """
    import itertools

    axes = []
    for j in range(q):
        if j in affine and box_hi[j] > box_lo[j]:
            axes.append((0, 1))
        else:
            axes.append((2,))
    return np.array(list(itertools.product(*axes)), dtype=np.int8).reshape(-1, q)
