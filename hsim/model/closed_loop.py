"""Closed-loop actuator models as numba kernels with analytic Jacobians.

Two plants, each closed by a linear controller (:mod:`hsim.model.controller`) acting on
``e = x_pd - x_p``:

``full`` (Eq. 52, with single-rod generality of Eqs. 2-4), state order ::

    [x_p, v_p, P_1, P_2, x_v, v_v, x_c1, ..., x_cnc]
    [m,   m/s, Pa,  Pa,  m,   m/s, controller states]

``reduced`` (Eq. 11, the P_L form the T-S model is built on), state order ::

    [x_p, v_p, P_L, x_v, v_v, x_c1, ..., x_cnc]

with ``P_L = P_1 - alpha P_2`` [Pa]. The step ``x_pd`` [m] is applied at t = 0;
the initial state is at rest: ``x_p = 0``, ``P_1 = P_2 = (P_s + P_r)/2``
(reduced: ``P_L = 0``), ``v_p = x_v = v_v = 0``, controller states 0.

Every kernel has the signature the integrator expects (:mod:`hsim.ode.solve`):
``rhs(t, y, p, dy)``, ``jac(t, y, p, J)`` writing in place, and the guard
``guard(t, y, p, counters) -> status`` called after every accepted step, where
``p`` is the float64 vector built by :func:`pack`.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from hsim.model.valve import flows, z1, z1_arg, z2

__all__ = ["pack", "initial_state", "state_names", "MODELS", "GUARD_STROKE",
           "full_rhs", "full_jac", "full_guard", "reduced_rhs", "reduced_jac", "reduced_guard"]

# ---- layout of the parameter vector p --------------------------------------
IA, IALPHA, IL, IKV, IW, IXI, IWV, IPS, IPR, IM, ID, IBETA, IKSP, IK, IV01, IV02, IPLAM, IXPD = range(18)
INC = 18        # controller order nc
ICTRL = 19      # A_c (nc*nc, row-major), B_c (nc), C_c (nc), D_c (1)
_FIELDS = ("A", "alpha", "L", "Kv", "w", "xi_v", "omega_v", "Ps", "Pr", "m", "d", "beta",
           "ksp", "k", "V01", "V02", "p_lam")

#: Guard status: the piston left the stroke [-L/2, L/2] or a chamber volume reached 0.
GUARD_STROKE = 1
#: Counter slots filled by the guards.
COUNT_CLAMPED = 0     # accepted steps with a negative pressure drop under a square root

PLANT_STATES = {
    "full": ("x_p", "v_p", "P_1", "P_2", "x_v", "v_v"),
    "reduced": ("x_p", "v_p", "P_L", "x_v", "v_v"),
}
STATE_UNITS = {"x_p": "m", "v_p": "m/s", "P_1": "Pa", "P_2": "Pa", "P_L": "Pa", "x_v": "m", "v_v": "m/s"}


def state_names(model: str, nc: int = 3) -> tuple[str, ...]:
    """State names of a closed loop, in the documented order."""
    return PLANT_STATES[model] + tuple(f"x_c{i + 1}" for i in range(nc))


def pack(params, controller, x_pd: float) -> np.ndarray:
    """Float64 parameter vector for the kernels (layout: the ``I*`` constants)."""
    head = [getattr(params, f) for f in _FIELDS] + [float(x_pd)]
    return np.ascontiguousarray(np.concatenate([head, controller.packed()]), dtype=np.float64)


def initial_state(model: str, params, nc: int) -> np.ndarray:
    """At rest at mid-stroke, controller states zero (see module docstring)."""
    n = len(PLANT_STATES[model]) + nc
    y0 = np.zeros(n)
    if model == "full":
        y0[2] = y0[3] = 0.5 * (params.Ps + params.Pr)
    return y0


# ---- controller block (shared by both loops) --------------------------------

@njit(cache=True, error_model="numpy", inline="always")
def _controller_rhs(y, p, off, e, dy):
    """x_c' = A_c x_c + B_c e into dy[off:]; returns u_v = C_c x_c + D_c e [V]."""
    nc = int(p[INC])
    a = ICTRL
    b = a + nc * nc
    c = b + nc
    u = p[c + nc] * e
    for i in range(nc):
        s = p[b + i] * e
        for j in range(nc):
            s += p[a + i * nc + j] * y[off + j]
        dy[off + i] = s
        u += p[c + i] * y[off + i]
    return u


