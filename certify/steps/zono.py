"""A Fig. 2 step proven with the zonotope engine (:mod:`certify.tube.zonotope`) into the same terminal set.

:func:`certify_box_zonotope` is the zonotope counterpart of :func:`certify.steps.solve.certify_box` (reduced
model, Eq. 11): the terminal set is the same (:mod:`certify.steps.terminal`: an exactly verified common P on
the region around the target over the box, its exact level ``c``), the tube is the zonotope engine's from
the rest state, and every ``check_every`` seconds the zonotope's **error hull** is tested: the interval hull
of ``e = x - x_eq(theta)``, ``x_eq = [x_pd, 0, k x_pd / A, 0, ...]``, formed from the zonotope *with* its
``k`` row, so the correlation between ``P_L`` and ``k`` that the tube carries is kept (the contraction
engine's box test subtracts the whole range of ``k x_pd / A`` instead). The inclusion is decided exactly
(:func:`certify.steps.terminal.error_box_inclusion`); the hull is formed in midpoint-radius arithmetic with
the pads of :func:`certify.tube.zonotope.ub`.

What a ``certified`` record proves: for every constant theta in the box, the reduced-model trajectory from
rest stays in the model's domain on ``[0, T]`` (inside the stored boxes ``lo[k] <= x(t) <= hi[k]`` for
``t`` in ``[t[k], t[k+1]]``), and at ``T`` its error lies in ``{e^T P e <= c}``, which it then never leaves
and in which it converges to ``x_eq(theta)`` (docs/roa.md Sec. 1). ``certify steps --engine zonotope`` stores
these records in the steps file (:mod:`certify.steps.file`); :func:`check_zonotope_record` decides one again on
load.
"""
from __future__ import annotations

import math
import time

import numpy as np

from certify.exact.dyadic import floor_float
import certify.steps.terminal as _term
from certify.tube.zonotope import U, Zonotope, reach_zonotope, ub

__all__ = ["certify_box_zonotope", "check_zonotope_record", "error_hull"]

#: Row of k in the parameter block (certify.tube.reduced.THETA); the state rows x_eq moves in are the terminal
#: set's own (x_p, P_L: certify.steps.terminal).
_K = 5
_XP, _PL = _term._E_XP, _term._E_PL


def error_hull(Z: Zonotope, n: int, x_pd: float, A: float) -> tuple[np.ndarray, np.ndarray]:
    """Outward hull of ``e = x - x_eq(theta)`` over the zonotope ``Z`` (rows: the n reduced states, then theta)."""
    c = Z.c[:n].copy()
    G = Z.G[:n].copy()
    extra = np.zeros(n)
    c0 = c[_XP] - x_pd
    extra[_XP] = U * abs(c0)
    c[_XP] = c0
    km = x_pd / A
    kr = float(ub(U * abs(km)))
    ck, Gk = Z.c[n + _K], Z.G[n + _K]
    c2 = c[_PL] - km * ck
    G2 = G[_PL] - km * Gk
    extra[_PL] = (kr * (abs(ck) + np.abs(Gk).sum()) + 2.0 * U * (abs(c[_PL]) + abs(km * ck) + abs(c2))
                  + 2.0 * U * (np.abs(G[_PL]) + np.abs(km * Gk) + np.abs(G2)).sum())
    c[_PL] = c2
    G[_PL] = G2
    r = ub(np.abs(G).sum(axis=1) + ub(extra))
    return np.nextafter(c - r, -np.inf), np.nextafter(c + r, np.inf)


#: Outward pad of a stored tube box, relative to its width and to its bounds: the re-run on load (another
#: machine's BLAS may round the zonotope products differently, by a few ulps) must lie inside the stored boxes.
_PAD_WIDTH, _PAD_VALUE = 2.0 ** -30, 2.0 ** -40


def _pad(lo, hi):
    w = hi - lo
    return (np.nextafter(lo - _PAD_WIDTH * w - _PAD_VALUE * np.abs(lo), -np.inf),
            np.nextafter(hi + _PAD_WIDTH * w + _PAD_VALUE * np.abs(hi), np.inf))


