"""A Fig. 2 step of the **full** model (Eq. 52) from rest, for every constant theta in a box: a rigorous tube
that ends in the full model's terminal set (docs/steps.md Sec. 6-7).

The same proposals as :func:`certify.steps.solve.certify_box` (hsim's trajectory at the box's center and
its sensitivities, a contraction metric from an LMI: floats, never trusted), in the tube's coordinates of
:mod:`certify.tube.full` (the reduced model's states plus ``psi = sigma - rho(x_p) P_L``), decided by the
two-block loop of :mod:`certify.tube.kernel`: the metric contracts the first eight states, ``psi`` is a
second block that only has to stay bounded. Every ``check_every`` seconds the node box at the chunk's end
(every theta of the box) is tested exactly against ``S_f`` (:meth:`certify.steps.terminal.FullTerminal.contains_split`,
sigma recovered from psi in interval arithmetic); the first inclusion certifies the step.
"""
from __future__ import annotations

import math
import time

import numpy as np

import certify.steps.terminal as _term
from certify.steps.solve import StepOptions, center_reason, node_enclosure, split_scores, tube_family, validate_steps
from certify.tube import engine as _eng
from certify.tube import full as _full

__all__ = ["certify_full_box", "check_full_record", "node_box2"]


def node_box2(x, S, thc, box, r1, r2, sd, d, nb):
    """Outward box of x(t_k, theta) at a node for a two-block tube: ``x_k + S_k dth`` plus the per-block ball
    (half-widths ``r_b sd_i d_i``, padded by 2^-40 for the rounding of the product)."""
    w = np.where(np.arange(x.size) < nb, r1, r2) * sd * d * (1.0 + 2.0 ** -40)
    dl, dh = _eng._dtheta(thc, box)
    return _eng._affine_box(x, S, dl, dh, w)


