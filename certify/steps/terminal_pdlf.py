"""A parameter-dependent terminal set of a step certificate (``StepOptions.terminal = "pdlf"``, docs/steps.md Sec. 10).

``Omega(theta) = {e : e^T P(phi(theta)) e <= c}`` with ``P(phi) = P0 + sum_j phi_j P_j`` of :mod:`certify.pdlf`,
verified exactly on the terminal region of :func:`certify.steps.terminal.terminal_region` over the box's outward phi
enclosure, ``c`` the exact level of :func:`certify.bounds.pdlf_box_bound`. :func:`pdlf_terminal_set` finds one,
:func:`shaped_pdlf_terminal` one shaped for an error set, :func:`check_pdlf_record_terminal` decides a stored one
again; the inclusion of a tube's end is :func:`certify.steps.zono.pdlf_inclusion` (at the corners of the enclosure,
:func:`pdlf_corners`).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from certify.exact.dyadic import floor_float
from certify.model.sector import Region
from certify.steps.terminal import check_record_claims, record_pl_frac, terminal_region

__all__ = ["PdlfTerminal", "pdlf_terminal_set", "shaped_pdlf_terminal", "check_pdlf_record_terminal", "pdlf_corners",
           "pdlf_poly_model"]


@dataclass(frozen=True)
class PdlfTerminal:
    """The terminal set of a parameter-dependent P over a box: ``Omega(theta) = {e : e^T P(phi(theta)) e <= c}``,
    ``P(phi) = P0 + sum_j phi_j Pk[j]`` (:mod:`certify.pdlf`, phi = (sqrt(P_s - P_r), beta, k, d, 1/m, k_sp)),
    with ``Mk`` the slack matrices of its exact verification on the terminal region over the box's phi enclosure
    and ``c`` an exact level with ``Omega(theta)`` inside the region for every theta of the box
    (:func:`certify.bounds.pdlf_box_bound`). ``corners``: ``P`` at the corners of the enclosure over the
    coordinates P depends on, exact rationals (rows of Fractions): for a fixed e, ``e^T P(phi) e`` is affine in
    phi, so ``max_theta e^T P e`` is one of theirs (docs/steps.md Sec. 10)."""

    f: float
    P0: np.ndarray
    Pk: dict
    Mk: dict
    c: Fraction
    corners: list
    decay_rate: float = 0.0


def pdlf_poly_model(box: dict, region: Region, *, base, controller):
    """The multi-affine T-S model (:func:`certify.pdlf.qft_poly_model`, physical sectors) on ``region`` over
    ``box`` (its P_s minimum bounds the valve sector when P_r > 0)."""
    from certify.pdlf import qft_poly_model

    return qft_poly_model("physical", region, base=base, controller=controller, ranges=dict(box))


def pdlf_corners(P0, Pk: dict, box: dict, Pr: float) -> list:
    """``P(phi)`` exactly at every corner of the outward rational enclosure of the box's image in the coordinates
    P depends on (:func:`certify.model.coords.phi_interval_exact`): a list of (n x n) rows of Fractions."""
    from certify.model import coords as _coords

    coords = [c for c in _coords.ORDER if c in Pk and np.any(np.asarray(Pk[c]) != 0.0)]
    F0 = [[Fraction(float(v)) for v in row] for row in np.asarray(P0, dtype=np.float64)]
    Fk = {c: [[Fraction(float(v)) for v in row] for row in np.asarray(Pk[c], dtype=np.float64)] for c in coords}
    ivals = [_coords.phi_interval_exact(c, *box[_coords.THETA_OF[c]], Pr) for c in coords]
    out = []
    for corner in itertools.product(*ivals):
        M = [list(row) for row in F0]
        for c, phi in zip(coords, corner):
            for i, row in enumerate(Fk[c]):
                Mi = M[i]
                for j, v in enumerate(row):
                    if v:
                        Mi[j] += phi * v
        out.append(M)
    return out


def _pdlf_level(P0, Pk, box: dict, region: Region, base, x_pd: float) -> Fraction:
    from certify.bounds import pdlf_box_bound

    return pdlf_box_bound(P0, Pk, box, region=region, A=base.A, Pr=base.Pr).c_star(x_pd)


def _from_result(r, f: float, c: Fraction, box: dict, Pr: float) -> PdlfTerminal:
    """The :class:`PdlfTerminal` of an exactly verified :func:`certify.pdlf.solve_pdlf` result at the level ``c``."""
    Pk = {k: np.asarray(v, dtype=np.float64) for k, v in r.Pk.items()}
    Mk = {k: np.asarray(v, dtype=np.float64) for k, v in r.Mk.items()}
    return PdlfTerminal(f, np.asarray(r.P0, dtype=np.float64), Pk, Mk, c, pdlf_corners(r.P0, Pk, box, Pr),
                        float(r.decay_rate))


def pdlf_terminal_set(box: dict, x_pd: float, opts, *, base, controller) -> tuple:
    """``(f, PdlfTerminal, "")`` for the first candidate f of ``opts.pl_fracs`` whose terminal region has an exactly
    verified P(phi) over the box (:func:`certify.pdlf.solve_pdlf`) and a positive exact level; ``(None, None,
    reason)`` when none has (the reason names every f tried)."""
    from certify.model.coords import phi_box
    from certify.pdlf import solve_pdlf

    tried = []
    for f in opts.pl_fracs:
        region = terminal_region(x_pd, opts.half_width, f)
        model = pdlf_poly_model(box, region, base=base, controller=controller)
        r = solve_pdlf(model, phi_box(box, base.Pr))
        if not r.certified:
            tried.append((f, f"{r.status}: {r.reason}" if r.reason else r.status))
            continue
        c = _pdlf_level(r.P0, r.Pk, box, region, base, x_pd)
        if c <= 0:
            tried.append((f, "the equilibrium leaves the terminal region"))
            continue
        return f, _from_result(r, f, c, box, base.Pr), ""
    return None, None, ("terminal set: no exactly verified P(phi) on the region around the target ("
                        + "; ".join(f"f = {f:g}: {why}" for f, why in tried) + ")")


def _region_faces(region: Region, box: dict, A: float, x_pd: float) -> tuple:
    """The terminal region's four faces in error coordinates as ``(c, b)`` (c an (8,) unit normal, b [m or Pa] the
    smallest offset over the box, rounded down: :func:`certify.bounds.face_offsets` at P_s,min and both ends of
    kappa = k / A)."""
    from certify.bounds import face_offsets

    Af = Fraction(float(A))
    kaps = [Fraction(float(box["k"][j])) / Af for j in (0, 1)]
    res = []
    for face, (i, b) in face_offsets(region, Fraction(float(box["Ps"][0])), kaps, Fraction(float(x_pd))).items():
        c = np.zeros(8)
        c[i] = 1.0 if face in ("x_p <= hi", "P_L <= f P_s") else -1.0
        res.append((c, floor_float(b)))     # a proposal's target: the exact level is pdlf_box_bound's
    return tuple(res)


def shaped_pdlf_terminal(box: dict, x_pd: float, pl_frac: float, half_width: float, points, *, base,
                         controller) -> dict:
    """A P(phi) shaped for one error set: the PDLF of :func:`pdlf_terminal_set`'s region with the region-of-attraction
    target of :class:`certify.pdlf.RoaTarget` (``{V <= 1}`` inside the region's faces at every corner, ``points``
    (m x 8 errors, e.g. a parallelotope's vertices around the tube's error) with ``e^T P e <= gamma``, gamma
    minimized), verified exactly, its level exact. A proposal for :func:`certify.steps.zono.pdlf_inclusion`, which
    decides. Returns ``{"P": PdlfTerminal or None, "c", "gamma", "reason"}``."""
    from certify.model.coords import phi_box
    from certify.pdlf import RoaTarget, solve_pdlf

    out = {"P": None, "c": None, "gamma": math.inf, "reason": ""}
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 8 or not np.all(np.isfinite(pts)):
        out["reason"] = "the error set's points are not finite 8-vectors"
        return out
    region = terminal_region(x_pd, half_width, pl_frac)
    fc = _region_faces(region, box, base.A, x_pd)
    if not all(b > 0.0 for _, b in fc):
        out["reason"] = "the equilibrium leaves the terminal region"
        return out
    model = pdlf_poly_model(box, region, base=base, controller=controller)
    r = solve_pdlf(model, phi_box(box, base.Pr), roa=RoaTarget(faces=fc, e0=tuple(pts)))
    out["gamma"] = float(r.gamma) if math.isfinite(r.gamma) else math.inf
    if not r.certified:
        out["reason"] = f"{r.status}: {r.reason}" if r.reason else r.status
        return out
    c = _pdlf_level(r.P0, r.Pk, box, region, base, x_pd)
    if c <= 0:
        out["reason"] = "level 0"
        return out
    out.update(P=_from_result(r, float(pl_frac), c, box, base.Pr), c=c)
    return out


def check_pdlf_record_terminal(rec: dict, box: dict, *, base, controller, opts) -> tuple:
    """``(reason, PdlfTerminal or None)``: the record's ``P0``, ``Pk``, ``Mk`` verified exactly
    (:func:`certify.pdlf.verify_pdlf`, decay rate 0, the coefficients' rounding covered) on the model rebuilt on
    the region around its target over ``box``'s phi enclosure; its ``c`` and ``T`` must be the re-derived level
    (rounded down) and the end of its tube. ``reason`` is "" when all hold."""
    from certify.model.coords import phi_box
    from certify.pdlf import rigor_reason, term_radius, verify_pdlf
    from certify.pdlf.corners import full_box, merge_pairs

    x_pd = float(rec["x_pd"])
    f, why = record_pl_frac(rec, opts)
    if why:
        return why, None
    P0 = np.asarray(rec.get("P0", np.full(1, np.nan)), dtype=np.float64)
    Pk, Mk = rec.get("Pk"), rec.get("Mk")
    n = P0.shape[0] if P0.ndim == 2 else 0
    if not (n and isinstance(Pk, dict) and isinstance(Mk, dict)):
        return "the record carries no P(phi) (P0, Pk, Mk) for its 'pdlf' terminal set", None
    Pk = {k: np.asarray(v, dtype=np.float64) for k, v in Pk.items()}
    Mk = {k: np.asarray(v, dtype=np.float64) for k, v in Mk.items()}
    mats = [P0, *Pk.values(), *Mk.values()]
    if not all(m.shape == (n, n) and np.all(np.isfinite(m)) for m in mats):
        return f"the record's P0, Pk, Mk must be finite {n} x {n} matrices", None
    region = terminal_region(x_pd, opts.half_width, f)
    model = pdlf_poly_model(box, region, base=base, controller=controller)
    why = rigor_reason(model)
    if why:
        return f"terminal P(phi): {why}", None
    fb = phi_box(box, base.Pr)
    pc = [c for c in model.coords if c in Pk and np.any(Pk[c] != 0.0)]
    try:
        ver = verify_pdlf(model, fb, P0, Pk, Mk, decay_rate=0.0, merged=merge_pairs(model, pc, full_box(model, fb)),
                          term_radius=term_radius(model))
    except ValueError as exc:
        return f"terminal P(phi): {exc}", None
    if not (ver.ok and ver.decay_rate_verified):
        return f"terminal P(phi): {ver.reason or 'not verified'}", None
    try:
        c = _pdlf_level(P0, Pk, box, region, base, x_pd)
    except ValueError as exc:
        return f"terminal P(phi): {exc}", None
    why = check_record_claims(rec, c, "P(phi)")
    if why:
        return why, None
    if c <= 0:
        return "the equilibrium leaves the terminal region (level 0)", None
    return "", PdlfTerminal(f, P0, Pk, Mk, c, pdlf_corners(P0, Pk, box, base.Pr), 0.0)