def _tube(box: dict, x_pd: float, base, controller, opts, stop, stop_every: int, attribute_every: int = 0):
    """The zonotope tube of the reduced loop from rest over the box (name -> (lo, hi)), steps of 1 / rate s."""
    from certify.tube.engine import MODELS
    from hsim.model import closed_loop as cl

    names = MODELS["reduced"].theta
    lo = np.array([box[nm][0] for nm in names])
    hi = np.array([box[nm][1] for nm in names])
    pc = base.replace(**{nm: 0.5 * (box[nm][0] + box[nm][1]) for nm in names})
    p = cl.pack(pc, controller, x_pd)
    x0 = cl.initial_state("reduced", pc, controller.order)
    return reach_zonotope(MODELS["reduced"], p, x0, lo, hi, opts.t_max, 1.0 / opts.rate, max_gens=opts.max_gens,
                          stop=stop, stop_every=stop_every, attribute_every=attribute_every), names


def _family(tube, box, names):
    """The stored family of a record: the zonotope's centres X (K+1, n) and its parameter columns per unit of
    theta S (K+1, n, 6); F and Sd are zero (the contraction engine's derivatives, unused here)."""
    half = np.array([0.5 * (box[nm][1] - box[nm][0]) for nm in names])
    S = np.divide(tube.param_gens, half[None, None, :], out=np.zeros_like(tube.param_gens), where=half > 0.0)
    return tube.centers, S


#: Steps between two remainder attributions (the partition's split score, ZonotopeTube.attribution).
_ATTRIBUTE_EVERY = 25


def certify_box_zonotope(box: dict, x_pd: float, *, base, controller, opts) -> dict:
    """Try to certify the step ``x_pd`` [m] from rest for every constant theta in ``box`` (name -> (lo, hi), SI)
    with the zonotope engine; ``opts`` a :class:`certify.steps.solve.StepOptions` (``engine="zonotope"``: steps
    of ``1 / rate`` s, ``max_gens``, ``t_max``, ``check_every``, the terminal region).

    Returns the record :func:`certify.steps.solve.certify_box` returns (the fields the file stores; ``X``/``S``
    the zonotope's centres and parameter columns, ``L`` = I, ``d`` = 1, ``F``/``Sd`` zero), plus ``engine``,
    ``steps``, ``halvings``, ``parts`` (seconds: terminal, tube) and, when certified, ``final`` (the zonotope at
    ``T``) and ``c_exact``.
    """
    from hsim.model import closed_loop as cl

    t0 = time.perf_counter()
    from certify.tube.engine import MODELS
    names = MODELS["reduced"].theta
    box = {nm: (float(box[nm][0]), float(box[nm][1])) for nm in names}
    rec = {"status": "failed", "reason": "", "x_pd": float(x_pd), "theta": box, "T": math.nan, "ratio": math.nan,
           "engine": "zonotope"}
    region = _term.terminal_region(x_pd, opts.half_width, opts.pl_frac)
    term = _term.terminal_certificate(box, region, base=base, controller=controller)
    if term.status != "certified":
        rec.update(reason=f"terminal set: no exactly verified common P on the region around the target ({term.status})",
                   seconds=time.perf_counter() - t0)
        return rec
    P = np.array(term.P, dtype=np.float64)
    c = _term.terminal_level(P, region, box, base.A, x_pd)
    if c <= 0:
        rec.update(reason="terminal set: the equilibrium leaves the terminal region", seconds=time.perf_counter() - t0)
        return rec
    t1 = time.perf_counter()
    n = 5 + controller.order
    last = {"ratio": math.nan}

    def stop(k, t, Z):
        elo, ehi = error_hull(Z, n, x_pd, base.A)
        ok, ratio = _term.error_box_inclusion(P, c, elo, ehi, quick=True)
        last["ratio"] = ratio
        return ok

    tube, _ = _tube(box, x_pd, base, controller, opts, stop, max(1, int(round(opts.check_every * opts.rate))),
                    _ATTRIBUTE_EVERY)
    t2 = time.perf_counter()
    rec.update(steps=len(tube.t) - 1, halvings=tube.halvings, ratio=last["ratio"], seconds=t2 - t0,
               parts={"terminal": t1 - t0, "tube": t2 - t1})
    if tube.status == "stopped":
        X, S = _family(tube, box, names)
        lo, hi = _pad(tube.lo, tube.hi)
        rec.update(status="certified", T=float(tube.t[-1]), t=tube.t, lo=lo, hi=hi, P=P, c_exact=c, c=floor_float(c),
                   final=tube.final, X=X, S=S, F=np.zeros_like(X), Sd=np.zeros_like(S),
                   thc=np.array([0.5 * (box[nm][0] + box[nm][1]) for nm in names]), L=np.eye(n), d=np.ones(n),
                   corners=[], terminal_decay=float(term.decay_rate))
        return rec
    # which side to halve: the remainder each parameter's range caused along the tube (a heuristic)
    rec["split_scores"] = {nm: float(v) for nm, v in zip(names, tube.attribution)}
    rec["split_basis"] = "zonotope"
    if tube.status == "ok":
        rec["reason"] = f"the tube did not enter the terminal set by t_max = {opts.t_max} s (max V / c = {last['ratio']:.3g})"
        return rec
    what = {"domain": "leaves the model's domain", "picard": "no a-priori box at the smallest step",
            "nonfinite": "a non-finite bound"}[tube.status]
    wide = ""
    if len(tube.lo):
        st = cl.state_names("reduced", controller.order)
        half = 0.5 * (tube.hi[-1] - tube.lo[-1])
        i = int(np.argmax(half / np.maximum(np.abs(tube.hi[-1]) + np.abs(tube.lo[-1]), 1e-300)))
        wide = (f"; last box: x_p +- {half[0]:.3g} m, P_L +- {half[2]:.3g} Pa, x_v +- {half[3]:.3g} m")
        rec["fail_state"] = st[i]
    rec.update(reason=f"tube: {what} at t = {tube.failed_at:.4g} s{wide}", fail_time=float(tube.failed_at))
    return rec


