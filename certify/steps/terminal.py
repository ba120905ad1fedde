"""The terminal set of a step certificate: a sublevel set of an exactly verified common P around the target.

For a parameter box B and a step x_pd, the terminal region is ``R_T = {x_pd - X <= x_p <= x_pd + X,
|P_L| <= f P_s}`` (:class:`certify.model.sector.Region`); the T-S vertex model of the reduced loop on
``R_T`` over B (:func:`certify.model.tsmodel.qft_vertices`, physical sectors) gets a common P
(:func:`certify.lmi.certify_cqlf`: exact verification with the rounding radius). ``c`` is the exact
worst-case level over B with ``{e : e^T P e <= c}`` inside ``R_T(theta)`` (:func:`certify.bounds.cqlf_box_bound`).
By docs/roa.md Sec. 1 every reduced-model trajectory whose error ``e = x - x_eq(theta)`` enters that set
stays in it and converges to ``x_eq(theta) = [x_pd, 0, k x_pd / A, 0, ...]`` (constant theta in B).

:func:`inclusion` decides exactly whether a box of states lies in the set for every theta in B: the
error box is ``[lo - max x_eq, hi - min x_eq]`` (x_eq moves only in P_L, linearly in k), and the maximum
of the convex ``e^T P e`` over a box is attained at a vertex (all 2^n vertices, rational arithmetic).

:func:`full_terminal` is the terminal set of the full model (Eq. 52, double rod): the same ``P`` on a smaller
level ``c_f`` and a band ``|P_1 + P_2 - P_s - P_r| <= sigma_T`` of the state the reduced model does not have
(docs/steps.md Sec. 6 has the theorem and its proof).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from certify.exact.dyadic import ceil_float, floor_float, sqrt_bound
from certify.model.sector import Region

__all__ = ["terminal_region", "terminal_certificate", "terminal_level", "inclusion", "error_box_inclusion",
           "check_record_terminal", "check_full_record_terminal", "terminal_set", "record_pl_frac",
           "parallelotope_inclusion", "shaped_terminal",
           "DEFAULT_HALF_WIDTH",
           "full_terminal", "FullTerminal", "FULL_ENTRY_SHARE", "FULL_BANDS", "full_band",
           "full_terminal_set", "exact_pair", "check_record_claims"]

#: Half-width X [m] of the terminal region's x_p interval around the target.
DEFAULT_HALF_WIDTH = 0.005


def terminal_region(x_pd: float, half_width: float = DEFAULT_HALF_WIDTH, pl_frac: float = 2.0 / 3.0) -> Region:
    """``x_pd - X <= x_p <= x_pd + X``, ``|P_L| <= f P_s`` [m, -]."""
    return Region(xp=(float(x_pd) - float(half_width), float(x_pd) + float(half_width)), pl_frac=float(pl_frac))


def _vertex_model(box: dict, region: Region, *, base, controller):
    from certify.model.tsmodel import qft_vertices

    return qft_vertices(dict(box), preset="physical", region=region, base=base, controller=controller)


def terminal_certificate(box: dict, region: Region, *, base, controller):
    """A ``cqlf`` certificate (common P, exact verification) of the reduced loop on ``region`` over ``box``."""
    from certify.lmi import certify_cqlf

    return certify_cqlf(_vertex_model(box, region, base=base, controller=controller))


def terminal_level(P, region: Region, box: dict, A: float, x_pd: float) -> Fraction:
    """Exact worst-case level c over the box (0 if the equilibrium leaves the region for some theta)."""
    from certify.bounds import cqlf_box_bound

    return cqlf_box_bound(P, region=region, ranges=box, A=A).c_star(x_pd)   # Condition.level: 0 if b < 0


def terminal_set(box: dict, x_pd: float, opts, *, base, controller) -> tuple:
    """The terminal set of a box for the step ``x_pd`` [m]: ``(f, P, c, reason)`` for the first candidate f of
    ``opts.pl_fracs`` (:class:`certify.steps.solve.StepOptions`) whose region has an exactly verified common P
    over the box and a positive exact level c; ``(None, None, None, reason)`` when none has (the reason names
    every f tried)."""
    tried = []           # (f, why) of every candidate that gave no set
    leaves = "the equilibrium leaves the terminal region"
    for f in opts.pl_fracs:
        region = terminal_region(x_pd, opts.half_width, f)
        term = terminal_certificate(box, region, base=base, controller=controller)
        if term.status != "certified":
            tried.append((f, term.status))
            continue
        P = np.array(term.P, dtype=np.float64)
        c = terminal_level(P, region, box, base.A, x_pd)
        if c <= 0:
            tried.append((f, leaves))
            continue
        return f, P, c, term
    if len(tried) == 1 and tried[0][1] == leaves:       # one f: the reason as it always read
        return None, None, None, f"terminal set: {leaves}"
    return None, None, None, ("terminal set: no exactly verified common P on the region around the target ("
                              + "; ".join(f"f = {f:g}: {why}" for f, why in tried) + ")")


#: Strictness margins of the vertex LMIs of :func:`shaped_terminal` (scaled coordinates), tried in turn.
SHAPED_EPS = (1e-7, 1e-6, 1e-5)
#: Weight of t (P_hat <= t I) in its objective gamma + REG t (bounds the condition number; as certify.roa.design).
SHAPED_REG = 1e-5


def shaped_terminal(box: dict, x_pd: float, pl_frac: float, half_width: float, points, *, base, controller) -> dict:
    """A common P shaped for one error set: the terminal set that best holds ``points`` (m x n errors ``e = x -
    x_eq``, e.g. the vertices of a parallelotope around the tube's error at a time T).

    Solves, in the power-of-two scaled coordinates of :func:`certify.lmi.scale_vertices` (the ROA design LMI of
    :func:`certify.roa.design.design_roa`, Boyd et al. 1994 Sec. 5.2, with the points in place of the initial
    error)::

        min gamma + reg t  s.t.  At^T Ph + Ph At <= -eps I (every vertex of the region's T-S model over the box),
                                 Ph <= t I, (Ph^-1)_ii <= b_i^2 (i = x_p, P_L: the region's nearest faces),
                                 p^T Ph p <= gamma (every point, scaled)

    so that ``{V <= 1}`` lies in the region and ``max V(points) = gamma``. The solution is mapped back exactly
    (powers of two), verified exactly (:func:`certify.exact.checks.verify_cqlf`) and its exact level c over the
    box computed (:func:`terminal_level`); float proposes, the caller decides the inclusion exactly. Returns
    ``{"P", "c", "gamma", "reason"}`` (``P`` None and ``reason`` why when no verified P came out).
    """
    import cvxpy as cp

    from certify.bounds import STATE_PL, STATE_XP
    from certify.conic import DEFAULT_SOLVER_OPTS, mirror, solve_cvxpy
    from certify.exact.checks import verify_cqlf
    from certify.lmi import scale_vertices
    from certify.model.rebuild import vertex_radius

    region = terminal_region(x_pd, half_width, pl_frac)
    model = _vertex_model(box, region, base=base, controller=controller)
    V = model.vertices
    n = V.shape[1]
    pts = np.asarray(points, dtype=np.float64).reshape(-1, n)
    out = {"P": None, "c": Fraction(0), "gamma": math.inf, "reason": ""}
    if not np.all(np.isfinite(pts)):
        out["reason"] = "the error points are not finite"
        return out
    Vu = np.unique(V.reshape(V.shape[0], -1), axis=0).reshape(-1, n, n)
    At, e, _k = scale_vertices(Vu)
    d = np.ldexp(1.0, e)
    bx = float(half_width)
    bp = min(float(pl_frac) * float(box["Ps"][0]) - float(kk) * float(x_pd) / base.A for kk in box["k"])
    if not (bx > 0.0 and bp > 0.0):
        out["reason"] = "the equilibrium leaves the terminal region"
        return out
    bsq = (bx * bx / d[STATE_XP] ** 2, bp * bp / d[STATE_PL] ** 2)
    sigma = 2.0 ** round(math.log2(min(bsq)))
    S = pts / d[None, :] / math.sqrt(sigma)
    I = np.eye(n)
    reasons = []
    for eps in SHAPED_EPS:
        Ph, gamma, t = cp.Variable((n, n), symmetric=True), cp.Variable(), cp.Variable()
        cons = [Ph << t * I] + [a.T @ Ph + Ph @ a + eps * I << 0 for a in At]
        for b2, idx in zip(bsq, (STATE_XP, STATE_PL)):
            ei = I[idx][None, :]
            cons.append(cp.bmat([[np.array([[b2 / sigma]]), ei], [ei.T, Ph]]) >> 0)
        cons.append(cp.sum(cp.multiply(S @ Ph, S), axis=1) <= gamma)
        prob = cp.Problem(cp.Minimize(gamma + SHAPED_REG * t), cons)
        status, info = solve_cvxpy(prob, dict(DEFAULT_SOLVER_OPTS), warm_start=False)
        if Ph.value is None or not str(status).startswith("optimal") or not np.all(np.isfinite(Ph.value)):
            reasons.append(f"eps {eps:g}: {status}")
            continue
        Pm = mirror(np.array(Ph.value, dtype=np.float64))
        P = Pm / d[:, None] / d[None, :] / sigma                      # exact: powers of two
        ver = verify_cqlf(P, V, symmetrize=False, radius=vertex_radius(model))
        if not ver.ok:
            reasons.append(f"eps {eps:g}: {ver.reason}")
            continue
        c = terminal_level(P, region, box, base.A, x_pd)
        if c <= 0:
            reasons.append(f"eps {eps:g}: the equilibrium leaves the terminal region")
            continue
        vals = np.einsum("ki,ij,kj->k", pts, P, pts)
        return {"P": P, "c": c, "gamma": float(np.max(vals) / float(c)), "reason": ""}
    out["reason"] = "shaped terminal P: " + "; ".join(reasons)
    return out


def record_pl_frac(rec: dict, opts) -> tuple:
    """``(f, reason)``: the terminal fraction f [-] a record used, which must be one of the recipe's candidates
    (``opts.pl_fracs``; a file written before the column is read with the recipe's one f)."""
    f = rec.get("pl_frac", math.nan)
    f = math.nan if f is None else float(f)
    if math.isnan(f):
        return None, f"the record names no terminal fraction pl_frac (the recipe's: {list(opts.pl_fracs)})"
    if f not in opts.pl_fracs:
        return None, f"the record's terminal fraction pl_frac = {f!r} is not one of the recipe's {list(opts.pl_fracs)}"
    return f, ""


def check_record_terminal(rec: dict, box: dict, *, base, controller, opts) -> tuple:
    """``(reason, c)``: the record's terminal P verified exactly on the rebuilt vertex model of the region around
    its target over ``box``, ``c`` its exact level; the record's ``c`` and ``T`` must be the re-derived level
    (rounded down) and the end of its tube. ``reason`` is "" when all hold (either engine)."""
    from certify.exact.checks import verify_cqlf
    from certify.model.rebuild import vertex_radius
    from certify.model.tsmodel import qft_vertices

    x_pd = float(rec["x_pd"])
    f, why = record_pl_frac(rec, opts)
    if why:
        return why, None
    region = terminal_region(x_pd, opts.half_width, f)
    model = qft_vertices(box, preset="physical", region=region, base=base, controller=controller)
    ver = verify_cqlf(rec["P"], model.vertices, symmetrize=False, radius=vertex_radius(model))
    if not ver.ok:
        return f"terminal P: {ver.reason}", None
    c = terminal_level(rec["P"], region, box, base.A, x_pd)
    why = check_record_claims(rec, c, "P")
    return (why, None) if why else ("", c)


def check_record_claims(rec: dict, c: Fraction, what: str) -> str:
    """"" or why the record's own claims (reported by step_summary and terminal()) are not the re-derived ones: its
    level ``c`` must be the exact level ``c`` of its terminal matrix (``what``) rounded down, its entry time ``T``
    the end of its tube."""
    from certify.exact.dyadic import floor_float

    if not float(rec["c"]) == floor_float(c):
        return (f"the record's terminal level c = {rec['c']!r} is not the exact level of its {what} on the region "
                f"(rounded down: {floor_float(c)!r})")
    if not float(rec["T"]) == float(rec["t"][-1]):
        return f"the record's entry time T = {rec['T']!r} s is not the end of its tube ({float(rec['t'][-1])!r} s)"
    return ""


def _error_box(lo, hi, x_pd: float, box: dict, A: float):
    """Exact error box [lo - max x_eq, hi - min x_eq] as Fractions (x_eq: Eq. 64)."""
    s = Fraction(float(x_pd))
    Af = Fraction(float(A))
    k_lo, k_hi = Fraction(float(box["k"][0])), Fraction(float(box["k"][1]))
    elo = [Fraction(float(v)) for v in lo]
    ehi = [Fraction(float(v)) for v in hi]
    elo[0] -= s
    ehi[0] -= s
    p_lo, p_hi = sorted((k_lo * s / Af, k_hi * s / Af))
    elo[2] -= p_hi
    ehi[2] -= p_lo
    return elo, ehi


def exact_pair(P) -> tuple:
    """``(float array, exact rows)`` of a P given as floats (each a dyadic rational, used exactly) or as rows of
    Fractions (e.g. a corner of a parameter-dependent P, :class:`PdlfTerminal`; the float copy only orders tests)."""
    if isinstance(P, (list, tuple)) and P and isinstance(P[0][0], Fraction):
        return np.array([[float(v) for v in row] for row in P]), P
    Pa = np.asarray(P, dtype=np.float64)
    return Pa, [[Fraction(float(v)) for v in row] for row in Pa]


class _VertexForm:
    """Exact ``y^T Q y`` at the vertices of a box ``lo <= y <= hi`` in integer arithmetic (the same values as in
    Fractions, without a gcd per operation): ``Q = N / D`` and ``y = Y / M`` with integer ``N``, ``Y`` and the
    least common denominators ``D``, ``M``, so ``y^T Q y = (Y^T N Y) / scale``, ``scale = D M^2``. A vertex is
    given by its bits (1: ``hi``); values are compared as integers on the common scale."""

    def __init__(self, Q, lo, hi):
        D = 1
        for row in Q:
            for v in row:
                D = math.lcm(D, v.denominator)
        self.N = [[v.numerator * (D // v.denominator) for v in row] for row in Q]
        lo = [Fraction(v) for v in lo]
        hi = [Fraction(v) for v in hi]
        M = 1
        for v in lo + hi:
            M = math.lcm(M, v.denominator)
        self.lo = [v.numerator * (M // v.denominator) for v in lo]
        self.hi = [v.numerator * (M // v.denominator) for v in hi]
        self.scale = D * M * M

    def value(self, bits) -> int:
        """``Y^T N Y`` at the vertex ``bits`` (``y^T Q y`` times :attr:`scale`)."""
        y = [h if b else lo for b, lo, h in zip(bits, self.lo, self.hi)]
        s = 0
        for yi, row in zip(y, self.N):
            if yi:
                acc = 0
                for a, yj in zip(row, y):
                    acc += a * yj
                s += yi * acc
        return s

    def exceeds(self, s: int, c: Fraction) -> bool:
        """Is the value ``s / scale`` above ``c``?"""
        return s * c.denominator > c.numerator * self.scale

    def fraction(self, s: int) -> Fraction:
        return Fraction(s, self.scale)


def inclusion(P, c: Fraction, lo, hi, x_pd: float, box: dict, A: float, *, quick: bool = False) -> tuple[bool, float]:
    """Is every ``x`` in the box ``[lo, hi]`` [SI] inside ``{e^T P e <= c}`` for every theta in ``box``?

    Returns (decided exactly, the float ratio max e^T P e / c for reporting). With ``quick`` the vertex
    whose float value is largest is evaluated exactly first: if it already exceeds ``c`` the answer is
    "no" (exactly, from that vertex alone) and the ratio returned is that vertex's, a lower bound of the
    maximum's; otherwise, and always without ``quick``, every vertex is evaluated exactly. The decision
    is the same either way.
    """
    elo, ehi = _error_box(lo, hi, x_pd, box, A)
    return error_box_inclusion(P, c, elo, ehi, quick=quick)


def error_box_inclusion(P, c: Fraction, elo, ehi, *, quick: bool = False) -> tuple[bool, float]:
    """Is every error ``e`` in the box ``[elo, ehi]`` (floats or Fractions, the model's state order) inside
    ``{e^T P e <= c}``? Decided exactly at the 2^n vertices (the maximum of the convex form over a box is at
    one); ``quick`` as in :func:`inclusion`. Returns (decided exactly, the float ratio max e^T P e / c)."""
    Pa, Pf = exact_pair(P)
    elo = [Fraction(v) for v in elo]
    ehi = [Fraction(v) for v in ehi]
    if any(a > b for a, b in zip(elo, ehi)):
        raise ValueError("error box: every lower bound must be <= its upper bound")
    n = len(elo)
    if c <= 0:
        return False, float("inf")
    vertices = list(itertools.product((0, 1), repeat=n))
    form = _VertexForm(Pf, elo, ehi)
    if quick:
        bits = np.array(vertices, dtype=bool)
        E = np.where(bits, np.array([float(v) for v in ehi]), np.array([float(v) for v in elo]))
        vf = np.einsum("ki,ij,kj->k", E, Pa, E)
        k = int(np.argmax(np.where(np.isfinite(vf), vf, np.inf)))
        v = form.value(vertices[k])
        if form.exceeds(v, c):
            return False, float(form.fraction(v) / c)
    worst = max(0, max(form.value(bits) for bits in vertices))
    return not form.exceeds(worst, c), float(form.fraction(worst) / c)


def _exact_inverse(Tf: list) -> list | None:
    """The exact inverse of a square matrix of Fractions (Gauss-Jordan), None if it is singular."""
    n = len(Tf)
    M = [list(row) + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(Tf)]
    for col in range(n):
        piv = next((r for r in range(col, n) if M[r][col] != 0), None)
        if piv is None:
            return None
        M[col], M[piv] = M[piv], M[col]
        inv = 1 / M[col][col]
        M[col] = [v * inv for v in M[col]]
        for r in range(n):
            if r != col and M[r][col] != 0:
                fac = M[r][col]
                M[r] = [a - fac * b for a, b in zip(M[r], M[col])]
    return [row[n:] for row in M]


def parallelotope_inclusion(P, c: Fraction, T, ylo, yhi, *, quick: bool = False) -> tuple[bool, float]:
    """Is every error ``e`` with ``T e`` in the box ``[ylo, yhi]`` inside ``{e^T P e <= c}``? ``T`` a square float
    matrix (e.g. ``L^T``, ``L`` the float Cholesky factor of P: the parallelotope then has nearly the
    ellipsoid's shape; or the error set's own principal axes, :func:`certify.steps.zono.principal_axes`). The
    convex form's maximum over the parallelotope is at one of its 2^n vertices ``T^-1 y``, ``y`` a vertex of the
    box: ``T^-1`` is formed exactly (Gauss-Jordan in rationals; a singular T decides "no"), each vertex and its
    ``e^T P e`` evaluated exactly. ``quick``: first the float estimate, which must be below 1 + 1e-6 for the exact
    pass to run. Returns (decided exactly, the float ratio)."""
    Ta = np.asarray(T, dtype=np.float64)
    n = Ta.shape[0]
    ylo = np.asarray(ylo, dtype=np.float64)
    yhi = np.asarray(yhi, dtype=np.float64)
    if Ta.shape != (n, n) or ylo.shape != (n,) or yhi.shape != (n,):
        raise ValueError(f"`T` must be square and the box of T e have its {n} rows, got {Ta.shape}, {ylo.shape}")
    if not (np.all(np.isfinite(Ta)) and np.all(np.isfinite(ylo)) and np.all(np.isfinite(yhi)) and np.all(ylo <= yhi)):
        return False, float("inf")
    if c <= 0:
        return False, float("inf")
    Pa, Pf = exact_pair(P)
    bits = np.array(list(itertools.product((0, 1), repeat=n)), dtype=bool)
    Y = np.where(bits, yhi, ylo)
    try:
        E = np.linalg.solve(Ta, Y.T).T
        vf = np.einsum("ki,ij,kj->k", E, Pa, E)
        ratio = float(np.max(vf) / float(c)) if np.all(np.isfinite(vf)) else float("inf")
    except np.linalg.LinAlgError:
        ratio = float("inf")
    if quick and not ratio <= 1.0 + 1e-6:
        return False, ratio
    Ti = _exact_inverse([[Fraction(float(v)) for v in row] for row in Ta])
    if Ti is None:
        return False, float("inf")
    # e^T P e = y^T Q y with Q = T^-T P T^-1, exact
    PTi = [[sum((Pf[i][k] * Ti[k][j] for k in range(n) if Ti[k][j]), Fraction(0)) for j in range(n)] for i in range(n)]
    Q = [[sum((Ti[k][i] * PTi[k][j] for k in range(n) if Ti[k][i]), Fraction(0)) for j in range(n)] for i in range(n)]
    form = _VertexForm(Q, [float(v) for v in ylo], [float(v) for v in yhi])
    worst = 0
    order = np.argsort(-vf) if np.isfinite(ratio) else range(len(Y))
    for idx in order:
        v = form.value(bits[idx])
        if v > worst:
            worst = v
            if form.exceeds(worst, c):
                break
    return not form.exceeds(worst, c), float(form.fraction(worst) / c)


#: :func:`full_terminal`'s ``entry_share`` for a step's terminal set (both engines): the largest level whose band
#: still exceeds the drift bound (the tubes' sigma is narrow: docs/steps.md Sec. 7).
FULL_ENTRY_SHARE = 0.05


# ---- the full model (Eq. 52) -------------------------------------------------------------------------------

#: Reduced error coordinates the full-model bounds use: x_p - x_pd, P_L - k x_pd / A, x_v.
_E_XP, _E_PL, _E_XV = 0, 2, 3
#: ... and v_p (the psi band's drift bound, docs/steps.md Sec. 9.1).
_E_VP = 1
#: The coordinates a full terminal set may band (:func:`full_terminal`'s ``band``).
FULL_BANDS = ("sigma", "psi")
#: Full-model state indices of the chamber pressures P_1, P_2 (hsim.model.closed_loop.state_names("full")).
_P1, _P2 = 2, 3


@dataclass(frozen=True)
class FullTerminal:
    """The terminal set of the full model for a parameter box and a step (:func:`full_terminal`).

    ``S_f = {x : e(x)^T P e(x) <= c, |sigma(x)| <= sigma_T}``, with ``e(x)`` the reduced error of the full
    state (``P_L = P_1 - P_2``) and ``sigma = P_1 + P_2 - P_s - P_r`` [Pa]. If ``ok``, every condition of the
    theorem of docs/steps.md Sec. 6 was verified exactly: for every constant theta in ``box``, a full-model
    trajectory that is in ``S_f`` at a time t0 stays in ``{V <= c exp(-2 alpha (t - t0))} x {|sigma| <=
    sigma_bar}`` for all t >= t0 and converges to an equilibrium with ``x_p = x_pd``, ``P_1 - P_2 = k x_pd / A``
    and ``|sigma| <= sigma_bar``. The numbers are exact rationals: ``c`` [-], ``alpha`` [1/s], ``sigma_bar``,
    ``drift`` (the bound on ``|sigma(t) - sigma(t0)|``) and ``sigma_T = sigma_bar - drift`` [Pa].

    ``band = "psi"`` (docs/steps.md Sec. 9.1): the set bands ``psi = sigma - rho(x_p) P_L`` instead,
    ``S_psi = {x : e(x)^T P e(x) <= c, |psi(x)| <= sigma_T}``, ``drift`` is then the psi drift bound plus the
    largest ``|rho P_L|`` on the set, and the same conclusions hold (``|sigma| <= sigma_bar`` for all t >= t0).
    ``sigma_T`` is in both cases the entry band of the banded coordinate [Pa].
    """

    ok: bool
    reason: str
    x_pd: float
    box: dict
    P: np.ndarray | None = None
    c: Fraction = Fraction(0)
    c_reduced: Fraction = Fraction(0)
    alpha: Fraction = Fraction(0)
    sigma_bar: Fraction = Fraction(0)
    drift: Fraction = Fraction(0)
    sigma_T: Fraction = Fraction(0)
    A: float = math.nan
    Pr: float = math.nan
    info: dict = field(default_factory=dict)
    band: str = "sigma"
    V01: float = math.nan
    V02: float = math.nan

    def contains(self, lo, hi) -> tuple[bool, float]:
        """Is every full state in the box ``[lo, hi]`` [SI, full-model order] inside ``S_f`` for every theta of
        the box? Decided exactly (:func:`inclusion` on the error box, the interval of the banded coordinate in
        rationals: sigma, or psi = sigma - rho(x_p) P_L for ``band = "psi"``). Returns (decided, the float ratio
        ``max(max V / c, max |band| / sigma_T)`` for reporting). A set that is not ``ok`` contains nothing."""
        lo = [Fraction(float(v)) for v in np.asarray(lo, dtype=np.float64).ravel()]
        hi = [Fraction(float(v)) for v in np.asarray(hi, dtype=np.float64).ravel()]
        n = None if self.P is None else np.asarray(self.P).shape[0] + 1     # the error has one state less
        if len(lo) != len(hi) or (n is not None and len(lo) != n) or any(a > b for a, b in zip(lo, hi)):
            raise ValueError(f"`lo`, `hi` must be full-model state boxes ({n if n else 'n'} states: x_p, v_p, P_1, "
                             f"P_2, x_v, v_v, x_c) with lo <= hi, got lengths {len(lo)}, {len(hi)}")
        if not self.ok:
            return False, math.inf
        ps_lo, ps_hi = (Fraction(float(v)) for v in self.box["Ps"])
        pr = Fraction(float(self.Pr))
        s_lo = lo[_P1] + lo[_P2] - ps_hi - pr
        s_hi = hi[_P1] + hi[_P2] - ps_lo - pr
        pl_lo = floor_float(lo[_P1] - hi[_P2])      # outward: the float box contains the exact P_L interval
        pl_hi = ceil_float(hi[_P1] - lo[_P2])
        elo = [float(lo[0]), float(lo[1]), pl_lo] + [float(v) for v in lo[4:]]
        ehi = [float(hi[0]), float(hi[1]), pl_hi] + [float(v) for v in hi[4:]]
        if self.band == "psi":           # psi = sigma - rho(x_p) P_L, rho decreasing in x_p: exact interval product
            v01, v02, a = Fraction(float(self.V01)), Fraction(float(self.V02)), Fraction(float(self.A))
            rho = [(v02 - v01 - 2 * a * x) / (v01 + v02) for x in (hi[0], lo[0])]
            prods = [r * q for r in rho for q in (lo[_P1] - hi[_P2], hi[_P1] - lo[_P2])]
            s_lo, s_hi = s_lo - max(prods), s_hi - min(prods)
        return self._decide(elo, ehi, s_lo, s_hi)

    def contains_split(self, lo, hi, sigma_lo, sigma_hi, *, quick: bool = False) -> tuple[bool, float]:
        """:meth:`contains` for a box given as the reduced model's states ``[lo, hi]`` (x_p, v_p, P_L, x_v, v_v,
        x_c; SI) and an interval ``[sigma_lo, sigma_hi]`` [Pa] of the banded coordinate: sigma = P_1 + P_2 - P_s -
        P_r, or psi for ``band = "psi"`` (the tube's coordinates, :mod:`certify.tube.full`): no correlation between
        P_L and sigma is lost. Exact; ``quick`` decides a clear miss from one vertex first (:func:`inclusion`: the
        same decision, a lower ratio)."""
        lo = [float(v) for v in np.asarray(lo, dtype=np.float64).ravel()]
        hi = [float(v) for v in np.asarray(hi, dtype=np.float64).ravel()]
        n = None if self.P is None else np.asarray(self.P).shape[0]
        if len(lo) != len(hi) or (n is not None and len(lo) != n) or any(a > b for a, b in zip(lo, hi)) or \
                not sigma_lo <= sigma_hi:
            raise ValueError(f"`lo`, `hi` must be reduced-model state boxes ({n if n else 'n'} states: x_p, v_p, P_L, "
                             f"x_v, v_v, x_c) and sigma_lo <= sigma_hi, got lengths {len(lo)}, {len(hi)}, sigma "
                             f"[{sigma_lo!r}, {sigma_hi!r}]")
        if not self.ok:
            return False, math.inf
        return self._decide(lo, hi, Fraction(float(sigma_lo)), Fraction(float(sigma_hi)), quick=quick)

    def _decide(self, elo, ehi, s_lo, s_hi, quick: bool = False) -> tuple[bool, float]:
        s_ratio = float(max(-s_lo, s_hi) / self.sigma_T)
        ok_e, v_ratio = inclusion(self.P, self.c, elo, ehi, self.x_pd, self.box, self.A, quick=quick)
        return bool(ok_e and -self.sigma_T <= s_lo and s_hi <= self.sigma_T), max(v_ratio, s_ratio)


def _full_constants(box: dict, region: Region, base, x_pd: float) -> dict:
    """The exact constants of the drift bound (docs/steps.md Sec. 6), as Fractions."""
    F = Fraction
    A, V01, V02 = F(float(base.A)), F(float(base.V01)), F(float(base.V02))
    x_lo, x_hi = F(region.xp[0]), F(region.xp[1])
    f = F(float(region.pl_frac))
    pr = F(float(base.Pr))
    ps_lo, ps_hi = F(float(box["Ps"][0])), F(float(box["Ps"][1]))
    k_mag = max(abs(F(float(box["k"][0]))), abs(F(float(box["k"][1]))))
    v1 = {x: V01 + A * x for x in (x_lo, x_hi)}
    v2 = {x: V02 - A * x for x in (x_lo, x_hi)}
    if min(v1.values()) <= 0 or min(v2.values()) <= 0:
        raise ValueError(f"the terminal region's x_p range {region.xp!r} m must keep both chamber volumes positive")
    d_min = (ps_lo * (1 - f) - pr) / 2          # smallest orifice pressure drop where |P_L| + |sigma| <= f P_s
    return {
        "A": A, "f": f, "ps_lo": ps_lo, "beta_hi": F(float(box["beta"][1])),
        "kvw": F(float(base.Kv)) * F(float(base.w)),
        "pl_eq": k_mag * abs(F(float(x_pd))) / A,
        # 1/V1 - 1/V2 is decreasing in x_p, 1/V1 + 1/V2 convex: their extremes over the range are at its ends
        "dinv": max(abs(1 / v1[x] - 1 / v2[x]) for x in (x_lo, x_hi)),
        "inv_v": max(1 / v1[x_lo], 1 / v2[x_hi]),
        "d_min": d_min,
        "sqrt_d_max": sqrt_bound((ps_hi * (1 + f) - pr) / 2, True),
        "sqrt_d_min": sqrt_bound(d_min, False) if d_min > 0 else Fraction(0),
        # the psi band (docs/steps.md Sec. 9.1): V_T = V_1 + V_2, rho = (V_02 - V_01 - 2 A x_p) / V_T affine in x_p
        "vt": V01 + V02,
        "rho_max": max(abs((V02 - V01 - 2 * A * x) / (V01 + V02)) for x in (x_lo, x_hi)),
    }


def _full_budget(cf: Fraction, inv: dict, k: dict, alpha: Fraction, band: str = "sigma") -> tuple[Fraction, Fraction | None]:
    """``(sigma_bar, drift)`` for the level ``cf`` (drift None if the band is empty); ``band`` "sigma" (docs/steps.md
    Sec. 6) or "psi" (Sec. 9.1: the psi drift bound plus the largest |rho P_L| on the set)."""
    ext = {i: sqrt_bound(cf * inv[i], True) for i in inv}                # max |e_i| on {V <= cf}
    sbar = k["f"] * k["ps_lo"] - k["pl_eq"] - ext[_E_PL]
    if sbar <= 0:
        return sbar, None
    if band == "psi":
        # psi' = -a sigma + (2 A / V_T) P_L v_p, 0 <= a <= ka |x_v|, sigma = psi + rho P_L: |psi| grows at most by
        # ka |x_v| |rho P_L| + (2 A / V_T) |P_L| |v_p|, each factor of e decaying like exp(-alpha (t - t0))
        pl_max = k["pl_eq"] + ext[_E_PL]
        ka = 2 * k["beta_hi"] * k["kvw"] / (k["vt"] * 2 * k["sqrt_d_min"])
        d_psi = pl_max * (ka * k["rho_max"] * ext[_E_XV] + 2 * k["A"] / k["vt"] * ext[_E_VP]) / alpha
        return sbar, d_psi + k["rho_max"] * pl_max
    # psi = sigma + beta (ln V1 V2 - its entry value): psi' = b - a sigma with |b| <= kb |x_v|, 0 <= a <= ka |x_v|
    log_span = k["beta_hi"] * k["A"] * k["dinv"] * 2 * ext[_E_XP]        # max |beta ln(V1 V2)| change
    int_xv = ext[_E_XV] / alpha                                          # >= integral of |x_v| after entry
    kb = k["beta_hi"] * k["kvw"] * k["sqrt_d_max"] * k["dinv"]
    ka = k["beta_hi"] * k["kvw"] * k["inv_v"] / (2 * k["sqrt_d_min"])
    return sbar, kb * int_xv + log_span * (1 + ka * int_xv)


def full_terminal(box: dict, x_pd: float, *, base, controller, half_width: float = DEFAULT_HALF_WIDTH,
                  pl_frac: float = 2.0 / 3.0, level=None, entry_share: float = 0.5, P=None,
                  decay_rate=None, band: str = "sigma") -> FullTerminal:
    """The terminal set of the full model (Eq. 52) around the step ``x_pd`` [m] for every theta in ``box``.

    The reduced terminal certificate (:func:`terminal_certificate` on :func:`terminal_region`; or the given
    ``P`` with its ``decay_rate`` [1/s], e.g. a file's, which are then only re-verified) is verified exactly
    with its decay rate alpha > 0; the level ``c`` is ``level`` (0 < level <= the reduced set's exact
    level) or the largest ``c_reduced 2^-j`` (j = 0..80) rounded down to a float at which the drift bound
    leaves at least ``entry_share`` of the band for entering (``sigma_T >= entry_share sigma_bar``). Every
    quantity of the theorem (docs/steps.md Sec. 6) is then evaluated in exact rationals (square roots bounded
    outward); the result is ``ok`` only if ``sigma_T > 0``. Needs the double-rod actuator (``alpha = 1``) with
    the turbulent orifice law (``p_lam = 0``), as the T-S model does (docs/montecarlo.md). ``band``
    (:data:`FULL_BANDS`): "sigma" bands ``sigma = P_1 + P_2 - P_s - P_r`` (the theorem of docs/steps.md Sec. 6,
    the default), "psi" bands ``psi = sigma - rho(x_p) P_L`` (the theorem of Sec. 9.1, a smaller drift bound: the
    zonotope engine's set).
    """
    from certify.exact.checks import verify_cqlf
    from certify.exact.linalg import pd_and_inv_diag
    from certify.lmi import certify_cqlf
    from certify.model.rebuild import vertex_radius

    if float(base.alpha) != 1.0:
        raise ValueError(f"`base.alpha` must be 1 (the double-rod actuator of Eq. 52) for the full-model terminal "
                         f"set, got {base.alpha!r}")
    if float(base.p_lam) != 0.0:
        raise ValueError(f"`base.p_lam` must be 0 [Pa] (the turbulent orifice law of the T-S model) for the "
                         f"full-model terminal set, got {base.p_lam!r}")
    if band not in FULL_BANDS:
        raise ValueError(f"`band` must be one of {FULL_BANDS}, got {band!r}")
    share = float(entry_share)
    if not 0.0 <= share < 1.0:
        raise ValueError(f"`entry_share` must satisfy 0 <= entry_share < 1 [-], got {entry_share!r}")
    if level is not None:
        try:
            level = Fraction(level)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"`level` must be a finite positive number [-], got {level!r}") from None
        if not level > 0:
            raise ValueError(f"`level` must satisfy 0 < level <= the reduced set's exact level [-], got {level!r}")
    box = {n: (float(v[0]), float(v[1])) for n, v in dict(box).items()}
    region = terminal_region(x_pd, half_width, pl_frac)
    head = {"x_pd": float(x_pd), "box": box, "A": float(base.A), "Pr": float(base.Pr), "band": band,
            "V01": float(base.V01), "V02": float(base.V02)}
    model = _vertex_model(box, region, base=base, controller=controller)
    if (P is None) != (decay_rate is None):
        raise ValueError("`P` and `decay_rate` must be given together (a terminal P and its decay rate [1/s]) or not "
                         "at all (the LMI proposes them)")
    if P is None:
        cert = certify_cqlf(model)
        if cert.status != "certified":
            return FullTerminal(False, f"no exactly verified common P on the region around the target "
                                       f"({cert.status})", **head)
        P, a_f = np.array(cert.P, dtype=np.float64), float(cert.decay_rate)
    else:
        P, a_f = np.array(P, dtype=np.float64), float(decay_rate)
        ne = 5 + controller.order
        if P.shape != (ne, ne) or not np.all(np.isfinite(P)) or not math.isfinite(a_f):
            return FullTerminal(False, f"the terminal P must be a finite ({ne}, {ne}) matrix and its decay rate "
                                       f"finite, got shape {P.shape} and {a_f!r} 1/s", **head)
    c_red = terminal_level(P, region, box, base.A, x_pd)
    if c_red <= 0:
        return FullTerminal(False, "the equilibrium leaves the terminal region", P=P, **head)
    ver = verify_cqlf(P, model.vertices, decay_rate=a_f, symmetrize=False, radius=vertex_radius(model)) \
        if a_f > 0 else None
    if ver is None or not (ver.ok and ver.decay_rate_verified):
        return FullTerminal(False, f"the decay rate {a_f!r} 1/s of the terminal P is not verified exactly (the drift "
                                   f"bound needs alpha > 0)", P=P, c_reduced=c_red, **head)
    alpha = Fraction(a_f)
    pd, inv = pd_and_inv_diag([[Fraction(float(v)) for v in row] for row in P], (_E_XP, _E_VP, _E_PL, _E_XV))
    if not pd:  # pragma: no cover - verify_cqlf proved P > 0
        raise RuntimeError("internal: a verified P is not positive definite")
    k = _full_constants(box, region, base, x_pd)
    common = dict(P=P, c_reduced=c_red, alpha=alpha, **head)
    if k["d_min"] <= 0:
        return FullTerminal(False, f"the region's P_L fraction f = {region.pl_frac!r} leaves no positive orifice "
                                   f"pressure drop at P_s = {box['Ps'][0]!r} Pa", **common)
    if level is not None:
        if not level <= c_red:
            raise ValueError(f"`level` must satisfy 0 < level <= {float(c_red)!r} (the reduced set's exact level) "
                             f"[-], got {float(level)!r}")
        levels = [level]
    else:
        levels = [floor_float(c_red / (1 << j)) for j in range(81)]     # floats: a file stores the level as is
        levels = [Fraction(v) for v in levels if v > 0]
    first = None
    for cf in levels:
        sbar, drift = _full_budget(cf, inv, k, alpha, band)
        first = first or (cf, sbar, drift)
        if drift is not None and sbar - drift > 0 and (level is not None or sbar - drift >= Fraction(share) * sbar):
            return FullTerminal(True, "", c=cf, sigma_bar=sbar, drift=drift, sigma_T=sbar - drift, **common)
    cf, sbar, drift = first
    why = (f"at level c = {float(cf):.6g} the P_L extent leaves no band for sigma (sigma_bar = {float(sbar):.6g} Pa)"
           if drift is None else
           f"at level c = {float(cf):.6g} the drift bound {float(drift):.6g} Pa is not below the band sigma_bar = "
           f"{float(sbar):.6g} Pa")
    return FullTerminal(False, why, c=cf, sigma_bar=max(sbar, Fraction(0)), drift=drift or Fraction(0), **common)


def full_band(opts) -> str:
    """The coordinate a step certificate's full terminal set bands (:data:`FULL_BANDS`), by its engine
    (:class:`certify.steps.solve.StepOptions`): the zonotope engine's tube carries psi as a row, so its set bands psi
    (docs/steps.md Sec. 9.1); the contraction engine's stays on sigma (Sec. 6), as its files were written."""
    return "psi" if opts.engine == "zonotope" else "sigma"


def full_terminal_set(box: dict, x_pd: float, opts, *, base, controller) -> tuple:
    """``(f, term, reason)``: the full terminal set (:func:`full_terminal`, the entry share
    :data:`FULL_ENTRY_SHARE`, the band :func:`full_band` of ``opts``) of the first candidate f of ``opts.pl_fracs``
    where it is ``ok`` (the full model's :func:`terminal_set`); ``(None, None, reason)`` naming every f tried."""
    tried = []
    for f in opts.pl_fracs:
        term = full_terminal(box, x_pd, base=base, controller=controller, half_width=opts.half_width, pl_frac=f,
                             entry_share=FULL_ENTRY_SHARE, band=full_band(opts))
        if term.ok:
            return f, term, ""
        tried.append(f"f = {f:g}: {term.reason}")
    return None, None, "terminal set: " + "; ".join(tried)


def check_full_record_terminal(rec: dict, box: dict, *, base, controller, opts) -> tuple:
    """``(reason, term)``: a full-model record's terminal set re-derived exactly (:func:`full_terminal`) from its
    stored P, decay rate and float level on the region of its f (one of the recipe's candidates,
    :func:`record_pl_frac`); the record's ``T`` must be the end of its tube. ``reason`` is "" when all hold
    (either engine)."""
    f, why = record_pl_frac(rec, opts)
    if why:
        return why, None
    decay = float(rec.get("decay", math.nan))
    if not (math.isfinite(decay) and decay > 0.0):
        return f"the terminal decay rate must be finite and > 0 [1/s], got {decay!r}", None
    term = full_terminal(box, float(rec["x_pd"]), base=base, controller=controller, half_width=opts.half_width,
                         pl_frac=f, level=float(rec["c"]), P=rec["P"], decay_rate=decay, band=full_band(opts))
    if not term.ok:
        return f"terminal set: {term.reason}", None
    if not float(rec["T"]) == float(rec["t"][-1]):
        return (f"the record's entry time T = {rec['T']!r} s is not the end of its tube ({float(rec['t'][-1])!r} s)",
                None)
    return "", term
