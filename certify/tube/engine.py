"""Reachable tubes of the closed loop from rest, for every constant parameter vector in a box.

:func:`reach` proposes everything in floating point — the center trajectory and its parameter
sensitivities (hsim's Rodas5P kernel), a contraction metric (an LMI along the center, cvxpy + Clarabel) —
and then *decides* the tube with the outward-rounded loop of :mod:`certify.tube.kernel`, which trusts
none of the proposals: a poor center or metric gives a wide tube or a failure, never a wrong one.

Units: SI throughout; states in the model's order (:func:`hsim.model.closed_loop.state_names`).
"""
from __future__ import annotations

import functools
import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from certify.tube import full as _full
from certify.tube import kernel as _k
from certify.tube import reduced as _red
from certify.tube.interval import down, up

__all__ = ["Tube", "TubeModel", "reach", "propose", "center", "design_metric", "MODELS", "run_kernel",
           "metric_factor", "select_corners", "node_box", "family_defect", "cell_grid"]


@dataclass(frozen=True)
class TubeModel:
    """A vector field x' = f(x, theta) on interval boxes, for :func:`run_kernel`.

    Attributes
    ----------
    f_box, jac_box, domain_ok : numba njit functions with the signatures of :mod:`certify.tube.kernel`
    theta : tuple of str
        Parameter names, in the order of the theta arrays.
    affine : tuple of int
        Parameters in which d f / d x is multi-affine for a fixed state (see ``kernel.corner_table``).
    kink : int
        Index of the state across whose zero d f / d x jumps (-1: none).
    neutral : int
        Number of trailing states that form the second block of a two-block metric (0: one block; see
        ``kernel.template``): states that need not contract, like the full model's sigma.
    """

    f_box: object
    jac_box: object
    domain_ok: object
    theta: tuple
    affine: tuple = ()
    kink: int = -1
    neutral: int = 0


#: The built-in models: name -> TubeModel.
MODELS = {"reduced": TubeModel(_red.f_box, _red.jac_box, _red.domain_ok, _red.THETA, _red.JX_MULTIAFFINE, _red.KINK),
          "full": TubeModel(_full.f_box, _full.jac_box, _full.domain_ok, _full.THETA, _full.JX_MULTIAFFINE, _full.KINK,
                            neutral=1)}

#: Metric designs of :func:`propose`: the Jacobians at which the LMI imposes contraction.
METRIC_DESIGNS = ("extremes", "corners")

#: Default scale of each reduced-model state [SI], rounded to a power of two (controller states: their peak).
_STATE_SCALE = {"x_p": 1e-3, "v_p": 1e-2, "P_L": 1e5, "x_v": 1e-6, "v_v": 1e-3, "psi": 1e5}


def tube_state_names(model: str, nc: int) -> tuple:
    """The tube's state order: the model's (:func:`hsim.model.closed_loop.state_names`), except the full
    model's, which is the reduced order plus ``psi = P_1 + P_2 - P_s - P_r - rho(x_p) P_L`` [Pa] (:mod:`certify.tube.full`)."""
    from hsim.model import closed_loop as cl

    return cl.state_names("reduced", nc) + ("psi",) if model == "full" else cl.state_names(model, nc)


@functools.lru_cache(maxsize=None)
def _compiled(tm: TubeModel, n: int):
    from hsim.ode.specialize import bind

    return bind(_k.template, F_BOX=tm.f_box, JAC_BOX=tm.jac_box, DOMAIN=tm.domain_ok, N=int(n), Q=len(tm.theta),
                KINK=int(tm.kink), NB=int(n) - int(tm.neutral))