def certify_full_box(box: dict, x_pd: float, *, base, controller, opts: StepOptions = StepOptions(),
                     entry_share: float = _term.FULL_ENTRY_SHARE, hint=None) -> dict:
    """Try to certify the full-model step ``x_pd`` [m] from rest for every constant theta in ``box`` (name -> (lo, hi),
    SI; a parameter it does not name is fixed at ``base``; validated like ``hsim.model.params.ranges``).

    Returns a record: ``status`` ("certified" or "failed"), ``reason``, ``T`` [s] (the first check time at which
    the tube's node box lies in ``S_f``), ``ratio`` (the inclusion's float ratio there), the terminal set's
    ``c``, ``sigma_T``, the tube's radii ``r`` (K+1, 2) and per-segment ``lam``, ``eps``, ``couplings`` (K, 2),
    the segment boxes ``lo``/``hi`` in the model's state order (``hsim.model.closed_loop.state_names("full")``,
    outward), ``tube_lo``/``tube_hi`` the same boxes in the tube's coordinates (:mod:`certify.tube.full`) and
    ``seconds``. ``entry_share`` is :func:`certify.steps.terminal.full_terminal`'s: a small share
    takes the largest level whose band still exceeds the drift bound (the tube's sigma is narrow). ``hint`` and
    the metric's fields of the record (``L``, ``d``, ``metric_rate``, ``metric_inherited``) are
    :func:`certify.steps.solve.certify_box`'s.
    """
    from hsim.model import closed_loop as cl

    from hsim.model.params import ranges

    t_start = time.perf_counter()
    (x_pd,) = validate_steps([x_pd], base)             # finite, positive, inside the stroke
    box = ranges(dict(box), base=base)                 # every side finite, lo <= hi, valid parameters
    rec = {"status": "failed", "reason": "", "x_pd": float(x_pd), "theta": box, "T": math.nan, "ratio": math.nan}
    term = _term.full_terminal(box, x_pd, base=base, controller=controller, half_width=opts.half_width,
                               pl_frac=opts.pl_frac, entry_share=entry_share)
    if not term.ok:
        rec.update(reason=f"terminal set: {term.reason}", seconds=time.perf_counter() - t_start)
        return rec
    rec.update(c=float(term.c), sigma_T=float(term.sigma_T), terminal_decay=float(term.alpha), pl_frac=opts.pl_frac)
    K = max(1, int(round(opts.t_max * opts.rate)))
    t = np.linspace(0.0, float(opts.t_max), K + 1)
    info = {}
    X, F, S, Sd, thc, p, d, M = _eng.propose("full", base, controller, x_pd, t, box, jac_points=opts.jac_points,
                                             iters=5, metric=opts.metric, hint=hint, info=info)
    if M is None:
        rec.update(reason="no contraction metric found along the center (float LMI)",
                   seconds=time.perf_counter() - t_start)
        return rec
    L = info["L"] if info["inherited"] else _eng.metric_factor(M)
    rec.update(L=L, d=d, metric_rate=float(info["rate"]), metric_inherited=bool(info["inherited"]))
    nb = X.shape[1] - 1
    # the tube's family: the box's center, or one center per cell (the box's center still proposes the metric)
    Xf, Ff, Sf, Sdf, thf, counts, cells, part = tube_family(box, x_pd, t, opts, (X, F, S, Sd, thc), base=base,
                                                            controller=controller, model="full")

    def _scores(upto):     # the partition's split heuristic (StepOptions.split_rule "defect")
        return split_scores(X, F, S, Sd, thc, box, d, L, base=base, controller=controller, x_pd=x_pd, upto=upto,
                            model="full")

    chunk = max(1, int(round(opts.check_every * opts.rate)))
    los, his, rs, lams, epss, cpls = [], [], [np.zeros(2)], [], [], []
    r = np.zeros(2)
    k0 = 0
    Tk = None
    ratio = math.nan
    while k0 < K:
        k1 = min(K, k0 + chunk)
        sl = slice(k0, k1 + 1)
        cpl = np.empty((k1 - k0, 2))
        st, at, lo, hi, rr, lam, eps, sd = _eng.run_kernel("full", t[sl], part(Xf, sl), part(Ff, sl), part(Sf, sl),
                                                             part(Sdf, sl), thf, box, p, d, L, r_init=r,
                                                             pieces=opts.pieces(box), couplings=cpl,
                                                             cells=cells)
        if st != 0:
            from certify.tube.kernel import FAIL

            kk = k0 + at
            rec.update(reason=f"tube: {FAIL[st]} at t = {t[kk]:.4g} s (radii {rr[at, 0]:.3g} / {rr[at, 1]:.3g} in "
                              f"the metric: the first eight states / psi)", fail_time=float(t[kk]),
                       fail_radius=[float(rr[at, 0]), float(rr[at, 1])])
            rs.extend(rr[1:at + 1])
            rec.update(r=np.array(rs), split_scores=_scores(kk), seconds=time.perf_counter() - t_start)
            return rec
        los.append(lo)
        his.append(hi)
        rs.extend(rr[1:])
        lams.append(lam)
        epss.append(eps)
        cpls.append(cpl)
        r = rr[-1].copy()
        k0 = k1
        nlo, nhi = node_enclosure(Xf, Sf, thf, k1, box, counts,
                                  lambda x, S_, c_, b: node_box2(x, S_, c_, b, r[0], r[1], sd, d, nb))
        s_lo, s_hi = _full.sigma_interval(nlo, nhi, p)
        ok, ratio = term.contains_split(nlo[:nb], nhi[:nb], s_lo, s_hi, quick=k1 < K)    # a clear miss: one vertex
        if ok:
            Tk = k1
            break
    lo = np.concatenate(los)
    hi = np.concatenate(his)
    flo, fhi = _full.model_order_boxes(lo, hi, p, box, base.Pr)     # the model's state order (P_1, P_2), outward
    k_end = lo.shape[0]
    rec.update(r=np.array(rs), lam=np.concatenate(lams), eps=np.concatenate(epss), couplings=np.concatenate(cpls),
               lo=flo, hi=fhi, tube_lo=lo, tube_hi=hi, t=t[:k_end + 1], ratio=ratio,
               state_names=cl.state_names("full", controller.order))
    if Tk is None:
        s_ratio = max(-s_lo, s_hi) / float(term.sigma_T)      # which of the two binds (the last check is exact)
        rec.update(reason=f"the tube did not enter the full terminal set by t_max = {opts.t_max} s "
                          f"(max(V / c_f, |sigma| / sigma_T) = {ratio:.3g}; |sigma| / sigma_T = {s_ratio:.3g})",
                   split_scores=_scores(K),
                   seconds=time.perf_counter() - t_start)
        return rec
    # the data of the proof, for the file and check_full_record: the center (tube coordinates), its metric, the
    # terminal P with its decay rate and level (a float: full_terminal's levels are)
    keep = slice(0, Tk + 1)
    rec.update(status="certified", T=float(t[Tk]), X=part(Xf, keep), F=part(Ff, keep), S=part(Sf, keep),
               Sd=part(Sdf, keep), thc=thf, L=L, d=d, P=np.array(term.P, dtype=np.float64), c=float(term.c),
               corners=list(_eng.MODELS["full"].affine), seconds=time.perf_counter() - t_start)
    return rec


