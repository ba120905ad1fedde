"""Rigorous enclosures of the model in ball arithmetic (python-flint arb, :mod:`certify.exact.rigorous`).

The same formulas as the float model, evaluated on balls from the recorded parameters, so that
each ball contains the exact value: the sector bounds (:func:`sector_enclosure`, the extremum
analysis of :func:`certify.model.sector.sector_bounds`), the vertex matrices of a T-S model
(:func:`vertex_enclosure`, Eq. 66 by :func:`certify.model.tsmodel._qft_matrix`) and the
coefficients of the multi-affine model (:func:`qft_terms_enclosure`). Used by
:mod:`certify.model.rebuild` and :mod:`certify.pdlf` to bound the rounding of stored floats.
"""
from __future__ import annotations

import itertools

import numpy as np

from hsim.model import params as _hp

from certify.model.sector import PAPER_EQ61, PRESETS, Region, _unique, _z1_points, _z2_points, z2_stationary_point
from certify.model.tsmodel import (QFT_PREMISES, VertexModel, _controller_mats, _qft_consts, _qft_matrix,
                                   _single_rod_matrix)

__all__ = ["z1_ball", "z2_ball", "sector_enclosure", "vertex_enclosure", "qft_terms_enclosure"]


def z1_ball(bb, PL, sg: float, Ps):
    """Ball enclosure of :func:`hsim.model.valve.z1` (value) at a point with a known sign of x_v.

    The pressure drop is :func:`hsim.model.valve.z1_arg` itself (its Python source, run on
    balls); the square root and the coefficient ``K_v w / sqrt(1 + alpha^3)`` are the
    formula of :func:`hsim.model.valve.z1` in ball arithmetic (tests/test_rigorous.py checks
    that the two agree).
    """
    from certify.exact.rigorous import bsqrt

    arg = _z1_arg_py(PL, sg, Ps, bb.Pr, bb.alpha)
    c = bb.Kv * bb.w / bsqrt(1 + bb.alpha ** 3, "1 + alpha^3")
    if bb.p_lam > 0:
        return c * arg / bsqrt(bsqrt(arg * arg + bb.p_lam * bb.p_lam, "dp^2 + p_lam^2"), "sqrt(dp^2 + p_lam^2)")
    return c * bsqrt(arg, f"the orifice pressure drop at P_s = {float(Ps.mid())!r} Pa, sgn(x_v) = {sg:+.0f}")


def _z1_arg_py(PL, sg, Ps, Pr, alpha):
    from hsim.model.valve import z1_arg

    return z1_arg.py_func(PL, sg, Ps, Pr, alpha)


def z2_ball(bb, xp, beta):
    """Ball enclosure of :func:`hsim.model.valve.z2` (its Python source run on balls)."""
    from hsim.model.valve import z2

    return z2.py_func(xp, beta, bb.V01, bb.V02, bb.A1, bb.A2)[0]


def sector_enclosure(ranges, region: Region = Region(), *, base=None, preset: str = "physical") -> dict:
    """Balls containing the sector bounds g1, g2, h1, h2 of :func:`sector_bounds`, computed rigorously.

    The same extremum analysis as :func:`certify.model.sector.sector_bounds` (the same candidate points:
    polygon vertices for z1, interval ends and the stationary point for z2) evaluated in
    ball arithmetic (:mod:`certify.exact.rigorous`) from the recorded parameters, so each
    returned ball contains the exact extreme over the candidates, i.e. the exact sector
    bound; the ``paper`` preset gives balls of the printed Eq. 61 values.

    Returns
    -------
    dict
        ``{"g1", "g2", "h1", "h2"}`` -> ``flint.arb`` [m^2/s, Pa/m^3].

    Raises
    ------
    ValueError
        As :func:`sector_bounds`, and a square-root argument that is not certainly positive.
    """
    from certify.exact.rigorous import ball, ball_params, bmax, bmin, precision

    if preset not in PRESETS:
        raise ValueError(f"`preset` must be one of {PRESETS}, got {preset!r}")
    base = _hp.nominal() if base is None else base
    box = _hp.ranges(ranges, base=base)
    region.check(base)
    with precision():
        if preset == "paper":
            return {k: ball(v) for k, v in PAPER_EQ61.items()}
        bb = ball_params(base)
        f = ball(region.pl_frac)
        g = [z1_ball(bb, s * f * ball(Ps), sg, ball(Ps)) for Ps, s, sg in _z1_points(box["Ps"])]
        xstar = z2_stationary_point(bb)        # the same formula, in balls
        xs = [xstar if x is None else ball(x) for x in _z2_points(base, region.xp)]
        h = [z2_ball(bb, x, ball(beta)) for beta in _unique(box["beta"]) for x in xs]
        return {"g1": bmax(g), "g2": bmin(g), "h1": bmax(h), "h2": bmin(h)}


def _premise_balls(model: VertexModel, sb: dict) -> list:
    """Per premise (rho order) the balls of its coordinates at vertex 1 and 2 (as ``Premise.coordinates``)."""
    from certify.exact.rigorous import ball

    out = []
    for sym, prem in model.premises:
        if sym in ("g", "h"):
            pair = (sb[f"{sym}1"], sb[f"{sym}2"])
        else:
            hi, lo = ball(prem.hi), ball(prem.lo)
            pair = (1 / hi, 1 / lo) if prem.reciprocal else (hi, lo)
        out.append((sym, pair))
    return out


def vertex_enclosure(model: VertexModel) -> np.ndarray:
    """Balls containing the exact vertex matrices of a ``"qft"`` or ``"single-rod"`` model.

    The same formulas as :func:`certify.model.tsmodel.qft_vertices` / ``single_rod_vertices``
    (``_qft_matrix``, ``_single_rod_matrix``) evaluated in ball arithmetic
    (:mod:`certify.exact.rigorous`) from the recorded parameters, with the sector bounds of
    :func:`sector_enclosure`.

    Returns
    -------
    (r, n, n) ndarray of ``flint.arb`` (object dtype), in rho order.
    """
    from certify.exact.rigorous import ball_params, precision

    if model.model not in ("qft", "single-rod"):
        raise ValueError(f"vertex_enclosure: model must be 'qft' or 'single-rod', got {model.model!r}")
    with precision():
        sb = sector_enclosure(model.ranges, model.region, base=model.base, preset=model.preset)
        bb = ball_params(model.base)
        prem = _premise_balls(model, sb)
        if model.model == "qft":
            consts = _qft_consts(bb, _controller_mats(model.controller, balls=True), object)
        out = []
        for idx in itertools.product((0, 1), repeat=len(prem)):
            val = {sym: pair[i] for (sym, pair), i in zip(prem, idx)}
            out.append(_qft_matrix(val, consts) if model.model == "qft" else _single_rod_matrix(val, bb, object)[0])
    return np.array(out, dtype=object)


def qft_terms_enclosure(base, controller, terms: dict) -> dict:
    """Balls of the exact coefficients of :func:`certify.model.tsmodel.qft_terms` (same monomials, structural zeros exact).

    Since every entry is a single monomial, the coefficient of S at an entry owned by S is
    ``_qft_matrix`` at the indicator point of S, evaluated in ball arithmetic.
    """
    from certify.exact.rigorous import ball_params, precision

    out = {}
    with precision():
        consts = _qft_consts(ball_params(base), _controller_mats(controller, balls=True), object)
        for S, C in terms.items():
            A = _qft_matrix({s: 1 if s in S else 0 for s in QFT_PREMISES}, consts)
            E = np.zeros(C.shape, dtype=object)
            nz = C != 0.0
            E[nz] = A[nz]
            out[S] = E
    return out

