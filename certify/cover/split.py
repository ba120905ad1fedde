"""Which dimension of a box to halve (:func:`choose_split`; rules ``lyapunov``, ``widest``, ``roa``, ``resolve``,
``resolve-half``).

docs/pdlf.md Sec. 6-7 compares the rules. Only float estimates are used here: a split
choice never decides a status, it only shapes the tree (a function of the box alone, so
the tree does not depend on the number of workers).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from hsim.model.params import UNCERTAIN as _NAMES

from certify import pdlf as _pdlf
from certify.pdlf.solve import balanced_scaling
from certify.conic import DEFAULT_SOLVER_OPTS
from certify.cover.config import CoverConfig, tolerance_opts
from certify.model import coords as _coords

__all__ = ["choose_split"]


def _normalized_widths(theta_box, root):
    out = {}
    for n in _NAMES:
        W = root[n][1] - root[n][0]
        out[n] = (theta_box[n][1] - theta_box[n][0]) / W if W > 0 else 0.0
    return out


def _splittable(theta_box, cfg, model):
    dep = model.support()
    wn = _normalized_widths(theta_box, cfg.ranges)
    out = []
    for n in _NAMES:
        coords = [c for c, info in _coords.COORDS.items() if info[0] == n and c in model.coords]
        if not coords or coords[0] not in dep:
            continue
        if wn[n] > cfg.min_width * (1.0 + 1e-12):
            out.append(n)
    return out, wn


def _roa_step_float(P0, Pk, theta_box, cfg: CoverConfig, model) -> float:
    """Float estimate of the largest step the box bound of :func:`certify.bounds.pdlf_box_bound`
    certifies for this P on ``theta_box`` (split scores only; never a decision)."""
    coords = [c for c in model.coords if c in Pk and np.any(Pk[c] != 0.0)]
    phi = _coords.phi_box(theta_box, model.base.Pr, model.coords)
    A = model.base.A
    kaps = sorted({float(theta_box["k"][0]) / A, float(theta_box["k"][1]) / A})
    W, q = -math.inf, {0: -math.inf, 2: -math.inf}
    per = []   # per corner: q_PL, P_s and kappas of its P_L offset (certify.bounds.pdlf_box_bound, per_corner)
    for bits in range(2 ** len(coords)):
        P = np.array(P0, dtype=np.float64)
        at = {}
        for j, c in enumerate(coords):
            at[c] = phi[c][(bits >> j) & 1]
            P = P + at[c] * Pk[c]
        d = np.sqrt(np.abs(np.diag(P))) + 1e-300
        Pn = P / d[:, None] / d[None, :]
        try:
            Qn = np.linalg.inv(0.5 * (Pn + Pn.T))
        except np.linalg.LinAlgError:
            return 0.0
        if np.linalg.eigvalsh(0.5 * (Pn + Pn.T))[0] <= 0.0:
            return 0.0
        for i in (0, 2):
            q[i] = max(q[i], Qn[i, i] / d[i] ** 2)
        for kk in kaps:
            W = max(W, P[0, 0] + 2.0 * kk * P[0, 2] + kk * kk * P[2, 2])
        per.append((Qn[2, 2] / d[2] ** 2, at["sqrtPs"] ** 2 + model.base.Pr if "sqrtPs" in at else float(theta_box["Ps"][0]),
                    [at["k"] / A] if "k" in at else kaps))
    lo, hi = cfg.xp
    rows = [(q[0], hi, -1.0), (q[0], -lo, 1.0)]
    for qv, ps, kv in per:
        rows += [(qv, cfg.pl_frac * ps, -kk) for kk in kv] + [(qv, cfg.pl_frac * ps, kk) for kk in kv]
    best = math.inf
    for qi, b0, b1 in rows:
        r = math.sqrt(max(W * qi, 0.0))
        if r - b1 > 0.0:
            best = min(best, b0 / (r - b1))
        if b1 < 0.0:
            best = min(best, b0 / -b1)
    return best if math.isfinite(best) else 0.0


def _halves(theta_box, n) -> tuple:
    """The lower and the upper half of ``theta_box`` along ``n`` (two dicts)."""
    lo, hi = theta_box[n]
    mid = 0.5 * (lo + hi)
    return tuple(dict(theta_box, **{n: half}) for half in ((lo, mid), (mid, hi)))


def _roa_split_scores(theta_box, cfg, model, cand, result) -> dict:
    """Per candidate dimension: the float ROA step of the box's P on the worse of its two halves."""
    return {n: min(_roa_step_float(result["P0"], result["Pk"], tb, cfg, model) for tb in _halves(theta_box, n))
            for n in cand}


#: Clarabel gap tolerance of the scoring SDPs of the ``resolve`` rule [-] (a ranking, never a decision).
RESOLVE_TOL = 1e-3


def _score_half(tb, cfg, model) -> float:
    """Solver ``gamma`` of the cheaper ROA SDP on one half ``tb`` (``inf`` if the solve fails)."""
    from certify.cover.target import roa_target

    pc = tuple(c for c in cfg.p_coords if c != "sqrtPs")
    phi = _coords.phi_box(tb, model.base.Pr, model.coords)
    r = _pdlf.solve_pdlf(model, phi, p_coords=pc, slack=cfg.slack, eps=cfg.eps,
                         solver_opts=tolerance_opts(1, RESOLVE_TOL), verify=False, roa=roa_target(tb, cfg, model))
    return r.gamma if r.P0 is not None and math.isfinite(r.gamma) else math.inf


