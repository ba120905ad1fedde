"""The servovalve and chamber functions shared by the simulator and the certifier.

Written once, as numba ``njit`` functions callable from kernels and from Python:

* :func:`orifice_sqrt` - the turbulent orifice law sqrt(dp) of Eq. 2 with a
  negative pressure drop clamped to zero (or, optionally, a laminar
  regularization near dp = 0),
* :func:`z1` - the valve gain of Eq. 13a (reduced model, P_L form),
* :func:`z2` - the hydraulic stiffness of Eq. 13b,
* :func:`flows` - the chamber flows Q1, Q2 of Eq. 2.

All arguments and results are SI: pressures [Pa], positions [m], areas [m^2],
volumes [m^3], bulk modulus [Pa], flow coefficient [m^(3/2)/kg^(1/2)].
``sgn(x_v) = +1`` for ``x_v >= 0`` and -1 otherwise (Eq. 2c).
"""
from __future__ import annotations

import math

from numba import njit

__all__ = ["orifice_sqrt", "z1", "z1_arg", "z2", "flows", "sgn"]


@njit(cache=True, error_model="numpy", inline="always")
def sgn(x):
    """Eq. 2c: +1 for x >= 0, -1 for x < 0."""
    return 1.0 if x >= 0.0 else -1.0


@njit(cache=True, error_model="numpy", inline="always")
def orifice_sqrt(dp, p_lam):
    """sqrt(dp) of the orifice law and its derivative d/d(dp).

    Parameters
    ----------
    dp : float
        Pressure drop across the orifice [Pa].
    p_lam : float
        Laminar regularization pressure [Pa]. 0: turbulent law, dp < 0 clamped to
        0 (value and derivative 0). > 0: ``dp / (dp^2 + p_lam^2)^(1/4)``, which is
        sqrt(dp) for dp >> p_lam, linear (laminar) near 0 and odd (reverse flow).

    Returns
    -------
    s : float   [Pa^(1/2)]
    ds : float  [Pa^(-1/2)]
    """
    if p_lam > 0.0:
        r = dp * dp + p_lam * p_lam
        q = math.sqrt(math.sqrt(r))
        return dp / q, (0.5 * dp * dp + p_lam * p_lam) / (r * q)
    if dp <= 0.0:
        return 0.0, 0.0
    s = math.sqrt(dp)
    return s, 0.5 / s


@njit(cache=True, error_model="numpy", inline="always")
def z1_arg(PL, xv, Ps, Pr, alpha):
    """The pressure drop under the square root of Eq. 13a [Pa] (negative: clamped)."""
    ps = Ps - Pr
    return (1.0 + alpha) * 0.5 * ps + sgn(xv) * ((1.0 - alpha) * 0.5 * ps - PL)


@njit(cache=True, error_model="numpy", inline="always")
def z1(PL, xv, Ps, Pr, Kv, w, alpha, p_lam):
    """Valve gain z1 of Eq. 13a [m^2/s] and its derivative dz1/dP_L [m^2/(s Pa)].

    z1 = Kv w / sqrt(1 + alpha^3) * sqrt((1 + alpha) Ps'/2 + sgn(x_v) [(1 - alpha) Ps'/2 - P_L])

    with Ps' = Ps - Pr: the paper assumes Pr = 0; with Ps - Pr the double-rod
    form (alpha = 1) is exact whenever P1 + P2 = Ps + Pr.
    """
    c = Kv * w / math.sqrt(1.0 + alpha * alpha * alpha)
    s, ds = orifice_sqrt(z1_arg(PL, xv, Ps, Pr, alpha), p_lam)
    return c * s, -c * sgn(xv) * ds


@njit(cache=True, error_model="numpy", inline="always")
def z2(xp, beta, V01, V02, A1, A2):
    """Hydraulic stiffness z2 of Eq. 13b [Pa/m^3] and dz2/dx_p [Pa/m^4].

    z2 = beta / (V01 + A1 x_p) + alpha^2 beta / (V02 - A2 x_p),  alpha = A2/A1.
    """
    alpha = A2 / A1
    V1 = V01 + A1 * xp
    V2 = V02 - A2 * xp
    val = beta / V1 + alpha * alpha * beta / V2
    der = -beta * A1 / (V1 * V1) + alpha * alpha * beta * A2 / (V2 * V2)
    return val, der


@njit(cache=True, error_model="numpy", inline="always")
def flows(xv, P1, P2, Ps, Pr, Kv, w, p_lam):
    """Chamber flows of Eq. 2 [m^3/s] and their partial derivatives.

    Q1 = Kv w x_v sqrt((Ps - Pr)/2 + sgn(x_v) ((Ps + Pr)/2 - P1))
    Q2 = Kv w x_v sqrt((Ps - Pr)/2 + sgn(x_v) (P2 - (Ps + Pr)/2))

    Returns
    -------
    Q1, Q2, dQ1/dx_v, dQ1/dP1, dQ2/dx_v, dQ2/dP2, dp1, dp2
        ``dp1``, ``dp2`` are the pressure drops under the square roots [Pa]; a
        negative one is clamped (cavitation / over-pressure).
    """
    sg = sgn(xv)
    half = 0.5 * (Ps - Pr)
    mid = 0.5 * (Ps + Pr)
    dp1 = half + sg * (mid - P1)
    dp2 = half + sg * (P2 - mid)
    s1, ds1 = orifice_sqrt(dp1, p_lam)
    s2, ds2 = orifice_sqrt(dp2, p_lam)
    g = Kv * w
    return (g * xv * s1, g * xv * s2, g * s1, -g * xv * sg * ds1, g * s2, g * xv * sg * ds2, dp1, dp2)
