r"""The PDLF search on a phi box: one semidefinite program, then the exact check.

Numerics
--------
The LMIs are solved in scaled coordinates: a power-of-two state scaling ``D`` and time
scaling ``2**k`` (:class:`certify.lmi.Scaling`, from :func:`certify.lmi.scale_vertices`,
refined by :func:`_scaling` so that a common P of the frozen vertices at the box centre has a
unit-order diagonal) applied to the corner matrices (exact similarity), and box-normalized
coordinates ``phi_i = c_i + r_i t_i``, ``t_i in [-1, 1]``; then ``Q(t) = Q_0 + sum t_i Q_i``,
``I <= Q(v) <= tau I`` (minimize ``tau``), the corner LMIs ``<= -eps I`` and the convexity
LMIs ``a_i + M_i >= eps I``, ``M_i >= eps I`` (strict, so an exact positive-definiteness
test decides them; conditions 1-3 of :mod:`certify.pdlf.verify`). The conic program is
assembled with :mod:`certify.conic`. The solution is mapped back to SI coordinates (``P_0``,
``P_i`` in the units of phi), and *only* :func:`certify.pdlf.verify.verify_pdlf` - exact
rational arithmetic on the stored float64 data - can mark a box certified.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from certify import conic
from certify.lmi import Scaling, scale_vertices, solve_scaled
from certify.pdlf.corners import corner_names, full_box, merge_pairs, points
from certify.pdlf.model import PolyModel, rigor_reason, term_radius
from certify.pdlf.verify import PDLFVerification, verify_pdlf

__all__ = ["DEFAULT_EPS", "DEFAULT_P_COORDS", "THIN", "RoaTarget", "PDLFResult", "solve_pdlf"]

#: Strictness margin of every LMI in scaled coordinates (Q(v) >= I, ||At|| ~ 1).
DEFAULT_EPS = 1e-5

#: Relative width below which a phi interval is treated as a point by the solver.
THIN = 1e-9

#: Coordinates P(phi) depends on by default (measured: docs/pdlf.md).
DEFAULT_P_COORDS = {"physical": ("beta", "minv", "k"), "paper": ("minv", "k")}

_SLACK = ("free", "plain")


@dataclass
class PDLFResult:
    """Outcome of :func:`solve_pdlf` on one phi box.

    Attributes
    ----------
    status : {"certified", "infeasible", "unverified"}
        ``certified`` only if the solver returned ``optimal`` and :func:`verify_pdlf`
        passed; ``infeasible`` if Clarabel reported the LMIs infeasible.
    P0 : (n, n) ndarray or None
    Pk : dict coord -> (n, n) ndarray
        ``P(phi) = P0 + sum_k phi_k Pk[k]`` (SI, phi units); zero for coordinates P
        does not depend on.
    Mk : dict coord -> (n, n) ndarray
        Slack matrices of the convexity conditions (SI; multiplied by ``delta_k``).
    decay_rate : float
        Exactly verified decay rate [1/s] (NaN if not certified).
    margin : float
        Float estimate of the worst relative margin (reporting).
    """

    status: str
    reason: str
    P0: np.ndarray | None
    Pk: dict
    Mk: dict
    decay_rate: float
    phi_box: dict
    eps: float
    p_coords: tuple
    slack: str
    scaling: dict
    n_solves: int
    solve_seconds: float
    verify_seconds: float
    solver_status: str
    iterations: int | None = None
    tau: float = float("nan")
    verification: PDLFVerification | None = None
    solver_seconds: float = 0.0
    gamma: float = float("nan")

    @property
    def certified(self) -> bool:
        return self.status == "certified"


@dataclass(frozen=True)
class RoaTarget:
    """Region-of-attraction constraints for :func:`solve_pdlf` (SI error coordinates).

    With ``V = e^T P(phi) e`` the solver imposes, at every corner ``v`` of the coordinates P
    depends on, ``P(v) >= c_k c_k^T / b_k^2`` for every face (Schur complement of
    ``[[b_k^2, c_k^T], [c_k, P(v)]] >= 0``: ``{V <= 1}`` lies in ``c_k^T e <= b_k``) and
    ``e0_j^T P(v) e0_j <= gamma`` for every listed initial error, and minimizes
    ``gamma + reg tau``. So ``gamma <= 1`` means (to solver accuracy) that every ``e0_j`` lies
    in ``{V <= 1}`` inside the faces at every corner. The exact decision is made elsewhere
    (:func:`certify.bounds.pdlf_box_bound`).

    Attributes
    ----------
    faces : tuple of (c, b)
        ``c`` an (n,) vector, ``b > 0`` the worst-case face offset over the box [m or Pa].
    e0 : tuple of (n,) vectors
        Initial errors [SI], e.g. ``-x_pd [1, 0, kappa, 0, ...]`` at both ends of kappa.
    gamma_max : float or None
        If given, also impose ``gamma <= gamma_max`` (default: gamma is only minimized).
    reg : float
        Weight of ``tau`` (``Q(v) <= tau I``, scaled) in the objective (bounds the condition number).
    step : float
        The design step [m] (recorded only).
    ps_slopes : tuple of float, optional
        Per face, ``d b / d P_s`` [-] (``f`` for a ``P_L`` face, 0 for ``x_p``). The offsets ``b`` are the
        worst case over the box, at ``P_s = ps_ref`` [Pa] and ``kappa = kappa_ref`` [Pa/m]; when
        ``sqrtPs = sqrt(P_s - pr)`` is a P coordinate, each corner ``v`` of the P coordinates gets its own
        ``b + slope (P_s(v) - ps_ref)``, as the exact test takes it (:func:`certify.bounds.pdlf_box_bound`,
        ``per_corner``; docs/roa.md Sec. 3). None: every corner keeps the worst case.
    kappa_slopes : tuple of float, optional
        Per face, ``d b / d kappa`` [m] (``-S`` for the upper ``P_L`` face): likewise, when ``k`` is a P
        coordinate, ``+ slope (k(v) / area - kappa_ref)`` at each corner (``kappa_ref`` the box's largest kappa).
    ps_ref, pr : float
        [Pa], see ``ps_slopes``.
    kappa_ref, area : float
        [Pa/m], [m^2], see ``kappa_slopes``.
    """

    faces: tuple
    e0: tuple
    gamma_max: float | None = None
    reg: float = 1e-5
    step: float = float("nan")
    ps_slopes: tuple | None = None
    ps_ref: float = float("nan")
    pr: float = 0.0
    kappa_slopes: tuple | None = None
    kappa_ref: float = float("nan")
    area: float = float("nan")

    def check(self, n: int) -> None:
        if not self.faces or not self.e0:
            raise ValueError("RoaTarget: `faces` and `e0` must be non-empty")
        for c, b in self.faces:
            c = np.asarray(c, dtype=np.float64)
            if c.shape != (n,) or not np.all(np.isfinite(c)) or not np.any(c != 0.0):
                raise ValueError(f"RoaTarget: face normal must be a finite non-zero ({n},) vector, got {c!r}")
            if not (math.isfinite(b) and b > 0.0):
                raise ValueError(f"RoaTarget: face offset must be finite and > 0 [m or Pa], got {b!r} "
                                 f"(the equilibrium is on or outside the validity region)")
        for e in self.e0:
            e = np.asarray(e, dtype=np.float64)
            if e.shape != (n,) or not np.all(np.isfinite(e)):
                raise ValueError(f"RoaTarget: initial error must be a finite ({n},) vector, got {e!r}")
        if not (math.isfinite(self.reg) and self.reg >= 0.0):
            raise ValueError(f"RoaTarget: `reg` must be finite and >= 0, got {self.reg!r}")
        if self.ps_slopes is not None:
            if len(self.ps_slopes) != len(self.faces) or not all(math.isfinite(v) and v >= 0.0 for v in self.ps_slopes):
                raise ValueError(f"RoaTarget: `ps_slopes` must give one finite slope >= 0 per face, got "
                                 f"{self.ps_slopes!r} for {len(self.faces)} faces")
            if not (math.isfinite(self.ps_ref) and self.ps_ref > 0.0 and math.isfinite(self.pr) and self.pr >= 0.0):
                raise ValueError(f"RoaTarget: `ps_ref` must be finite and > 0 and `pr` finite and >= 0 [Pa], got "
                                 f"{self.ps_ref!r}, {self.pr!r}")
        if self.kappa_slopes is not None:
            if len(self.kappa_slopes) != len(self.faces) or not all(math.isfinite(v) and v <= 0.0 for v in self.kappa_slopes):
                raise ValueError(f"RoaTarget: `kappa_slopes` must give one finite slope <= 0 per face, got "
                                 f"{self.kappa_slopes!r} for {len(self.faces)} faces")
            if not (math.isfinite(self.kappa_ref) and self.kappa_ref >= 0.0 and math.isfinite(self.area)
                    and self.area > 0.0):
                raise ValueError(f"RoaTarget: `kappa_ref` must be finite and >= 0 [Pa/m] and `area` finite and > 0 "
                                 f"[m^2], got {self.kappa_ref!r}, {self.area!r}")


def _is_thin(lo, hi):
    return not hi - lo > THIN * max(abs(lo), abs(hi))


def balanced_scaling(A_stack, opts):
    """Power-of-two scaling: :func:`certify.lmi.scale_vertices`, then refined so that a common
    P of the given matrices has a unit-order diagonal (one small solve).

    Returns ``(scaling, Q)`` with Q that common P in the refined scaled coordinates, or
    ``(balancing scaling, None)`` if the small solve fails.
    """
    At, e0, k0 = scale_vertices(A_stack)
    _, Q, _ = solve_scaled(At, 0.0, 1e-6, opts)
    if Q is None or not np.all(np.diag(Q) > 0):
        return Scaling(e0, k0), None
    de = np.round(-0.5 * np.log2(np.diag(Q))).astype(int)
    r = np.ldexp(1.0, de)
    return Scaling.with_time_unit(A_stack, e0 + de), Q * r[:, None] * r[None, :]


def solve_pdlf(model: PolyModel, box: Mapping, *, p_coords=None, slack: str = "free", decay_rate: float = 0.0,
               eps: float = DEFAULT_EPS, solver_opts=None, verify: bool = True, post_decay: bool = True,
               merge: bool = True, lyap_scaling: bool = True, roa: "RoaTarget | None" = None, lift: bool = True):
    """Search a PDLF on a phi box and verify it exactly.

    Parameters
    ----------
    model : PolyModel
    box : mapping coord -> (lo, hi)
        phi box (:func:`certify.model.coords.phi_box`); every coordinate of ``model.coords``.
    p_coords : sequence of str, optional
        Coordinates P may depend on (default :data:`DEFAULT_P_COORDS` of the preset);
        coordinates with a thin interval are dropped. ``()`` is a common P.
    slack : {"free", "plain"}
        Convexity conditions: ``"free"``: slack matrices ``M_k >= eps I`` (relaxation,
        docs/pdlf.md); ``"plain"``: the multi-convexity of Gahinet et al. with the fixed
        ``M_k = 2 eps I`` (so that ``a_k + M_k >= eps I`` is a strict inequality).
    decay_rate : float
        Decay rate alpha imposed in the LMIs [1/s] (default 0).
    eps : float
        Strictness margin of every LMI (scaled coordinates, ``Q(v) >= I``).
    solver_opts : dict, optional
        Clarabel settings overriding :data:`certify.conic.DEFAULT_SOLVER_OPTS`.
    verify : bool
        Run :func:`verify_pdlf` (default; without it nothing is certified).
    post_decay : bool
        After the solve, try to verify the larger decay rate implied by the margins.
    merge : bool
        Use the product structure of :func:`merge_pairs` (fewer corner LMIs).
    lyap_scaling : bool
        Refine the state scaling with a common P at the box centre.
    lift : bool
        Give Q(v) at each corner v of the P coordinates its own matrix variable, tied to the affine
        coefficients by equality rows (default). The same problem with a sparser KKT system: every
        corner LMI then touches 36 + 180 instead of 398 variables (Table 4, ROA mode); measured 1.2-1.6x
        faster solves with the same iterations and optimum to 4 digits (docs/pdlf.md). False: the
        coefficient form.
    roa : RoaTarget, optional
        Region-of-attraction constraints (docs/roa.md Sec. 8): at every corner ``v`` of the
        P coordinates ``P(v) >= c_k c_k^T / b_k^2`` (``{V <= 1}`` inside the faces) and
        ``e0_j^T P(v) e0_j <= gamma``; the objective becomes ``gamma + reg tau`` and the
        normalization ``Q(v) >= I`` becomes ``Q(v) >= eps I`` (the ROA constraints fix the
        scale of P). The solver's ``gamma`` is returned in :attr:`PDLFResult.gamma`; the
        exact ROA decision is :func:`certify.bounds.pdlf_box_bound` on the result.

    Returns
    -------
    PDLFResult
    """
    if roa is not None and not isinstance(roa, RoaTarget):
        raise ValueError(f"`roa` must be a RoaTarget or None, got {type(roa).__name__}")
    if slack not in _SLACK:
        raise ValueError(f"`slack` must be one of {_SLACK}, got {slack!r}")
    eps = float(eps)
    if not (math.isfinite(eps) and eps > 0.0):
        raise ValueError(f"`eps` must be finite and > 0, got {eps!r}")
    n = model.n
    fb = full_box(model, box)
    for c in model.coords:
        lo, hi = fb[c]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"box of `{c}` must be finite with lo <= hi, got {box[c]!r}")
    if p_coords is None:
        p_coords = DEFAULT_P_COORDS[model.preset]
    unknown = set(p_coords) - set(model.coords)
    if unknown:
        raise ValueError(f"`p_coords` must be coordinates of the model {model.coords}, got {sorted(unknown)}")
    opts = conic.solver_options(solver_opts)
    # thin intervals are a point for the solver (the exact verification checks both ends)
    thin = {c for c in model.coords if _is_thin(*fb[c])}
    fs = dict(fb)
    for c in thin:
        mid = 0.5 * (fb[c][0] + fb[c][1])
        fs[c] = (mid, mid)
    pc = tuple(c for c in model.coords if c in set(p_coords) and c not in thin and model.depends_on(c))
    merged = merge_pairs(model, pc, fb) if merge else []
    cen = {c: 0.5 * (fs[c][0] + fs[c][1]) for c in model.coords}
    rad = {c: 0.5 * (fs[c][1] - fs[c][0]) for c in model.coords}
    names = [v for v in corner_names(model, pc) if not (v in thin)]
    fixed = {c: cen[c] for c in model.coords}
    corners = points(names, fs, merged, fixed)
    Acorn = np.array([model.evaluate(v) for v in corners])
    t_start = time.perf_counter()
    if lyap_scaling:
        centre = dict(fixed)
        sv = points(list(model.svars), fs, [], centre)
        sc, _ = balanced_scaling(np.array([model.evaluate(v) for v in sv]), opts)
    else:
        sc = Scaling(*scale_vertices(Acorn)[1:])
    At = sc.A(Acorn)
    bld = conic.Builder(n)
    B = bld.B
    q0 = bld.matrix_var()
    qv = {c: bld.matrix_var() for c in pc}
    mv = {c: bld.matrix_var() for c in pc} if slack == "free" else {}
    tau = bld.scalar_var()
    gam = bld.scalar_var() if roa is not None else None
    alpha_t = math.ldexp(float(decay_rate), -sc.k)
    Mfix = 2.0 * eps if slack == "plain" else 0.0

    def tvals(v):
        return [0.0 if rad[c] == 0 else (v[c] - cen[c]) / rad[c] for c in pc]

    lifted = {}
    eye_m = np.eye(B.m)

    def pblocks(tv, G):
        """Blocks of ``G`` applied to Q(v) = Q0 + sum t_c Q_c: on the coefficients, or (``lift``) on one
        matrix variable per corner v, tied to the coefficients by equalities."""
        if not lift:
            return [(q0, G)] + [(qv[c], t * G) for c, t in zip(pc, tv) if t != 0.0]
        key = tuple(float(t) for t in tv)
        if key not in lifted:
            y = bld.matrix_var()
            bld.eq([(y, eye_m), (q0, -eye_m)] + [(qv[c], -t * eye_m) for c, t in zip(pc, tv) if t != 0.0], B.m)
            lifted[key] = y
        return [(lifted[key], G)]

    # ROA data in scaled coordinates: P = D^-1 Q D^-1 / sigma (sigma a power of two), so that
    # P >= c c^T / b^2  <=>  Q >= ch ch^T with ch = sqrt(sigma) D c / b, and
    # e0^T P e0 = eh^T Q eh with eh = D^-1 e0 / sqrt(sigma)
    sigma = 1.0
    if roa is not None:
        roa.check(n)
        dc = [np.asarray(c, dtype=np.float64) * sc.s for c, _ in roa.faces]
        sigma = math.ldexp(1.0, int(round(math.log2(min(b * b / float(v @ v) for v, (_, b) in zip(dc, roa.faces))))))
        ch = [math.sqrt(sigma) * v / b for v, (_, b) in zip(dc, roa.faces)]
        per_ps = roa.ps_slopes is not None and "sqrtPs" in pc
        per_k = roa.kappa_slopes is not None and "k" in pc

        def corner_faces(v):
            """The scaled face vectors at the P corner v (own P_s and kappa offsets, or the worst case)."""
            if not (per_ps or per_k):
                return ch
            out = []
            for i, (w, (_, b)) in enumerate(zip(dc, roa.faces)):
                if per_ps:
                    b += roa.ps_slopes[i] * max(v["sqrtPs"] ** 2 + roa.pr - roa.ps_ref, 0.0)
                if per_k:
                    b += roa.kappa_slopes[i] * min(v["k"] / roa.area - roa.kappa_ref, 0.0)
                out.append(math.sqrt(sigma) * w / b)
            return out
        eh = [np.asarray(e, dtype=np.float64) / sc.s / math.sqrt(sigma) for e in roa.e0]
        g_e = [np.einsum("ij,qij->q", np.outer(e, e), B.E)[None, :] for e in eh]
    qlow = eps if roa is not None else 1.0
    # (1) qlow I <= Q(v) <= tau I at the corners of the P coordinates (qlow = 1, or eps with the ROA
    #     constraints, which fix the scale); ROA: Q(v) >= ch ch^T, gamma >= eh^T Q(v) eh
    for v in points(list(pc), fs, [], fixed):
        tv = tvals(v)
        pos = pblocks(tv, B.S_id)
        bld.lmi(pos, -qlow * np.eye(n))
        bld.lmi(pblocks(tv, -B.S_id) + [(tau, B.s_I[:, None])], np.zeros((n, n)))
        if roa is not None:
            for h in corner_faces(v):
                bld.lmi(pos, -np.outer(h, h))
            for g in g_e:
                bld.nonneg([(gam, np.ones((1, 1)))] + pblocks(tv, -g), 0.0)
    if roa is not None and roa.gamma_max is not None:
        bld.nonneg([(gam, -np.ones((1, 1)))], float(roa.gamma_max))
    # (2) corner Lyapunov LMIs: -(At^T Q + Q At + 2 alpha Q + sum M) - eps I >= 0
    lyap = B.lyap(At) + (2.0 * alpha_t) * B.S_id
    constM = -(eps + len(pc) * Mfix) * np.eye(n)
    for v, Lb in zip(corners, lyap):
        blocks = pblocks(tvals(v), -Lb)
        blocks += [(mv[c], -B.S_id) for c in mv]
        bld.lmi(blocks, constM)
    # (3) convexity along each P coordinate: a_k + M_k >= eps I, M_k >= eps I
    n_mc = 0
    for c in pc:
        dterms = model.derivative(c)
        dn = [v for v in corner_names(model, (), dterms) if v != c and v not in thin]
        for v in points(dn, fs, merged, fixed):
            G = sc.A(model.evaluate(v, dterms) * rad[c])
            blocks = [(qv[c], B.lyap(G))]
            if c in mv:
                blocks.append((mv[c], B.S_id))
            bld.lmi(blocks, (Mfix - eps) * np.eye(n))
            n_mc += 1
        if c in mv:
            bld.lmi([(mv[c], B.S_id)], -eps * np.eye(n))
    A, b, cones = bld.assemble()
    cvec = np.zeros(bld.nvar)
    if roa is None:
        cvec[tau] = 1.0
    else:
        cvec[gam] = 1.0
        cvec[tau] = float(roa.reg)
    t0 = time.perf_counter()
    st, x, info = conic.solve(A, b, cvec, cones, opts)
    t_solve = time.perf_counter() - t0
    n_cones = sum(1 for kind, _ in cones if kind == "psd")
    scaling = {"state_exponents": [int(v) for v in sc.e], "time_exponent": int(sc.k),
               "n_cones": int(n_cones), "n_vars": int(bld.nvar), "n_mc": int(n_mc),
               "merged": [list(p) for p in merged], "thin": sorted(thin)}
    if roa is not None:
        scaling["roa_sigma_exponent"] = int(round(math.log2(sigma)))
    gamv = float("nan")

    def res(status, reason, P0=None, Pk=None, Mk=None, dr=float("nan"), ver=None, vsec=0.0, tauv=float("nan")):
        return PDLFResult(status=status, reason=reason, P0=P0, Pk=Pk or {}, Mk=Mk or {}, decay_rate=dr,
                          phi_box={c: fb[c] for c in model.coords}, eps=eps, p_coords=pc, slack=slack,
                          scaling=scaling, n_solves=1, solve_seconds=time.perf_counter() - t_start,
                          verify_seconds=vsec, solver_status=st, iterations=info.get("iterations"), tau=tauv,
                          verification=ver, solver_seconds=t_solve, gamma=gamv)

    if x is None or not np.all(np.isfinite(x)) or st not in conic.SOLUTION_STATUSES:
        why = f"solver returned {st}" + (f": {info['error']}" if "error" in info else "")
        return res("infeasible" if st == "infeasible" else "unverified", why)
    m = B.m
    Q0 = B.smat(x[q0:q0 + m])
    Q = {c: B.smat(x[qv[c]:qv[c] + m]) for c in pc}
    Mt = {c: B.smat(x[mv[c]:mv[c] + m]) for c in mv}
    if slack == "plain":
        Mt = {c: Mfix * np.eye(n) for c in pc}
    # back to SI phi coordinates: Q(t) = Q0 + sum t_c Q_c with t_c = (phi_c - cen_c) / rad_c
    P0t = Q0.copy()
    for c in pc:
        P0t = P0t - (cen[c] / rad[c]) * Q[c]
    P0 = conic.mirror(sc.P_si(P0t) / sigma)
    Pk = {c: np.zeros((n, n)) for c in model.coords}
    Mk = {c: np.zeros((n, n)) for c in model.coords}
    for c in pc:
        Pk[c] = conic.mirror(sc.P_si(Q[c] / rad[c]) / sigma)
        Mk[c] = conic.mirror(sc.L_si(Mt[c] / (rad[c] * rad[c])) / sigma)
    tauv = float(x[tau])
    if roa is not None:
        gamv = float(x[gam])
    if not verify:
        return res("unverified", "not verified (verify=False)", P0, Pk, Mk, tauv=tauv)
    t1 = time.perf_counter()
    dr_try = float(decay_rate)
    if post_decay:
        # eps I <= -(L + 2 alpha Q + sum M) and Q <= tau I imply a further eps / (2 tau) (scaled)
        dr_try = float(decay_rate) + 0.5 * math.ldexp(eps / (2.0 * max(tauv, 1.0)), sc.k)
    why = rigor_reason(model)
    if why:
        return res("unverified", f"exact verification failed: {why}", P0, Pk, Mk, tauv=tauv)
    rad = term_radius(model)
    ver = verify_pdlf(model, fb, P0, Pk, Mk, decay_rate=dr_try, merged=merged, term_radius=rad)
    if not ver.decay_rate_verified and dr_try != decay_rate:
        ver = verify_pdlf(model, fb, P0, Pk, Mk, decay_rate=float(decay_rate), merged=merged, term_radius=rad)
    vsec = time.perf_counter() - t1
    if ver.ok and ver.decay_rate_verified:
        return res("certified", "", P0, Pk, Mk, ver.decay_rate, ver, vsec, tauv)
    return res("unverified", f"exact verification failed: {ver.reason}", P0, Pk, Mk, ver=ver, vsec=vsec, tauv=tauv)
