r"""Outward-rounded enclosures of the model data (ball arithmetic, python-flint ``arb``).

A certificate's exact check (:mod:`certify.exact.checks`, :func:`certify.pdlf.verify_pdlf`)
decides the LMIs exactly on the *stored float64* vertex matrices or model
coefficients. Those floats were formed in floating point from the parameters
(products such as ``k/m``, ``h g``, ``k_sp omega_v^2 C_c``, square roots in the
sector bounds), so they are not exactly the matrices of the physics. This module
closes that gap: it recomputes every entry in ball arithmetic (Arb, Johansson,
IEEE TC 66(8), 2017; 256-bit midpoints with rigorous radii) from the recorded
parameters and returns, per entry, a dyadic float ``R >= |A_true - A_stored|``.
The exact checks then prove the LMIs for *every* matrix within ``R`` of the stored
one (:func:`certify.exact.checks.verify_cqlf` with ``radius``), hence for the true one.

What "the recorded parameters" means: each recorded float64 ``x`` is taken as the
ball containing both its exact binary value and its shortest decimal
representation ``repr(x)`` (e.g. ``12.3`` for the float nearest to 12.3), so the
certificate holds for the decimal value a user typed as well as for the float the
code used. Derived quantities (``1/m``, ``A2 = alpha A``, square roots, the
stationary point of z2, ...) are computed in ball arithmetic from these.

Only this module talks to python-flint; everything it returns to the exact checks
is a float64 array of radii or a :class:`fractions.Fraction`.
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from fractions import Fraction

import numpy as np
from flint import arb, ctx

from certify.exact.dyadic import ceil_float

__all__ = ["PREC", "ball", "ball_params", "bsqrt", "bmax", "bmin", "decimal_hull", "upper_fraction",
           "lower_fraction", "radius_about", "radius_matrix", "ball_array", "precision"]

#: Working precision of the ball computations [bits].
PREC = 256


@contextmanager
def precision(bits: int = PREC):
    """Run a block at ``bits`` of working precision (python-flint's precision is global)."""
    old = ctx.prec
    ctx.prec = int(bits)
    try:
        yield
    finally:
        ctx.prec = old


def ball(x, name: str = "value") -> arb:
    """The ball holding both the exact binary value of ``float(x)`` and its shortest decimal ``repr``.

    Integers and :class:`~fractions.Fraction` are exact; an ``arb`` is returned as is.
    ``name`` names the quantity in error messages.

    Raises
    ------
    ValueError
        A non-finite or non-numeric value.
    """
    if isinstance(x, arb):
        return x
    if isinstance(x, bool):
        raise ValueError(f"`{name}` must be a real number, got {x!r}")
    if isinstance(x, (int, np.integer)):
        return arb(int(x))
    if isinstance(x, Fraction):
        return arb(x.numerator) / arb(x.denominator)
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a real number, got {x!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"`{name}` must be finite, got {x!r}")
    b = arb(v)
    d = arb(repr(v))
    return b if d.is_exact() and d == b else b.union(d)


def decimal_hull(x) -> tuple:
    """Exact rationals ``(lo, hi)`` holding the binary value of the float ``x`` and its shortest decimal
    (the rational counterpart of :func:`ball`)."""
    b, d = Fraction(float(x)), Fraction(repr(float(x)))
    return min(b, d), max(b, d)


def bmax(vals) -> arb:
    """A ball containing the maximum of the values of a non-empty sequence of balls."""
    out = vals[0]
    for v in vals[1:]:
        out = out.max(v)
    return out


def bmin(vals) -> arb:
    """A ball containing the minimum of the values of a non-empty sequence of balls."""
    out = vals[0]
    for v in vals[1:]:
        out = out.min(v)
    return out


def bsqrt(x: arb, what: str = "argument") -> arb:
    """Square root of a ball that is certainly positive (ValueError otherwise, naming `what`)."""
    if not x > 0:
        raise ValueError(f"square root of {what} is not certainly positive: {x}")
    return x.sqrt()


class _BallParams:
    """Ball-valued view of a parameter object: every numeric field becomes :func:`ball` of it."""

    def __init__(self, params):
        fields = params.to_dict() if hasattr(params, "to_dict") else dict(vars(params))
        for k, v in fields.items():
            if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool):
                setattr(self, k, ball(v, k))
        if hasattr(self, "A") and hasattr(self, "alpha"):
            self.A1 = self.A
            self.A2 = self.alpha * self.A


def ball_params(params) -> _BallParams:
    """``params`` (e.g. :class:`hsim.model.params.Params`) with every number replaced by its :func:`ball`;
    ``A1 = A`` and ``A2 = alpha A`` are derived in ball arithmetic."""
    return _BallParams(params)


def ball_array(a) -> np.ndarray:
    """Object array of :func:`ball` of every entry of a float array."""
    a = np.asarray(a, dtype=np.float64)
    out = np.empty(a.shape, dtype=object)
    for idx, v in np.ndenumerate(a):
        out[idx] = ball(v)
    return out


def _exact(a: arb) -> Fraction:
    if not a.is_exact():
        raise ValueError(f"internal: {a} is not an exact ball")
    m, e = a.man_exp()
    m, e = int(m), int(e)
    return Fraction(m * 2 ** e) if e >= 0 else Fraction(m, 2 ** -e)


def upper_fraction(a) -> Fraction:
    """An exact rational ``>=`` every point of the ball ``a``."""
    a = ball(a)
    if not a.is_finite():
        raise ValueError(f"ball is not finite: {a}")
    return _exact(a.upper())


def lower_fraction(a) -> Fraction:
    """An exact rational ``<=`` every point of the ball ``a``."""
    a = ball(a)
    if not a.is_finite():
        raise ValueError(f"ball is not finite: {a}")
    return _exact(a.lower())


def radius_about(b, center: float) -> float:
    """A float64 ``r >= sup |x - center|`` over the ball ``b`` (0 iff ``b`` is the exact point ``center``)."""
    c = float(center)
    if not math.isfinite(c):
        raise ValueError(f"center must be finite, got {center!r}")
    b = ball(b)
    with precision():
        d = abs(b - arb(c))
    return ceil_float(upper_fraction(d))


def radius_matrix(balls, centers) -> np.ndarray:
    """Entrywise :func:`radius_about` of an object array of balls about a float array of the same shape."""
    centers = np.asarray(centers, dtype=np.float64)
    balls = np.asarray(balls, dtype=object)
    if balls.shape != centers.shape:
        raise ValueError(f"enclosure shape {balls.shape} differs from the matrix shape {centers.shape}")
    out = np.zeros(centers.shape)
    for idx, c in np.ndenumerate(centers):
        out[idx] = radius_about(balls[idx], c)
    return out
