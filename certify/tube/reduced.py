"""The reduced closed loop (Eq. 11 + the controller) on interval boxes: f, its Jacobians, its domain.

The same equations as :func:`hsim.model.closed_loop.reduced_rhs` / ``reduced_jac`` (which the tests
compare point by point), evaluated in outward-rounded interval arithmetic (:mod:`certify.tube.interval`)
over a box of states ``x`` and of the uncertain parameters ``theta`` in :data:`THETA` order. The other
parameters come from the float vector ``p`` of :func:`hsim.model.closed_loop.pack` (exact floats).

Units (SI): states ``[x_p m, v_p m/s, P_L Pa, x_v m, v_v m/s, x_c ...]``; ``theta = [P_s Pa, beta Pa,
m kg, d N s/m, k_sp m/V, k N/m]``.

The orifice law is the turbulent one (``p_lam = 0``); with ``sgn(x_v)`` of Eq. 2c the function is
continuous and piecewise smooth, with a kink of ``dz1 x_v / dx_v`` across ``x_v = 0``. On a box that
contains ``x_v = 0`` both one-sided branches are evaluated and hulled, so the interval Jacobian
contains Clarke's generalized Jacobian (the convex hull of both one-sided ones): the mean-value
inclusions the tube uses hold row by row (Clarke, Optimization and Nonsmooth Analysis, 1983, Thm. 2.3.7).

:func:`domain_ok` is the model's domain on the box: inside the stroke, positive chamber volumes, positive
square-root arguments of z1 on every branch present, positive mass and bulk modulus.
"""
from __future__ import annotations

from numba import njit

from certify.tube.interval import down, hull, iadd, idiv, imul, isqrt, isub, up
from hsim.model.closed_loop import IA, IALPHA, ICTRL, IKV, IL, INC, IPLAM, IPR, IV01, IV02, IW, IWV, IXI, IXPD

__all__ = ["THETA", "f_box", "jac_box", "domain_ok", "N_PLANT", "JX_MULTIAFFINE", "KINK"]

#: The uncertain parameters, in order (hsim.model.params.UNCERTAIN).
THETA = ("Ps", "beta", "m", "d", "ksp", "k")
#: For a fixed state, d f / d x is multi-affine in (beta, 1/m, d, ksp, k): row v_p is (-k, -d, A) / m,
#: row P_L is beta times a function of the state and P_s, row v_v is ksp times constants; 1/m is monotone in
#: m, so the corners in m give the extremes of 1/m. P_s enters through sqrt(arg) and 1 / sqrt(arg): not affine.
JX_MULTIAFFINE = (1, 2, 3, 4, 5)
#: The state whose sign switches the branch of the orifice law (x_v): d f / d x jumps across x_v = 0.
KINK = 3
N_PLANT = 5


@njit(cache=True)
def _c(p):
    """Kv w / sqrt(1 + alpha^3) as an interval."""
    al = p[IALPHA]
    a3l, a3h = imul(al, al, al, al)
    a3l, a3h = imul(a3l, a3h, al, al)
    sl, sh = isqrt(down(1.0 + a3l), up(1.0 + a3h))
    gl, gh = imul(p[IKV], p[IKV], p[IW], p[IW])
    return idiv(gl, gh, sl, sh)


@njit(cache=True)
def _args(PLl, PLh, Psl, Psh, p):
    """Square-root arguments of z1: branch + (x_v >= 0): Ps - Pr - P_L; branch - : alpha (Ps - Pr) + P_L."""
    psl, psh = isub(Psl, Psh, p[IPR], p[IPR])
    apl, aph = isub(psl, psh, PLl, PLh)
    al = p[IALPHA]
    bl, bh = imul(psl, psh, al, al)
    aml, amh = iadd(bl, bh, PLl, PLh)
    return apl, aph, aml, amh