@dataclass
class Tube:
    """A tube: ``x(t, theta)`` lies in ``[lo[k], hi[k]]`` for ``t`` in ``[t[k], t[k+1]]`` and every theta in the box.

    Attributes
    ----------
    t : (K+1,) segment boundaries [s]
    lo, hi : (K, n) enclosure per segment [SI, model state order]
    r : (K+1,) radius of the remainder ball in the metric at the nodes [-]
    lam : (K,) certified matrix-measure bound per segment [1/s]
    eps : (K,) certified defect bound per segment [1/s, metric units]
    status : int  (:data:`certify.tube.kernel.OK` or a ``FAIL_*`` code), failed_at : segment index
    center : (K+1, n) nodes, sens : (K+1, n, q) sensitivities, theta_c : (q,), box : name -> (lo, hi)
    M : (n, n) metric (scaled coordinates ``z = x / d``), d : (n,) scale [SI]
    """

    t: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    r: np.ndarray
    lam: np.ndarray
    eps: np.ndarray
    status: int
    failed_at: int
    center: np.ndarray
    sens: np.ndarray
    theta_c: np.ndarray
    box: dict
    M: np.ndarray
    d: np.ndarray
    sd: np.ndarray
    seconds: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == _k.OK

    @property
    def message(self) -> str:
        if self.ok:
            return "ok"
        return f"{_k.FAIL[self.status]} on segment {self.failed_at} (t = {self.t[self.failed_at]:.6g} s)"

    def node_box(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Enclosure of x(t_k, theta) at node k (tighter than the segment boxes): :func:`node_box`."""
        return node_box(self.center[k], self.sens[k], self.theta_c, self.box, self.r[k], self.sd, self.d)


def node_box(x, S, thc, box, r, sd, d) -> tuple[np.ndarray, np.ndarray]:
    """Outward box of x(t_k, theta) at a node for every theta in ``box`` (in the model's parameter order): ``x_k + S_k dth`` plus the
    ball of radius r (half-widths r sd d; the relative pad 2^-40 covers the rounding of that product)."""
    dl, dh = _dtheta(thc, box)
    return _affine_box(x, S, dl, dh, r * sd * d * (1.0 + 2.0 ** -40))


def _dtheta(thc, box):
    lo = np.array([down(float(b[0]) - c) for c, b in zip(thc, box.values())])
    hi = np.array([up(float(b[1]) - c) for c, b in zip(thc, box.values())])
    return lo, hi


def _affine_box(x, S, dl, dh, w):
    """Outward box of x + S dth + [-w, w] for dth in [dl, dh] (float arithmetic rounded outward per operation)."""
    lo = np.empty_like(x)
    hi = np.empty_like(x)
    for i in range(x.size):
        a = x[i]
        b = x[i]
        for j in range(S.shape[1]):
            p = (S[i, j] * dl[j], S[i, j] * dh[j])
            a = down(a + down(min(p)))
            b = up(b + up(max(p)))
        lo[i] = down(a - up(w[i]))
        hi[i] = up(b + up(w[i]))
    return lo, hi


def _pow2(v: float) -> float:
    return math.ldexp(1.0, int(round(math.log2(v)))) if v > 0 and math.isfinite(v) else 1.0


def state_scale(model: str, X: np.ndarray, names) -> np.ndarray:
    """Scale d (powers of two) per state: the table above, controller states by their peak along X."""
    d = []
    for i, nm in enumerate(names):
        d.append(_pow2(_STATE_SCALE[nm]) if nm in _STATE_SCALE else _pow2(float(np.max(np.abs(X[:, i]))) or 1.0))
    return np.array(d)


def center(model: str, params, controller, x_pd: float, t_nodes: np.ndarray, box: dict, *, rtol: float = 1e-10,
           rel_step: float = 1e-4):
    """Float center: the trajectory X at the box's midpoint, its derivatives F, central-difference sensitivities
    S (n_t, n, q) and their derivatives Sd; returns (X, F, S, Sd, theta_c)."""
    from hsim.simulation import simulate

    names = MODELS[model].theta
    thc = np.array([0.5 * (float(box[nm][0]) + float(box[nm][1])) for nm in names])
    pc = params.replace(**dict(zip(names, thc)))

    from hsim.model import closed_loop as cl

    def run(pp):    # the trajectory in the tube model's coordinates (full: P_L and psi, certify.tube.full)
        tr = simulate(pp, x_pd=x_pd, t_end=float(t_nodes[-1]), t_eval=t_nodes, model=model, rtol=rtol,
                      controller=controller, max_steps=2_000_000)
        if tr.status != "success":
            return tr, None
        if model != "full":
            return tr, np.array(tr.x)
        return tr, _full.psi_of(_full.to_tube(tr.x, pp.Ps, pp.Pr), cl.pack(pp, controller, x_pd))

    tr, X = run(pc)
    if X is None:
        raise RuntimeError(f"center trajectory failed: {tr.message}")
    S = np.zeros(X.shape + (len(names),))
    for j, nm in enumerate(names):
        lo, hi = float(box[nm][0]), float(box[nm][1])
        if hi <= lo:
            continue
        h = rel_step * max(hi - lo, abs(thc[j]) * 1e-3)
        xs = []
        for sgn in (1.0, -1.0):
            tr2, X2 = run(pc.replace(**{nm: thc[j] + sgn * h}))
            if X2 is None:
                raise RuntimeError(f"sensitivity trajectory ({nm}) failed: {tr2.message}")
            xs.append(X2)
        S[:, :, j] = (xs[0] - xs[1]) / (2.0 * h)
    S[0] = 0.0   # the rest state does not depend on theta (reduced model; full model: P_L = psi = 0)
    if model == "full":
        X[0] = 0.0   # exactly: the kernel starts from radius 0 (the float map of P_1 + P_2 - P_s - P_r may round)

    p = cl.pack(pc, controller, x_pd)
    F = np.empty_like(X)
    if model == "full":
        ol, oh = np.empty(X.shape[1]), np.empty(X.shape[1])
        for k in range(X.shape[0]):
            _full.f_box(X[k], X[k], thc, thc, p, ol, oh)
            F[k] = 0.5 * (ol + oh)
    else:
        rhs = cl.MODELS[model][0]
        for k in range(X.shape[0]):
            rhs(0.0, X[k], p, F[k])
    return X, F, S, sensitivity_rates(MODELS[model], X, S, thc, p), thc


def sensitivity_rates(tm: TubeModel, X, S, thc, p):
    """Sd_k = J_x(x_k) S_k + J_theta(x_k) at theta_c (floats: the derivatives of the sensitivity
    equation, the Hermite data of S)."""
    n, q = X.shape[1], S.shape[2]
    Jl = np.empty((n, n))
    Jh = np.empty((n, n))
    Tl = np.empty((n, q))
    Th = np.empty((n, q))
    Sd = np.empty_like(S)
    for k in range(X.shape[0]):
        tm.jac_box(X[k], X[k], thc, thc, p, 0, Jl, Jh, Tl, Th)
        Sd[k] = 0.5 * (Jl + Jh) @ S[k] + 0.5 * (Tl + Th)
    return Sd


def _jacobians(model, X, p, thl, thh, every: int, kink_tol: float = 5e-6):
    """Float Jacobians along X at the two extreme corners of the box; both one-sided ones where the kink
    state is within ``kink_tol`` [SI] of zero."""
    tm = MODELS[model] if isinstance(model, str) else model
    jac, names = tm.jac_box, tm.theta
    n = X.shape[1]
    q = len(names)
    Jl = np.empty((n, n))
    Jh = np.empty((n, n))
    Tl = np.empty((n, q))
    Th = np.empty((n, q))
    out = []
    idx = set(range(0, X.shape[0], every)) | {X.shape[0] - 1}
    for k in range(X.shape[0] - 1):
        if tm.kink >= 0 and X[k, tm.kink] * X[k + 1, tm.kink] <= 0.0:
            idx.add(k)
    kink = tm.kink
    for k in sorted(idx):
        x = X[k].copy()
        near = kink >= 0 and abs(x[kink]) <= kink_tol
        for th in (thl, thh):
            for b in ((1, 2) if near else (0,)):
                jac(x, x, th, th, p, b, Jl, Jh, Tl, Th)
                out.append(0.5 * (Jl + Jh))
    return out


def _metric_lmi(Js, d):
    """solve(lam) -> M or None: the float LMI  M >= I,  J~^T M + M J~ <= 2 lam M  at the Jacobians, min trace M."""
    import cvxpy as cp

    n = len(d)
    Dm = np.diag(d)
    Di = np.diag(1.0 / d)
    Jt = [Di @ J @ Dm for J in Js]

    # lam is a cvxpy Parameter (lam M is DPP): the problem is canonicalized once, each rate re-uses it
    M = cp.Variable((n, n), symmetric=True)
    rate = cp.Parameter()
    cons = [M >> np.eye(n)] + [J.T @ M + M @ J - 2.0 * rate * M << 0 for J in Jt]
    pr = cp.Problem(cp.Minimize(cp.trace(M)), cons)

    def solve(lam):
        rate.value = float(lam)
        try:
            with warnings.catch_warnings():   # an inaccurate M is only a poorer proposal: the tube loop decides
                warnings.simplefilter("ignore", UserWarning)
                pr.solve(solver="CLARABEL")
        except cp.error.SolverError:
            return None
        if pr.status not in ("optimal", "optimal_inaccurate") or M.value is None:
            return None
        Mv = 0.5 * (M.value + M.value.T)
        return Mv if np.all(np.linalg.eigvalsh(Mv) > 0) else None

    return solve


def _bisect(solve, lo, hi, iters):
    """Bisect the rate in [lo, hi] (hi assumed feasible, checked): (M, feasible rate, infeasible bound) or (None, nan, lo)."""
    M = solve(hi)
    if M is None:
        return None, math.nan, lo
    best = (M, hi)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        Mm = solve(mid)
        if Mm is None:
            lo = mid
        else:
            hi = mid
            best = (Mm, mid)
    return best[0], best[1], lo


def _back_off(solve, M, lam):
    """The tube needs the bound on a neighbourhood of the samples, not only at them: re-solve at 0.8 lam."""
    Mb = solve(0.8 * lam)
    return (Mb, 0.8 * lam) if Mb is not None else (M, lam)


def design_metric(Js, d, *, lam_target=None, lam_lo=-40.0, iters=7):
    """A contraction metric M (scaled coordinates) with J~^T M + M J~ <= 2 lam M at the given Jacobians
    (J~ = D^-1 J D), bisecting lam; returns (M, lam) of the best feasible solve, or (None, nan).

    M is a float *proposal*: Clarabel's ``optimal_inaccurate`` is accepted, because nothing is concluded from
    it; the rigorous loop bounds the matrix measure of whatever M it is given (interval Cholesky).
    """
    solve = _metric_lmi(Js, d)
    if lam_target is not None:
        return solve(lam_target), lam_target
    M, lam, _ = _bisect(solve, lam_lo, 0.0, iters)
    if M is None:
        return None, math.nan
    return _back_off(solve, M, lam)


def corner_jacobians(model, X, p, box, points: int, kink_tol: float = 5e-6, thetas: bool = False):
    """Float Jacobians at ``points`` nodes along X times every corner of the box (both one-sided ones
    where the kink state is within ``kink_tol`` [SI] of zero). Returns the stack (n_cand, n, n), the node of
    each and a mask of the two extreme corners (all parameters low, all high: :func:`propose`'s start); with
    ``thetas`` also the corner of each, (n_cand, q) in the model's theta order [SI]."""
    tm = MODELS[model] if isinstance(model, str) else model
    names = tm.theta
    n, q = X.shape[1], len(names)
    lo = np.array([float(box[nm][0]) for nm in names])
    hi = np.array([float(box[nm][1]) for nm in names])
    free = [j for j in range(q) if hi[j] > lo[j]]
    Jl, Jh, Tl, Th = np.empty((n, n)), np.empty((n, n)), np.empty((n, q)), np.empty((n, q))
    K = X.shape[0] - 1
    nodes = set(np.unique(np.linspace(0, K, int(points)).astype(int)).tolist())
    for k in range(K):      # the sign changes of the kink state: where the one-sided Jacobians differ
        if tm.kink >= 0 and X[k, tm.kink] * X[k + 1, tm.kink] <= 0.0:
            nodes.add(k)
    out, at, ext, ths = [], [], [], []
    top = (1 << len(free)) - 1
    for k in sorted(nodes):
        x = np.ascontiguousarray(X[k])
        branches = (1, 2) if tm.kink >= 0 and abs(x[tm.kink]) <= kink_tol else (0,)
        for c in range(1 << len(free)):
            th = lo.copy()
            for b, j in enumerate(free):
                if c >> b & 1:
                    th[j] = hi[j]
            for br in branches:
                tm.jac_box(x, x, th, th, p, br, Jl, Jh, Tl, Th)
                out.append(0.5 * (Jl + Jh))
                at.append(k)
                ext.append(c in (0, top))
                ths.append(th.copy())
    if thetas:
        return np.array(out), np.array(at), np.array(ext), np.array(ths)
    return np.array(out), np.array(at), np.array(ext)


def float_measures(Js, d, M) -> np.ndarray:
    """Float matrix measures mu_M(D^-1 J D) = lambda_max(sym(L^T J~ L^-T)) of a stack of Jacobians [1/s]."""
    L = np.linalg.cholesky(0.5 * (M + M.T))
    Jt = Js * (d[None, :] / d[:, None])[None]
    A = L.T @ Jt @ np.linalg.inv(L).T
    return np.linalg.eigvalsh(0.5 * (A + np.swapaxes(A, 1, 2)))[:, -1]


def family_defect(rhs, x, f, S, Sd, dth, pp, d, L, fx) -> float:
    """Float defect |x' + S' dth - f(x + S dth, theta)|_M of the first-order family at one node [1/s, scaled].

    ``x``, ``f`` = x', ``S``, ``Sd`` = S' are the center's data at the node, ``dth`` = theta - theta_c,
    ``pp`` theta packed for ``rhs`` (``hsim.model.closed_loop.pack``), ``d`` the state scale and ``L`` the
    metric factor (M = L L^T on x / d); ``fx`` is scratch of the state size. Non-finite where the vector
    field is (the family left the model's domain). A float estimate: the kernel bounds it rigorously."""
    rhs(0.0, x + S @ dth, pp, fx)
    return float(np.linalg.norm(L.T @ ((f + Sd @ dth - fx) / d)))


def design_metric_cut(Js, d, start, *, rounds: int = 4, add: int = 32, iters: int = 7, lam_lo: float = -40.0,
                      re_iters: int = 3, slack: float = 0.1):
    """A contraction metric for every Jacobian of the stack ``Js`` (n_cand, n, n) by cutting planes.

    The LMI of :func:`design_metric` is solved on a working set (``start``: indices into ``Js``); then the
    float measure of every candidate in the new metric is computed, and the ``add`` worst that exceed the
    design rate lam by more than ``slack |lam|`` join the set, up to ``rounds`` bisections. Later rounds
    bisect only between the previous round's infeasible rate (more constraints cannot make it feasible)
    and the current metric's worst measure (feasible: that metric attains it), ``re_iters`` times. The last
    metric is backed off like :func:`design_metric`'s. Returns (M, lam, worst float measure over all
    candidates, size of the set M was designed on); the worst is within the slack of the design rate
    unless the rounds ran out. (None, nan, nan, size) if the first LMI has no solution. A proposal only:
    the tube loop decides.
    """
    work = sorted(set(int(i) for i in start))
    lo, hi, it = lam_lo, 0.0, iters
    M = lam = solve = None
    used = 0
    for _ in range(max(1, int(rounds))):
        si = _metric_lmi(Js[work], d)
        Mi, li, lo = _bisect(si, lo, hi, it)
        if Mi is None:
            break
        M, lam, solve, used = Mi, li, si, len(work)
        mu = float_measures(Js, d, M)
        have = set(work)
        new = [int(i) for i in np.argsort(-mu) if mu[i] > lam + slack * abs(lam) and int(i) not in have][:add]
        if not new:
            break
        work = sorted(set(work) | set(new))
        hi, it = min(0.0, float(mu.max())), re_iters
    if M is None:
        return None, math.nan, math.nan, len(work)
    M, lam = _back_off(solve, M, lam)
    return M, lam, float(float_measures(Js, d, M).max()), used


def select_corners(model, X, thc, box, p, d, L, *, points: int = 12, rel: float = 0.05) -> tuple:
    """The multi-affine parameters whose range moves the matrix-measure bound (a speed choice, never a soundness one).

    At ``points`` nodes of the center, the bound with only parameter j as an interval is compared with the bound
    at theta_c; j is kept when it raises it by more than ``rel * max(1, |bound|)`` [1/s] at some node. The kernel
    then takes corners in the kept parameters and intervals in the others (both sound).
    """
    tm = MODELS[model] if isinstance(model, str) else model
    names = tm.theta
    n, q = X.shape[1], len(names)
    Lil, Lih, _ = _k.metric_data(np.ascontiguousarray(L, dtype=np.float64))
    tl = np.array([float(box[nm][0]) for nm in names])
    th = np.array([float(box[nm][1]) for nm in names])
    Jl, Jh, Tl, Th = np.empty((n, n)), np.empty((n, n)), np.empty((n, q)), np.empty((n, q))
    Hl, Hh, W = np.empty((n, n)), np.empty((n, n)), np.empty((4, n, n))
    scale = d[None, :] / d[:, None]

    def mu(x, lo, hi):
        worst = -np.inf
        for b in ((1, 2) if tm.kink >= 0 else (0,)):
            tm.jac_box(x, x, lo, hi, p, b, Jl, Jh, Tl, Th)
            worst = max(worst, _k._measure_ub(Jl * scale, Jh * scale, L, Lil, Lih, Hl, Hh, W))
        return worst

    keep = set()
    for k in np.unique(np.linspace(0, X.shape[0] - 1, points).astype(int)):
        x = np.ascontiguousarray(X[k])
        m0 = mu(x, thc, thc)
        for j in tm.affine:
            if j in keep or not th[j] > tl[j]:
                continue
            lo, hi = thc.copy(), thc.copy()
            lo[j], hi[j] = tl[j], th[j]
            if not mu(x, lo, hi) - m0 <= rel * max(1.0, abs(m0)):
                keep.add(j)
    return tuple(sorted(keep))


def metric_factor(M) -> np.ndarray:
    """The float lower-triangular factor L that *defines* the metric (M = L L^T exactly)."""
    M = np.asarray(M, dtype=np.float64)
    L = np.linalg.cholesky(0.5 * (M + M.T))
    if not (np.all(np.isfinite(L)) and np.all(np.diag(L) > 0.0)):
        raise ValueError("the metric M must be symmetric positive definite")
    return np.ascontiguousarray(np.tril(L))


#: Largest number of defect sub-boxes per segment (:func:`run_kernel`'s ``pieces``).
MAX_SUBBOXES = 4096


def check_pieces(pieces, tl, th) -> np.ndarray:
    """The defect grid as (q,) int64: ``None`` -> all 1; each entry an integer in 1..16 (1 on a degenerate
    side), at most :data:`MAX_SUBBOXES` sub-boxes, and the float grid edges ``tl + (th - tl) (i / m)``
    (the kernel's) strictly increasing, so the sub-boxes tile the box. Raises ValueError naming the rule."""
    q = len(tl)
    if pieces is None:
        return np.ones(q, dtype=np.int64)
    pcs = [int(v) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else None for v in pieces]
    if len(pcs) != q or any(v is None or not 1 <= v <= 16 for v in pcs):
        raise ValueError(f"`pieces` must be {q} integers in 1..16 (sub-boxes per parameter), got {list(pieces)!r}")
    if math.prod(pcs) > MAX_SUBBOXES:
        raise ValueError(f"`pieces` {pcs}: at most {MAX_SUBBOXES} sub-boxes, got {math.prod(pcs)}")
    for j, m in enumerate(pcs):
        if m == 1:
            continue
        if not th[j] > tl[j]:
            raise ValueError(f"`pieces`[{j}] = {m}: a degenerate side ({tl[j]!r} = {th[j]!r}) takes 1 piece")
        edges = [tl[j]] + [tl[j] + (th[j] - tl[j]) * (i / m) for i in range(1, m)] + [th[j]]
        if not all(a < b for a, b in zip(edges, edges[1:])):
            raise ValueError(f"`pieces`[{j}] = {m}: the float grid of [{tl[j]!r}, {th[j]!r}] is not strictly increasing")
    return np.array(pcs, dtype=np.int64)


def cell_grid(cells, tl, th) -> tuple[np.ndarray, np.ndarray]:
    """The cells of a uniform grid of the box [tl, th] (``cells``: q ints, :func:`check_pieces`' rules) as
    (C, q) lower and upper bounds, cell ``c`` at grid index ``(c % m_0, (c // m_0) % m_1, ...)``; adjacent cells
    share their float edge ``tl + (th - tl) (i / m)``, so the cells tile the box exactly."""
    m = check_pieces(cells, tl, th)
    C = int(np.prod(m))
    lo = np.empty((C, len(tl)))
    hi = np.empty((C, len(tl)))
    for c in range(C):
        idx = c
        for j, mj in enumerate(m):
            i = idx % mj
            idx //= mj
            lo[c, j] = tl[j] if i == 0 else tl[j] + (th[j] - tl[j]) * (i / mj)
            hi[c, j] = th[j] if i == mj - 1 else tl[j] + (th[j] - tl[j]) * ((i + 1) / mj)
    return lo, hi


def run_kernel(model, t, X, F, S, Sd, thc, box, p, d, L, r_init=0.0, corner_params=None, pieces=None,
               couplings=None, cells=None):
    """The rigorous loop on given float data (the center, sensitivities and metric are only data).

    ``model``: a name of :data:`MODELS` or a :class:`TubeModel`; ``t`` (K+1,) [s]; ``X``, ``F`` (K+1, n)
    center nodes and their time derivatives; ``S``, ``Sd`` (K+1, n, q) sensitivities and their time derivatives
    (any floats; ``S[0]`` must be the exact
    d x(0) / d theta and ``X[0]`` the exact initial state: the tube starts with radius 0); ``thc`` (q,)
    the expansion point; ``box`` name -> (lo, hi); ``p`` the model's float parameter vector; ``d`` (n,)
    powers of two (scaled state z = x / d); ``L`` (n, n) lower triangular with a positive diagonal: the
    metric of z is M = L L^T exactly (:func:`metric_factor` of a float M); ``r_init`` the radius at ``t[0]`` (0 from an exact start; a chunk continues
    the previous chunk's last radius); ``corner_params`` the parameters (indices) bounded at their corners
    in the matrix measure (default every multi-affine one, ``TubeModel.affine``; any subset of it is sound:
    the others are intervals; :func:`select_corners` picks the ones that matter); ``pieces`` (q ints >= 1,
    default all 1) the grid on which the defect is bounded sub-box by sub-box, each around its own center
    (the mean-value form's remainder shrinks with the square of the sub-box width: a tighter defect
    for prod(pieces) times its cost; any grid is sound). ``cells`` (q ints >= 1, optional): a piecewise family,
    one center per cell of that uniform grid of the box (:func:`cell_grid`): then ``X``, ``F`` are (C, K+1, n),
    ``S``, ``Sd`` (C, K+1, n, q) and ``thc`` (C, q), each cell's family is compared with the solutions of its own
    parameters, the defect bound is the largest over the cells (each cell with its own ``pieces`` grid) and the
    tube the union of the cells' families plus one ball. Returns (status, failed_at, lo, hi, r, lam, eps, sd).
    """
    tm = MODELS[model] if isinstance(model, str) else model
    names = tm.theta
    n = X.shape[-1]
    L = np.ascontiguousarray(L, dtype=np.float64)
    d = np.ascontiguousarray(d, dtype=np.float64)
    if L.shape != (n, n) or not np.array_equal(L, np.tril(L)) or not np.all(np.diag(L) > 0) or not np.all(np.isfinite(L)):
        raise ValueError(f"`L` must be a finite ({n}, {n}) lower-triangular matrix with a positive diagonal")
    if d.shape != (n,) or not np.all(np.frexp(d)[0] == 0.5):
        raise ValueError(f"`d` must be {n} powers of two (exact scaling)")
    nb = n - int(tm.neutral)
    r0 = np.atleast_1d(np.asarray(r_init, dtype=np.float64)).ravel()
    if r0.size != (2 if tm.neutral else 1) or not np.all(np.isfinite(r0)) or not np.all(r0 >= 0.0):
        raise ValueError(f"`r_init` must be {'a pair of finite radii' if tm.neutral else 'a finite radius'} >= 0, "
                         f"got {r_init!r}")
    if tm.neutral and np.any(L[nb:, :nb] != 0.0):
        raise ValueError(f"`L` must be block diagonal (blocks of {nb} and {n - nb} states) for a two-block model")
    Lil, Lih, sd = _k.metric_data(L)
    tl = np.array([float(box[nm][0]) for nm in names])
    th = np.array([float(box[nm][1]) for nm in names])
    if cells is None:
        X, F, S, Sd = X[None], F[None], S[None], Sd[None]
        thc = np.asarray(thc, dtype=np.float64)[None]
        ctl, cth = tl[None], th[None]
    else:
        ctl, cth = cell_grid(cells, tl, th)
        thc = np.asarray(thc, dtype=np.float64)
    C = ctl.shape[0]
    if (X.ndim != 3 or X.shape[0] != C or F.shape != X.shape or S.shape != X.shape + (len(names),)
            or Sd.shape != S.shape or thc.shape != (C, len(names)) or not np.all(np.isfinite(thc))):
        raise ValueError(f"`X`, `F` must be ({C}, K+1, n), `S`, `Sd` ({C}, K+1, n, {len(names)}) and `thc` "
                         f"({C}, {len(names)}) finite for {C} cell(s), got {X.shape}, {F.shape}, {S.shape}, "
                         f"{Sd.shape}, {thc.shape}")
    dtl = np.empty((C, len(names)))
    dth = np.empty((C, len(names)))
    for c in range(C):
        dtl[c], dth[c] = _dtheta(thc[c], {nm: (ctl[c, j], cth[c, j]) for j, nm in enumerate(names)})
    cps = tuple(tm.affine) if corner_params is None else tuple(int(j) for j in corner_params)
    if any(j not in tm.affine for j in cps):
        raise ValueError(f"`corner_params` {cps} must be among the model's multi-affine parameters {tuple(tm.affine)}")
    corners = _k.corner_table(len(names), cps, tl, th)
    pcs = check_pieces(pieces, tl, th)
    for c in range(C):      # the sub-box grid of every cell must tile it too
        check_pieces(pcs, ctl[c], cth[c])
    K = t.size - 1
    lo = np.full((K, n), np.nan)
    hi = np.full((K, n), np.nan)
    r = np.full((K + 1, 2), np.nan)
    lam = np.full((K, 2), np.nan)
    eps = np.full((K, 2), np.nan)
    cpl = np.full((K, 2), np.nan)
    fn = _compiled(tm, n)
    status, at = fn(np.ascontiguousarray(t), np.ascontiguousarray(X), np.ascontiguousarray(F), np.ascontiguousarray(S),
                    np.ascontiguousarray(Sd), np.ascontiguousarray(thc), dtl, dth, ctl, cth, tl, th,
                    corners, pcs, p, d, L, Lil, Lih, sd, float(r0[0]), float(r0[-1]) if tm.neutral else 0.0,
                    lo, hi, r, lam, eps, cpl)
    if couplings is not None:
        couplings[...] = cpl
    if not tm.neutral:
        r, lam, eps = r[:, 0].copy(), lam[:, 0].copy(), eps[:, 0].copy()
    return int(status), int(at), lo, hi, r, lam, eps, sd


#: An inherited metric (``propose(..., hint=...)``) is used when its worst float measure over the box's candidate
#: Jacobians is within this fraction of the rate it had on the box that designed it (the cutting planes' slack).
INHERIT_SLACK = 0.1


def propose(model: str, base, controller, x_pd: float, t, box: dict, *, jac_points: int | None, iters: int = 7,
            metric: str = "extremes", hint=None, info: dict | None = None):
    """The float proposals of a tube (nothing here is trusted): the center and its sensitivities (:func:`center`),
    the model's parameter vector at theta_c, the state scale and, unless ``jac_points`` is None, a metric from
    the LMI at ``jac_points`` points along the center (None if the LMI has no solution): ``metric="extremes"``
    imposes contraction at the two extreme corners of the box, ``"corners"`` at every corner, by cutting planes
    (:func:`design_metric_cut`, started from the extremes). Returns (X, F, S, Sd, theta_c, p, d, M).

    ``hint = (L, d, rate)``: a metric to inherit (the factor L of M = L L^T, its state scale d and its worst float
    measure ``rate`` [1/s] on the box it was made for, e.g. the parent box of a partition). It is taken instead of
    a new design, with its own d, when its worst float measure over this box's candidate Jacobians (the ones the
    design would start from) is negative and at most ``rate + INHERIT_SLACK |rate|``: the LMI solves are skipped.
    ``info`` (a dict, optional) receives ``rate`` [1/s]: a new metric's worst float measure over those candidates,
    an inherited one's ``rate`` unchanged (the rate of the box that designed it, so a chain of inheritances is
    compared with the design, not with its last link), NaN without a metric; ``inherited`` (bool); with a hint
    ``measured`` (the hint's worst measure on this box) and, when inherited, ``L`` (the hint's factor, to be used
    as is). Like M itself these are proposals: the rigorous loop bounds the measure of any metric."""
    from hsim.model import closed_loop as cl

    if metric not in METRIC_DESIGNS:
        raise ValueError(f"`metric` must be one of {METRIC_DESIGNS}, got {metric!r}")
    names = MODELS[model].theta
    X, F, S, Sd, thc = center(model, base, controller, x_pd, t, box)
    p = cl.pack(base.replace(**dict(zip(names, thc))), controller, x_pd)
    d = state_scale(model, X, tube_state_names(model, controller.order))
    n = X.shape[1]
    nb = n - MODELS[model].neutral      # a two-block model: the metric is designed on the first block
    M = None
    got = {"rate": math.nan, "inherited": False}
    if jac_points is not None:
        if metric == "extremes":
            thl = np.array([box[nm][0] for nm in names])
            thh = np.array([box[nm][1] for nm in names])
            Js = np.array([J[:nb, :nb] for J in _jacobians(model, X, p, thl, thh, max(1, (len(t) - 1) // int(jac_points)))])
        else:
            Jc, _, ext = corner_jacobians(model, X, p, box, int(jac_points))
            Js = np.ascontiguousarray(Jc[:, :nb, :nb])
        if hint is not None:
            Lh, dh, rh = (np.asarray(hint[0], dtype=np.float64), np.asarray(hint[1], dtype=np.float64), float(hint[2]))
            if Lh.shape != (n, n) or dh.shape != (n,):
                raise ValueError(f"`hint`: L must be ({n}, {n}) and d ({n},), got {Lh.shape} and {dh.shape}")
            Mh = Lh @ Lh.T
            try:        # a hint read back from a file is not trusted: one that is no metric is not taken
                mu = float(float_measures(Js, dh[:nb], Mh[:nb, :nb]).max()) if np.all(dh > 0) else math.nan
            except np.linalg.LinAlgError:
                mu = math.nan
            got["measured"] = mu
            if math.isfinite(rh) and rh < 0.0 and mu < 0.0 and mu <= rh + INHERIT_SLACK * abs(rh):
                M, d = Mh, dh.copy()
                got.update(rate=rh, inherited=True, L=Lh.copy())
        if M is None:
            if metric == "extremes":
                M, _ = design_metric(list(Js), d[:nb], iters=iters)
                if M is not None:
                    got["rate"] = float(float_measures(Js, d[:nb], M).max())
            else:
                M, _, got["rate"], _ = design_metric_cut(Js, d[:nb], np.flatnonzero(ext), iters=iters)
            if M is not None and nb < n:
                M = np.block([[M, np.zeros((nb, n - nb))], [np.zeros((n - nb, nb)), np.eye(n - nb)]])
    if info is not None:
        info.update(got)
    return X, F, S, Sd, thc, p, d, M


def reach(box: dict, x_pd: float, *, t_end: float = 1.0, segments: int = 20000, model: str = "reduced",
          base=None, controller=None, metric=None, jac_points: int = 100, pieces=None) -> Tube:
    """Tube of ``model`` from rest over [0, t_end] for every constant theta in ``box`` (name -> (lo, hi), SI).

    ``segments`` uniform segments; ``metric`` (optional): an (M, d) pair to reuse; ``pieces``: the defect
    grid of :func:`run_kernel`.
    """
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    if model not in MODELS:
        raise ValueError(f"`model` must be one of {sorted(MODELS)}, got {model!r}")
    base = nominal() if base is None else base
    controller = qft() if controller is None else controller
    names = MODELS[model].theta
    box = {nm: (float(box[nm][0]), float(box[nm][1])) for nm in names}
    secs = {}
    t0 = time.perf_counter()
    t = np.linspace(0.0, float(t_end), int(segments) + 1)
    X, F, S, Sd, thc, p, d, M = propose(model, base, controller, x_pd, t, box,
                                        jac_points=None if metric is not None else jac_points)
    if metric is not None:
        M, d = metric
    elif M is None:
        raise RuntimeError("no contraction metric found along the center")
    secs["center and metric"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    status, at, lo, hi, r, lam, eps, sd = run_kernel(model, t, X, F, S, Sd, thc, box, p, d, metric_factor(M), pieces=pieces)
    secs["tube"] = time.perf_counter() - t0
    return Tube(t=t, lo=lo, hi=hi, r=r, lam=lam, eps=eps, status=status, failed_at=at, center=X, sens=S, theta_c=thc,
                box=box, M=M, d=d, sd=sd, seconds=secs)