@njit(cache=True, error_model="numpy", inline="always")
def _controller_jac(p, off, ivv, J):
    """Controller rows and the u_v column coupling into the valve velocity row."""
    nc = int(p[INC])
    a = ICTRL
    b = a + nc * nc
    c = b + nc
    g = p[IKSP] * p[IWV] * p[IWV]
    for i in range(nc):
        J[off + i, 0] = -p[b + i]                    # d x_c'/d x_p (e = x_pd - x_p)
        for j in range(nc):
            J[off + i, off + j] = p[a + i * nc + j]
        J[ivv, off + i] = g * p[c + i]               # d v_v'/d x_c
    J[ivv, 0] += -g * p[c + nc]                      # through D_c e


@njit(cache=True, error_model="numpy", inline="always")
def _outside_stroke(xp, p):
    """x_p outside [-L/2, L/2] or a chamber volume not positive."""
    half = 0.5 * p[IL]
    A1 = p[IA]
    return xp < -half or xp > half or p[IV01] + A1 * xp <= 0.0 or p[IV02] - p[IALPHA] * A1 * xp <= 0.0


# ---- full model, Eq. 52 -------------------------------------------------------

@njit(cache=True, error_model="numpy")
def full_rhs(t, y, p, dy):
    xp, vp, P1, P2, xv, vv = y[0], y[1], y[2], y[3], y[4], y[5]
    A1 = p[IA]
    A2 = p[IALPHA] * A1
    V1 = p[IV01] + A1 * xp
    V2 = p[IV02] - A2 * xp
    Q1, Q2, _, _, _, _, _, _ = flows(xv, P1, P2, p[IPS], p[IPR], p[IKV], p[IW], p[IPLAM])
    wv = p[IWV]
    dy[0] = vp
    dy[1] = (A1 * P1 - A2 * P2 - p[IK] * xp - p[ID] * vp) / p[IM]
    dy[2] = p[IBETA] / V1 * (Q1 - A1 * vp)
    dy[3] = p[IBETA] / V2 * (-Q2 + A2 * vp)
    dy[4] = vv
    u = _controller_rhs(y, p, 6, p[IXPD] - xp, dy)
    dy[5] = -wv * wv * xv - 2.0 * p[IXI] * wv * vv + p[IKSP] * wv * wv * u


@njit(cache=True, error_model="numpy")
def full_jac(t, y, p, J):
    xp, vp, P1, P2, xv = y[0], y[1], y[2], y[3], y[4]
    J[:, :] = 0.0
    A1 = p[IA]
    A2 = p[IALPHA] * A1
    beta = p[IBETA]
    V1 = p[IV01] + A1 * xp
    V2 = p[IV02] - A2 * xp
    Q1, Q2, dQ1x, dQ1P, dQ2x, dQ2P, _, _ = flows(xv, P1, P2, p[IPS], p[IPR], p[IKV], p[IW], p[IPLAM])
    m = p[IM]
    wv = p[IWV]
    J[0, 1] = 1.0
    J[1, 0] = -p[IK] / m
    J[1, 1] = -p[ID] / m
    J[1, 2] = A1 / m
    J[1, 3] = -A2 / m
    J[2, 0] = -beta * A1 / (V1 * V1) * (Q1 - A1 * vp)
    J[2, 1] = -beta * A1 / V1
    J[2, 2] = beta / V1 * dQ1P
    J[2, 4] = beta / V1 * dQ1x
    J[3, 0] = beta * A2 / (V2 * V2) * (-Q2 + A2 * vp)
    J[3, 1] = beta * A2 / V2
    J[3, 3] = -beta / V2 * dQ2P
    J[3, 4] = -beta / V2 * dQ2x
    J[4, 5] = 1.0
    J[5, 4] = -wv * wv
    J[5, 5] = -2.0 * p[IXI] * wv
    _controller_jac(p, 6, 5, J)


