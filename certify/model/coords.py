"""The phi coordinates of a parameter point: the one map theta -> phi used by every module.

A parameter-dependent Lyapunov function is ``P(theta) = P0 + sum_c phi_c(theta) P_c``
and the multi-affine T-S model of :mod:`certify.pdlf` is written in the same
coordinates. With the return pressure ``Pr`` [Pa]:

=========  ==========  ==============  ================
phi name   theta name  unit of phi     definition
=========  ==========  ==============  ================
sqrtPs     Ps          Pa^(1/2)        sqrt(Ps - Pr)
beta       beta        Pa              beta
k          k           N/m             k
d          d           N*s/m           d
minv       m           1/kg            1/m
ksp        ksp         m/V             ksp
=========  ==========  ==============  ================

:func:`phi` is the float map (scalars or arrays, the same IEEE operations either way);
:func:`phi_box` an outward enclosure of a theta box checked exactly by
:func:`contains_exact`; :func:`phi_interval_exact` a rational enclosure.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from fractions import Fraction

import numpy as np

from hsim.model import params as _hp
from certify.exact.dyadic import sqrt_bound

#: phi coordinates: name -> (theta name, unit of phi, definition).
COORDS = {
    "sqrtPs": ("Ps", "Pa^(1/2)", "sqrt(Ps - Pr)"),
    "beta": ("beta", "Pa", "beta"),
    "k": ("k", "N/m", "k"),
    "d": ("d", "N*s/m", "d"),
    "minv": ("m", "1/kg", "1/m"),
    "ksp": ("ksp", "m/V", "ksp"),
}
#: All coordinates, in the order of :data:`hsim.model.params.UNCERTAIN`.
ORDER = tuple(COORDS)
PHYSICAL_COORDS = ORDER
PAPER_COORDS = ("k", "d", "minv", "ksp")
#: phi name -> theta name.
THETA_OF = {c: v[0] for c, v in COORDS.items()}


def theta_float(name, v):
    """``v`` as a float, or ``ValueError`` naming ``theta[name]``, its unit and the rule (finite real)."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise ValueError(f"theta[`{name}`] must be a finite real number [{_hp.UNITS[name]}], got {v!r}")
    return float(v)


def phi_value(coord: str, v, Pr):
    """``phi_coord`` of the theta value ``v`` (float or array, SI); ``Pr`` [Pa] the return pressure."""
    if coord == "sqrtPs":
        return np.sqrt(v - Pr) if isinstance(v, np.ndarray) else math.sqrt(v - Pr)
    if coord == "minv":
        return 1.0 / v
    if coord not in COORDS:
        raise ValueError(f"unknown phi coordinate {coord!r}; known: {', '.join(ORDER)}")
    return v


def phi(theta: Mapping, Pr: float, coords=ORDER) -> dict:
    """phi coordinates of a parameter point (float, validated) or of arrays of points.

    Parameters
    ----------
    theta : mapping
        Values of the names of :data:`hsim.model.params.UNCERTAIN` [SI]; floats or
        equally shaped numpy arrays (arrays are not validated: the caller's samples are).
    Pr : float
        Return pressure [Pa].
    coords : iterable of str
        Coordinates wanted (default all).
    """
    out = {}
    for c in coords:
        tname = COORDS[c][0]
        v = theta[tname]
        v = np.asarray(v, dtype=np.float64) if isinstance(v, np.ndarray) else theta_float(tname, v)
        out[c] = phi_value(c, v, Pr)
    return out


def contains_exact(coord, plo, phi_hi, tlo, thi, Pr) -> bool:
    """Exact check that the phi interval ``[plo, phi_hi]`` contains phi([tlo, thi]).

    The theta ends (and ``Pr``) are read both as binary64 values and as their shortest
    decimals (:func:`certify.exact.rigorous.decimal_hull`), like the parameters of
    :mod:`certify.exact.rigorous`.
    """
    from certify.exact.rigorous import decimal_hull as _hull

    F = Fraction
    a, b = F(plo), F(phi_hi)
    x, y = _hull(tlo)[0], _hull(thi)[1]
    if coord == "sqrtPs":
        pr_lo, pr_hi = _hull(Pr)
        return a >= 0 and a * a <= x - pr_hi and b * b >= y - pr_lo and a <= b
    if coord == "minv":
        return x > 0 and a * y <= 1 and b * x >= 1 and a <= b
    return a <= x and b >= y and a <= b


def phi_box(theta_box: Mapping, Pr: float, coords=ORDER) -> dict:
    """phi interval of every coordinate containing the image of a theta box (outward rounded).

    ``sqrtPs``: ``[sqrt(Ps_lo - Pr), sqrt(Ps_hi - Pr)]`` and ``minv``: ``[1/m_hi, 1/m_lo]``,
    each end moved outward until :func:`contains_exact` confirms containment; the
    other coordinates are the theta interval itself. A degenerate theta interval of a
    non-identity coordinate gives a (tiny) non-degenerate phi interval.
    """
    out = {}
    for c in coords:
        tname = COORDS[c][0]
        tlo, thi = (float(v) for v in theta_box[tname])
        if c == "minv":
            lo, hi = 1.0 / thi, 1.0 / tlo
        else:
            lo, hi = phi_value(c, tlo, Pr), phi_value(c, thi, Pr)
        for _ in range(64):
            if contains_exact(c, lo, hi, tlo, thi, Pr):
                break
            lo, hi = np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)
        else:  # pragma: no cover - cannot happen for finite input
            raise RuntimeError(f"could not enclose phi({tname}) interval")
        out[c] = (float(lo), float(hi))
    return out


def phi_interval_exact(coord, lo, hi, Pr) -> tuple:
    """Exact rational enclosure ``[a, b]`` of ``phi([lo, hi])`` for one coordinate (binary64 ends)."""
    lo, hi = Fraction(float(lo)), Fraction(float(hi))
    if coord == "sqrtPs":
        pr = Fraction(float(Pr))
        return sqrt_bound(lo - pr, False), sqrt_bound(hi - pr, True)
    if coord == "minv":
        return 1 / hi, 1 / lo
    return lo, hi
