"""The terminal set of a step certificate: a sublevel set of an exactly verified common P around the target.

For a parameter box B and a step x_pd, the terminal region is ``R_T = {x_pd - X <= x_p <= x_pd + X,
|P_L| <= f P_s}`` (:class:`certify.model.sector.Region`); the T-S vertex model of the reduced loop on
``R_T`` over B (:func:`certify.model.tsmodel.qft_vertices`, physical sectors) gets a common P
(:func:`certify.lmi.certify_cqlf`: exact verification with the rounding radius). ``c`` is the exact
worst-case level over B with ``{e : e^T P e <= c}`` inside ``R_T(theta)`` (:func:`certify.bounds.cqlf_box_bound`).
By docs/roa.md Sec. 1 every reduced-model trajectory whose error ``e = x - x_eq(theta)`` enters that set
stays in it and converges to ``x_eq(theta) = [x_pd, 0, k x_pd / A, 0, ...]`` (constant theta in B).

:func:`inclusion` decides exactly whether a box of states lies in the set for every theta in B: the
error box is ``[lo - max x_eq, hi - min x_eq]`` (x_eq moves only in P_L, linearly in k), and the maximum
of the convex ``e^T P e`` over a box is attained at a vertex (all 2^n vertices, rational arithmetic).
"""
from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np

from certify.model.sector import Region

__all__ = ["terminal_region", "terminal_certificate", "terminal_level", "inclusion", "DEFAULT_HALF_WIDTH"]

#: Half-width X [m] of the terminal region's x_p interval around the target.
DEFAULT_HALF_WIDTH = 0.005


def terminal_region(x_pd: float, half_width: float = DEFAULT_HALF_WIDTH, pl_frac: float = 2.0 / 3.0) -> Region:
    """``x_pd - X <= x_p <= x_pd + X``, ``|P_L| <= f P_s`` [m, -]."""
    return Region(xp=(float(x_pd) - float(half_width), float(x_pd) + float(half_width)), pl_frac=float(pl_frac))


def terminal_certificate(box: dict, region: Region, *, base, controller):
    """A ``cqlf`` certificate (common P, exact verification) of the reduced loop on ``region`` over ``box``."""
    from certify.lmi import certify_cqlf
    from certify.model.tsmodel import qft_vertices

    model = qft_vertices(dict(box), preset="physical", region=region, base=base, controller=controller)
    return certify_cqlf(model)


def terminal_level(P, region: Region, box: dict, A: float, x_pd: float) -> Fraction:
    """Exact worst-case level c over the box (0 if the equilibrium leaves the region for some theta)."""
    from certify.bounds import cqlf_box_bound

    return cqlf_box_bound(P, region=region, ranges=box, A=A).c_star(x_pd)   # Condition.level: 0 if b < 0


def _error_box(lo, hi, x_pd: float, box: dict, A: float):
    """Exact error box [lo - max x_eq, hi - min x_eq] as Fractions (x_eq: Eq. 64)."""
    s = Fraction(float(x_pd))
    Af = Fraction(float(A))
    k_lo, k_hi = Fraction(float(box["k"][0])), Fraction(float(box["k"][1]))
    elo = [Fraction(float(v)) for v in lo]
    ehi = [Fraction(float(v)) for v in hi]
    elo[0] -= s
    ehi[0] -= s
    p_lo, p_hi = sorted((k_lo * s / Af, k_hi * s / Af))
    elo[2] -= p_hi
    ehi[2] -= p_lo
    return elo, ehi


def _quad(Pf, e) -> Fraction:
    """Exact e^T P e (Fractions)."""
    v = Fraction(0)
    for i in range(len(e)):
        if e[i] == 0:
            continue
        row = Pf[i]
        acc = Fraction(0)
        for j in range(len(e)):
            acc += row[j] * e[j]
        v += e[i] * acc
    return v


def inclusion(P, c: Fraction, lo, hi, x_pd: float, box: dict, A: float, *, quick: bool = False) -> tuple[bool, float]:
    """Is every ``x`` in the box ``[lo, hi]`` [SI] inside ``{e^T P e <= c}`` for every theta in ``box``?

    Returns (decided exactly, the float ratio max e^T P e / c for reporting). With ``quick`` the vertex
    whose float value is largest is evaluated exactly first: if it already exceeds ``c`` the answer is
    "no" (exactly, from that vertex alone) and the ratio returned is that vertex's, a lower bound of the
    maximum's; otherwise, and always without ``quick``, every vertex is evaluated exactly. The decision
    is the same either way.
    """
    Pa = np.asarray(P, dtype=np.float64)
    Pf = [[Fraction(float(v)) for v in row] for row in Pa]
    elo, ehi = _error_box(lo, hi, x_pd, box, A)
    n = len(elo)
    if c <= 0:
        return False, float("inf")
    vertices = list(itertools.product((0, 1), repeat=n))
    if quick:
        bits = np.array(vertices, dtype=bool)
        E = np.where(bits, np.array([float(v) for v in ehi]), np.array([float(v) for v in elo]))
        vf = np.einsum("ki,ij,kj->k", E, Pa, E)
        k = int(np.argmax(np.where(np.isfinite(vf), vf, np.inf)))
        v = _quad(Pf, [ehi[i] if b else elo[i] for i, b in enumerate(vertices[k])])
        if v > c:
            return False, float(v / c)
    worst = Fraction(0)
    for bits in vertices:
        v = _quad(Pf, [ehi[i] if b else elo[i] for i, b in enumerate(bits)])
        if v > worst:
            worst = v
    return worst <= c, float(worst / c)
