r"""Common quadratic Lyapunov function (CQLF) LMI of Eq. 32, with scaling and margins.

The T-S closed loop :math:`\dot e = \sum_\rho q_\rho(z) A_\rho e` (Eq. 65,
:math:`q_\rho \ge 0`, :math:`\sum q_\rho = 1`) is globally asymptotically
stable if there is :math:`P = P^T \succ 0` with
:math:`A_\rho^T P + P A_\rho \prec 0` for every vertex (Eq. 32; Boyd, El Ghaoui,
Feron & Balakrishnan 1994, *Linear Matrix Inequalities in System and Control
Theory*, SIAM, Sec. 5.1). With a decay rate :math:`\alpha`,
:math:`A_\rho^T P + P A_\rho + 2\alpha P \prec 0` gives
:math:`\dot V \le -2\alpha V` for :math:`V = e^T P e` (Boyd et al., Sec. 5.1.1).

Scaling
-------
The vertex matrices of the hydraulic closed loop have entries from ~1e-6 to
~1e13 (Pa/m^3 next to m^2/kg); an unscaled SDP either fails or returns a matrix
that satisfies the LMIs only in the solver's equilibrated norm. Every vertex is
transformed by the *same* similarity ``At = D^{-1} A D / 2**k`` where

* ``D = diag(s)`` comes from ``scipy.linalg.matrix_balance`` (LAPACK ``xGEBAL``,
  powers of two) applied to the elementwise maximum ``max_rho |A_rho|``, and
* ``2**k`` (integer k) is the power of two nearest to ``max_rho ||D^{-1} A_rho D||_2``
  (a change of time unit, tau = 2**k t).

A common state scaling keeps the problem equivalent (``Pt`` is a CQLF for the
``At`` iff ``P = D^{-1} Pt D^{-1}`` is one for the ``A``), and because every
factor is a power of two, ``At``, the map back ``P = D^{-1} Pt D^{-1}`` and the
decay rate ``alpha = alpha_t 2**k`` are exact in floating point (barring
over/underflow). Soundness never depends on that exactness: the certificate is
the exact check of the SI matrices (below).

Normalization and margins
-------------------------
The LMIs are homogeneous in P, so a normalization is needed. In the scaled
coordinates the problem solved at a decay level ``alpha_t`` is

.. math::

    \min_{P_t, t}\ t \quad\text{s.t.}\quad
    I \preceq P_t \preceq t I,\qquad
    A_{t,\rho}^T P_t + P_t A_{t,\rho} + 2\alpha_t P_t \preceq -\varepsilon I
    \ \ (\rho = 1..r).

``Pt >= I`` fixes the scale (the margin on ``P > 0`` is then 1, in scaled
units), minimizing ``t`` bounds the condition number of ``Pt`` (a well
conditioned ``Pt`` is far from the boundary of the cone and survives rounding),
and ``eps`` is the explicit strictness margin of the vertex LMIs, relative to
``lambda_min(Pt) >= 1`` and ``||At|| ~ 1``. The default ``eps = 1e-6`` is 100
times Clarabel's feasibility tolerance (1e-8) so that a solution that is
feasible to solver accuracy is still strictly feasible, and small enough not to
cost decay rate: any Pt >= I feasible at ``alpha_t`` without margin satisfies
the margin at ``alpha_t - eps/2`` (because ``eps Pt >= eps I``), so the margin
lowers the achievable decay rate by at most ``eps/2 = 5e-7`` in scaled units,
``eps/2 * 2**k`` [1/s] in SI (1e-3 1/s for the QFT vertices, k = 11). Both are
recorded in the result.

Decay-rate maximization
-----------------------
The upper end of the search is the spectral-abscissa bound
``alpha_bound = min_rho(-max Re eig(A_rho))``: if ``A^T P + P A + 2 alpha P < 0``
with ``P > 0`` then every eigenvalue of ``A`` has real part < -alpha. The
bisection on ``alpha`` re-solves *one* compiled problem (``cvxpy.Parameter`` for
``alpha``, ``eps`` and the scaled vertices; the product ``alpha * Pt`` is
DPP-compliant), so the cvxpy canonicalization is paid once per shape (r, n) and
process.

What is certified
-----------------
Floating-point SDP solutions are not guaranteed to be feasible: solvers stop at
a tolerance (~1e-8) and approach the optimum from outside the feasible set as
often as from inside (YALMIP note "Strict inequalities",
https://yalmip.github.io/inside/strictinequalities/). Every candidate ``P`` is therefore mapped back to
SI coordinates and checked exactly by :func:`certify.exact.checks.verify_cqlf`. A level
counts only if the solver returned ``optimal`` *and* the exact check passed;
``infeasible``, ``optimal_inaccurate``, solver errors and exactly-failing
matrices are never reported as certified.

Backends
--------
``backend="cvxpy"`` (default, the reference) builds the problem with cvxpy and
solves it with Clarabel; it keeps one compiled problem per shape (r, n) in a small
module-level cache (so a sweep over vertex sets of the same shape compiles once; the
cache is not thread-safe, so run parallel sweeps in separate processes).
``backend="clarabel"`` assembles the same conic program directly with
:mod:`certify.conic` (variables: the upper triangle of ``Pt`` column by column, then
``t``; Clarabel's svec) and skips cvxpy's compile and overhead. Both report cvxpy's
status words (:data:`certify.conic.STATUS`).
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from hsim.io import plain as _plain

from certify import conic
from certify.conic import DEFAULT_SOLVER_OPTS, solve_cvxpy
from certify.exact.checks import Verification, _as_vertices, verify_cqlf

__all__ = [
    "solve_cqlf", "certify_cqlf", "CQLFResult", "Scaling", "scale_vertices", "solve_scaled",
    "spectral_abscissa_bound", "DEFAULT_EPS", "DEFAULT_SOLVER_OPTS", "DEFAULT_BISECTION_TOL", "DEFAULT_MAX_BISECTION",
]

#: Strictness margin of the vertex LMIs in scaled coordinates (Pt >= I, ||At|| ~ 1).
DEFAULT_EPS = 1e-6
#: Relative bisection tolerance: stop when ``hi - lo <= tol * alpha_bound``.
DEFAULT_BISECTION_TOL = 1e-2
#: Maximum number of bisection solves (after the alpha = 0 solve).
DEFAULT_MAX_BISECTION = 30

_BACKENDS = ("cvxpy", "clarabel")


# ---------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------
@dataclass
class CQLFResult:
    """Outcome of :func:`solve_cqlf`.

    Attributes
    ----------
    P : ndarray, shape (n, n), or None
        Lyapunov matrix in the (SI) coordinates of the vertices, exactly symmetric;
        the exactly verified matrix if ``status == "certified"``, otherwise the last
        candidate returned by the solver (``None`` if there was none).
    status : {"certified", "infeasible", "unverified"}
        ``certified`` only if a solve was ``optimal`` and its P passed
        :func:`certify.exact.checks.verify_cqlf`; ``infeasible`` if the solver reported the
        LMI infeasible at the first level; ``unverified`` otherwise.
    reason : str
        Why the result is not certified (empty when certified).
    decay_rate : float
        Largest exactly verified decay rate alpha [1/s] (0 if only Eq. 32 itself was
        verified; NaN if nothing was certified).
    alpha_bound : float
        Spectral-abscissa bound ``min_rho(-max Re eig A_rho)`` [1/s]; no CQLF can
        certify a larger decay rate.
    eps : float
        Strictness margin of the vertex LMIs in scaled coordinates.
    scaling : dict
        ``state_exponents`` (list of int e_i with s_i = 2**e_i, D = diag(s)),
        ``time_exponent`` (int k), ``scaled_norm`` (max ||At||_2) and
        ``exact_similarity`` (True if D^{-1} A D / 2**k was exact for every entry).
    verification : Verification or None
        Exact verification of `P` (at `decay_rate`).
    n_solves : int
        Number of SDP solves.
    solve_seconds : list of float
        Wall-clock time of each solve, including the backend's overhead [s].
    solver_settings : dict
        Solver name, backend and the Clarabel settings used.
    levels : list of dict
        One entry per solve: ``alpha`` [1/s], ``solver_status``, ``verified``
        (bool or None if not checked), ``reason``, ``seconds``.
    backend : str
        ``"cvxpy"`` or ``"clarabel"``.
    """

    P: np.ndarray | None
    status: str
    reason: str
    decay_rate: float
    alpha_bound: float
    eps: float
    scaling: dict
    verification: Verification | None
    n_solves: int
    solve_seconds: list = field(default_factory=list)
    solver_settings: dict = field(default_factory=dict)
    levels: list = field(default_factory=list)
    backend: str = "cvxpy"

    @property
    def certified(self) -> bool:
        """True iff ``status == "certified"``."""
        return self.status == "certified"


# ---------------------------------------------------------------------------
# scaling
# ---------------------------------------------------------------------------
class Scaling:
    """State scaling ``D = diag(2**e)`` and time scaling ``2**k``: ``At = D^-1 A D / 2**k``.

    Every factor is a power of two, so the maps are exact in floating point (barring
    over/underflow).

    Attributes
    ----------
    e : (n,) int array
        State exponents.
    k : int
        Time exponent (time unit ``2**-k`` s).
    s : (n,) array
        ``2**e``.
    """

    def __init__(self, e, k):
        self.e = np.asarray(e, dtype=int)
        self.k = int(k)
        self.s = np.ldexp(1.0, self.e)

    @classmethod
    def with_time_unit(cls, vertices, e) -> "Scaling":
        """The state exponents ``e`` with ``2**k`` the power of two nearest to
        ``max_rho ||D^-1 A_rho D||_2`` (``k = 0`` if that norm is 0 or not finite)."""
        nrm = max(float(np.linalg.norm(a, 2)) for a in cls(e, 0).A(vertices))
        return cls(e, int(np.round(np.log2(nrm))) if nrm > 0.0 and math.isfinite(nrm) else 0)

    def A(self, M):
        """``D^-1 M D / 2**k`` for a matrix or a stack of matrices [1/(time unit)]."""
        return np.ldexp(M * self.s[None, :] / self.s[:, None], -self.k)

    def P_si(self, Q):
        """A Lyapunov matrix back to SI: ``D^-1 Q D^-1``."""
        return Q / self.s[:, None] / self.s[None, :]

    def L_si(self, X):
        """An LMI-side matrix (a multiple of ``At^T Q``) back to SI: ``2**k D^-1 X D^-1``."""
        return np.ldexp(X / self.s[:, None] / self.s[None, :], self.k)


def scale_vertices(vertices):
    """Common power-of-two similarity and time scaling of a vertex set.

    Parameters
    ----------
    vertices : array_like, shape (r, n, n)
        Vertex matrices ``A_rho`` (SI).

    Returns
    -------
    At : ndarray, shape (r, n, n)
        ``D^{-1} A_rho D / 2**k``.
    state_exponents : ndarray of int, shape (n,)
        ``e_i`` with ``D = diag(2**e_i)``.
    time_exponent : int
        ``k``.

    Notes
    -----
    ``D`` is ``scipy.linalg.matrix_balance(max_rho |A_rho|, permute=False,
    separate=True)``, rounded to exact powers of two; ``2**k`` is the power of two
    nearest to ``max_rho ||D^{-1} A_rho D||_2`` (``k = 0`` if that norm is 0).
    """
    V = np.asarray(vertices, dtype=np.float64)
    _, (s, _perm) = scipy.linalg.matrix_balance(np.max(np.abs(V), axis=0), permute=False, separate=True)
    sc = Scaling.with_time_unit(V, np.round(np.log2(s)).astype(int))
    return sc.A(V), sc.e, sc.k


def spectral_abscissa_bound(vertices):
    """``(alpha_bound, worst)``: ``min_rho(-max Re eig A_rho)`` [1/s] and its vertex index.

    Float eigenvalues (``numpy.linalg.eigvals``); the bound is the upper end of the
    decay-rate bisection, not part of any certificate.
    """
    V = np.asarray(vertices, dtype=np.float64)
    absc = np.array([np.max(np.linalg.eigvals(a).real) for a in V])
    worst = int(np.argmax(absc))
    return float(-absc[worst]), worst


# ---------------------------------------------------------------------------
# backends: each returns (status, Pt or None, info) for given At, alpha_t, eps
# ---------------------------------------------------------------------------
class _CvxpyLMI:
    """One compiled cvxpy problem per (r, n): vertices, alpha and eps are Parameters."""

    def __init__(self, r, n):
        import cvxpy as cp

        self.cp = cp
        I = np.eye(n)
        self.P = cp.Variable((n, n), symmetric=True, name="Pt")
        self.t = cp.Variable(name="t")
        self.alpha = cp.Parameter(nonneg=True, name="alpha_t")
        self.eps = cp.Parameter(nonneg=True, name="eps")
        self.A = [cp.Parameter((n, n), name=f"A{p}") for p in range(r)]
        cons = [self.P >> I, self.P << self.t * I]
        for a in self.A:
            cons.append(a.T @ self.P + self.P @ a + 2.0 * self.alpha * self.P + self.eps * I << 0)
        self.problem = cp.Problem(cp.Minimize(self.t), cons)
        if not self.problem.is_dpp():  # pragma: no cover - structural guarantee
            raise RuntimeError("internal error: CQLF problem is not DPP")

    def solve(self, At, alpha_t, eps, opts):
        for a, v in zip(self.A, At):
            a.value = v
        self.alpha.value = float(alpha_t)
        self.eps.value = float(eps)
        status, info = solve_cvxpy(self.problem, opts)
        if status == "solver_error":
            return status, None, info
        Pt = None if self.P.value is None else np.array(self.P.value, dtype=np.float64)
        return status, Pt, info


@functools.lru_cache(maxsize=8)
def _cvxpy_lmi(r, n):
    return _CvxpyLMI(r, n)


def solve_scaled(At, alpha_t, eps, opts):
    """One solve of the scaled program (module docstring) assembled directly for Clarabel.

    Parameters
    ----------
    At : (r, n, n) array
        Scaled vertex matrices [1/(time unit)].
    alpha_t : float
        Decay rate in the scaled time unit.
    eps : float
        Strictness margin of the vertex LMIs.
    opts : mapping
        Clarabel settings (:func:`certify.conic.solver_options`).

    Returns
    -------
    (status, Pt, info)
        cvxpy's status word, the scaled ``Pt`` (None unless the status comes with a
        solution) and the solver's iteration count and time.
    """
    n = At.shape[-1]
    bld = conic.Builder(n)
    B = bld.B
    p = bld.matrix_var()
    t = bld.scalar_var()
    bld.lmi([(p, B.S_id)], -np.eye(n))                                # Pt - I >= 0
    bld.lmi([(p, -B.S_id), (t, B.s_I[:, None])], np.zeros((n, n)))   # t I - Pt >= 0
    for L in B.lyap(At, alpha_t):                                      # -(At^T Pt + Pt At + 2 alpha_t Pt) - eps I >= 0
        bld.lmi([(p, -L)], -eps * np.eye(n))
    c = np.zeros(bld.nvar)
    c[t] = 1.0
    A, b, cones = bld.assemble()
    status, x, info = conic.solve(A, b, c, cones, opts)
    Pt = B.smat(x[:B.m]) if status in conic.SOLUTION_STATUSES and x is not None else None
    return status, Pt, info


# ---------------------------------------------------------------------------
# solve_cqlf
# ---------------------------------------------------------------------------
def _check_positive(name, value, unit=""):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a real number{unit}, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"`{name}` must be finite and > 0{unit}, got {value!r}")
    return v


def _validate_vertices(vertices):
    try:
        V = np.array(vertices, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"`vertices` must be a real array of shape (r, n, n), got {type(vertices).__name__}") from None
    if V.ndim != 3 or V.shape[1] != V.shape[2] or V.shape[1] == 0:
        raise ValueError(f"`vertices` must have shape (r, n, n) with n >= 1, got {V.shape}")
    return _as_vertices(V, V.shape[1])


def solve_cqlf(vertices, *, eps=DEFAULT_EPS, decay_rate=None, bisection_tol=DEFAULT_BISECTION_TOL,
               max_bisection=DEFAULT_MAX_BISECTION, solver_opts=None, backend="cvxpy", radius=None):
    """Find and exactly verify a common quadratic Lyapunov function (Eq. 32).

    Parameters
    ----------
    vertices : array_like, shape (r, n, n)
        Vertex matrices ``A_rho`` of the T-S error dynamics (Eq. 65) [SI].
    eps : float, optional
        Strictness margin of the vertex LMIs in scaled coordinates (see module
        docstring). Default :data:`DEFAULT_EPS` = 1e-6.
    decay_rate : None or float, optional
        ``None`` (default): maximize the decay rate by bisection on ``[0, alpha_bound]``.
        A float ``alpha >= 0`` [1/s]: solve one feasibility problem at that rate.
    radius : array_like, shape (r, n, n), optional
        Rounding bound of the vertices (:func:`certify.model.rebuild.vertex_radius`): every exact
        check carries its margin (:func:`certify.exact.checks.verify_cqlf`).
    bisection_tol : float, optional
        Relative tolerance: bisection stops when ``hi - lo <= bisection_tol * alpha_bound``.
        Default 1e-2 (about 7 solves; near the optimum each solve needs 40-50
        interior-point iterations, so 1e-3 roughly doubles the cost for a 1 % gain).
    max_bisection : int, optional
        Maximum number of bisection solves after the ``alpha = 0`` solve. Default 30.
    solver_opts : dict, optional
        Clarabel settings overriding :data:`DEFAULT_SOLVER_OPTS` (e.g. ``tol_feas``,
        ``max_iter``, ``verbose``).
    backend : {"cvxpy", "clarabel"}, optional
        ``"cvxpy"`` (reference) or ``"clarabel"`` (direct assembly, faster).

    Returns
    -------
    CQLFResult

    Raises
    ------
    ValueError
        For vertices not of shape (r, n, n) with r, n >= 1, non-finite entries,
        non-positive `eps` or `bisection_tol`, negative `decay_rate`,
        ``max_bisection < 0`` or an unknown backend.
    """
    V = _validate_vertices(vertices)
    r, n, _ = V.shape
    eps = _check_positive("eps", eps)
    bisection_tol = _check_positive("bisection_tol", bisection_tol)
    if isinstance(max_bisection, bool) or not isinstance(max_bisection, (int, np.integer)) or max_bisection < 0:
        raise ValueError(f"`max_bisection` must be an integer >= 0, got {max_bisection!r}")
    if decay_rate is not None:
        try:
            dr = float(decay_rate)
        except (TypeError, ValueError):
            raise ValueError(f"`decay_rate` must be None or a real number [1/s], got {decay_rate!r}") from None
        if not (math.isfinite(dr) and dr >= 0.0):
            raise ValueError(f"`decay_rate` must be None or finite and >= 0 [1/s], got {decay_rate!r}")
        decay_rate = dr
    if backend not in _BACKENDS:
        raise ValueError(f"`backend` must be one of {_BACKENDS}, got {backend!r}")
    opts = conic.solver_options(solver_opts)

    At, e, k = scale_vertices(V)
    sc = Scaling(e, k)
    exact_sim = bool(np.array_equal(np.ldexp(At, k) * sc.s[:, None] / sc.s[None, :], V))
    scaling = {"state_exponents": [int(x) for x in e], "time_exponent": int(k),
               "scaled_norm": float(max(np.linalg.norm(a, 2) for a in At)),
               "exact_similarity": exact_sim}
    alpha_bound, worst = spectral_abscissa_bound(V)
    solve = _cvxpy_lmi(r, n).solve if backend == "cvxpy" else solve_scaled

    levels, seconds = [], []
    last_P = [None]

    def attempt(alpha_si):
        """Solve at one level; returns (verified?, P_SI, Verification, solver status, reason)."""
        alpha_t = math.ldexp(alpha_si, -k)
        t0 = time.perf_counter()
        status, Pt, info = solve(At, alpha_t, eps, opts)
        dt = time.perf_counter() - t0
        seconds.append(dt)
        P_si, ver, ok = None, None, False
        if Pt is not None and np.all(np.isfinite(Pt)):
            P_si = sc.P_si(conic.mirror(Pt))
            last_P[0] = P_si
        if status != "optimal":
            why = f"solver returned {status} at alpha={alpha_si:g}"
            if "error" in info:
                why += f": {info['error']}"
        elif P_si is None:
            why = f"solver returned optimal but no finite P at alpha={alpha_si:g}"
        else:
            ver = verify_cqlf(P_si, V, decay_rate=alpha_si, symmetrize=False, radius=radius)
            ok = ver.ok and ver.decay_rate_verified
            why = "" if ok else f"P failed exact verification at alpha={alpha_si:g}: {ver.reason}"
        levels.append({"alpha": alpha_si, "solver_status": status, "verified": (ok if ver is not None else None),
                       "reason": why, "seconds": dt, **{kk: vv for kk, vv in info.items() if kk != "error"}})
        return ok, P_si, ver, status, why

    settings = {"solver": "CLARABEL", "backend": backend, **opts}

    def result(status, reason, P, decay, ver):
        return CQLFResult(P=P, status=status, reason=reason, decay_rate=decay, alpha_bound=alpha_bound,
                          eps=eps, scaling=scaling, verification=ver, n_solves=len(seconds),
                          solve_seconds=seconds, solver_settings=settings, levels=levels, backend=backend)

    hurwitz_note = ""
    if alpha_bound <= 0.0:
        hurwitz_note = (f"; vertex {worst} (rho = {worst + 1}) has max Re eig = {-alpha_bound:.6g} >= 0 [1/s] "
                        f"(float eigenvalues), so no CQLF can exist")

    first = 0.0 if decay_rate is None else decay_rate
    ok, P0, ver0, st0, why0 = attempt(first)
    if not ok:
        status = "infeasible" if st0 == "infeasible" else "unverified"
        if decay_rate is not None and decay_rate >= alpha_bound > 0.0:
            why0 += f"; requested decay rate {decay_rate:g} >= spectral-abscissa bound {alpha_bound:g} [1/s]"
        return result(status, why0 + hurwitz_note, last_P[0], float("nan"), ver0)
    if decay_rate is not None:
        return result("certified", "", P0, decay_rate, ver0)

    # bisection on [lo, hi] in SI units; lo is always an exactly verified level
    lo, hi = 0.0, alpha_bound
    best_P, best_ver = P0, ver0
    count = 0
    while count < max_bisection and hi - lo > bisection_tol * alpha_bound:
        mid_t = 0.5 * (math.ldexp(lo, -k) + math.ldexp(hi, -k))
        mid = math.ldexp(mid_t, k)                    # exact: the solver sees alpha_t = mid / 2**k
        count += 1
        ok, P_mid, ver_mid, _st, _why = attempt(mid)
        if ok:
            lo, best_P, best_ver = mid, P_mid, ver_mid
        else:
            hi = mid
    return result("certified", "", best_P, lo, best_ver)


# ---------------------------------------------------------------------------
# glue: model -> Certificate
# ---------------------------------------------------------------------------
_MODEL_ATTRS = ("vertices", "state_names", "model", "ranges", "sector", "preset")


def certify_cqlf(model, **opts):
    """Solve Eq. 32 for a vertex model and package the outcome as a Certificate.

    Parameters
    ----------
    model : object
        Anything with attributes ``vertices`` (r, n, n), ``state_names`` (n str),
        ``model`` (str), ``ranges`` (dict name -> (lo, hi) in SI units), ``sector``
        (dict) and ``preset`` (str), e.g. :class:`certify.model.tsmodel.VertexModel`.
    **opts
        Keyword arguments of :func:`solve_cqlf`.

    Returns
    -------
    certify.certificate.Certificate
        ``kind = "cqlf"``; ``status`` as in :class:`CQLFResult`. Solver details
        (alpha_bound, scaling, timings, settings, levels) are in ``extra``.

    Raises
    ------
    ValueError
        If `model` lacks one of the attributes or ``state_names`` does not match n.
    """
    from certify.certificate import Certificate

    missing = [a for a in _MODEL_ATTRS if not hasattr(model, a)]
    if missing:
        raise ValueError(f"`model` is missing attribute(s) {', '.join(repr(a) for a in missing)} "
                         f"(needs {', '.join(_MODEL_ATTRS)})")
    V = _validate_vertices(model.vertices)
    n = V.shape[1]
    names = [str(s) for s in model.state_names]
    if len(names) != n:
        raise ValueError(f"`model.state_names` must have {n} entries to match the vertices, got {len(names)}")
    ranges = {str(k): [float(v[0]), float(v[1])] for k, v in dict(model.ranges).items()}
    recipe = dict(getattr(model, "recipe", None) or {})
    if not recipe:
        raise ValueError("`model` has no `recipe`: a certificate must say which physics its vertices are "
                         "(build the model with certify.model.tsmodel / certify.model.cases, or use solve_cqlf for bare matrices)")
    from certify.model.rebuild import vertex_radius

    res = solve_cqlf(V, radius=vertex_radius(model), **opts)
    ver = res.verification
    P = res.P if res.P is not None else np.full((n, n), np.nan)
    extra = {
        "alpha_bound": res.alpha_bound,
        "scaling": res.scaling,
        "n_solves": res.n_solves,
        "solve_seconds": res.solve_seconds,
        "solver_settings": res.solver_settings,
        "levels": res.levels,
        "backend": res.backend,
    }
    return Certificate(
        P=P, vertices=V, kind="cqlf", status=res.status, state_names=names, model=str(model.model),
        ranges=ranges, sector=_plain(dict(model.sector)), preset=str(model.preset),
        decay_rate=float(res.decay_rate), eps=float(res.eps),
        min_eig_P=float(ver.min_eig_P) if ver is not None else float("nan"),
        max_vertex_eig=float(ver.max_vertex_eig) if ver is not None else float("nan"),
        reason=res.reason, extra=_plain(extra), recipe=_plain(recipe), verification=ver)