@njit(cache=True)
def _z2(xpl, xph, betal, betah, p):
    """z2 = beta (1/V1 + alpha^2/V2), dz2/dx_p = beta (-A1/V1^2 + alpha^3 A1/V2^2), and 1/V1 + alpha^2/V2."""
    A1 = p[IA]
    al = p[IALPHA]
    A2l, A2h = imul(al, al, A1, A1)
    t1l, t1h = imul(A1, A1, xpl, xph)
    V1l, V1h = iadd(p[IV01], p[IV01], t1l, t1h)
    t2l, t2h = imul(A2l, A2h, xpl, xph)
    V2l, V2h = isub(p[IV02], p[IV02], t2l, t2h)
    i1l, i1h = idiv(1.0, 1.0, V1l, V1h)
    a2l, a2h = imul(al, al, al, al)
    i2l, i2h = idiv(a2l, a2h, V2l, V2h)
    wl, wh = iadd(i1l, i1h, i2l, i2h)
    zl, zh = imul(betal, betah, wl, wh)
    # derivative: -A1/V1^2 + alpha^2 A2 / V2^2
    q1l, q1h = imul(i1l, i1h, i1l, i1h)
    q1l, q1h = imul(q1l, q1h, A1, A1)
    r2l, r2h = idiv(1.0, 1.0, V2l, V2h)
    q2l, q2h = imul(r2l, r2h, r2l, r2h)
    q2l, q2h = imul(q2l, q2h, a2l, a2h)
    q2l, q2h = imul(q2l, q2h, A2l, A2h)
    dl, dh = isub(q2l, q2h, q1l, q1h)
    dzl, dzh = imul(betal, betah, dl, dh)
    return zl, zh, dzl, dzh, wl, wh


@njit(cache=True)
def _valve_terms(PLl, PLh, xvl, xvh, Psl, Psh, p, mode):
    """Over the branches present on the box: z1 x_v, z1, x_v dz1/dP_L, x_v dz1/dP_s (intervals).

    ``mode`` 0: the branches of sgn(x_v) present on the box; 1: only the x_v >= 0 branch, on the box
    clipped to x_v >= 0; 2: only the x_v < 0 branch, on its closure x_v <= 0 (the one-sided limits)."""
    cl, ch = _c(p)
    apl, aph, aml, amh = _args(PLl, PLh, Psl, Psh, p)
    al = p[IALPHA]
    first = True
    zxl = zxh = zl = zh = gpl = gph = gsl = gsh = 0.0
    for branch in range(2):
        if branch == 0:
            if not (mode == 1 or (mode == 0 and xvh >= 0.0)):
                continue
            lo = max(xvl, 0.0)
            hi = max(xvh, 0.0)     # forced on a box below 0: the one-sided limit at x_v = 0
            sl, sh = isqrt(apl, aph)
            dargl, dargh = 1.0, 1.0        # d arg / d Ps
            sgn = 1.0
        else:
            if not (mode == 2 or (mode == 0 and xvl < 0.0)):
                continue
            lo = min(xvl, 0.0)
            hi = min(xvh, 0.0)
            sl, sh = isqrt(aml, amh)
            dargl, dargh = al, al
            sgn = -1.0
        z1l, z1h = imul(cl, ch, sl, sh)
        ml, mh = imul(z1l, z1h, lo, hi)                   # z1 x_v
        # x_v dz1/dP_L = -c |x_v| / (2 sqrt(arg)); |x_v| = sgn x_v on this branch
        al_, ah_ = (lo, hi) if sgn > 0 else (-hi, -lo)
        hl, hh = idiv(cl, ch, down(2.0 * sl), up(2.0 * sh))  # c / (2 sqrt(arg))
        pl_, ph_ = imul(hl, hh, al_, ah_)
        pl_, ph_ = -ph_, -pl_
        # x_v dz1/dP_s = x_v c darg / (2 sqrt(arg))
        ql_, qh_ = imul(hl, hh, dargl, dargh)
        ql_, qh_ = imul(ql_, qh_, lo, hi)
        if first:
            zxl, zxh, zl, zh, gpl, gph, gsl, gsh = ml, mh, z1l, z1h, pl_, ph_, ql_, qh_
            first = False
        else:
            zxl, zxh = hull(zxl, zxh, ml, mh)
            zl, zh = hull(zl, zh, z1l, z1h)
            gpl, gph = hull(gpl, gph, pl_, ph_)
            gsl, gsh = hull(gsl, gsh, ql_, qh_)
    return zxl, zxh, zl, zh, gpl, gph, gsl, gsh


@njit(cache=True)
def _u(xl, xh, p, off):
    """Controller output u = C x_c + D (x_pd - x_p) as an interval."""
    nc = int(p[INC])
    c = ICTRL + nc * nc + nc
    el, eh = isub(p[IXPD], p[IXPD], xl[0], xh[0])
    ul, uh = imul(p[c + nc], p[c + nc], el, eh)
    for i in range(nc):
        tl, th = imul(p[c + i], p[c + i], xl[off + i], xh[off + i])
        ul, uh = iadd(ul, uh, tl, th)
    return ul, uh, el, eh


