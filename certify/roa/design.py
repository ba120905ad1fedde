r"""Choosing a common P for the region of attraction: the ROA design LMI (:func:`design_roa`).

Boyd, El Ghaoui, Feron & Balakrishnan (1994, *Linear Matrix Inequalities in System and
Control Theory*, SIAM, Sec. 5.2) pose the invariant-ellipsoid LMIs in
``Q = P^{-1}``: ``A Q + Q A^T < 0``, ``c^T Q c <= b^2``,
``[[gamma, e0^T], [e0, Q]] >= 0``. By Schur complements the same feasible set is,
in P itself, ``A^T P + P A < 0``, ``[[b^2, c^T], [c, P]] >= 0``,
``e0^T P e0 <= gamma``; this module solves the P form (no float inversion of the
solver's matrix before the exact check), in the power-of-two state and time
scaling of :func:`certify.lmi.scale_vertices`, minimizing gamma for a design step
and bisecting on the step. Every candidate is verified exactly
(:func:`certify.exact.checks.verify_cqlf`) and analysed exactly
(:func:`certify.roa.analysis.analyze`); the result is a normal ``cqlf`` certificate with
``extra["purpose"] = "roa"`` (``docs/roa.md`` Sec. 4).
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from hsim.model import params as _hp
from hsim.model.controller import qft as _qft

from certify.bounds import STATE_PL, STATE_XP, cqlf_box_bound, quadratic_step_bound
from certify.conic import solve_cvxpy
from certify.exact.checks import verify_cqlf
from certify.exact.dyadic import floor_float
from certify.model.sector import Region
from certify.roa.analysis import RoaAnalysis, analyze

__all__ = ["RoaDesign", "design_roa", "nominal_ranges", "relative_box", "DEFAULT_ROA_EPS", "DEFAULT_STEP_TOL",
           "DEFAULT_REG"]

#: Strictness margins tried in turn for the vertex LMIs of the ROA design (scaled coordinates).
DEFAULT_ROA_EPS = (1e-7, 1e-6, 1e-5)
#: Relative stopping tolerance of the step bisection in :func:`design_roa`.
DEFAULT_STEP_TOL = 2e-3
#: Weight of ``t`` (``P_hat <= t I``) in the design objective ``gamma + REG t``: bounds the condition number.
DEFAULT_REG = 1e-5


class _RoaLMI:
    """One compiled cvxpy problem per (r, n): min gamma + reg t over the scaled P_hat.

    Constraints (scaled coordinates, see :func:`design_roa`)::

        At_rho^T Ph + Ph At_rho <= -eps I         (every vertex)
        [[beta_i, e_i^T], [e_i, Ph]] >= 0          (i = x_p, P_L: (Ph^{-1})_ii <= beta_i)
        trace(E_j Ph) <= gamma                     (E_j = e0_j e0_j^T, both kappa ends)
        Ph <= t I
    """

    def __init__(self, r, n):
        import cvxpy as cp

        self.cp = cp
        I = np.eye(n)
        self.P = cp.Variable((n, n), symmetric=True, name="Ph")
        self.gamma = cp.Variable(name="gamma")
        self.t = cp.Variable(name="t")
        self.A = [cp.Parameter((n, n), name=f"A{p}") for p in range(r)]
        self.eps = cp.Parameter(nonneg=True, name="eps")
        self.reg = cp.Parameter(nonneg=True, name="reg")
        self.beta = [cp.Parameter((1, 1), nonneg=True, name=f"beta{i}") for i in range(2)]
        self.E = [cp.Parameter((n, n), PSD=True, name=f"E{j}") for j in range(2)]
        cons = [self.P << self.t * I]
        for a in self.A:
            cons.append(a.T @ self.P + self.P @ a + self.eps * I << 0)
        for bi, idx in zip(self.beta, (STATE_XP, STATE_PL)):
            ei = I[idx][None, :]
            cons.append(cp.bmat([[bi, ei], [ei.T, self.P]]) >> 0)
        for Ej in self.E:
            cons.append(cp.trace(Ej @ self.P) <= self.gamma)
        self.problem = cp.Problem(cp.Minimize(self.gamma + self.reg * self.t), cons)

    def solve(self, At, beta, E, eps, reg, opts):
        for a, v in zip(self.A, At):
            a.value = v
        for p, v in zip(self.beta, beta):
            p.value = np.array([[v]])
        for p, v in zip(self.E, E):
            p.value = v
        self.eps.value = eps
        self.reg.value = reg
        status, info = solve_cvxpy(self.problem, opts)
        if status == "solver_error":
            return status, None, info["error"]
        Ph = None if self.P.value is None else np.array(self.P.value, dtype=np.float64)
        return status, Ph, ""


@functools.lru_cache(maxsize=8)
def _roa_lmi(r, n):
    return _RoaLMI(r, n)


@dataclass
class RoaDesign:
    """Outcome of :func:`design_roa`.

    Attributes
    ----------
    certificate : certify.certificate.Certificate or None
        ``kind = "cqlf"`` with ``extra["purpose"] = "roa"``; None if no candidate passed
        the exact verification.
    analysis : RoaAnalysis or None
        Exact analysis of the certificate.
    max_step : float
        Largest certified step of the best P [m] (0 if none).
    target : float or None
        Requested design step [m] (None: maximized).
    solves : list of dict
        One entry per SDP solve: design step, eps, solver status, gamma, exactly verified,
        exact max step, seconds.
    model : certify.model.tsmodel.VertexModel
    seconds : float
        Wall time of the design [s].
    """

    certificate: object
    analysis: RoaAnalysis | None
    max_step: float
    target: float | None
    solves: list
    model: object
    seconds: float = 0.0

    @property
    def certified(self) -> bool:
        """True iff a P was exactly verified and (for a target step) the target is certified."""
        if self.certificate is None or self.analysis is None:
            return False
        return self.analysis.ok(self.target) if self.target is not None else self.max_step > 0.0


def nominal_ranges(base=None) -> dict:
    """The frozen nominal point as a degenerate box name -> (v, v) (SI)."""
    return _hp.ranges("nominal", base=base)


def relative_box(rel: float, base=None) -> dict:
    """Box ``v (1 -+ rel)`` around the base point for every uncertain parameter (k = 0 stays 0)."""
    rel = float(rel)
    if not (math.isfinite(rel) and 0.0 <= rel < 1.0):
        raise ValueError(f"`rel` must satisfy 0 <= rel < 1 [-], got {rel!r}")
    base = _hp.nominal() if base is None else base
    return {n: (getattr(base, n) * (1.0 - rel), getattr(base, n) * (1.0 + rel)) for n in _hp.UNCERTAIN}


def _decay_estimate(Ph, At, k):
    """Float estimate [1/s] of the largest alpha with A^T P + P A + 2 alpha P < 0 (scaled data)."""
    import scipy.linalg

    best = math.inf
    for a in At:
        M = -(a.T @ Ph + Ph @ a)
        M = 0.5 * (M + M.T)
        try:
            lam = scipy.linalg.eigh(M, 0.5 * (Ph + Ph.T), eigvals_only=True)[0]
        except (np.linalg.LinAlgError, ValueError):
            return 0.0
        best = min(best, 0.5 * lam)
    return max(0.0, math.ldexp(best, k))


def design_roa(ranges="table4", *, region: Region = Region(), preset: str = "physical", base=None,
               controller=None, x_pd=None, eps=DEFAULT_ROA_EPS, reg: float = DEFAULT_REG,
               step_tol: float = DEFAULT_STEP_TOL, max_solves: int = 24, solver_opts=None) -> RoaDesign:
    """Choose a common P that certifies the largest step (or a given step) for a box and region.

    Solves, in the scaled coordinates of :func:`certify.lmi.scale_vertices`
    (``At = D^{-1} A D / 2**k``, ``P = D^{-1} Ph D^{-1} / sigma``, all factors powers of two)::

        min gamma + reg t   s.t.  At^T Ph + Ph At <= -eps I (vertices),  Ph <= t I,
                                  (Ph^{-1})_ii <= beta_i = b_i^2 / (d_i^2 sigma) (i = x_p, P_L),
                                  et0^T Ph et0 <= gamma  (et0 = D^{-1} e0 / sqrt(sigma), kappa ends)

    so ``gamma`` is ``max V(e0)`` for the design step and ``{V <= 1}`` lies inside the region
    (``b_i`` the smallest face offset of state i over the box). Each solution is mapped
    back exactly, verified exactly (:func:`certify.exact.checks.verify_cqlf` on all vertices) and
    analysed exactly (:class:`RoaAnalysis`); the margins ``eps`` are tried in turn until
    one verifies. Without ``x_pd`` the design step is bisected between 0 and
    :func:`certify.bounds.quadratic_step_bound`, keeping the P with the largest exactly certified step.

    Parameters
    ----------
    ranges : str, path or mapping
        Parameter box (:func:`hsim.model.params.ranges`; see also :func:`nominal_ranges`, :func:`relative_box`).
    region : Region
    preset : {"physical", "paper"}
    base : hsim.model.params.Params, optional
    controller : hsim.model.controller.Controller, optional
    x_pd : float, optional
        Design step [m] (positive); default: maximize.
    eps : float or sequence of float
        Strictness margins of the vertex LMIs (scaled), tried in order.
    reg : float
        Weight of the condition-number term.
    step_tol : float
        Relative tolerance of the bisection on the step.
    max_solves : int
        Budget of SDP solves.
    solver_opts : dict, optional
        Clarabel settings (default :data:`certify.conic.DEFAULT_SOLVER_OPTS`).

    Returns
    -------
    RoaDesign

    Raises
    ------
    ValueError
        Bad box/region/preset, a non-positive design step, or a step whose equilibrium leaves the region.
    """
    from certify.certificate import Certificate
    from hsim.io import plain as _jsonable

    from certify.conic import DEFAULT_SOLVER_OPTS, mirror
    from certify.lmi import scale_vertices
    from certify.model.rebuild import vertex_radius
    from certify.model.tsmodel import qft_vertices

    t_start = time.perf_counter()
    base = _hp.nominal() if base is None else base
    ctrl = _qft() if controller is None else controller
    model = qft_vertices(ranges, preset=preset, region=region, base=base, controller=ctrl)
    radius = vertex_radius(model)
    box = {k: (float(a), float(b)) for k, (a, b) in model.ranges.items()}
    eps_list = (float(eps),) if np.ndim(eps) == 0 else tuple(float(e) for e in eps)
    if not eps_list or any(not (math.isfinite(e) and e > 0.0) for e in eps_list):
        raise ValueError(f"`eps` must be positive margins, got {eps!r}")
    opts = dict(DEFAULT_SOLVER_OPTS)
    opts.update(solver_opts or {})
    V = model.vertices
    Vu = np.unique(V.reshape(V.shape[0], -1), axis=0).reshape(-1, V.shape[1], V.shape[2])
    At, e, k = scale_vertices(Vu)
    d = np.ldexp(1.0, e)
    n = V.shape[1]
    lmi = _roa_lmi(At.shape[0], n)
    A1 = base.A
    Ps_lo = box["Ps"][0]
    kaps = [box["k"][0] / A1, box["k"][1] / A1]
    ubound = quadratic_step_bound(region, box, A1, 1)
    if x_pd is not None:
        x_pd = float(x_pd)
        if not (math.isfinite(x_pd) and x_pd > 0.0):
            raise ValueError(f"`x_pd` must be a positive design step [m], got {x_pd!r}")

    solves = []
    best = {"P": None, "step": 0.0, "ver": None, "row": None, "Ph": None}

    def face_offsets(s):
        bx = min(region.xp[1] - s, s - region.xp[0])
        bp = min(region.pl_frac * Ps_lo - kk * s for kk in kaps)
        return bx, bp

    def attempt(s):
        bx, bp = face_offsets(s)
        if not (bx > 0.0 and bp > 0.0):
            raise ValueError(f"design step x_pd = {s!r} m puts the equilibrium on or outside the validity region "
                             f"{region.to_dict()}")
        bsq = (bx * bx / (d[STATE_XP] ** 2), bp * bp / (d[STATE_PL] ** 2))
        sigma = 2.0 ** round(math.log2(min(bsq)))
        beta = (bsq[0] / sigma, bsq[1] / sigma)
        E = []
        for kk in kaps:
            e0 = np.zeros(n)
            e0[STATE_XP], e0[STATE_PL] = -s, -kk * s
            et = e0 / d / math.sqrt(sigma)
            E.append(np.outer(et, et))
        row = None
        for ep in eps_list:
            t0 = time.perf_counter()
            st, Ph, err = lmi.solve(At, beta, E, ep, reg, opts)
            dt = time.perf_counter() - t0
            row = {"x_pd": s, "eps": ep, "solver_status": st, "gamma": None, "verified": False,
                   "max_step": 0.0, "seconds": dt, "error": err}
            solves.append(row)
            if Ph is None or not np.all(np.isfinite(Ph)) or not st.startswith("optimal"):
                continue
            Ph = mirror(Ph)
            P = Ph / d[:, None] / d[None, :] / sigma           # exact: powers of two
            row["gamma"] = float(max(np.trace(Ej @ Ph) for Ej in E))
            ver = verify_cqlf(P, V, symmetrize=False, radius=radius)
            row["verified"] = bool(ver.ok)
            if not ver.ok:
                row["error"] = ver.reason
                continue
            bb = cqlf_box_bound(P, region=region, ranges=box, A=A1)
            ms = bb.max_step(1)
            row["max_step"] = ms
            if ms > best["step"]:
                best.update(P=P, step=ms, ver=ver, row=row, Ph=Ph)
            return ms
        return 0.0

    if x_pd is not None:
        attempt(x_pd)
    else:
        lo, hi = 0.0, ubound
        while len(solves) < max_solves and hi - lo > step_tol * hi:
            mid = 0.5 * (lo + hi)
            ms = attempt(mid)
            lo = max(lo, ms if ms >= mid else lo, best["step"])
            if ms < mid:
                hi = mid
    cert = an = None
    if best["P"] is not None:
        P = best["P"]
        rate_est = _decay_estimate(best["Ph"], At, k)
        rate, ver = 0.0, best["ver"]
        for f in (0.9, 0.5, 0.1):
            if rate_est <= 0.0:
                break
            v = verify_cqlf(P, V, decay_rate=f * rate_est, symmetrize=False, radius=radius)
            if v.ok and v.decay_rate_verified:
                rate, ver = f * rate_est, v
                break
        bb = cqlf_box_bound(P, region=region, ranges=box, A=A1)
        ms = bb.max_step(1)
        roa = {"x_pd_design": best["row"]["x_pd"], "gamma": best["row"]["gamma"], "eps": best["row"]["eps"],
               "solver_status": best["row"]["solver_status"], "max_step": ms,
               "c_star_at_max_step": floor_float(bb.c_star(ms)), "region": region.to_dict(),
               "quadratic_bound": ubound, "target": x_pd, "reg": reg, "n_solves": len(solves),
               "scaling": {"state_exponents": [int(x) for x in e], "time_exponent": int(k)},
               "formulation": "P form of Boyd et al. 1994 Sec. 5.2 (equivalent to the Q = P^-1 form)"}
        extra = {"purpose": "roa", "roa": roa, "solver_settings": {"solver": "CLARABEL", "backend": "cvxpy", **opts}}
        cert = Certificate(P=P, vertices=V, kind="cqlf", status="certified", state_names=list(model.state_names),
                           model="qft", ranges={kk: [a, b] for kk, (a, b) in box.items()},
                           sector=_jsonable(dict(model.sector)), preset=preset, decay_rate=float(rate),
                           eps=float(best["row"]["eps"]), min_eig_P=float(ver.min_eig_P),
                           max_vertex_eig=float(ver.max_vertex_eig), reason="", extra=_jsonable(extra),
                           recipe=_jsonable(dict(model.recipe)), verification=ver)
        an = analyze(cert, base=base, controller=ctrl)
    return RoaDesign(certificate=cert, analysis=an, max_step=an.max_step(1) if an else 0.0, target=x_pd,
                     solves=solves, model=model, seconds=time.perf_counter() - t_start)
