"""Exact binary64 arithmetic: every float64 is a dyadic rational ``m * 2**e``.

One convention for the whole project: :func:`dyadic` and :func:`dyadic_matrix` return
``(m, e)`` / ``(N, e)`` with ``x == m * 2**e`` and ``e <= 0`` (N an object array of
Python ints with a common exponent), so sums and products stay exact integers.
"""
from __future__ import annotations

import math
import struct
from fractions import Fraction

import numpy as np

__all__ = ["dyadic", "dyadic_matrix", "dyadic_sum", "to_float", "to_fraction_matrix", "floor_float", "ceil_float",
           "pow2", "int_matrix", "largest_true", "as_float_square", "sqrt_bound"]


def dyadic(x) -> tuple[int, int]:
    """``(m, e)`` with ``float(x) == m * 2**e`` exactly and ``e <= 0`` (``-e`` minimal)."""
    num, den = float(x).as_integer_ratio()
    return num, -(den.bit_length() - 1)


def dyadic_matrix(arr) -> tuple[np.ndarray, int]:
    """Exact ``(N, e)`` with ``arr == N * 2**e``: N an object ndarray of Python ints (shape of
    ``arr``), ``e <= 0`` the common exponent (the finest of the nonzero entries)."""
    a = np.asarray(arr, dtype=np.float64)
    flat = [dyadic(x) for x in a.ravel().tolist()]
    nz = [e for m, e in flat if m != 0]
    e0 = min(nz) if nz else 0
    N = np.array([m << (e - e0) if m else 0 for m, e in flat], dtype=object).reshape(a.shape)
    return N, e0


def dyadic_sum(terms) -> tuple[np.ndarray, int]:
    """Sum of exact dyadic matrices ``[(N, e), ...]`` (same shape; ``None`` entries skipped)."""
    terms = [t for t in terms if t is not None]
    e0 = min(e for _, e in terms)
    out = None
    for N, e in terms:
        S = N * (1 << (e - e0)) if e > e0 else N
        out = S if out is None else out + S
    return out, e0


def to_float(N, e):
    """Float approximation of an exact dyadic matrix ``N 2**e`` (reporting only)."""
    def f(x):
        x = int(x)
        b = abs(x).bit_length()
        if b > 900:
            s = b - 64
            return math.ldexp(float(x >> s), e + s)
        return math.ldexp(float(x), e)
    return np.array([[f(x) for x in row] for row in N.tolist()])


def pow2(e: int) -> Fraction:
    """``2**e`` as an exact Fraction (any integer e)."""
    return Fraction(1 << e) if e >= 0 else Fraction(1, 1 << -e)


def int_matrix(F):
    """Integer matrix N (nested lists) and positive integer den with ``F == N / den`` (F nested Fractions)."""
    den = 1
    for row in F:
        for x in row:
            den = math.lcm(den, x.denominator)
    return [[x.numerator * (den // x.denominator) for x in row] for row in F], den


def as_float_square(name, M):
    """Float64 copy of a finite square 2-D array; ValueError naming `name` otherwise."""
    try:
        arr = np.array(M, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a real numeric array, got {type(M).__name__}") from None
    if arr.ndim != 2:
        raise ValueError(f"`{name}` must be a 2-D array, got {arr.ndim}-D with shape {arr.shape}")
    if arr.shape[0] != arr.shape[1]:
        raise ValueError(f"`{name}` must be square, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"`{name}` must not be empty, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i, j = map(int, np.argwhere(bad)[0])
        raise ValueError(f"`{name}` must be finite, got {name}[{i}, {j}] = {float(arr[i, j])!r}")
    return arr


def to_fraction_matrix(M, *, name="M"):
    """Convert a float matrix to a nested list of exact :class:`fractions.Fraction`.

    Every float64 is a dyadic rational, and ``Fraction(float)`` reproduces it
    exactly (no decimal rounding).

    Parameters
    ----------
    M : array_like, shape (n, n)
        Finite real square matrix.
    name : str, optional
        Argument name used in error messages.

    Returns
    -------
    list of list of Fraction
        ``F[i][j] == Fraction(float(M[i, j]))``.

    Raises
    ------
    ValueError
        If `M` is not 2-D, not square, empty, or has NaN/inf entries.
    """
    arr = as_float_square(name, M)
    return [[Fraction(float(x)) for x in row] for row in arr]


def floor_float(x: Fraction) -> float:
    """Largest float64 ``<= x`` (``x`` a Fraction or int)."""
    x = Fraction(x)
    f = float(x)
    if Fraction(f) > x:
        f = math.nextafter(f, -math.inf)
    return f


def ceil_float(x: Fraction) -> float:
    """Smallest float64 ``>= x``."""
    x = Fraction(x)
    f = float(x)
    if Fraction(f) < x:
        f = math.nextafter(f, math.inf)
    return f


def _f2i(x: float) -> int:
    return struct.unpack("<q", struct.pack("<d", x))[0]


def _i2f(i: int) -> float:
    return struct.unpack("<d", struct.pack("<q", i))[0]


def largest_true(pred, hi: float) -> float:
    """Largest float ``t`` in ``[0, hi]`` with ``pred(t)`` for a predicate true on ``[0, t*]``.

    ``pred(0.0)`` must be True. If ``pred(hi)`` is True, ``hi`` is returned.
    """
    if pred(hi):
        return hi
    lo_i, hi_i = _f2i(0.0), _f2i(hi)   # non-negative floats: the bit pattern is monotone
    while hi_i - lo_i > 1:
        mid = (lo_i + hi_i) // 2
        if pred(_i2f(mid)):
            lo_i = mid
        else:
            hi_i = mid
    return _i2f(lo_i)


def sqrt_bound(x: Fraction, up: bool, bits: int = 80) -> Fraction:
    """Rational lower (``up=False``) or upper bound of ``sqrt(x)`` for a rational ``x >= 0``, with ``bits``
    fractional bits (the bound is within ``2**-bits`` of the root)."""
    x = Fraction(x)
    if x < 0:
        raise ValueError(f"`x` must be >= 0 for a square root, got {x!r}")
    scaled = x * (1 << (2 * bits))
    n = scaled.numerator // scaled.denominator          # floor
    r = math.isqrt(n)
    if up and Fraction(r * r) < scaled:
        r += 1                                          # isqrt(floor) + 1 > sqrt(scaled) when not exact
    return Fraction(r, 1 << bits)
