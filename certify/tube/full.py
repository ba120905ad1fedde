"""The full closed loop (Eq. 52 + the controller) on interval boxes, in the tube's coordinates.

The full model's chambers are sealed when the valve is closed, so it has a line of equilibria along
``sigma = P_1 + P_2 - P_s - P_r`` (docs/steps.md Sec. 6): along sigma it does not contract, and one
contraction metric for all its states has rate 0 at rest and near the target. The tube therefore works in
the coordinates ::

    z = [x_p, v_p, P_L, x_v, v_v, x_c1, ..., x_cnc, psi]      (SI: m, m/s, Pa, m, m/s, ..., Pa)

with ``P_L = P_1 - P_2`` and ``psi = sigma - rho(x_p) P_L`` last, ``rho = (V_02 - V_01 - 2 A x_p) / V_T``,
``V_T = V_01 + V_02``: the first ``n - 1`` states are the reduced model's (same order, same scale), ``psi`` is
the second block of the kernel's two-block comparison system (:mod:`certify.tube.kernel`). psi removes what
couples sigma to the first block (docs/steps.md Sec. 7): ``psi' = (2 beta / V_T)(Q_1 - Q_2) + (2 A / V_T) P_L v_p``.
The double-rod actuator of Eq. 52 (``alpha = 1``, so ``V_1 + V_2 = V_T``) only: :func:`domain_ok` refuses another
alpha. At rest ``P_L = psi = 0`` for every theta, so the initial state does not depend on theta.

In sigma coordinates (``g = K_v w``, ``b_i = beta / V_i``, ``u_i = Q_i - A v_p``; ``domain_sigma`` and the rows
but the last, ``_f_common`` / ``_jac_common``) the pressure rows are ::

    P_L'   = b_1 u_1 + b_2 u_2,        sigma' = b_1 u_1 - b_2 u_2,
    Q_i    = g x_v sqrt(dp_i),         x_v >= 0: dp_1 = (P_s - P_r - sigma - P_L) / 2, dp_2 = (P_s - P_r + sigma - P_L) / 2
                                       x_v <  0: dp_1 = (P_s - P_r + sigma + P_L) / 2, dp_2 = (P_s - P_r - sigma + P_L) / 2

(the flows of :func:`hsim.model.valve.flows`); the public ``f_box``, ``jac_box``, ``domain_ok`` evaluate it on the
box ``sigma in psi + rho(x_p) P_L``, write the psi row out and apply the chain rule (tests/test_full_tube.py
compares them with :func:`hsim.model.closed_loop.full_rhs` through the change of coordinates). As in
:mod:`certify.tube.reduced`, on a box that straddles ``x_v = 0`` both branches are evaluated and hulled
(Clarke's generalized Jacobian), ``branch`` 1 / 2 gives the one-sided Jacobians, and ``theta = [P_s Pa,
beta Pa, m kg, d N s/m, k_sp m/V, k N/m]``.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from certify.tube.interval import hull, iadd, idiv, imul, isqrt, isub, down, up
from certify.tube.reduced import JX_MULTIAFFINE, THETA, shared_f, shared_jac
from hsim.model.closed_loop import IA, IALPHA, IKV, IL, IPLAM, IPR, IV01, IV02, IW

__all__ = ["THETA", "f_box", "jac_box", "domain_ok", "KINK", "JX_MULTIAFFINE", "to_tube", "psi_of", "to_full_box",
           "sigma_interval", "model_order_boxes"]

#: The state whose sign switches the orifice branch (x_v), as in the reduced model.
KINK = 3
#: The plant's states before the controller's (x_p, v_p, P_L, x_v, v_v); sigma follows the controller.
N_PLANT = 5


def to_tube(X, Ps, Pr):
    """Full-model states (rows, the order of ``hsim.model.closed_loop.state_names("full")``) to the sigma
    coordinates (the last column sigma; :func:`psi_of` then gives the tube's). Floats: for the center, which is
    only a proposal."""
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    Z = np.empty_like(X)
    Z[:, 0:2] = X[:, 0:2]
    Z[:, 2] = X[:, 2] - X[:, 3]
    Z[:, 3:-1] = X[:, 4:]
    Z[:, -1] = X[:, 2] + X[:, 3] - Ps - Pr
    return Z


def to_full_box(lo, hi, ps_lo, ps_hi, Pr):
    """An outward box of the full-model states for a box of sigma coordinates and every P_s in [ps_lo, ps_hi]:
    ``P_1 = (P_s + P_r + sigma + P_L) / 2``, ``P_2 = (P_s + P_r + sigma - P_L) / 2`` in interval arithmetic."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    outl = np.empty(lo.shape)
    outh = np.empty(lo.shape)
    for k in range(lo.shape[0]):
        outl[k, 0:2], outh[k, 0:2] = lo[k, 0:2], hi[k, 0:2]
        outl[k, 4:], outh[k, 4:] = lo[k, 3:-1], hi[k, 3:-1]
        bl, bh = iadd(ps_lo, ps_hi, Pr, Pr)
        bl, bh = iadd(bl, bh, lo[k, -1], hi[k, -1])
        p1l, p1h = iadd(bl, bh, lo[k, 2], hi[k, 2])
        p2l, p2h = isub(bl, bh, lo[k, 2], hi[k, 2])
        outl[k, 2], outh[k, 2] = 0.5 * p1l, 0.5 * p1h      # halving is exact
        outl[k, 3], outh[k, 3] = 0.5 * p2l, 0.5 * p2h
    return outl, outh


@njit(cache=True)
def _side(xvl, xvh, mode, br):
    """Orifice branch ``br`` (0: x_v >= 0, 1: x_v < 0) of an x_v interval: ``(present, lo, hi, |lo|, |hi|)``, the part
    of ``[xvl, xvh]`` on that side and its magnitude's interval; ``mode`` 0 takes the branches the interval meets,
    1 / 2 one closed side (x_v >= 0 / x_v <= 0) whatever the interval."""
    if br == 0:
        lo = max(xvl, 0.0)
        hi = max(xvh, 0.0)
        return mode == 1 or (mode == 0 and xvh >= 0.0), lo, hi, lo, hi
    lo = min(xvl, 0.0)
    hi = min(xvh, 0.0)
    return mode == 2 or (mode == 0 and xvl < 0.0), lo, hi, -hi, -lo


@njit(cache=True)
def _drops(PLl, PLh, sgl, sgh, Psl, Psh, p, branch):
    """(dp_1, dp_2) on one orifice branch (0: x_v >= 0, 1: x_v < 0), intervals [Pa]."""
    hl, hh = isub(Psl, Psh, p[IPR], p[IPR])
    if branch == 0:
        al, ah = iadd(sgl, sgh, PLl, PLh)
        d1l, d1h = isub(hl, hh, al, ah)
        bl, bh = isub(sgl, sgh, PLl, PLh)
        d2l, d2h = iadd(hl, hh, bl, bh)
    else:
        al, ah = iadd(sgl, sgh, PLl, PLh)
        d1l, d1h = iadd(hl, hh, al, ah)
        bl, bh = isub(sgl, sgh, PLl, PLh)
        d2l, d2h = isub(hl, hh, bl, bh)
    return 0.5 * d1l, 0.5 * d1h, 0.5 * d2l, 0.5 * d2h


@njit(cache=True)
def _volumes(xpl, xph, p):
    """1 / V_1 and 1 / V_2 (intervals) and A."""
    A = p[IA]
    tl, th = imul(A, A, xpl, xph)
    V1l, V1h = iadd(p[IV01], p[IV01], tl, th)
    V2l, V2h = isub(p[IV02], p[IV02], tl, th)
    i1l, i1h = idiv(1.0, 1.0, V1l, V1h)
    i2l, i2h = idiv(1.0, 1.0, V2l, V2h)
    return i1l, i1h, i2l, i2h


@njit(cache=True)
def _flows(xl, xh, Psl, Psh, p, mode, out):
    """Over the branches present (mode 0), or one closed side (1: x_v >= 0, 2: x_v <= 0), hulled into ``out``
    (2 x 5 x 2: flow i, [Q_i, dQ_i/dx_v, dQ_i/dP_L, dQ_i/dsigma, dQ_i/dP_s], lo/hi)."""
    gl, gh = imul(p[IKV], p[IKV], p[IW], p[IW])
    n = xl.shape[0]
    first = True
    for br in range(2):
        present, lo, hi, al_, ah_ = _side(xl[3], xh[3], mode, br)
        if not present:
            continue
        d1l, d1h, d2l, d2h = _drops(xl[2], xh[2], xl[n - 1], xh[n - 1], Psl, Psh, p, br)
        for i in range(2):
            dl, dh = (d1l, d1h) if i == 0 else (d2l, d2h)
            sl, sh = isqrt(dl, dh)
            gsl, gsh = imul(gl, gh, sl, sh)                     # dQ/dx_v = g sqrt(dp)
            ql, qh = imul(gsl, gsh, lo, hi)                     # Q = g x_v sqrt(dp)
            # g |x_v| / (4 sqrt(dp)) and g x_v / (4 sqrt(dp))
            cl, ch = idiv(gl, gh, down(4.0 * sl), up(4.0 * sh))
            ml, mh = imul(cl, ch, al_, ah_)
            xvl, xvh = imul(cl, ch, lo, hi)
            # d dp/d P_L = -sgn/2 on flow 1 and flow 2; d dp/d sigma = -sgn/2 (flow 1), +sgn/2 (flow 2)
            dPLl, dPLh = -mh, -ml
            if i == 0:
                dsl, dsh = -mh, -ml
            else:
                dsl, dsh = ml, mh
            vals = ((ql, qh), (gsl, gsh), (dPLl, dPLh), (dsl, dsh), (xvl, xvh))
            for j in range(5):
                vl, vh = vals[j]
                if first:
                    out[i, j, 0], out[i, j, 1] = vl, vh
                else:
                    out[i, j, 0], out[i, j, 1] = hull(out[i, j, 0], out[i, j, 1], vl, vh)
        first = False


@njit(cache=True)
def domain_sigma(xl, xh, tl, th, p):
    """(sigma coordinates) Is every point of the box inside the model's domain: the stroke, positive chamber volumes, positive
    pressure drops under every square root on each branch present, positive m, beta and P_s > P_r, the
    turbulent orifice law (``p_lam = 0``) and the double-rod actuator (``alpha = 1``)."""
    half = 0.5 * p[IL]
    if not (xl[0] >= -half and xh[0] <= half):
        return False
    if not (tl[1] > 0.0 and tl[2] > 0.0 and tl[0] > p[IPR]):
        return False
    if p[IPLAM] != 0.0 or p[IALPHA] != 1.0:
        return False
    A = p[IA]
    tlo, thi = imul(A, A, xl[0], xh[0])
    if not (down(p[IV01] + tlo) > 0.0 and down(p[IV02] - thi) > 0.0):
        return False
    n = xl.shape[0]
    for br in range(2):
        if br == 0 and not xh[3] >= 0.0:
            continue
        if br == 1 and not xl[3] < 0.0:
            continue
        d1l, _, d2l, _ = _drops(xl[2], xh[2], xl[n - 1], xh[n - 1], tl[0], th[0], p, br)
        if not (d1l > 0.0 and d2l > 0.0):
            return False
    return True


@njit(cache=True)
def _f_common(xl, xh, tl, th, p, ol, oh):
    """(sigma coordinates) Interval enclosure of every row of the rhs but the last (the caller's: psi)."""
    shared_f(xl, xh, tl, th, p, ol, oh)      # x_p, v_p, the valve and the controller: the reduced model's rows
    A = p[IA]
    fl = np.empty((2, 5, 2))
    _flows(xl, xh, tl[0], th[0], p, 0, fl)
    i1l, i1h, i2l, i2h = _volumes(xl[0], xh[0], p)
    avl, avh = imul(A, A, xl[1], xh[1])
    u1l, u1h = isub(fl[0, 0, 0], fl[0, 0, 1], avl, avh)
    u2l, u2h = isub(fl[1, 0, 0], fl[1, 0, 1], avl, avh)
    c1l, c1h = imul(i1l, i1h, u1l, u1h)
    c2l, c2h = imul(i2l, i2h, u2l, u2h)
    s_l, s_h = iadd(c1l, c1h, c2l, c2h)
    ol[2], oh[2] = imul(tl[1], th[1], s_l, s_h)


@njit(cache=True)
def _jac_common(xl, xh, tl, th, p, branch, Jl, Jh, Tl, Th):
    """(sigma coordinates) Interval Jacobians of every row but the last (left zero: the caller's, psi), d f / d x
    into [Jl, Jh] (n x n), d f / d theta into [Tl, Th] (n x 6). ``branch``: 0 every branch of sgn(x_v) on the box
    (hulled); 1 / 2 only the x_v >= 0 / x_v <= 0 side."""
    n = xl.shape[0]
    s = n - 1
    bl, bh = tl[1], th[1]
    shared_jac(xl, xh, tl, th, p, Jl, Jh, Tl, Th)     # the reduced model's rows (x_p, v_p, valve, controller)
    A = p[IA]
    # the P_L row: f_PL = beta (u1 / V1 + u2 / V2)
    fl = np.empty((2, 5, 2))
    _flows(xl, xh, tl[0], th[0], p, branch, fl)
    i1l, i1h, i2l, i2h = _volumes(xl[0], xh[0], p)
    avl, avh = imul(A, A, xl[1], xh[1])
    u1l, u1h = isub(fl[0, 0, 0], fl[0, 0, 1], avl, avh)
    u2l, u2h = isub(fl[1, 0, 0], fl[1, 0, 1], avl, avh)
    b1l, b1h = imul(bl, bh, i1l, i1h)                # beta / V1
    b2l, b2h = imul(bl, bh, i2l, i2h)
    # d/dx_p: -beta A / V1^2 u1 (flow 1), +beta A / V2^2 u2 (flow 2)
    e1l, e1h = imul(b1l, b1h, i1l, i1h)
    e1l, e1h = imul(e1l, e1h, A, A)
    e1l, e1h = imul(e1l, e1h, u1l, u1h)
    e1l, e1h = -e1h, -e1l
    e2l, e2h = imul(b2l, b2h, i2l, i2h)
    e2l, e2h = imul(e2l, e2h, A, A)
    e2l, e2h = imul(e2l, e2h, u2l, u2h)
    # P_L row = flow-1 term + flow-2 term, per column
    for col in range(5):
        if col == 0:        # x_p
            a1l, a1h, a2l, a2h = e1l, e1h, e2l, e2h
            cidx = 0
        elif col == 1:      # v_p: -A beta / V_i
            a1l, a1h = imul(-A, -A, b1l, b1h)
            a2l, a2h = imul(-A, -A, b2l, b2h)
            cidx = 1
        else:               # x_v, P_L, sigma: beta / V_i dQ_i / d.
            j = 1 if col == 2 else (2 if col == 3 else 3)
            a1l, a1h = imul(b1l, b1h, fl[0, j, 0], fl[0, j, 1])
            a2l, a2h = imul(b2l, b2h, fl[1, j, 0], fl[1, j, 1])
            cidx = 3 if col == 2 else (2 if col == 3 else s)
        Jl[2, cidx], Jh[2, cidx] = iadd(a1l, a1h, a2l, a2h)
    # d/dP_s: beta / V_i dQ_i/dP_s; d/dbeta: u_i / V_i
    a1l, a1h = imul(b1l, b1h, fl[0, 4, 0], fl[0, 4, 1])
    a2l, a2h = imul(b2l, b2h, fl[1, 4, 0], fl[1, 4, 1])
    c1l, c1h = imul(i1l, i1h, u1l, u1h)
    c2l, c2h = imul(i2l, i2h, u2l, u2h)
    Tl[2, 0], Th[2, 0] = iadd(a1l, a1h, a2l, a2h)
    Tl[2, 1], Th[2, 1] = iadd(c1l, c1h, c2l, c2h)


# ---- the tube's coordinates: psi = sigma - rho(x_p) P_L ----------------------------------------------------
# rho = (1/V_1 - 1/V_2) / (1/V_1 + 1/V_2) = (V_2 - V_1) / (V_1 + V_2) = (V_02 - V_01 - 2 A x_p) / V_T, V_T = V_01 + V_02:
# sigma' - rho P_L' = (1 - rho) b_1 u_1 - (1 + rho) b_2 u_2 = (2 beta / V_T) (Q_1 - Q_2) (the A v_p terms cancel), so
#   psi' = (2 beta / V_T) (Q_1 - Q_2) + (2 A / V_T) P_L v_p,   Q_1 - Q_2 = -g |x_v| sigma / (sqrt(dp_1) + sqrt(dp_2))


@njit(cache=True)
def _rho(xpl, xph, p):
    """rho(x_p) = (V_02 - V_01 - 2 A x_p) / V_T (interval) and rho' = -2 A / V_T (interval)."""
    A = p[IA]
    vtl, vth = iadd(p[IV01], p[IV01], p[IV02], p[IV02])
    al, ah = imul(2.0 * A, 2.0 * A, xpl, xph)       # 2 A is exact
    nl, nh = isub(p[IV02], p[IV02], p[IV01], p[IV01])
    nl, nh = isub(nl, nh, al, ah)
    rl, rh = idiv(nl, nh, vtl, vth)
    dl, dh = idiv(-2.0 * A, -2.0 * A, vtl, vth)
    return rl, rh, dl, dh, vtl, vth


@njit(cache=True)
def _sigma_box(xl, xh, p, sl, sh):
    """The sigma-coordinate box of a psi-coordinate box (sigma in psi + rho(x_p) P_L); returns rho, rho', V_T."""
    n = xl.shape[0]
    for i in range(n):
        sl[i] = xl[i]
        sh[i] = xh[i]
    rl, rh, dl, dh, vtl, vth = _rho(xl[0], xh[0], p)
    al, ah = imul(rl, rh, xl[2], xh[2])
    sl[n - 1], sh[n - 1] = iadd(xl[n - 1], xh[n - 1], al, ah)
    return rl, rh, dl, dh, vtl, vth


@njit(cache=True)
def _psi_row(sl, sh, Psl, Psh, p, mode):
    """Over the branches present (mode 0) or one closed side (1, 2), on a sigma-coordinate box: hulls of
    D = Q_1 - Q_2 and its partials in (x_v, P_L, sigma, P_s) at fixed sigma (module comment above)."""
    n = sl.shape[0]
    gl, gh = imul(p[IKV], p[IKV], p[IW], p[IW])
    first = True
    out = np.zeros((5, 2))
    for br in range(2):
        present, lo, hi, al_, ah_ = _side(sl[3], sh[3], mode, br)
        if not present:
            continue
        d1l, d1h, d2l, d2h = _drops(sl[2], sh[2], sl[n - 1], sh[n - 1], Psl, Psh, p, br)
        s1l, s1h = isqrt(d1l, d1h)
        s2l, s2h = isqrt(d2l, d2h)
        ssl, ssh = iadd(s1l, s1h, s2l, s2h)
        # s_1 - s_2 = (dp_1 - dp_2) / (s_1 + s_2) = -sgn sigma / (s_1 + s_2)
        ql, qh = idiv(sl[n - 1], sh[n - 1], ssl, ssh)
        if br == 0:                                          # sgn(x_v) = +1 on this side
            ql, qh = -qh, -ql
        dxl, dxh = imul(gl, gh, ql, qh)                      # dD/dx_v = g (s_1 - s_2)
        Dl, Dh = imul(dxl, dxh, lo, hi)                      # D = g x_v (s_1 - s_2)
        i1l, i1h = idiv(1.0, 1.0, s1l, s1h)
        i2l, i2h = idiv(1.0, 1.0, s2l, s2h)
        dfl, dfh = isub(i1l, i1h, i2l, i2h)                  # 1/s_1 - 1/s_2
        sml, smh = iadd(i1l, i1h, i2l, i2h)                  # 1/s_1 + 1/s_2
        cl, ch = imul(gl, gh, 0.25, 0.25)                    # g / 4 (exact scaling)
        ml, mh = imul(cl, ch, al_, ah_)                      # g |x_v| / 4
        xvl, xvh = imul(cl, ch, lo, hi)                      # g x_v / 4
        pl_l, pl_h = imul(ml, mh, dfl, dfh)                  # dD/dP_L = -g|x_v|/4 (1/s_1 - 1/s_2)
        pl_l, pl_h = -pl_h, -pl_l
        sgl, sgh = imul(ml, mh, sml, smh)                    # dD/dsigma = -g|x_v|/4 (1/s_1 + 1/s_2)
        sgl, sgh = -sgh, -sgl
        psl, psh = imul(xvl, xvh, dfl, dfh)                  # dD/dP_s = g x_v/4 (1/s_1 - 1/s_2)
        vals = ((Dl, Dh), (dxl, dxh), (pl_l, pl_h), (sgl, sgh), (psl, psh))
        for j in range(5):
            vl, vh = vals[j]
            if first:
                out[j, 0], out[j, 1] = vl, vh
            else:
                out[j, 0], out[j, 1] = hull(out[j, 0], out[j, 1], vl, vh)
        first = False
    return out


def psi_of(X, p):
    """sigma-coordinate rows (the last column sigma) to psi = sigma - rho(x_p) P_L (floats: the center)."""
    X = np.array(X, dtype=np.float64)
    vt = p[IV01] + p[IV02]
    X[:, -1] = X[:, -1] - (p[IV02] - p[IV01] - 2.0 * p[IA] * X[:, 0]) / vt * X[:, 2]
    return X


@njit(cache=True)
def domain_ok(xl, xh, tl, th, p):
    """Is every point of the (psi-coordinate) box inside the model's domain (:func:`domain_sigma`)?"""
    n = xl.shape[0]
    sl = np.empty(n)
    sh = np.empty(n)
    _sigma_box(xl, xh, p, sl, sh)
    return domain_sigma(sl, sh, tl, th, p)


@njit(cache=True)
def f_box(xl, xh, tl, th, p, ol, oh):
    """Interval enclosure of the full closed-loop rhs in the tube's coordinates (module comment above)."""
    n = xl.shape[0]
    sl = np.empty(n)
    sh = np.empty(n)
    _, _, _, _, vtl, vth = _sigma_box(xl, xh, p, sl, sh)
    _f_common(sl, sh, tl, th, p, ol, oh)
    D = _psi_row(sl, sh, tl[0], th[0], p, 0)
    A = p[IA]
    kl, kh = imul(2.0, 2.0, tl[1], th[1])
    kl, kh = idiv(kl, kh, vtl, vth)                           # 2 beta / V_T
    al, ah = imul(kl, kh, D[0, 0], D[0, 1])
    cl, ch = idiv(2.0 * A, 2.0 * A, vtl, vth)                 # 2 A / V_T
    bl, bh = imul(xl[2], xh[2], xl[1], xh[1])
    bl, bh = imul(cl, ch, bl, bh)
    ol[n - 1], oh[n - 1] = iadd(al, ah, bl, bh)


@njit(cache=True)
def jac_box(xl, xh, tl, th, p, branch, Jl, Jh, Tl, Th):
    """Interval Jacobians in the tube's coordinates: the other rows in sigma coordinates, the psi row written out,
    then the chain rule through sigma = psi + rho(x_p) P_L (the x_p column gains J_sigma rho' P_L, the P_L column
    J_sigma rho)."""
    n = xl.shape[0]
    s = n - 1
    sl = np.empty(n)
    sh = np.empty(n)
    rl, rh, rdl, rdh, vtl, vth = _sigma_box(xl, xh, p, sl, sh)
    _jac_common(sl, sh, tl, th, p, branch, Jl, Jh, Tl, Th)
    D = _psi_row(sl, sh, tl[0], th[0], p, branch)
    A = p[IA]
    kl, kh = imul(2.0, 2.0, tl[1], th[1])
    kl, kh = idiv(kl, kh, vtl, vth)                           # 2 beta / V_T
    cl, ch = idiv(2.0 * A, 2.0 * A, vtl, vth)                 # 2 A / V_T
    Jl[s, 3], Jh[s, 3] = imul(kl, kh, D[1, 0], D[1, 1])      # x_v
    al, ah = imul(kl, kh, D[2, 0], D[2, 1])                   # P_L: (2 beta/V_T) dD/dP_L + (2A/V_T) v_p
    bl, bh = imul(cl, ch, xl[1], xh[1])
    Jl[s, 2], Jh[s, 2] = iadd(al, ah, bl, bh)
    Jl[s, 1], Jh[s, 1] = imul(cl, ch, xl[2], xh[2])          # v_p: (2A/V_T) P_L
    Jl[s, s], Jh[s, s] = imul(kl, kh, D[3, 0], D[3, 1])      # sigma
    Tl[s, 0], Th[s, 0] = imul(kl, kh, D[4, 0], D[4, 1])      # P_s
    ql, qh = idiv(2.0, 2.0, vtl, vth)
    Tl[s, 1], Th[s, 1] = imul(ql, qh, D[0, 0], D[0, 1])      # beta: (2 / V_T) D
    # chain rule: d/dx_p += J_sigma rho' P_L, d/dP_L += J_sigma rho
    pdl, pdh = imul(rdl, rdh, xl[2], xh[2])
    for i in range(n):
        js_l, js_h = Jl[i, s], Jh[i, s]
        al, ah = imul(js_l, js_h, pdl, pdh)
        Jl[i, 0], Jh[i, 0] = iadd(Jl[i, 0], Jh[i, 0], al, ah)
        al, ah = imul(js_l, js_h, rl, rh)
        Jl[i, 2], Jh[i, 2] = iadd(Jl[i, 2], Jh[i, 2], al, ah)


def sigma_interval(lo, hi, p):
    """An outward interval of sigma = psi + rho(x_p) P_L over a box of the tube's coordinates [Pa] (the
    terminal set bounds sigma, not psi)."""
    n = len(lo)
    sl = np.empty(n)
    sh = np.empty(n)
    _sigma_box(np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64), p, sl, sh)
    return float(sl[-1]), float(sh[-1])


def model_order_boxes(lo, hi, p, box: dict, Pr: float):
    """Segment boxes of the tube's coordinates (K, 9) to outward boxes in the model's state order (K, 9:
    ``hsim.model.closed_loop.state_names("full")``, P_1 and P_2) for every theta of ``box``: sigma recovered from
    psi (:func:`certify.tube.full.sigma_interval`), then P_1, P_2 for every P_s of the box."""
    a, b = np.array(lo, dtype=np.float64), np.array(hi, dtype=np.float64)
    for k in range(a.shape[0]):
        a[k, -1], b[k, -1] = sigma_interval(lo[k], hi[k], p)
    return to_full_box(a, b, box["Ps"][0], box["Ps"][1], float(Pr))