@njit(cache=True, error_model="numpy")
def full_guard(t, y, p, counters):
    if _outside_stroke(y[0], p):
        return GUARD_STROKE
    _, _, _, _, _, _, dp1, dp2 = flows(y[4], y[2], y[3], p[IPS], p[IPR], p[IKV], p[IW], p[IPLAM])
    if dp1 < 0.0 or dp2 < 0.0:
        counters[COUNT_CLAMPED] += 1
    return 0


# ---- reduced model, Eq. 11 ----------------------------------------------------

@njit(cache=True, error_model="numpy")
def reduced_rhs(t, y, p, dy):
    xp, vp, PL, xv, vv = y[0], y[1], y[2], y[3], y[4]
    A1 = p[IA]
    zz1, _ = z1(PL, xv, p[IPS], p[IPR], p[IKV], p[IW], p[IALPHA], p[IPLAM])
    zz2, _ = z2(xp, p[IBETA], p[IV01], p[IV02], A1, p[IALPHA] * A1)
    wv = p[IWV]
    dy[0] = vp
    dy[1] = (A1 * PL - p[IK] * xp - p[ID] * vp) / p[IM]
    dy[2] = zz2 * (zz1 * xv - A1 * vp)
    dy[3] = vv
    u = _controller_rhs(y, p, 5, p[IXPD] - xp, dy)
    dy[4] = -wv * wv * xv - 2.0 * p[IXI] * wv * vv + p[IKSP] * wv * wv * u


@njit(cache=True, error_model="numpy")
def reduced_jac(t, y, p, J):
    xp, vp, PL, xv = y[0], y[1], y[2], y[3]
    J[:, :] = 0.0
    A1 = p[IA]
    zz1, dz1 = z1(PL, xv, p[IPS], p[IPR], p[IKV], p[IW], p[IALPHA], p[IPLAM])
    zz2, dz2 = z2(xp, p[IBETA], p[IV01], p[IV02], A1, p[IALPHA] * A1)
    m = p[IM]
    wv = p[IWV]
    J[0, 1] = 1.0
    J[1, 0] = -p[IK] / m
    J[1, 1] = -p[ID] / m
    J[1, 2] = A1 / m
    J[2, 0] = dz2 * (zz1 * xv - A1 * vp)
    J[2, 1] = -A1 * zz2
    J[2, 2] = zz2 * dz1 * xv
    J[2, 3] = zz2 * zz1
    J[3, 4] = 1.0
    J[4, 3] = -wv * wv
    J[4, 4] = -2.0 * p[IXI] * wv
    _controller_jac(p, 5, 4, J)


@njit(cache=True, error_model="numpy")
def reduced_guard(t, y, p, counters):
    if _outside_stroke(y[0], p):
        return GUARD_STROKE
    if z1_arg(y[2], y[3], p[IPS], p[IPR], p[IALPHA]) < 0.0:
        counters[COUNT_CLAMPED] += 1
    return 0


#: model name -> (rhs, jac, guard). Compiled on first use: for the generic kernel with its signatures
#: (:func:`hsim.ode.solve.compile_problem`), or inside a specialized kernel (:mod:`hsim.ode.specialize`).
MODELS = {
    "full": (full_rhs, full_jac, full_guard),
    "reduced": (reduced_rhs, reduced_jac, reduced_guard),
}
