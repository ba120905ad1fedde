"""The region-of-attraction target of one box (ROA mode, ``CoverConfig(roa_step=S)``, docs/roa.md Sec. 8).

:func:`roa_target` gives the LMI constraints the box solve carries (:class:`certify.pdlf.RoaTarget`);
:func:`_roa_bound` is the exact test that decides the step for a box's P, while solving
(:mod:`certify.cover.box`) and on load (:mod:`certify.cover.verify`): the test
:func:`certify.roa.analyze` applies to the finished file.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from fractions import Fraction

import numpy as np

from certify import pdlf as _pdlf
from certify import bounds as _bounds
from certify.cover.config import CoverConfig, _model_of

__all__ = ["roa_target"]


def _roa_faces(theta_box: Mapping, cfg: CoverConfig, model, S: float):
    """Worst-case face offsets over the box for the step S: ``(b_xp, b_PL, kappas)`` (floats).

    The faces of :func:`certify.bounds.pdlf_box_bound` (``certify.bounds.faces``: offset
    ``b0 + b1 S`` at ``P_s,min`` of the box), minimized over both ends of ``kappa = k / A``.
    """
    A = model.base.A
    kaps = sorted({float(theta_box["k"][0]) / A, float(theta_box["k"][1]) / A})
    off = {_bounds.STATE_XP: math.inf, _bounds.STATE_PL: math.inf}
    for i, b in _bounds.face_offsets(cfg.region(), Fraction(float(theta_box["Ps"][0])), kaps, S).values():
        off[i] = min(off[i], float(b))      # rounding is monotone: the float of the exact minimum
    return off[_bounds.STATE_XP], off[_bounds.STATE_PL], kaps


def roa_target(theta_box: Mapping, cfg: CoverConfig, model=None, step: float | None = None) -> "_pdlf.RoaTarget":
    """The ROA constraints of one box for the step ``step`` (default ``cfg.roa_step``) [m].

    Faces ``e_1`` (x_p) and ``e_3`` (P_L) with their smallest offsets over the box
    (:func:`_roa_faces`: ``P_s,min`` of the box, both ends of kappa; the LMI raises the P_L offset at each
    corner of the P coordinates to that corner's ``f P_s - kappa S``, as the exact test does) and the initial errors
    ``e0 = -S [1, 0, kappa, 0, ...]`` of the step from rest at both ends of kappa: the data
    :func:`certify.bounds.pdlf_box_bound` bounds over the box, so that ``gamma <= 1`` in the LMI
    means (to solver accuracy) that its sufficient conditions hold.
    """
    model = _model_of(cfg) if model is None else model
    S = float(cfg.roa_step if step is None else step)
    n = model.n
    b_xp, b_pl, kaps = _roa_faces(theta_box, cfg, model, S)
    e1, e3 = np.zeros(n), np.zeros(n)
    e1[0], e3[2] = 1.0, 1.0
    e0 = []
    for kk in kaps:
        e = np.zeros(n)
        e[0], e[2] = -S, -kk * S
        e0.append(e)
    # per-corner offsets of the P_L face (b = f P_s - kappa S at the corner's P_s and kappa), as the exact
    # test takes them (certify.bounds.pdlf_box_bound, per_corner): x_p face 0, P_L face f and -S
    return _pdlf.RoaTarget(faces=((e1, b_xp), (e3, b_pl)), e0=tuple(e0), reg=float(cfg.roa_reg), step=S,
                           ps_slopes=(0.0, float(cfg.region().pl_frac)), ps_ref=float(theta_box["Ps"][0]),
                           pr=float(model.base.Pr), kappa_slopes=(0.0, -S), kappa_ref=max(kaps),
                           area=float(model.base.A))


def _roa_bound(P0, Pk, theta_box, cfg: CoverConfig, model):
    """Exact :func:`certify.bounds.pdlf_box_bound` of a box's P (the test :func:`certify.roa.analyze` applies)."""
    return _bounds.pdlf_box_bound(P0, Pk, theta_box, region=cfg.region(), A=model.base.A, Pr=model.base.Pr)
