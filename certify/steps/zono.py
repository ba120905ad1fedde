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
from fractions import Fraction

import numpy as np

from certify.exact.dyadic import floor_float
import certify.steps.terminal as _term
import certify.steps.terminal_pdlf as _tpd
from certify.tube.zonotope import U, Zonotope, mr_mul, reach_zonotope, ub

__all__ = ["certify_box_zonotope", "check_zonotope_record", "error_hull", "error_zonotope", "terminal_inclusion",
           "pdlf_inclusion",
           "full_inclusion"]

#: Row of k in the parameter block (certify.tube.reduced.THETA); the state rows x_eq moves in are the terminal
#: set's own (x_p, P_L: certify.steps.terminal).
_K = 5
_XP, _PL = _term._E_XP, _term._E_PL


def error_zonotope(Z: Zonotope, n: int, x_pd: float, A: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(c, G, r)``: every ``e = x - x_eq(theta)`` over the zonotope ``Z`` (rows: the n reduced states, then
    theta) lies in ``{c + G s : |s|_inf <= 1} + [-r, r]`` (``r`` bounds the roundings of forming c and G)."""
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
    return c, G, ub(extra)


def error_hull(Z: Zonotope, n: int, x_pd: float, A: float) -> tuple[np.ndarray, np.ndarray]:
    """Outward hull of ``e = x - x_eq(theta)`` over the zonotope ``Z`` (:func:`error_zonotope`)."""
    c, G, extra = error_zonotope(Z, n, x_pd, A)
    r = ub(np.abs(G).sum(axis=1) + extra)
    return np.nextafter(c - r, -np.inf), np.nextafter(c + r, np.inf)


def error_parallelotope(Z: Zonotope, n: int, x_pd: float, A: float, T) -> tuple[np.ndarray, np.ndarray]:
    """Outward box ``[ylo, yhi]`` of ``T e`` over the error zonotope (:func:`error_zonotope`), ``T`` a float matrix:
    ``e`` then lies in the parallelotope ``{e : T e in [ylo, yhi]}`` (midpoint-radius products, :func:`mr_mul`)."""
    c, G, extra = error_zonotope(Z, n, x_pd, A)
    T = np.asarray(T, dtype=np.float64)
    ym, yr = mr_mul(T, 0.0, c, 0.0)
    Hm, Hr = mr_mul(T, 0.0, G, 0.0)
    r = ub(np.abs(Hm).sum(axis=1) + Hr.sum(axis=1) + np.abs(T) @ extra + yr)
    return np.nextafter(ym - r, -np.inf), np.nextafter(ym + r, np.inf)


def principal_axes(G, W=None) -> np.ndarray:
    """A float matrix ``T`` whose rows are the principal axes of the generator matrix ``G`` (n x m) in the
    coordinates ``W e`` (default: those where every row of the hull has radius 1), rows normalized again to
    radius 1: ``T = U^T diag(1 / r) W``, ``U`` the left singular vectors of ``diag(1 / r) W G``. The box of ``T e``
    over the zonotope is then a tight parallelotope around a thin set."""
    G = np.asarray(G, dtype=np.float64)
    if W is None:
        r0 = np.abs(G).sum(axis=1)
        W = np.diag(1.0 / np.where(r0 > 0.0, r0, 1.0))
    M = W @ G
    r = np.abs(M).sum(axis=1)
    r = np.where(r > 0.0, r, 1.0)
    U = np.linalg.svd(M / r[:, None], full_matrices=False)[0]
    if U.shape[1] < G.shape[0]:                   # fewer generators than rows: complete the basis
        U = np.linalg.qr(np.hstack([U, np.eye(G.shape[0])]))[0][:, :G.shape[0]]
    return U.T @ (W / r[:, None])


def _parallelotopes(P, Z: Zonotope, n: int, x_pd: float, A: float) -> list:
    """The transforms T of the parallelotope tests: the error's principal axes in its own unit-radius coordinates
    and in the ellipsoid's (``L^T e``), and the ellipsoid's axes (``L^T``; ``L`` the float Cholesky factor of P)."""
    G = error_zonotope(Z, n, x_pd, A)[1]
    finite = bool(np.all(np.isfinite(G)))
    Ts = [principal_axes(G)] if finite else []
    try:
        L = np.linalg.cholesky(np.asarray(P, dtype=np.float64))
    except np.linalg.LinAlgError:
        return Ts
    if np.all(np.isfinite(L)):
        if finite:
            Ts.append(principal_axes(G, L.T))
        Ts.append(np.triu(L.T))
    return Ts


def terminal_inclusion(P, c, Z: Zonotope, n: int, x_pd: float, A: float, *, quick: bool = False) -> tuple[bool, float]:
    """Does every ``e = x - x_eq(theta)`` over the zonotope ``Z`` lie in ``{e^T P e <= c}``? Decided exactly by
    any of three enclosures of the error: the parallelotopes on the error's principal axes
    (:func:`principal_axes`) and on the ellipsoid's (``T = L^T``, ``L`` the float Cholesky factor of P), each by
    :func:`certify.steps.terminal.parallelotope_inclusion`, or the error's box
    (:func:`certify.steps.terminal.error_box_inclusion`). Returns (decided, the smallest float ratio)."""
    import itertools

    Pa = _term.exact_pair(P)[0]       # P floats or exact rows (a corner of a P(phi)); the floats order the tests
    bits = np.array(list(itertools.product((0, 1), repeat=n)), dtype=bool)

    def fratio(E):
        v = np.einsum("ki,ij,kj->k", E, Pa, E)
        return float(np.max(v) / float(c)) if float(c) > 0.0 and np.all(np.isfinite(v)) else math.inf

    tests = []       # (float ratio, exact decision): decided in the order of the float ratio
    for T in _parallelotopes(Pa, Z, n, x_pd, A):
        ylo, yhi = error_parallelotope(Z, n, x_pd, A, T)
        try:
            r = fratio(np.linalg.solve(T, np.where(bits, yhi, ylo).T).T)
        except np.linalg.LinAlgError:
            r = math.inf
        tests.append((r, lambda T=T, ylo=ylo, yhi=yhi: _term.parallelotope_inclusion(P, c, T, ylo, yhi)))
    elo, ehi = error_hull(Z, n, x_pd, A)
    tests.append((fratio(np.where(bits, ehi, elo)), lambda: _term.error_box_inclusion(P, c, elo, ehi)))
    tests.sort(key=lambda x: x[0])
    for r, decide in tests:
        if quick and not r <= 1.0 + 1e-6:
            break
        ok, ratio = decide()
        if ok:
            return True, ratio
    return False, tests[0][0]


def full_inclusion(term, Z: Zonotope, n: int, x_pd: float, A: float, p, *, quick: bool = False) -> tuple[bool, float]:
    """Does every full-model state over the zonotope ``Z`` (rows: the ``n`` states of the tube's coordinates of
    :mod:`certify.tube.full`, ``psi`` last, then theta) lie in the full terminal set ``term``
    (:class:`certify.steps.terminal.FullTerminal`, docs/steps.md Sec. 6, 9.1)? The error part (the first ``n - 1``
    rows, the reduced model's states, with the theta rows) by :func:`terminal_inclusion` on ``{e^T P e <= c_f}``;
    the banded coordinate on the zonotope's outward hull against ``[-sigma_T, sigma_T]`` in rationals: psi (its own
    row) for ``term.band == "psi"``, sigma = psi + rho(x_p) P_L (:func:`certify.tube.full.sigma_interval`) for
    "sigma". Returns (decided exactly, the float ratio ``max(V / c_f, |band| / sigma_T)``)."""
    from certify.tube import full as _full

    if not term.ok:
        return False, math.inf
    zl, zh = Z.hull()
    if term.band == "psi":
        s_lo, s_hi = float(zl[n - 1]), float(zh[n - 1])
    else:
        s_lo, s_hi = _full.sigma_interval(zl[:n], zh[:n], p)
    if not (math.isfinite(s_lo) and math.isfinite(s_hi)):
        return False, math.inf
    s_ok = -term.sigma_T <= Fraction(s_lo) and Fraction(s_hi) <= term.sigma_T
    s_ratio = max(-s_lo, s_hi) / float(term.sigma_T)
    if quick and not s_ok:
        return False, s_ratio
    rows = np.r_[0:n - 1, n:Z.c.size]
    ok, ratio = terminal_inclusion(term.P, term.c, Zonotope(Z.c[rows], Z.G[rows]), n - 1, x_pd, A, quick=quick)
    return bool(ok and s_ok), max(ratio, s_ratio)


def _inclusion(term, P, c, n: int, x_pd: float, A: float, p):
    """``inside(Z, quick) -> (decided, ratio)``: the exact terminal inclusion of a zonotope for the set a record
    uses, :func:`full_inclusion` for a full terminal set ``term`` (:class:`certify.steps.terminal.FullTerminal`),
    else :func:`terminal_inclusion` on ``{e^T P e <= c}`` (the reduced model)."""
    if isinstance(term, _term.FullTerminal):
        return lambda Z, quick: full_inclusion(term, Z, n, x_pd, A, p, quick=quick)
    if isinstance(term, _tpd.PdlfTerminal):
        return lambda Z, quick: pdlf_inclusion(term, Z, n, x_pd, A, quick=quick)
    return lambda Z, quick: terminal_inclusion(P, c, Z, n, x_pd, A, quick=quick)


def pdlf_inclusion(term, Z: Zonotope, n: int, x_pd: float, A: float, *, quick: bool = False) -> tuple[bool, float]:
    """Does every ``e = x - x_eq(theta)`` over the zonotope ``Z`` lie in ``{e^T P(phi(theta)) e <= c}`` for the
    theta it belongs to (``term`` a :class:`certify.steps.terminal_pdlf.PdlfTerminal`)? Sufficient, decided exactly: the
    error set is enclosed without its theta (:func:`terminal_inclusion`'s enclosures) and tested against P at every
    corner of the phi enclosure (P(phi(theta)) is a convex combination of the corner matrices, so ``e^T P e`` is at
    most the largest corner's). The corners are decided in turn and the first that fails ends the test. Returns
    (decided exactly, the largest ratio found)."""
    if term.c <= 0:
        return False, math.inf
    worst = 0.0
    for M in term.corners:
        ok, ratio = terminal_inclusion(M, term.c, Z, n, x_pd, A, quick=quick)
        worst = max(worst, ratio)
        if not ok:
            return False, worst
    return True, worst


def _vertices(Z: Zonotope, n: int, x_pd: float, A: float, P=None) -> np.ndarray:
    """The 2^n vertices (float) of the principal-axes parallelotope around the error of ``Z`` (in the metric of
    ``P`` when given: :func:`principal_axes`), the points a shaped terminal P is designed for (the exact test is
    :func:`terminal_inclusion`'s)."""
    import itertools

    G = error_zonotope(Z, n, x_pd, A)[1]
    T = principal_axes(G) if P is None else principal_axes(G, np.linalg.cholesky(P).T)
    ylo, yhi = error_parallelotope(Z, n, x_pd, A, T)
    bits = np.array(list(itertools.product((0, 1), repeat=n)), dtype=bool)
    return np.linalg.solve(T, np.where(bits, yhi, ylo).T).T


#: Outward pad of a stored tube box, relative to its width and to its bounds: the re-run on load (another
#: machine's BLAS may round the zonotope products differently, by a few ulps) must lie inside the stored boxes.
_PAD_WIDTH, _PAD_VALUE = 2.0 ** -30, 2.0 ** -40


def _pad(lo, hi):
    w = hi - lo
    return (np.nextafter(lo - _PAD_WIDTH * w - _PAD_VALUE * np.abs(lo), -np.inf),
            np.nextafter(hi + _PAD_WIDTH * w + _PAD_VALUE * np.abs(hi), np.inf))


def _loop_data(box: dict, x_pd: float, base, controller, model: str):
    """``(p, x0)``: the packed constants at the box's midpoint and the rest state in the tube's coordinates
    (the full model's: :mod:`certify.tube.full`, where ``P_L = psi = 0`` at rest for every theta)."""
    from certify.tube.engine import MODELS
    from hsim.model import closed_loop as cl

    names = MODELS[model].theta
    pc = base.replace(**{nm: 0.5 * (box[nm][0] + box[nm][1]) for nm in names})
    p = cl.pack(pc, controller, x_pd)
    x0 = np.zeros(6 + controller.order) if model == "full" else cl.initial_state("reduced", pc, controller.order)
    return p, x0


def _tube(box: dict, x_pd: float, base, controller, opts, stop, stop_every: int, attribute_every: int = 0, loop=None):
    """The zonotope tube of ``opts.model``'s loop from rest over the box (name -> (lo, hi)), steps of 1 / rate s;
    ``loop`` the box's ``(p, x0)`` of :func:`_loop_data` when the caller has them."""
    from certify.tube.engine import MODELS

    names = MODELS[opts.model].theta
    lo = np.array([box[nm][0] for nm in names])
    hi = np.array([box[nm][1] for nm in names])
    p, x0 = _loop_data(box, x_pd, base, controller, opts.model) if loop is None else loop
    return reach_zonotope(MODELS[opts.model], p, x0, lo, hi, opts.t_max, 1.0 / opts.rate, max_gens=opts.max_gens,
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
    of ``1 / rate`` s, ``max_gens``, ``t_max``, ``check_every``, the terminal region; ``model`` "reduced" into the
    common P's set, or "full" in the tube's coordinates of :mod:`certify.tube.full` into the full terminal set
    ``S_f``, :func:`full_inclusion`).

    Returns the record :func:`certify.steps.solve.certify_box` returns (the fields the file stores; ``X``/``S``
    the zonotope's centres and parameter columns, ``L`` = I, ``d`` = 1, ``F``/``Sd`` zero; for the full model
    ``lo``/``hi`` in the model's state order (P_1, P_2), ``tube_lo``/``tube_hi`` in the tube's and ``decay`` the
    terminal set's decay rate), plus ``engine``, ``steps``, ``halvings``, ``parts`` (seconds: terminal, tube) and,
    when certified, ``final`` (the zonotope at ``T``) and ``c_exact``.
    """
    from certify.tube.engine import MODELS, tube_state_names

    t0 = time.perf_counter()
    full = opts.model == "full"
    names = MODELS[opts.model].theta
    box = {nm: (float(box[nm][0]), float(box[nm][1])) for nm in names}
    rec = {"status": "failed", "reason": "", "x_pd": float(x_pd), "theta": box, "T": math.nan, "ratio": math.nan,
           "engine": "zonotope"}
    p, x0 = _loop_data(box, x_pd, base, controller, opts.model)
    n = x0.size
    if full:
        f, term, why = _term.full_terminal_set(box, x_pd, opts, base=base, controller=controller)
        P, c = (None, None) if f is None else (np.array(term.P, dtype=np.float64), term.c)
    elif opts.terminal == "pdlf":
        f, term, why = _tpd.pdlf_terminal_set(box, x_pd, opts, base=base, controller=controller)
        P, c = (None, None) if f is None else (term.P0, term.c)
    else:
        f, P, c, term = _term.terminal_set(box, x_pd, opts, base=base, controller=controller)
        why = term                       # the reason when no candidate has a set
    if f is None:
        rec.update(reason=why, seconds=time.perf_counter() - t0)
        return rec
    inside = _inclusion(term, P, c, n, x_pd, base.A, p)
    rec["pl_frac"] = f
    t1 = time.perf_counter()
    last = {"ratio": math.nan}
    checks = []      # (steps so far, ratio, zonotope) at every check: where a shaped terminal P may be tried

    def stop(k, t, Z):
        ok, ratio = inside(Z, True)
        last["ratio"] = ratio
        if opts.shaped:      # kept only for a shaped P (a zonotope per check, ~90 kB each)
            checks.append((k, ratio, Z))
        return ok

    tube, _ = _tube(box, x_pd, base, controller, opts, stop, max(1, int(round(opts.check_every * opts.rate))),
                    _ATTRIBUTE_EVERY, loop=(p, x0))
    t2 = time.perf_counter()
    rec.update(steps=len(tube.t) - 1, halvings=tube.halvings, ratio=last["ratio"], seconds=t2 - t0,
               parts={"terminal": t1 - t0, "tube": t2 - t1}, terminal=opts.terminal)
    K, final = len(tube.t) - 1, tube.final
    if tube.status != "stopped" and opts.shaped:
        shaped = _shaped(box, x_pd, f, opts, checks, base=base, controller=controller)
        rec["parts"]["shaped"] = time.perf_counter() - t2
        rec["shaped_tries"] = shaped["tries"]
        if shaped["P"] is not None:
            K, final, P, c = shaped["k"], shaped["Z"], shaped["P"], shaped["c"]
            if opts.terminal == "pdlf":             # the record stores the shaped P(phi)
                term, P = P, P.P0
            rec.update(ratio=shaped["ratio"], terminal="shaped" if opts.terminal == "common" else "pdlf-shaped",
                       terminal_decay=0.0)
    if tube.status == "stopped" or rec["terminal"] in ("shaped", "pdlf-shaped"):
        X, S = _family(tube, box, names)
        lo, hi = tube.lo[:K], tube.hi[:K]
        if full:
            from certify.tube.full import model_order_boxes

            rec.update(tube_lo=lo, tube_hi=hi, decay=float(term.alpha))
            lo, hi = model_order_boxes(lo, hi, p, box, base.Pr)
        lo, hi = _pad(lo, hi)
        rec.update(status="certified", T=float(tube.t[K]), t=tube.t[:K + 1], lo=lo, hi=hi, P=P, c_exact=c,
                   c=float(c) if full else floor_float(c), final=final, X=X[:K + 1], S=S[:K + 1],
                   F=np.zeros_like(X[:K + 1]), Sd=np.zeros_like(S[:K + 1]),
                   thc=np.array([0.5 * (box[nm][0] + box[nm][1]) for nm in names]),
                   L=np.eye(n), d=np.ones(n), corners=[], seconds=time.perf_counter() - t0)
        rec.setdefault("terminal_decay", float(term.alpha if full else term.decay_rate))
        if opts.terminal == "pdlf":
            rec.update(P0=term.P0, Pk=term.Pk, Mk=term.Mk)
        return rec
    # which side to halve: the remainder each parameter's range caused along the tube (a heuristic)
    rec["split_scores"] = {nm: float(v) for nm, v in zip(names, tube.attribution)}
    rec["split_basis"] = "zonotope"
    tried = [r for r in rec.get("shaped_tries", []) if math.isfinite(r["gamma"])]
    shaped_note = ""
    if tried:
        best = min(tried, key=lambda r: r["gamma"])
        shaped_note = (f"; shaped terminal P: best max V / c = {best['gamma']:.3g} at t = {float(tube.t[best['k']]):.3g} s"
                       f" ({len(rec['shaped_tries'])} tried)")
    if tube.status == "ok":
        what = "max(V / c_f, |psi| / psi_T)" if full else "max V / c"
        rec["reason"] = (f"the tube did not enter the {'full ' if full else ''}terminal set by t_max = {opts.t_max} s "
                         f"({what} = {last['ratio']:.3g}){shaped_note}")
        return rec
    what = {"domain": "leaves the model's domain", "picard": "no a-priori box at the smallest step",
            "nonfinite": "a non-finite bound"}[tube.status]
    wide = ""
    if len(tube.lo):
        st = tube_state_names(opts.model, controller.order)
        half = 0.5 * (tube.hi[-1] - tube.lo[-1])
        i = int(np.argmax(half / np.maximum(np.abs(tube.hi[-1]) + np.abs(tube.lo[-1]), 1e-300)))
        wide = (f"; last box: x_p +- {half[0]:.3g} m, P_L +- {half[2]:.3g} Pa, x_v +- {half[3]:.3g} m")
        rec["fail_state"] = st[i]
    rec.update(reason=f"tube: {what} at t = {tube.failed_at:.4g} s{wide}{shaped_note}", fail_time=float(tube.failed_at))
    return rec


#: Check times a shaped terminal P is tried at (:func:`_shaped`), at most this many + 3.
_SHAPED_TRIES = 3
#: A shaped P is tried only where the common P came within this max V / c of the tube's error (a budget, not a
#: proof: measured, the shaped P cut the ratio 2.5 -> 0.74 on Table 4's 1/2 box, a factor 3.4; the factor
#: 10 leaves room for about three times that).
_SHAPED_MAX_RATIO = 10.0


def _shaped(box, x_pd, f, opts, checks, *, base, controller) -> dict:
    """A terminal P shaped for the tube's error at one of its check times (:func:`certify.steps.terminal.
    shaped_terminal`, two rounds: the parallelotope on the error's principal axes, then on its axes in the first
    P's metric), decided exactly by :func:`terminal_inclusion`; with ``opts.terminal == "pdlf"`` a P(phi) shaped
    the same way (:func:`certify.steps.terminal_pdlf.shaped_pdlf_terminal`, decided by :func:`pdlf_inclusion`; ``P`` is
    then its :class:`certify.steps.terminal_pdlf.PdlfTerminal`). The check times: the one where the first set came
    closest, then earlier ones while the shaped P improves, then the one after. Returns ``{"P", "c", "k", "Z",
    "ratio", "tries"}`` (``P`` None if none holds)."""
    n = 5 + controller.order
    if opts.terminal == "pdlf":       # a P(phi) shaped the same way (its metric: the mean of its corner matrices)
        design = _tpd.shaped_pdlf_terminal
        metric = lambda T: np.mean([_term.exact_pair(M)[0] for M in T.corners], axis=0)  # noqa: E731
        include = lambda T, c, Z: pdlf_inclusion(T, Z, n, x_pd, base.A)  # noqa: E731
    else:
        design, metric = _term.shaped_terminal, lambda P: P
        include = lambda P, c, Z: terminal_inclusion(P, c, Z, n, x_pd, base.A)  # noqa: E731
    out = {"P": None, "c": None, "k": None, "Z": None, "ratio": math.nan, "tries": []}
    good = [i for i, (_, r, _) in enumerate(checks) if math.isfinite(r)]
    if not good or min(checks[i][1] for i in good) > _SHAPED_MAX_RATIO:
        return out
    done = {}

    def attempt(i):
        """gamma (max V / c over the parallelotope) of the P shaped at check i; certifies when <= 1 and exact."""
        if i in done:
            return done[i]
        k, _, Z = checks[i]
        P = None
        for _round in range(2):     # the principal axes in the metric of the first round's P
            sh = design(box, x_pd, f, opts.half_width, _vertices(Z, n, x_pd, base.A, P), base=base,
                        controller=controller)
            if sh["P"] is None:
                break
            P = metric(sh["P"])
            row = {"k": int(k), "gamma": sh["gamma"], "reason": sh["reason"], "included": False}
            out["tries"].append(row)
            if sh["gamma"] <= 1.0 + 1e-6:
                ok, ratio = include(sh["P"], sh["c"], Z)
                row["included"] = bool(ok)
                if ok:
                    out.update(P=sh["P"], c=sh["c"], k=int(k), Z=Z, ratio=ratio)
                    done[i] = -1.0
                    return done[i]
        if sh["P"] is None:
            out["tries"].append({"k": int(k), "gamma": math.inf, "reason": sh["reason"], "included": False})
        done[i] = min((r["gamma"] for r in out["tries"] if r["k"] == k), default=math.inf)
        return done[i]

    # from the check where the common P came closest, walk to the earlier checks while the shaped P gets better
    # (the error is smaller earlier, until the transient's width dominates), then one later
    i0 = min(good, key=lambda i: checks[i][1])
    best = attempt(i0)
    i = i0
    while best >= 0.0 and len(done) < _SHAPED_TRIES + 3 and i - 1 in good:
        g = attempt(i - 1)
        if g < 0.0 or g >= best:
            break
        best, i = g, i - 1
    if out["P"] is None and i0 + 1 in good:
        attempt(i0 + 1)
    return out


def check_zonotope_record(rec: dict, *, base, controller, opts) -> str:
    """Decide a stored zonotope record again ("" or the reason): the terminal set exactly (the reduced model's P
    by :func:`certify.steps.terminal.check_record_terminal`; the full model's ``S_f`` re-derived from the stored
    P, decay rate and level by :func:`certify.steps.terminal.full_terminal`), the tube re-run by the engine from
    the recipe to the stored step count (the same step times; the stored boxes, in the model's state order, must
    contain the re-run's converted the same way, and the stored centres and parameter columns must be the
    re-run's), and the exact terminal inclusion of the re-run's end."""
    from certify.tube.engine import MODELS

    full = opts.model == "full"
    names = MODELS[opts.model].theta
    box = {nm: (float(rec["theta"][nm][0]), float(rec["theta"][nm][1])) for nm in names}
    x_pd = float(rec["x_pd"])
    t = np.asarray(rec["t"], dtype=np.float64)
    p, x0 = _loop_data(box, x_pd, base, controller, opts.model)
    n = x0.size
    if full:
        why, term = _term.check_full_record_terminal(rec, box, base=base, controller=controller, opts=opts)
        c = None if term is None else term.c
    elif opts.terminal == "pdlf":
        why, term = _tpd.check_pdlf_record_terminal(rec, box, base=base, controller=controller, opts=opts)
        c = None if term is None else term.c
    else:
        why, c = _term.check_record_terminal(rec, box, base=base, controller=controller, opts=opts)
        term = None                      # the reduced model's set is the record's P at the exact level c
    if why:
        return why
    K = t.size - 1
    if K < 1 or rec["lo"].shape != (K, n) or rec["hi"].shape != (K, n):
        return f"the stored tube must have {K} boxes of {n} states, got {rec['lo'].shape} / {rec['hi'].shape}"
    # the fields this engine does not use must hold what it writes (a NaN or an edit there never passes)
    mid = np.array([0.5 * (box[nm][0] + box[nm][1]) for nm in names])
    unused = {"node_F": np.all(rec["F"] == 0.0), "node_Sd": np.all(rec["Sd"] == 0.0),
              "rec_L": np.array_equal(rec["L"], np.eye(n)), "rec_d": np.array_equal(rec["d"], np.ones(n)),
              "rec_thc": np.array_equal(rec["thc"], mid),
              # rec_head: the contraction metric's columns, and the decay rate where the terminal set has none
              # (a record the engine hands over in memory has none of these keys)
              "corner_mask": rec.get("corners", []) == [],
              "metric_rate": math.isnan(rec.get("metric_rate", math.nan)),
              "metric_inherited": rec.get("metric_inherited") is None,
              "decay": full or math.isnan(rec.get("decay", math.nan))}
    bad = [k for k, ok in unused.items() if not ok]
    if bad:
        return (f"{', '.join(bad)} of a zonotope record must be what the engine writes (zero, I, 1, the box's "
                "midpoint; in rec_head no corners, NaN)")
    tube, _ = _tube(box, x_pd, base, controller, opts, lambda k, tt, Z: k == K, 1, loop=(p, x0))
    if tube.status != "stopped":
        return f"the tube does not re-verify: it stops ({tube.status}) at t = {tube.failed_at:.6g} s, before the stored end"
    if not np.array_equal(tube.t, t):
        return "the stored step times are not the engine's (edited or truncated tube)"
    lo, hi = tube.lo, tube.hi
    if full:
        from certify.tube.full import model_order_boxes

        lo, hi = model_order_boxes(lo, hi, p, box, base.Pr)
    if not (np.all(rec["lo"] <= lo) and np.all(rec["hi"] >= hi)):
        return "the stored tube does not contain the re-verified one (edited or truncated tube)"
    X, S = _family(tube, box, names)
    # informative data (no claim rests on them), compared to 1e-9 of each state's largest value: another machine's
    # BLAS may round the re-run differently by a few ulps
    tol_x = 1e-9 * np.max(np.abs(X), axis=0) + 1e-300
    tol_s = 1e-9 * np.max(np.abs(S), axis=(0, 2))[None, :, None] + 1e-300
    if not (rec["X"].shape == X.shape and rec["S"].shape == S.shape and np.all(np.abs(rec["X"] - X) <= tol_x)
            and np.all(np.abs(rec["S"] - S) <= tol_s)):
        return "the stored centres or parameter columns are not the engine's"
    ok, ratio = _inclusion(term, rec["P"], c, n, x_pd, base.A, p)(tube.final, False)
    if not ok:
        what = "full terminal set (max(V / c_f, |psi| / psi_T)" if full else "terminal set (max V / c"
        return f"the tube's end is not inside the {what} = {ratio:.6g})"
    return ""