def check_zonotope_record(rec: dict, *, base, controller, opts) -> str:
    """Decide a stored zonotope record again ("" or the reason): the terminal P exactly
    (:func:`certify.steps.terminal.check_record_terminal`), the tube re-run by the engine from the recipe to the stored
    step count (the same step times; the stored boxes must contain the re-run's, and the stored centres and
    parameter columns must be the re-run's), and the exact terminal inclusion of the re-run's error hull."""
    from certify.tube.engine import MODELS

    names = MODELS["reduced"].theta
    box = {nm: (float(rec["theta"][nm][0]), float(rec["theta"][nm][1])) for nm in names}
    x_pd = float(rec["x_pd"])
    why, c = _term.check_record_terminal(rec, box, base=base, controller=controller, opts=opts)
    if why:
        return why
    t = np.asarray(rec["t"], dtype=np.float64)
    K = t.size - 1
    n = 5 + controller.order
    if K < 1 or rec["lo"].shape != (K, n) or rec["hi"].shape != (K, n):
        return f"the stored tube must have {K} boxes of {n} states, got {rec['lo'].shape} / {rec['hi'].shape}"
    # the fields this engine does not use must hold what it writes (a NaN or an edit there never passes)
    mid = np.array([0.5 * (box[nm][0] + box[nm][1]) for nm in names])
    unused = {"node_F": np.all(rec["F"] == 0.0), "node_Sd": np.all(rec["Sd"] == 0.0),
              "rec_L": np.array_equal(rec["L"], np.eye(n)), "rec_d": np.array_equal(rec["d"], np.ones(n)),
              "rec_thc": np.array_equal(rec["thc"], mid)}
    bad = [k for k, ok in unused.items() if not ok]
    if bad:
        return f"{', '.join(bad)} of a zonotope record must be what the engine writes (zero, I, 1, the box's midpoint)"
    tube, _ = _tube(box, x_pd, base, controller, opts, lambda k, tt, Z: k == K, 1)
    if tube.status != "stopped":
        return f"the tube does not re-verify: it stops ({tube.status}) at t = {tube.failed_at:.6g} s, before the stored end"
    if not np.array_equal(tube.t, t):
        return "the stored step times are not the engine's (edited or truncated tube)"
    if not (np.all(rec["lo"] <= tube.lo) and np.all(rec["hi"] >= tube.hi)):
        return "the stored tube does not contain the re-verified one (edited or truncated tube)"
    X, S = _family(tube, box, names)
    # informative data (no claim rests on them), compared to 1e-9 of each state's largest value: another machine's
    # BLAS may round the re-run differently by a few ulps
    tol_x = 1e-9 * np.max(np.abs(X), axis=0) + 1e-300
    tol_s = 1e-9 * np.max(np.abs(S), axis=(0, 2))[None, :, None] + 1e-300
    if not (rec["X"].shape == X.shape and rec["S"].shape == S.shape and np.all(np.abs(rec["X"] - X) <= tol_x)
            and np.all(np.abs(rec["S"] - S) <= tol_s)):
        return "the stored centres or parameter columns are not the engine's"
    elo, ehi = error_hull(tube.final, n, x_pd, base.A)
    ok, ratio = _term.error_box_inclusion(rec["P"], c, elo, ehi)
    if not ok:
        return f"the tube's end is not inside the terminal set (max V / c = {ratio:.6g})"
    return ""
