"""One parameter box, one step: the tube from rest until it enters a certified terminal set.

:func:`certify_box` proves that for every constant theta in the box the reduced-model step response to
``x_pd`` converges to its equilibrium: (1) a terminal common P on the region around the target
(:mod:`certify.steps.terminal`), (2) the rigorous tube (:mod:`certify.tube`) run segment chunk by chunk
from rest, (3) after each chunk the exact test that the tube's enclosure at that node lies in the
terminal sublevel set; the first node that passes ends the tube (time ``T``). Everything the proof
uses is returned (and stored), so :func:`check_record` can decide it again without the simulator.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from certify.exact.dyadic import floor_float
import certify.steps.terminal as _term
from certify.tube import engine as _eng

__all__ = ["StepOptions", "certify_box", "check_record", "split_scores", "DEFAULT_PL_FRAC", "SPLIT_RULES", "MODELS", "ENGINES",
           "validate_steps", "parse_cells", "center_reason", "cell_centers", "node_enclosure", "MAX_CELLS", "metric_scores",
           "tube_family"]

#: Split rules of the partition (:attr:`StepOptions.split_rule`).
SPLIT_RULES = ("defect", "widest")
#: Tube engines (:attr:`StepOptions.engine`): contraction plus a parameter family (:mod:`certify.tube.kernel`) and
#: zonotopes by conservative linearization (:mod:`certify.tube.zonotope`, :mod:`certify.steps.zono`).
ENGINES = ("contraction", "zonotope")
#: Terminal sets (:attr:`StepOptions.terminal`).
TERMINALS = ("common", "pdlf")
#: Models a step certificate proves (:attr:`StepOptions.model`): the reduced P_L model (Eq. 11) and the full
#: two-chamber model (Eq. 52).
MODELS = ("reduced", "full")

#: f [-] of the terminal region |P_L| <= f P_s: narrow enough for a common P over Table 4, wide enough for
#: the equilibrium load pressure k x_pd / A of every step of Fig. 2 (2.3 MPa at 40 mm, k = 36 kN/m).
DEFAULT_PL_FRAC = 0.4
#: Largest number of cells of a piecewise family (:attr:`StepOptions.cells`).
MAX_CELLS = 256


@dataclass(frozen=True)
class StepOptions:
    """Settings of a step certificate (recorded in the file; all SI).

    Attributes
    ----------
    t_max : float
        Longest tube [s].
    rate : int
        Segments per second of the tube (uniform) [1/s].
    check_every : float
        Interval between the terminal-inclusion checks [s].
    half_width : float
        X [m]: the terminal region's x_p interval is [x_pd - X, x_pd + X].
    pl_frac : float or tuple of floats
        f [-]: the terminal region's |P_L| <= f P_s; several values (strictly decreasing, each in (0, 1), at most
        8) are candidates tried in that order: a box's terminal set is the first whose common P verifies exactly
        on that box (a larger f gives a larger terminal set, so the tube may stop earlier, but its sectors are
        wider, so a wide box may have no common P; docs/steps.md Sec. 8). The record stores the f it used.
        Candidates need the reduced model or the zonotope engine (the full model's contraction path takes one f).
    jac_points : int
        Points along the center where the metric LMI imposes contraction.
    metric : str
        Which Jacobians the metric LMI takes at those points (:data:`certify.tube.engine.METRIC_DESIGNS`):
        ``"corners"`` every corner of the box, by cutting planes (default); ``"extremes"`` the two extreme
        corners only (cheaper, weaker on wide boxes: docs/steps.md Sec. 3).
    defect_split : int
        Pieces per parameter side of the grid on which the tube's defect is bounded sub-box by sub-box
        (``pieces`` of :func:`certify.tube.engine.run_kernel`): 1 (default) one mean-value form around the
        box's center; 2 halves the remainder's width (2^6 sub-boxes: the tube loop ~4x slower, docs/steps.md Sec. 2).
    split_rule : str
        Which side of a failed box the partition halves (:data:`SPLIT_RULES`): ``"defect"`` (default) the
        parameter whose range alone gives the family the largest float defect along the center
        (:func:`split_scores`; a terminal-set failure falls back to ``"widest"``); ``"widest"`` the widest
        side relative to its centre value. A heuristic: it decides the partition, never a proof. The full
        model's scores are those of its tube's family in the tube's coordinates (:func:`split_scores`).
    model : str
        The model whose steps are proven (:data:`MODELS`): ``"reduced"`` (Eq. 11, default;
        :func:`certify_box`) or ``"full"`` (Eq. 52, the two chamber pressures; the two-block tube into the
        full terminal set of docs/steps.md Sec. 6-7, :func:`certify.steps.full.certify_full_box`).
    cells : tuple
        Cells per parameter side (6 ints >= 1, the order ``Ps, beta, m, d, ksp, k``; default all 1): a
        **piecewise family**. The box is cut into that uniform grid and every cell gets a center of its own
        (its midpoint's trajectory and sensitivities); one metric and one radius serve them all, and the tube
        is the union of the cells' families plus that ball (``cells`` of :func:`certify.tube.engine.run_kernel`).
        The family's second-order error shrinks with the square of the cell's side; a cell costs its center
        (13 simulations, ~0.1 s) and one defect evaluation per segment (~1 s for 5 000 segments), a box solve
        7-30 s (docs/steps.md Sec. 2). Both models.
    engine : str
        The tube engine (:data:`ENGINES`): ``"contraction"`` (default; the options above) or ``"zonotope"``
        (:func:`certify.steps.zono.certify_box_zonotope`: both models, the full one in the tube's coordinates of
        :mod:`certify.tube.full` into the full terminal set; steps of ``1 / rate`` s, halved where needed;
        ``metric``, ``jac_points``, ``defect_split`` and ``cells`` do not apply and must keep their defaults;
        docs/steps.md Sec. 8-9).
    max_gens : int
        Generators the zonotope keeps (order reduction beyond; zonotope engine only, >= 20).
    shaped : bool or None
        Zonotope engine and reduced model only (``None``, the default, is True there and False elsewhere; True
        elsewhere is refused: the full terminal set needs a decay rate, which a shaped P does not have): when the
        tube does not enter the common P's terminal set, try a
        terminal P shaped for the tube's error at its best check times (:func:`certify.steps.terminal.
        shaped_terminal`: the same region, verified exactly, the inclusion decided exactly; docs/steps.md Sec. 8).
        The record stores whichever P it used, and the check on load does not depend on how it was found.
        With ``terminal="pdlf"`` the shaped set is a P(phi) (:func:`certify.steps.terminal_pdlf.shaped_pdlf_terminal`).
    terminal : str
        The terminal set (:data:`TERMINALS`): ``"common"`` (default) a sublevel set of one exactly verified common P
        over the box; ``"pdlf"`` (zonotope engine, reduced model) of a parameter-dependent ``P(phi) = P0 + sum phi_j
        P_j`` (:mod:`certify.pdlf`, verified exactly on the terminal region over the box's phi enclosure; the
        inclusion decided at every corner of that enclosure; docs/steps.md Sec. 10). A common P exists only on
        small boxes (Table 3: sides 1/16), a P(phi) on all of Table 3.
    """

    t_max: float = 1.0
    rate: int = 5000
    check_every: float = 0.02
    half_width: float = _term.DEFAULT_HALF_WIDTH
    pl_frac: float = DEFAULT_PL_FRAC
    jac_points: int = 30
    metric: str = "corners"
    defect_split: int = 1
    split_rule: str = "defect"
    model: str = "reduced"
    cells: tuple = (1, 1, 1, 1, 1, 1)
    engine: str = "contraction"
    max_gens: int = 800
    shaped: bool | None = None
    terminal: str = "common"

    def __post_init__(self):
        cells = self.cells
        if (not isinstance(cells, (tuple, list)) or len(cells) != 6
                or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 16 for v in cells)):
            raise ValueError(f"`cells` must be 6 integers in 1..16 (cells per side, order {_names()}), got {cells!r}")
        object.__setattr__(self, "cells", tuple(int(v) for v in cells))
        if math.prod(self.cells) > MAX_CELLS:
            raise ValueError(f"`cells` {self.cells}: at most {MAX_CELLS} cells, got {math.prod(self.cells)}")
        for name, unit in (("t_max", "s"), ("check_every", "s"), ("half_width", "m")):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"`{name}` must be a finite number > 0 [{unit}], got {v!r}")
        for name in ("rate", "jac_points", "defect_split"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"`{name}` must be an integer >= 1, got {v!r}")
        object.__setattr__(self, "pl_frac", _pl_candidates(self.pl_frac))
        if self.defect_split > 4:
            raise ValueError(f"`defect_split` must be an integer in 1..4 (pieces per side), got {self.defect_split!r}")
        if self.split_rule not in SPLIT_RULES:
            raise ValueError(f"`split_rule` must be one of {SPLIT_RULES}, got {self.split_rule!r}")
        if self.metric not in _eng.METRIC_DESIGNS:
            raise ValueError(f"`metric` must be one of {_eng.METRIC_DESIGNS}, got {self.metric!r}")
        if self.model not in MODELS:
            raise ValueError(f"`model` must be one of {MODELS}, got {self.model!r}")
        if self.engine not in ENGINES:
            raise ValueError(f"`engine` must be one of {ENGINES}, got {self.engine!r}")
        if isinstance(self.pl_frac, tuple) and self.model != "reduced" and self.engine != "zonotope":
            raise ValueError(f"`pl_frac`: several candidates {list(self.pl_frac)} need the reduced model or the "
                             f"zonotope engine, got model {self.model!r} with engine {self.engine!r}")
        if isinstance(self.max_gens, bool) or not isinstance(self.max_gens, int) or self.max_gens < 20:
            raise ValueError(f"`max_gens` must be an integer >= 20 (generators), got {self.max_gens!r}")
        if self.terminal not in TERMINALS:
            raise ValueError(f"`terminal` must be one of {TERMINALS}, got {self.terminal!r}")
        if self.terminal == "pdlf" and not (self.engine == "zonotope" and self.model == "reduced"):
            raise ValueError(f"`terminal` 'pdlf' (a parameter-dependent terminal P) needs the zonotope engine with the "
                             f"reduced model, got engine {self.engine!r} with model {self.model!r}")
        applies = self.engine == "zonotope" and self.model == "reduced"
        if self.shaped is None:
            object.__setattr__(self, "shaped", applies)
        if not isinstance(self.shaped, bool):
            raise ValueError(f"`shaped` must be True, False or None (the default), got {self.shaped!r}")
        if self.shaped and not applies:
            raise ValueError(f"`shaped` applies to the zonotope engine with the reduced model only, got engine {self.engine!r} with model {self.model!r}, terminal {self.terminal!r}")
        if self.engine == "zonotope":
            d = StepOptions()
            for name in ("metric", "jac_points", "defect_split", "cells"):
                if getattr(self, name) != getattr(d, name):
                    raise ValueError(f"`{name}` applies to the contraction engine only: with engine 'zonotope' it must "
                                     f"keep its default {getattr(d, name)!r}, got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        return {"t_max": float(self.t_max), "rate": int(self.rate), "check_every": float(self.check_every),
                "half_width": float(self.half_width),
                "pl_frac": list(self.pl_frac) if isinstance(self.pl_frac, tuple) else float(self.pl_frac),
                "jac_points": int(self.jac_points),
                "metric": str(self.metric), "defect_split": int(self.defect_split), "split_rule": str(self.split_rule),
                "model": str(self.model), **({"cells": list(self.cells)} if self.cells != (1,) * 6 else {}),
                **({"engine": str(self.engine), "max_gens": int(self.max_gens), "shaped": bool(self.shaped)}
                   if self.engine != "contraction" else {}),
                **({"terminal": str(self.terminal)} if self.terminal != "common" else {})}

    @property
    def pl_fracs(self) -> tuple:
        """The terminal fractions f [-] a box tries, in order (one or more)."""
        return self.pl_frac if isinstance(self.pl_frac, tuple) else (self.pl_frac,)

    def pieces(self, box: dict) -> tuple:
        """The defect grid of a box (name -> (lo, hi)): ``defect_split`` on every non-degenerate side."""
        return tuple(int(self.defect_split) if box[nm][1] > box[nm][0] else 1 for nm in _names())

    def cells_of(self, box: dict) -> tuple:
        """The cell grid of a box (name -> (lo, hi)): ``cells`` on every non-degenerate side, 1 on the others."""
        return tuple(int(m) if box[nm][1] > box[nm][0] else 1 for m, nm in zip(self.cells, _names()))


def _pl_candidates(v):
    """:attr:`StepOptions.pl_frac` normalized: a float, or a tuple of >= 2 strictly decreasing floats in (0, 1)."""
    many = isinstance(v, (tuple, list, np.ndarray))
    vals = list(v) if many else [v]
    if not 1 <= len(vals) <= 8:
        raise ValueError(f"`pl_frac` must be one fraction or 1..8 candidates [-], got {v!r}")
    for f in vals:
        if isinstance(f, bool) or not isinstance(f, (int, float, np.floating)) or not 0.0 < f < 1.0:
            raise ValueError(f"`pl_frac` must satisfy 0 < pl_frac < 1 [-], got {f!r}")
    vals = [float(f) for f in vals]
    if any(a <= b for a, b in zip(vals, vals[1:])):
        raise ValueError(f"`pl_frac` candidates must be strictly decreasing (the order they are tried), got {vals!r}")
    return tuple(vals) if len(vals) > 1 else vals[0]


def parse_cells(spec) -> tuple:
    """``"NAME=N[,NAME=N ...]"`` (``certify steps --cells``; None or ``"-"``: one cell) as :attr:`StepOptions.cells`
    (6 ints, the order of the uncertain parameters; names not given take 1). Raises ValueError naming the item."""
    names = list(_names())
    out = [1] * len(names)
    for item in ([] if spec in (None, "-") else str(spec).split(",")):
        nm, sep, val = item.strip().partition("=")
        if not sep or nm not in names:
            raise ValueError(f"`--cells`: {item!r} must be NAME=N with NAME one of {names}")
        try:
            out[names.index(nm)] = int(val)
        except ValueError:
            raise ValueError(f"`--cells`: {item!r}: N must be an integer in 1..16 (cells on that side)") from None
    return tuple(out)


def validate_steps(steps, base) -> list:
    """Steps x_pd [m] as floats: finite, positive, distinct, inside the stroke (L/2)."""
    out = []
    for s in steps:
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or not s > 0:
            raise ValueError(f"`steps` must be finite positive positions x_pd [m], got {s!r}")
        if not s < 0.5 * base.L:
            raise ValueError(f"`steps`: x_pd = {s!r} m must lie inside the stroke (< L/2 = {0.5 * base.L!r} m)")
        out.append(float(s))
    if not out:
        raise ValueError("`steps` must name at least one step x_pd [m]")
    if len(set(out)) != len(out):
        raise ValueError(f"`steps` must be distinct, got {out!r}")
    return out


def _names():
    return _eng.MODELS["reduced"].theta


def _point_rhs(model: str, th):
    """The vector field of the tube's model at one state and theta (floats): the reduced model's own rhs, or the
    full model's in the tube's coordinates (:func:`certify.tube.full.f_box` on a point box, theta ``th``)."""
    from hsim.model import closed_loop as cl

    if model == "reduced":
        return cl.MODELS["reduced"][0]
    from certify.tube import full as _full

    tv = np.asarray(th, dtype=np.float64)

    def rhs(_t, x, pp, out):
        ol, oh = np.empty(x.size), np.empty(x.size)
        _full.f_box(x, x, tv, tv, pp, ol, oh)
        out[:] = 0.5 * (ol + oh)
    return rhs


def split_scores(X, F, S, Sd, thc, box, d, L, *, base, controller, x_pd, upto: int, points: int = 200,
                 model: str = "reduced") -> dict:
    """Per parameter (name -> float): the largest float defect |delta|_M of the first-order family along the
    center (nodes 0..``upto``, about ``points`` of them) with only that parameter at either end of its side,
    the others at the box's center: delta = x_k' + S_k' dth - f(x_k + S_k dth, theta). The defect is the
    family's second-order error, which grows with the square of a side: halving the side with the largest
    score shrinks the tube most (docs/steps.md Sec. 3). Float, a split heuristic only. ``model``: the tube's
    model (``X`` ... in its coordinates, :func:`_point_rhs`)."""
    from hsim.model import closed_loop as cl

    names = _names()
    fx = np.empty(X.shape[1])
    ks = np.unique(np.linspace(0, max(0, int(upto)), int(points)).astype(int))
    out = {}
    for j, nm in enumerate(names):
        worst = 0.0
        lo, hi = box[nm]
        for end in ((lo, hi) if hi > lo else ()):
            th = np.array(thc, dtype=np.float64)
            th[j] = end
            pp = cl.pack(base.replace(**dict(zip(names, th))), controller, x_pd)
            dth = th - thc
            rhs = _point_rhs(model, th)
            for k in ks:
                v = _eng.family_defect(rhs, X[k], F[k], S[k], Sd[k], dth, pp, d, L, fx)
                worst = max(worst, v) if math.isfinite(v) else math.inf   # a family leaving the model: split it
        out[nm] = worst
    return out


def metric_scores(X, p, box, d, *, points: int = 10) -> dict:
    """Per parameter (name -> float [1/s]): how much halving its side lowers the best contraction rate a metric
    reaches on the candidate Jacobians (every corner of the box at ``points`` nodes of the center ``X``): the
    box's worst float measure minus the better half's, each from its own cutting-plane design
    (:func:`certify.tube.engine.design_metric_cut`, 2 rounds; 13 designs of ~3 s). The split heuristic of a box
    whose metric does not contract (its design rate >= 0): there the defect does not decide, the parameters that
    spoil the contraction do (on Table 4: m and beta, whose defect scores are the smallest; docs/steps.md
    Sec. 4). A metric kept fixed ranks them wrongly (it rewards the halves it was not designed for), so each half
    gets its own. Float, a split heuristic only."""
    d = np.asarray(d, dtype=np.float64)

    def rate(b):
        Jc, _, ext = _eng.corner_jacobians("reduced", X, p, b, int(points))
        _, _, worst, _ = _eng.design_metric_cut(np.ascontiguousarray(Jc), d, np.flatnonzero(ext), iters=4, rounds=2)
        return worst if math.isfinite(worst) else math.inf

    w0 = rate(box)
    out = {}
    for nm in _names():
        lo, hi = box[nm]
        if not hi > lo:
            out[nm] = 0.0
            continue
        mid = 0.5 * (lo + hi)
        out[nm] = w0 - min(rate(dict(box, **{nm: (lo, mid)})), rate(dict(box, **{nm: (mid, hi)})))
    return out


def _cells_of_box(box: dict, counts) -> list:
    """The cells of the grid ``counts`` of ``box`` as boxes (name -> (lo, hi)), in :func:`certify.tube.engine.cell_grid`'s order."""
    names = _names()
    lo, hi = _eng.cell_grid(counts, np.array([box[nm][0] for nm in names]), np.array([box[nm][1] for nm in names]))
    return [{nm: (lo[c, j], hi[c, j]) for j, nm in enumerate(names)} for c in range(lo.shape[0])]


def cell_centers(box: dict, x_pd: float, t, counts, *, base, controller, model: str = "reduced") -> tuple:
    """The centers of a piecewise family (:attr:`StepOptions.cells`): per cell of the grid ``counts`` of ``box``
    (:func:`certify.tube.engine.cell_grid`), the trajectory at the cell's midpoint and its sensitivities in the tube's
    coordinates of ``model`` (:func:`certify.tube.engine.center`). Returns X, F (C, K+1, n), S, Sd (C, K+1, n, 6),
    thc (C, 6)."""
    out = [_eng.center(model, base, controller, x_pd, t, cb) for cb in _cells_of_box(box, counts)]
    return tuple(np.array([o[i] for o in out]) for i in range(5))


def tube_family(box: dict, x_pd: float, t, opts: StepOptions, center: tuple, *, base, controller,
                model: str = "reduced") -> tuple:
    """The family a box's tube runs on: the box's own center (``center`` = X, F, S, Sd, thc of
    :func:`certify.tube.engine.propose`), or with cells one center per cell (:func:`cell_centers`). Returns
    (X, F, S, Sd, thc, counts, cells, part): ``counts`` the box's cell grid, ``cells`` the ``cells`` argument of
    :func:`certify.tube.engine.run_kernel` (None for one cell), ``part(A, s)`` the nodes ``s`` of every cell of A."""
    counts = opts.cells_of(box)
    if math.prod(counts) == 1:
        return (*center, counts, None, lambda A, s: A[s])
    fam = cell_centers(box, x_pd, t, counts, base=base, controller=controller, model=model)
    return (*fam, counts, counts, lambda A, s: A[:, s])


def node_enclosure(X, S, thc, k: int, box: dict, counts, node) -> tuple:
    """Outward box of x(t_k, theta) for every theta in ``box`` at node k: ``node(x_k, S_k, thc, box)`` (the node box of
    the family plus its ball, e.g. :func:`certify.tube.engine.node_box`), or with cells (``X`` (C, K+1, n),
    ``counts`` the grid) the union of every cell's over its own part of the box."""
    if math.prod(counts) == 1:
        return node(X[k], S[k], thc, box)
    nl, nh = None, None
    for c, cb in enumerate(_cells_of_box(box, counts)):
        a, b = node(X[c, k], S[c, k], thc[c], cb)
        nl, nh = (a, b) if nl is None else (np.minimum(nl, a), np.maximum(nh, b))
    return nl, nh


def certify_box(box: dict, x_pd: float, *, base, controller, opts: StepOptions = StepOptions(), hint=None) -> dict:
    """Try to certify the step ``x_pd`` [m] from rest for every constant theta in ``box`` (name -> (lo, hi), SI).

    Returns a record: ``status`` ("certified" or "failed"), ``reason``, ``T`` [s], ``ratio`` (max V / c at
    T), and the data of the proof (``t``, ``X``, ``F``, ``S``, ``thc``, ``L`` metric factor, ``d``,
    ``P`` terminal, ``lo``/``hi`` the tube), ``seconds``; for a failure also ``fail_state``/``fail_time``.
    Once a metric exists (certified or not) the record also has ``L``, ``d``, ``metric_rate`` (the metric's
    worst float measure over the candidate Jacobians of the box that designed it [1/s]) and ``metric_inherited``. ``hint = (L, d, rate)``: a metric
    to inherit, e.g. the parent box's (:func:`certify.tube.engine.propose`; the partition passes it on).
    """
    from hsim.model import closed_loop as cl

    if opts.engine == "zonotope":
        from certify.steps.zono import certify_box_zonotope
        return certify_box_zonotope(box, x_pd, base=base, controller=controller, opts=opts)
    t_start = time.perf_counter()
    names = _names()
    box = {nm: (float(box[nm][0]), float(box[nm][1])) for nm in names}
    rec = {"status": "failed", "reason": "", "x_pd": float(x_pd), "theta": box, "T": math.nan, "ratio": math.nan}
    f, P, c, term = _term.terminal_set(box, x_pd, opts, base=base, controller=controller)
    if f is None:
        rec["reason"] = term
        rec["seconds"] = time.perf_counter() - t_start
        return rec
    rec["pl_frac"] = f
    K = max(1, int(round(opts.t_max * opts.rate)))
    t = np.linspace(0.0, float(opts.t_max), K + 1)
    info = {}
    X, F, S, Sd, thc, p, d, M = _eng.propose("reduced", base, controller, x_pd, t, box, jac_points=opts.jac_points,
                                             iters=5, metric=opts.metric, hint=hint, info=info)
    if M is None:
        rec["reason"] = "no contraction metric found along the center (float LMI)"
        rec["seconds"] = time.perf_counter() - t_start
        return rec
    L = info["L"] if info["inherited"] else _eng.metric_factor(M)
    rec.update(L=L, d=d, metric_rate=float(info["rate"]), metric_inherited=bool(info["inherited"]))
    corners = _eng.select_corners("reduced", X, thc, box, p, d, L)
    # the tube's family: the box's center, or one center per cell (the box's center still proposes the metric)
    Xf, Ff, Sf, Sdf, thf, counts, cells, part = tube_family(box, x_pd, t, opts, (X, F, S, Sd, thc), base=base,
                                                            controller=controller)
    chunk = max(1, int(round(opts.check_every * opts.rate)))
    los, his, rs = [], [], [0.0]
    r = 0.0
    k0 = 0
    Tk = None
    ratio = math.nan
    while k0 < K:
        k1 = min(K, k0 + chunk)
        sl = slice(k0, k1 + 1)
        st, at, lo, hi, rr, lam, eps, sd = _eng.run_kernel("reduced", t[sl], part(Xf, sl), part(Ff, sl), part(Sf, sl),
                                                             part(Sdf, sl), thf, box, p, d, L, r_init=r,
                                                             corner_params=corners, pieces=opts.pieces(box),
                                                             cells=cells)
        if st != 0:
            from certify.tube.kernel import FAIL
            kk = k0 + at
            rad = float(rr[at])                     # the radius entering the failing segment (finite)
            half = rad * sd * d                     # the ball's half-width per state [SI]
            i = int(np.argmax(rad * sd))            # the widest state relative to its scale
            name = cl.state_names("reduced", controller.order)[i]
            if rec["metric_rate"] >= 0.0:   # the metric does not contract even at the candidates: split for it
                rec.update(split_scores=metric_scores(X, p, box, d), split_basis="metric")
            else:
                rec["split_scores"] = split_scores(X, F, S, Sd, thc, box, d, L, base=base, controller=controller,
                                                   x_pd=x_pd, upto=kk)
            rec.update(reason=f"tube: {FAIL[st]} at t = {t[kk]:.4g} s (radius {rad:.3g} in the metric; widest "
                              f"relative to its scale: {name} +- {half[i]:.3g} {cl.STATE_UNITS.get(name, 'SI')})",
                       fail_time=float(t[kk]), fail_radius=rad, fail_state=name, fail_half_width=float(half[i]))
            rec["seconds"] = time.perf_counter() - t_start
            return rec
        los.append(lo)
        his.append(hi)
        rs.extend(rr[1:].tolist())
        r = float(rr[-1])
        k0 = k1
        nlo, nhi = node_enclosure(Xf, Sf, thf, k1, box, counts, lambda x, S_, c_, b: _eng.node_box(x, S_, c_, b, r, sd, d))
        # before the last chunk a clear miss is decided from one vertex (the same answer, exactly)
        ok, ratio = _term.inclusion(P, c, nlo, nhi, x_pd, box, base.A, quick=k1 < K)
        if ok:
            Tk = k1
            break
    if Tk is None:
        rec.update(reason=f"the tube did not enter the terminal set by t_max = {opts.t_max} s (max V / c = {ratio:.3g})",
                   ratio=ratio, split_scores=split_scores(X, F, S, Sd, thc, box, d, L, base=base,
                                                          controller=controller, x_pd=x_pd, upto=K))
        rec["seconds"] = time.perf_counter() - t_start
        return rec
    keep = slice(0, Tk + 1)
    rec.update(status="certified", reason="", T=float(t[Tk]), ratio=ratio, t=t[:Tk + 1], X=part(Xf, keep),
               F=part(Ff, keep), S=part(Sf, keep), Sd=part(Sdf, keep), thc=thf, L=L, d=d, P=P, c=floor_float(c), lo=np.concatenate(los), hi=np.concatenate(his),
               r=np.array(rs), seconds=time.perf_counter() - t_start, terminal_decay=float(term.decay_rate),
               corners=list(corners))
    return rec


def center_reason(rec: dict, n: int, y0, cells: int = 1) -> str:
    """Why a stored center is not one the tube may start from ("" if it is): ``t`` (K+1,) from 0 increasing,
    ``X``, ``F`` (K+1, n), ``S``, ``Sd`` (K+1, n, 6), ``thc`` (6,) (with ``cells`` C > 1: one of each per cell,
    (C, K+1, n), (C, K+1, n, 6), (C, 6)), ``X[0]`` the exact rest state ``y0`` (tube coordinates) and
    ``S[0] = 0`` (the rest state does not depend on theta), for every cell."""
    t, X, F, S, Sd = rec["t"], rec["X"], rec["F"], rec["S"], rec["Sd"]
    lead = (cells,) if cells > 1 else ()
    if (X.shape != lead + (t.size, n) or F.shape != X.shape or S.shape != lead + (t.size, n, len(_names()))
            or Sd.shape != S.shape or np.shape(rec["thc"]) != lead + (len(_names()),)):
        return (f"the stored center, its derivative and sensitivities have inconsistent shapes (X {X.shape}, S "
                f"{S.shape}, thc {np.shape(rec['thc'])} for {cells} cell(s) of {t.size} nodes)")
    if not (t.ndim == 1 and t.size >= 2 and t[0] == 0.0 and np.all(np.diff(t) > 0)):
        return "tube times must start at 0 and increase"
    X0, S0 = (X[:, 0], S[:, 0]) if cells > 1 else (X[None, 0], S[0])
    if not (all(np.array_equal(x0, y0) for x0 in X0) and np.all(S0 == 0.0)):
        return "the center must start at the rest state (tube coordinates) with zero sensitivity"
    return ""


def check_record(rec: dict, *, base, controller, opts: StepOptions) -> str:
    """Decide a stored certified record again (""/reason): the terminal P exactly on the rebuilt model,
    the tube re-run by the rigorous loop on the stored center and metric (the stored tube must contain
    it), and the exact terminal inclusion at the stored end time."""
    from hsim.model import closed_loop as cl

    if opts.engine == "zonotope":
        from certify.steps.zono import check_zonotope_record
        return check_zonotope_record(rec, base=base, controller=controller, opts=opts)
    names = _names()
    box = {nm: (float(rec["theta"][nm][0]), float(rec["theta"][nm][1])) for nm in names}
    x_pd = float(rec["x_pd"])
    t, X, F, S, Sd = rec["t"], rec["X"], rec["F"], rec["S"], rec["Sd"]
    counts = opts.cells_of(box)
    C = math.prod(counts)
    why = center_reason(rec, 5 + controller.order, cl.initial_state("reduced", base, controller.order), C)
    if why:
        return why
    why, c = _term.check_record_terminal(rec, box, base=base, controller=controller, opts=opts)
    if why:
        return why
    if not math.isnan(rec.get("decay", math.nan)):     # the reduced model's terminal set has no decay rate
        return f"decay of a reduced-model record must be NaN (what the engine writes), got {rec['decay']!r}"
    L = np.asarray(rec["L"], dtype=np.float64)
    if not np.array_equal(L, np.tril(L)):
        return "the metric factor L must be lower triangular"
    thc = np.asarray(rec["thc"], dtype=np.float64)
    # the model's constants at the box's midpoint (as certify_box packs them; the kernel takes theta from the box)
    mid = [0.5 * (box[nm][0] + box[nm][1]) for nm in names]
    p = cl.pack(base.replace(**dict(zip(names, thc if C == 1 else mid))), controller, x_pd)
    corners = tuple(int(j) for j in rec.get("corners", _eng.MODELS["reduced"].affine))
    st, at, lo, hi, rr, lam, eps, sd = _eng.run_kernel("reduced", t, X, F, S, Sd, thc, box, p, np.asarray(rec["d"]), L,
                                                         corner_params=corners, pieces=opts.pieces(box),
                                                         cells=counts if C > 1 else None)
    if st != 0:
        from certify.tube.kernel import FAIL
        return f"the tube does not re-verify: {FAIL[st]} on segment {at}"
    if lo.shape != rec["lo"].shape or not (np.all(rec["lo"] <= lo) and np.all(rec["hi"] >= hi)):
        return "the stored tube does not contain the re-verified one (edited or truncated tube)"
    r_end, d_ = float(rr[-1]), np.asarray(rec["d"])
    nlo, nhi = node_enclosure(X, S, thc, t.size - 1, box, counts, lambda x, S_, c_, b: _eng.node_box(x, S_, c_, b, r_end, sd, d_))
    ok, ratio = _term.inclusion(rec["P"], c, nlo, nhi, x_pd, box, base.A)
    if not ok:
        return f"the tube's end is not inside the terminal set (max V / c = {ratio:.6g})"
    return ""