def check_full_record(rec: dict, *, base, controller, opts: StepOptions) -> str:
    """Decide a stored certified full-model record again (""/reason), without the simulator: the terminal set
    re-verified exactly from the stored P, decay rate and level (:func:`certify.steps.terminal.full_terminal`),
    the two-block tube re-run by the rigorous loop on the stored center and metric from the exact rest state
    (the stored tube, in the model's state order, must contain the re-run one converted the same way), and the
    exact inclusion of its end in ``S_f``."""
    from certify.tube.kernel import FAIL
    from hsim.model import closed_loop as cl

    names = _eng.MODELS["full"].theta
    box = {nm: (float(rec["theta"][nm][0]), float(rec["theta"][nm][1])) for nm in names}
    x_pd = float(rec["x_pd"])
    t, X, F, S, Sd = rec["t"], rec["X"], rec["F"], rec["S"], rec["Sd"]
    n = 6 + controller.order
    counts = opts.cells_of(box)
    C = math.prod(counts)
    why = center_reason(rec, n, np.zeros(n), C)   # at rest P_L = psi = 0 for every theta (certify.tube.full)
    if why:
        return why
    why, term = _term.check_full_record_terminal(rec, box, base=base, controller=controller, opts=opts)
    if why:
        return why
    thc = np.asarray(rec["thc"], dtype=np.float64)
    # the model's constants at the box's midpoint (as certify_full_box packs them; the kernel takes theta from the box)
    mid = [0.5 * (box[nm][0] + box[nm][1]) for nm in names]
    p = cl.pack(base.replace(**dict(zip(names, thc if C == 1 else mid))), controller, x_pd)
    d = np.asarray(rec["d"], dtype=np.float64)
    corners = tuple(int(j) for j in rec.get("corners", _eng.MODELS["full"].affine))
    st, at, lo, hi, rr, lam, eps, sd = _eng.run_kernel("full", t, X, F, S, Sd, thc, box, p, d, rec["L"],
                                                         r_init=np.zeros(2), corner_params=corners,
                                                         pieces=opts.pieces(box), cells=counts if C > 1 else None)
    if st != 0:
        return f"the tube does not re-verify: {FAIL[st]} on segment {at}"
    flo, fhi = _full.model_order_boxes(lo, hi, p, box, base.Pr)
    if flo.shape != rec["lo"].shape or not (np.all(rec["lo"] <= flo) and np.all(rec["hi"] >= fhi)):
        return "the stored tube does not contain the re-verified one (edited or truncated tube)"
    nb = n - 1
    r1, r2 = float(rr[-1, 0]), float(rr[-1, 1])
    nlo, nhi = node_enclosure(X, S, thc, t.size - 1, box, counts, lambda x, S_, c_, b: node_box2(x, S_, c_, b, r1, r2, sd,
                                                                                               d, nb))
    s_lo, s_hi = _full.sigma_interval(nlo, nhi, p)
    ok, ratio = term.contains_split(nlo[:nb], nhi[:nb], s_lo, s_hi)
    if not ok:
        return f"the tube's end is not inside the full terminal set (max(V / c_f, |sigma| / sigma_T) = {ratio:.6g})"
    return ""