@njit(cache=True)
def domain_ok(xl, xh, tl, th, p):
    """Is every point of the box inside the model's domain (see the module docstring)?"""
    half = 0.5 * p[IL]
    if not (xl[0] >= -half and xh[0] <= half):
        return False
    if not (tl[1] > 0.0 and tl[2] > 0.0 and tl[0] > p[IPR]):
        return False
    if p[IPLAM] != 0.0:
        return False
    A1 = p[IA]
    t1l, _ = imul(A1, A1, xl[0], xh[0])
    if not down(p[IV01] + t1l) > 0.0:
        return False
    A2l, A2h = imul(p[IALPHA], p[IALPHA], A1, A1)
    _, t2h = imul(A2l, A2h, xl[0], xh[0])
    if not down(p[IV02] - t2h) > 0.0:
        return False
    apl, aph, aml, amh = _args(xl[2], xh[2], tl[0], th[0], p)
    if xh[3] >= 0.0 and not apl > 0.0:
        return False
    if xl[3] < 0.0 and not aml > 0.0:
        return False
    return True


@njit(cache=True)
def shared_f(xl, xh, tl, th, p, ol, oh):
    """The rows both tube models share (same state indices): x_p' = v_p, v_p' = (A P_L - k x_p - d v_p) / m, the
    valve (x_v' = v_v, v_v' = -w^2 x_v - 2 xi w v_v + ksp w^2 u) and the controller (A_c x_c + B_c e); the
    caller writes the pressure rows."""
    ml, mh, dl, dh, kspl, ksph, kl, kh = tl[2], th[2], tl[3], th[3], tl[4], th[4], tl[5], th[5]
    A1 = p[IA]
    ol[0], oh[0] = xl[1], xh[1]
    # (A P_L - k x_p - d v_p) / m
    sl, sh = imul(A1, A1, xl[2], xh[2])
    t_l, t_h = imul(kl, kh, xl[0], xh[0])
    sl, sh = isub(sl, sh, t_l, t_h)
    t_l, t_h = imul(dl, dh, xl[1], xh[1])
    sl, sh = isub(sl, sh, t_l, t_h)
    ol[1], oh[1] = idiv(sl, sh, ml, mh)
    ol[3], oh[3] = xl[4], xh[4]
    # valve: -w^2 x_v - 2 xi w v_v + ksp w^2 u
    wv = p[IWV]
    w2l, w2h = imul(wv, wv, wv, wv)
    ul, uh, el, eh = _u(xl, xh, p, N_PLANT)
    al, ah = imul(w2l, w2h, xl[3], xh[3])
    gl, gh = imul(2.0 * p[IXI], 2.0 * p[IXI], wv, wv)
    t_l, t_h = imul(gl, gh, xl[4], xh[4])
    al, ah = iadd(al, ah, t_l, t_h)
    t_l, t_h = imul(kspl, ksph, w2l, w2h)
    t_l, t_h = imul(t_l, t_h, ul, uh)
    ol[4], oh[4] = isub(t_l, t_h, al, ah)
    # controller: A_c x_c + B_c e
    nc = int(p[INC])
    a = ICTRL
    b = a + nc * nc
    for i in range(nc):
        sl, sh = imul(p[b + i], p[b + i], el, eh)
        for j in range(nc):
            t_l, t_h = imul(p[a + i * nc + j], p[a + i * nc + j], xl[N_PLANT + j], xh[N_PLANT + j])
            sl, sh = iadd(sl, sh, t_l, t_h)
        ol[N_PLANT + i], oh[N_PLANT + i] = sl, sh


@njit(cache=True)
def f_box(xl, xh, tl, th, p, ol, oh):
    """Interval enclosure of the reduced closed-loop rhs over the box (x, theta): out = [ol, oh]."""
    shared_f(xl, xh, tl, th, p, ol, oh)
    A1 = p[IA]
    # z2 (z1 x_v - A v_p)
    zl, zh, _, _, _, _ = _z2(xl[0], xh[0], tl[1], th[1], p)
    zxl, zxh, _, _, _, _, _, _ = _valve_terms(xl[2], xh[2], xl[3], xh[3], tl[0], th[0], p, 0)
    t_l, t_h = imul(A1, A1, xl[1], xh[1])
    ql, qh = isub(zxl, zxh, t_l, t_h)
    ol[2], oh[2] = imul(zl, zh, ql, qh)