def _resolve_scores(theta_box, cfg, model, cand) -> dict:
    """Per candidate dimension: ``(gamma of the better half, gamma of the worse half)`` of the ROA
    SDP re-solved on each half (:func:`_score_half`: :func:`certify.pdlf.solve_pdlf` with the box's ROA
    target, no exact check). Cheaper than the box SDP: P does not depend on ``sqrtPs`` (so the
    ``(sqrtPs, s1)`` product merge halves the corner LMIs) and the gap tolerance is :data:`RESOLVE_TOL`.
    A failed solve scores ``inf``."""
    scores = {}
    for n in cand:
        g = [_score_half(tb, cfg, model) for tb in _halves(theta_box, n)]
        scores[n] = (min(g), max(g))
    return scores


#: Relative difference below which the ``resolve-half`` rule's float estimate does not tell two halves apart [-].
HALF_TIE = 1e-3


def _resolve_half_scores(theta_box, cfg, model, cand, result) -> dict:
    """Per candidate dimension: the scoring ``gamma`` (:func:`_score_half`) of one half only, the one on which the
    box's own P certifies the larger float ROA step (:func:`_roa_step_float`), or the smaller of both halves' when
    those steps agree to :data:`HALF_TIE` (relative; e.g. ``d``, on which P does not depend): at most the scoring
    solves of :func:`_resolve_scores`, half of them where the estimate tells the halves apart."""
    scores = {}
    for n in cand:
        halves = _halves(theta_box, n)
        steps = [_roa_step_float(result["P0"], result["Pk"], tb, cfg, model) for tb in halves]
        if abs(steps[0] - steps[1]) <= HALF_TIE * max(abs(steps[0]), abs(steps[1])):
            scores[n] = min(_score_half(tb, cfg, model) for tb in halves)
        else:
            scores[n] = _score_half(halves[0] if steps[0] > steps[1] else halves[1], cfg, model)
    return scores


def choose_split(theta_box: Mapping, cfg: CoverConfig, model, result: Mapping | None = None) -> int:
    """Index (in :data:`hsim.model.params.UNCERTAIN`) of the dimension to halve, or -1 if none.

    ``widest``: the largest width relative to the root box. ``lyapunov``: a common P of
    the 4 frozen vertex matrices at the box centre is computed (scaled coordinates);
    for every splittable dimension the frozen matrices with that dimension at its lower
    and upper end (others at the centre) are formed, and the dimension whose ends give
    the largest ``lambda_max(At^T Q + Q At)`` (the centre certificate violated most)
    is chosen. ``roa`` (ROA mode): with the box's own P (``result["P0"]``, ``["Pk"]``, the
    solution that failed the ROA target), the float estimate of the box bound of
    :func:`certify.bounds.pdlf_box_bound` is evaluated on both halves of every splittable
    dimension; the dimension whose worse half has the largest certified step is chosen if
    it improves on the whole box by more than 1e-4 (relative), otherwise (or without a P)
    the ``lyapunov`` rule decides. ``resolve`` (ROA mode, after an SDP solution): the ROA SDP is
    re-solved on both halves of every splittable dimension (:func:`_resolve_scores`, a cheaper SDP
    than the box's) and the dimension with the smallest solver ``gamma`` on its better half is
    chosen (then: on its worse half): the split that most nearly certifies one half at once
    (``gamma <= 1``). ``resolve-half``: the same with one scoring solve per dimension, on the half where the
    box's own P certifies the larger float step (both halves where that estimate ties, :func:`_resolve_half_scores`).
    If every scoring solve fails, the ``roa`` rule decides. Ties go to the first dimension in UNCERTAIN order.
    """
    cand, wn = _splittable(theta_box, cfg, model)
    if not cand:
        return -1
    has_p = result is not None and result.get("P0") is not None and cfg.roa_step is not None
    if cfg.rule == "resolve" and has_p:
        scores = _resolve_scores(theta_box, cfg, model, cand)
        best = min(cand, key=lambda n: (scores[n], _NAMES.index(n)))
        if math.isfinite(scores[best][0]):
            return _NAMES.index(best)
    if cfg.rule == "resolve-half" and has_p:
        scores = _resolve_half_scores(theta_box, cfg, model, cand, result)
        best = min(cand, key=lambda n: (scores[n], _NAMES.index(n)))
        if math.isfinite(scores[best]):
            return _NAMES.index(best)
    if cfg.rule in ("roa", "resolve", "resolve-half") and has_p:
        base_step = _roa_step_float(result["P0"], result["Pk"], theta_box, cfg, model)
        scores = _roa_split_scores(theta_box, cfg, model, cand, result)
        best = max(cand, key=lambda n: (scores[n], -_NAMES.index(n)))
        if scores[best] > base_step * (1.0 + 1e-4):
            return _NAMES.index(best)
    if cfg.rule == "widest":
        best = max(cand, key=lambda n: (wn[n], -_NAMES.index(n)))
        return _NAMES.index(best)
    centre = {n: 0.5 * (theta_box[n][0] + theta_box[n][1]) for n in _NAMES}
    Vc = _pdlf.frozen_vertices(centre, model)
    sc, Q = balanced_scaling(Vc, dict(DEFAULT_SOLVER_OPTS, max_threads=1))
    if Q is None:
        best = max(cand, key=lambda n: (wn[n], -_NAMES.index(n)))
        return _NAMES.index(best)
    scores = {}
    for n in cand:
        worst = -math.inf
        for end in (0, 1):
            th = dict(centre)
            th[n] = theta_box[n][end]
            for A in sc.A(_pdlf.frozen_vertices(th, model)):
                L = A.T @ Q + Q @ A
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (L + L.T))[-1]))
        scores[n] = worst
    best = max(cand, key=lambda n: (scores[n], -_NAMES.index(n)))
    return _NAMES.index(best)
