"""The points at which the PDLF conditions are imposed (solver) and checked (verifier).

A box is a mapping variable -> ``(lo, hi)`` over the phi coordinates and the sector
variables (:func:`full_box`); the conditions are multi-affine in every variable they
depend on, so they are enumerated at the corners of the variables an expression contains
(:func:`corner_names`, :func:`points`), with a coordinate and a sector variable that enter
only as a product taking the two diagonal corners (:func:`merge_pairs`).
"""
from __future__ import annotations

import itertools

import numpy as np

__all__ = ["full_box", "merge_pairs", "points", "corner_names"]


def full_box(model, box):
    """Intervals of every variable: the phi box plus the sector intervals."""
    fb = {c: (float(box[c][0]), float(box[c][1])) for c in model.coords}
    for s, lo, hi in zip(model.svars, model.sector.lo, model.sector.hi):
        fb[s] = (float(lo), float(hi))
    return fb


def _cooccur(terms, a, b) -> bool:
    """Whether every (non-zero) monomial containing a contains b and vice versa."""
    for mono, C in terms.items():
        if np.any(C != 0.0) and ((a in mono) != (b in mono)):
            return False
    return True


def merge_pairs(model, pc, fb) -> list:
    """Pairs ``(c, s)`` (coordinate, sector variable) that enter only as the product ``c s``.

    If P does not depend on ``c`` (``c not in pc``), every monomial of A and of every
    ``dA/dphi_k`` (k in pc) containing ``c`` contains ``s`` and vice versa, and both
    intervals are positive, then every checked expression is affine in ``sigma = c s``
    whose range is ``[c_lo s_lo, c_hi s_hi]``: the two "diagonal" corners
    ``(c_lo, s_lo)`` and ``(c_hi, s_hi)`` replace the four combinations. Physical
    preset: ``(sqrtPs, s1)`` (``sigma`` is z1 / 1, the valve gain at the given P_s).
    """
    out = []
    sets = [model.terms] + [model.derivative(k) for k in pc]
    for c in model.coords:
        if c in pc or fb[c][0] <= 0.0:
            continue
        for s in model.svars:
            if fb[s][0] <= 0.0 or any(s in p for p in out):
                continue
            if all(_cooccur(t, c, s) for t in sets) and model.depends_on(c):
                out.append((c, s))
                break
    return out


def points(names, fb, merged, fixed=None):
    """Corner value dicts over the variables ``names`` (merged pairs take 2 diagonal values)."""
    axes = []
    done = set()
    for c, s in merged:
        if c in names and s in names:
            axes.append([{c: fb[c][0], s: fb[s][0]}, {c: fb[c][1], s: fb[s][1]}])
            done.update((c, s))
    for v in names:
        if v not in done:
            axes.append([{v: fb[v][0]}, {v: fb[v][1]}])
    out = []
    for combo in itertools.product(*axes):
        d = dict(fixed or {})
        for part in combo:
            d.update(part)
        out.append(d)
    return out


def corner_names(model, pc, terms=None):
    """Variables to enumerate for expressions built from ``terms`` (default A) and P."""
    sup = model.support(terms)
    return [v for v in model.variables if v in sup or v in pc]