@njit(cache=True)
def shared_jac(xl, xh, tl, th, p, Jl, Jh, Tl, Th):
    """Zero the Jacobians, then the rows both tube models share (those of :func:`shared_f`)."""
    ml, mh, dl, dh, kspl, ksph, kl, kh = tl[2], th[2], tl[3], th[3], tl[4], th[4], tl[5], th[5]
    Jl[:, :] = 0.0
    Jh[:, :] = 0.0
    Tl[:, :] = 0.0
    Th[:, :] = 0.0
    A1 = p[IA]
    Jl[0, 1] = Jh[0, 1] = 1.0
    Jl[1, 0], Jh[1, 0] = idiv(-kh, -kl, ml, mh)
    Jl[1, 1], Jh[1, 1] = idiv(-dh, -dl, ml, mh)
    Jl[1, 2], Jh[1, 2] = idiv(A1, A1, ml, mh)
    # d f1 / d m = -(A P_L - k x_p - d v_p) / m^2; d/d d = -v_p / m; d/d k = -x_p / m
    sl, sh = imul(A1, A1, xl[2], xh[2])
    t_l, t_h = imul(kl, kh, xl[0], xh[0])
    sl, sh = isub(sl, sh, t_l, t_h)
    t_l, t_h = imul(dl, dh, xl[1], xh[1])
    sl, sh = isub(sl, sh, t_l, t_h)
    m2l, m2h = imul(ml, mh, ml, mh)
    ql, qh = idiv(sl, sh, m2l, m2h)
    Tl[1, 2], Th[1, 2] = -qh, -ql
    ql, qh = idiv(xl[1], xh[1], ml, mh)
    Tl[1, 3], Th[1, 3] = -qh, -ql
    ql, qh = idiv(xl[0], xh[0], ml, mh)
    Tl[1, 5], Th[1, 5] = -qh, -ql
    # valve rows
    Jl[3, 4] = Jh[3, 4] = 1.0
    wv = p[IWV]
    w2l, w2h = imul(wv, wv, wv, wv)
    Jl[4, 3], Jh[4, 3] = -w2h, -w2l
    gl, gh = imul(2.0 * p[IXI], 2.0 * p[IXI], wv, wv)
    Jl[4, 4], Jh[4, 4] = -gh, -gl
    ul, uh, _, _ = _u(xl, xh, p, N_PLANT)
    Tl[4, 4], Th[4, 4] = imul(w2l, w2h, ul, uh)
    kgl, kgh = imul(kspl, ksph, w2l, w2h)
    nc = int(p[INC])
    a = ICTRL
    b = a + nc * nc
    c = b + nc
    for i in range(nc):
        Jl[4, N_PLANT + i], Jh[4, N_PLANT + i] = imul(kgl, kgh, p[c + i], p[c + i])
        Jl[N_PLANT + i, 0] = Jh[N_PLANT + i, 0] = -p[b + i]
        for j in range(nc):
            Jl[N_PLANT + i, N_PLANT + j] = Jh[N_PLANT + i, N_PLANT + j] = p[a + i * nc + j]
    t_l, t_h = imul(kgl, kgh, p[c + nc], p[c + nc])
    Jl[4, 0], Jh[4, 0] = -t_h, -t_l


@njit(cache=True)
def jac_box(xl, xh, tl, th, p, branch, Jl, Jh, Tl, Th):
    """Interval Jacobians over the box: d f / d x into [Jl, Jh] (n x n), d f / d theta into [Tl, Th] (n x 6).

    ``branch``: 0 every branch of sgn(x_v) on the box (hulled); 1 / 2 only the x_v >= 0 / x_v <= 0 side
    (one-sided Jacobians, for the kink state :data:`KINK`)."""
    shared_jac(xl, xh, tl, th, p, Jl, Jh, Tl, Th)
    A1 = p[IA]
    # P_L row
    zl, zh, dzl, dzh, wl, wh = _z2(xl[0], xh[0], tl[1], th[1], p)
    zxl, zxh, z1l, z1h, gpl, gph, gsl, gsh = _valve_terms(xl[2], xh[2], xl[3], xh[3], tl[0], th[0], p, branch)
    t_l, t_h = imul(A1, A1, xl[1], xh[1])
    ql, qh = isub(zxl, zxh, t_l, t_h)                  # z1 x_v - A v_p
    Jl[2, 0], Jh[2, 0] = imul(dzl, dzh, ql, qh)
    t_l, t_h = imul(A1, A1, zl, zh)
    Jl[2, 1], Jh[2, 1] = -t_h, -t_l
    Jl[2, 2], Jh[2, 2] = imul(zl, zh, gpl, gph)
    Jl[2, 3], Jh[2, 3] = imul(zl, zh, z1l, z1h)
    Tl[2, 0], Th[2, 0] = imul(zl, zh, gsl, gsh)
    Tl[2, 1], Th[2, 1] = imul(wl, wh, ql, qh)
