"""Lyapunov cross-check of simulated states against a certificate, as numba kernels.

Coordinates (Eq. 64): the certificate's error state is
``e = [x_p - x_pd, v_p, P_L - k x_pd / A, x_v, v_v, x_c]`` with ``P_L = P_1 - P_2``
for the full model (double-rod, alpha = 1) and the state P_L for the reduced one.
At a state x: ``V = e^T P e`` and ``Vdot = 2 e^T P edot`` with ``edot`` taken from
the nonlinear vector field itself (``full_rhs`` / ``reduced_rhs``).

Validity region (where the T-S model is exact, so the certificate claims Vdot < 0
for e != 0):

* reduced model (Eq. 11): ``x_lo <= x_p <= x_hi`` and ``|P_L| <= f (P_s - P_r)``;
* full model (Eq. 52): ``x_lo <= x_p <= x_hi`` and the effective valve gain
  ``g_eff = (Q1/V1 + Q2/V2) / (x_v (1/V1 + 1/V2))`` in ``[g2, g1]``;
* both: z2 (Eq. 13b) in the certificate's ``[h2, h1]``.

Why the full-model region is exact (proved in docs/montecarlo.md): with alpha = 1,
``P_L' = P_1' - P_2' = z2 (g_eff x_v - A v_p)`` with the same
``z2 = beta (1/V1 + 1/V2)`` as Eq. 13b, and the v_p row is
``(A P_L - k x_p - d v_p)/m``; every other row is linear. So the full model's error
dynamics are ``sum_rho q_rho A_rho e`` with memberships built from ``g_eff`` instead
of z1, whenever ``g_eff`` lies in [g2, g1] and z2 in [h2, h1] (x_p in the region).
``g_eff`` is a weighted mean of ``Kv w sqrt(dp1)`` and ``Kv w sqrt(dp2)``
(weights ``(1/V_i) / (1/V1 + 1/V2)``), well defined at x_v = 0.

Rounding: a point is a violation only if ``Vdot`` exceeds a forward-error bound
``tau`` of its own floating-point evaluation (see :func:`vdot_tolerance`), so a
"violation" is a real contradiction of the certificate and not round-off near the
equilibrium.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from hsim.model.closed_loop import (IA, IBETA, ID, IK, IKSP, IKV, IM, INC, IPLAM, IPR, IPS, ICTRL, IV01, IV02, IW, IWV, IXI,
                     IXPD, full_rhs, reduced_rhs)
from hsim.model.valve import orifice_sqrt, sgn, z2

__all__ = ["MODEL_FULL", "MODEL_REDUCED", "EXIT_NAMES", "error_state", "g_eff", "region_exit",
           "vdot_tolerance", "v_tolerance", "row_magnitudes", "lyapunov_point"]

MODEL_FULL = 0
MODEL_REDUCED = 1
#: Codes of the bound by which a state left the validity region (0: inside).
EXIT_NAMES = ("inside", "x_p<lo", "x_p>hi", "g_eff<g2", "g_eff>g1", "|P_L|>f*Ps", "z2<h2", "z2>h1")
_EPS = float(np.finfo(np.float64).eps)
ROUNDING_FACTOR = 16.0   # multiple of eps per elementary operation chain in the bound


@njit(cache=True, error_model="numpy", inline="always")
def g_eff(x, p):
    """Effective valve gain of the full model [m^2/s] (module docstring)."""
    xp, P1, P2, xv = x[0], x[2], x[3], x[4]
    A = p[IA]
    iV1 = 1.0 / (p[IV01] + A * xp)
    iV2 = 1.0 / (p[IV02] - A * xp)
    sg = sgn(xv)
    half = 0.5 * (p[IPS] - p[IPR])
    mid = 0.5 * (p[IPS] + p[IPR])
    s1, _ = orifice_sqrt(half + sg * (mid - P1), p[IPLAM])
    s2, _ = orifice_sqrt(half + sg * (P2 - mid), p[IPLAM])
    return p[IKV] * p[IW] * (iV1 * s1 + iV2 * s2) / (iV1 + iV2)


@njit(cache=True, error_model="numpy", inline="always")
def region_exit(x, p, model, xlo, xhi, pl_frac, g1, g2, h1, h2):
    """0 inside the validity region, else the code of the first violated bound (EXIT_NAMES).

    Besides the region's own bounds, z2 must lie in the certificate's [h2, h1]:
    automatic for physical sector bounds and beta in the box, but not for sector
    values that are not bounds of the physics (the paper preset).
    """
    if x[0] < xlo:
        return 1
    if x[0] > xhi:
        return 2
    zz2, _ = z2(x[0], p[IBETA], p[IV01], p[IV02], p[IA], p[IA])
    if zz2 < h2:
        return 6
    if zz2 > h1:
        return 7
    if model == MODEL_FULL:
        g = g_eff(x, p)
        if g < g2:
            return 3
        if g > g1:
            return 4
    else:
        if abs(x[2]) > pl_frac * (p[IPS] - p[IPR]):
            return 5
    return 0


@njit(cache=True, error_model="numpy", inline="always")
def error_state(x, p, model, e, xabs):
    """Error state e (8,) of x and |x| + |x_eq| per error component (for rounding bounds)."""
    x_pd = p[IXPD]
    pl_eq = p[IK] * x_pd / p[IA]
    nc = int(p[INC])
    e[0] = x[0] - x_pd
    xabs[0] = abs(x[0]) + abs(x_pd)
    e[1] = x[1]
    xabs[1] = abs(x[1])
    if model == MODEL_FULL:
        e[2] = x[2] - x[3] - pl_eq
        xabs[2] = abs(x[2]) + abs(x[3]) + abs(pl_eq)
        off = 4
    else:
        e[2] = x[2] - pl_eq
        xabs[2] = abs(x[2]) + abs(pl_eq)
        off = 3
    for i in range(2 + nc):
        e[3 + i] = x[off + i]
        xabs[3 + i] = abs(x[off + i])


@njit(cache=True, error_model="numpy", inline="always")
def _edot(x, p, model, dx, edot):
    """edot from the nonlinear vector field (dx: scratch of the state size)."""
    nc = int(p[INC])
    if model == MODEL_FULL:
        full_rhs(0.0, x, p, dx)
        edot[0] = dx[0]
        edot[1] = dx[1]
        edot[2] = dx[2] - dx[3]
        edot[3] = dx[4]
        edot[4] = dx[5]
        off = 6
    else:
        reduced_rhs(0.0, x, p, dx)
        for i in range(5):
            edot[i] = dx[i]
        off = 5
    for i in range(nc):
        edot[5 + i] = dx[off + i]


@njit(cache=True, error_model="numpy")
def row_magnitudes(x, p, model, mag):
    """Bound on the magnitudes of the terms summed in each row of the error dynamics (for rounding bounds)."""
    nc = int(p[INC])
    A = p[IA]
    m = p[IM]
    wv = p[IWV]
    a = ICTRL
    b = a + nc * nc
    c = b + nc
    err = p[IXPD] - x[0]
    xp, vp = x[0], x[1]
    V1 = p[IV01] + A * xp
    V2 = p[IV02] - A * xp
    if model == MODEL_FULL:
        P1, P2, xv, vv = x[2], x[3], x[4], x[5]
        q = p[IKV] * p[IW] * abs(xv) * math.sqrt(p[IPS] + abs(P1) + abs(P2))
        mag[1] = (A * (abs(P1) + abs(P2)) + p[IK] * abs(xp) + p[ID] * abs(vp)) / m
        off = 6
    else:
        PL, xv, vv = x[2], x[3], x[4]
        q = p[IKV] * p[IW] * abs(xv) * math.sqrt(p[IPS] + abs(PL))
        mag[1] = (A * abs(PL) + p[IK] * abs(xp) + p[ID] * abs(vp)) / m
        off = 5
    mag[2] = p[IBETA] * (q + A * abs(vp)) * (1.0 / abs(V1) + 1.0 / abs(V2))
    mag[0] = abs(vp)
    mag[3] = abs(vv)
    uc = abs(p[c + nc] * err)
    for i in range(nc):
        uc += abs(p[c + i] * x[off + i])
    mag[4] = wv * wv * abs(xv) + 2.0 * p[IXI] * wv * abs(vv) + p[IKSP] * wv * wv * uc
    for i in range(nc):
        s = abs(p[b + i] * err)
        for j in range(nc):
            s += abs(p[a + i * nc + j] * x[off + j])
        mag[5 + i] = s


@njit(cache=True, error_model="numpy")
def vdot_tolerance(P, e, edot, mag, xabs):
    """Forward-error bound on the computed Vdot = 2 e^T P edot [units of V per s].

    tau = 2 c eps ( |e|^T |P| (mag + |edot|) + xabs^T |P| |edot| ),  c = ROUNDING_FACTOR,
    where ``mag`` bounds the terms summed in each row of the vector field (so
    ``c eps mag`` bounds the rounding of edot) and ``xabs`` the terms of e.
    """
    n = e.size
    s = 0.0
    for i in range(n):
        for j in range(n):
            aP = abs(P[i, j])
            s += abs(e[i]) * aP * (mag[j] + abs(edot[j])) + xabs[i] * aP * abs(edot[j])
    return 2.0 * ROUNDING_FACTOR * _EPS * s


@njit(cache=True, error_model="numpy")
def v_tolerance(P, e, xabs):
    """Forward-error bound on the computed V = e^T P e: 2 c eps |e|^T |P| (|e| + xabs)."""
    n = e.size
    s = 0.0
    for i in range(n):
        for j in range(n):
            s += abs(e[i]) * abs(P[i, j]) * (abs(e[j]) + xabs[j])
    return 2.0 * ROUNDING_FACTOR * _EPS * s


@njit(cache=True, error_model="numpy", inline="always")
def lyapunov_point(x, p, model, P, e, xabs, edot, mag, dx):
    """(V, Vdot) at state x; e, xabs, edot, mag are (8,) and dx (n_states,) scratch arrays.

    ``P`` must be symmetric (:func:`hsim.ensemble.certificates.kernel_arrays` makes it so): one product
    ``P e`` gives both ``V = e^T (P e)`` and ``Vdot = 2 edot^T (P e)`` (= 2 e^T P edot).
    On return e, xabs, edot hold what :func:`vdot_tolerance` and :func:`v_tolerance`
    need (with ``row_magnitudes(x, p, model, mag)``) to bound the rounding of Vdot and V; ``mag`` is scratch
    here (it holds ``P e``; ``row_magnitudes`` fills it).
    """
    error_state(x, p, model, e, xabs)
    _edot(x, p, model, dx, edot)
    n = e.size
    # P e column by column: each (P e)_i is summed in j order as a row dot product would be (the same bits),
    # but the n sums advance together instead of one dependent chain after another
    Pe = mag
    for i in range(n):
        Pe[i] = 0.0
    for j in range(n):
        ej = e[j]
        for i in range(n):
            Pe[i] += P[i, j] * ej
    V = 0.0
    Vd = 0.0
    for i in range(n):
        V += e[i] * Pe[i]
        Vd += edot[i] * Pe[i]
    return V, 2.0 * Vd
