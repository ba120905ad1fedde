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
coordinates the *conditioned* problem solved at a decay level ``alpha_t`` is

.. math::

    \min_{P_t, t}\ t \quad\text{s.t.}\quad
    I \preceq P_t \preceq t I,\qquad
    A_{t,\rho}^T P_t + P_t A_{t,\rho} + 2\alpha_t P_t \preceq -\varepsilon I
    \ \ (\rho = 1..r),

and the *feasibility* problem is the same without ``t`` (no objective, no upper
bound ``Pt <= t I``). ``Pt >= I`` fixes the scale (the margin on ``P > 0`` is then
1, in scaled units), minimizing ``t`` bounds the condition number of ``Pt``, and
``eps`` is the explicit strictness margin of the vertex LMIs, relative to
``lambda_min(Pt) >= 1`` and ``||At|| ~ 1``. The default ``eps = 1e-6`` is 100
times Clarabel's feasibility tolerance (1e-8) so that a solution that is
feasible to solver accuracy is still strictly feasible, and small enough not to
cost decay rate: any Pt >= I feasible at ``alpha_t`` without margin satisfies
the margin at ``alpha_t - eps/2`` (because ``eps Pt >= eps I``), so the margin
lowers the achievable decay rate by at most ``eps/2 = 5e-7`` in scaled units,
``eps/2 * 2**k`` [1/s] in SI (1e-3 1/s for the QFT vertices, k = 11). Both are
recorded in the result.

Objective (``objective=``)
--------------------------
``"auto"`` (default) solves the feasibility problem first and the conditioned
one only when that gave no exactly verified P: after a candidate P that the exact
check rejected or an ``optimal_inaccurate`` one, and, at the first level only (the
one that decides "certified" or not), after any outcome but a clean
``infeasible``. ``"feasibility"`` and ``"condition"`` use one problem only
(``"condition"`` is the behaviour before issue 14). Why: minimizing ``t`` pushes
the interior-point method to the boundary of the feasible set and doubles its
iteration count (Table 4, paper preset, at alpha = 0: 30 against 12 iterations),
while a solve without objective stops at a well-centred interior point. Measured
on the 595 levels of the old bisections of 77 vertex sets (docs/lmi.md): the exact
check passed on the feasibility solution at 372 levels and on the conditioned one
at 365; the conditioned solve rescued one level the feasibility solve lost (a
solver error at the top level of one Table 3 corner), and the feasibility solve
never returned a P that the exact check rejected. Solver errors of the
feasibility solve happen above the rate the old path certified (200 of 201), hence
no fallback after them at bisection levels. This is what MATLAB ``feasp`` / YALMIP
users expect of an LMI feasibility problem; ``"condition"`` is ``mincx``-like.

Decay-rate maximization
-----------------------
The upper end of the search is the spectral-abscissa bound
``alpha_bound = min_rho(-max Re eig(A_rho))``: if ``A^T P + P A + 2 alpha P < 0``
with ``P > 0`` then every eigenvalue of ``A`` has real part < -alpha. The lower
end is the largest exactly verified level. With ``warm_start=True`` (default)
every P the solver returns is also tested at the decay rate it attains itself,
the generalized eigenvalue ``alpha(P) = min_rho lambda_min(-(A_rho^T P + P A_rho), 2P)``
(Boyd et al., Sec. 5.1.1, the GEVP for fixed P; :func:`float_decay_rate`) rounded
down by ``2**-20`` relative: if the exact check passes there, the bracket's lower
end jumps to that rate instead of to the level that was solved (a P found at
alpha = 0 already proves a positive rate). The bisection then goes on from the
midpoint of the new bracket and stops when ``hi - lo <= bisection_tol * alpha_bound``.
Clarabel has no warm start; fewer levels is the warm start. The bisection on the
cvxpy backend re-solves *one* compiled problem per objective (``cvxpy.Parameter``
for ``alpha``, ``eps`` and the scaled vertices; the product ``alpha * Pt`` is
DPP-compliant), so the cvxpy canonicalization is paid once per shape (r, n) and
process.

What is certified
-----------------
Floating-point SDP solutions are not guaranteed to be feasible: solvers stop at
a tolerance (~1e-8) and approach the optimum from outside the feasible set as
often as from inside (YALMIP note "Strict inequalities",
https://yalmip.github.io/inside/strictinequalities/). Every candidate ``P`` is therefore mapped back to
SI coordinates and checked exactly by :func:`certify.exact.checks.verify_cqlf`. A level
counts only if the solver returned ``optimal`` *and* the exact check passed
(at the level, or at the higher rate ``alpha(P)`` of the warm start);
``infeasible``, ``optimal_inaccurate``, solver errors and exactly-failing
matrices are never reported as certified.

Backends
--------
``backend="cvxpy"`` (default, the reference) builds the problem with cvxpy and
solves it with Clarabel; it keeps one compiled problem per (r, n, objective) in a small
module-level cache (so a sweep over vertex sets of the same shape compiles once; the
cache is not thread-safe, so run parallel sweeps in separate processes), and solves it
with cvxpy's ``warm_start=False`` (:func:`certify.conic.solve_cvxpy`: with cvxpy's default
the result would depend on what the cached problem solved before).
``backend="clarabel"`` assembles the same conic program directly with
:mod:`certify.conic` (variables: the upper triangle of ``Pt`` column by column, then
``t``; Clarabel's svec) and skips cvxpy's compile and overhead. Both report cvxpy's
status words (:data:`certify.conic.STATUS`). Every solve is one entry of
``CQLFResult.levels`` with its objective, iteration count and Clarabel time.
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
    "spectral_abscissa_bound", "float_decay_rate", "OBJECTIVES", "FEASIBILITY_SOLVER_OPTS", "DEFAULT_EPS",
    "DEFAULT_SOLVER_OPTS", "DEFAULT_BISECTION_TOL", "DEFAULT_MAX_BISECTION",
]

#: Strictness margin of the vertex LMIs in scaled coordinates (Pt >= I, ||At|| ~ 1).
DEFAULT_EPS = 1e-6
#: Relative bisection tolerance: stop when ``hi - lo <= tol * alpha_bound``.
DEFAULT_BISECTION_TOL = 1e-2
#: Maximum number of bisection solves (after the alpha = 0 solve).
DEFAULT_MAX_BISECTION = 30

_BACKENDS = ("cvxpy", "clarabel")
#: ``objective=`` of :func:`solve_cqlf`: feasibility first with the conditioned fallback, or one problem only.
OBJECTIVES = ("auto", "feasibility", "condition")
#: Clarabel settings of the feasibility problem on top of :data:`DEFAULT_SOLVER_OPTS` (a user's
#: ``solver_opts`` override them): with no objective the duality gap is only the size of the dual
#: iterate and says nothing about the primal P (the exact check judges P); measured: 6 % fewer
#: iterations over 77 vertex sets (12 -> 11 on Table 4), the same 74 certified, rates within 2e-5 1/s.
FEASIBILITY_SOLVER_OPTS = {"tol_gap_abs": 1e-5, "tol_gap_rel": 1e-5}
#: Relative step below the float generalized eigenvalue at which the warm start tests a P exactly
#: (the float estimate's relative error is ~ cond(Pt) 1e-16; 2**-20 ~ 1e-6 covers cond(Pt) up to ~1e9
#: and costs 1e-6 of the rate).
_WARM_SHRINK = 2.0 ** -20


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
        Number of SDP solves (a level solved twice by ``objective="auto"`` counts 2).
    solve_seconds : list of float
        Wall-clock time of each solve, including the backend's overhead [s].
    solver_settings : dict
        Solver name, backend, objective, warm_start, the Clarabel settings used and,
        under ``"feasibility"``, those that differ for the feasibility problem.
    levels : list of dict
        One entry per solve: ``alpha`` [1/s] (the level solved), ``objective``
        (``"feasibility"`` or ``"condition"``), ``solver_status``, ``verified`` (bool or
        None if not checked), ``alpha_verified`` [1/s] (the rate the exact check proved
        for this P: ``alpha``, or the higher warm-start rate; NaN if none), ``reason``,
        ``seconds`` (wall, backend overhead included), ``iterations`` and
        ``solver_seconds`` (Clarabel's own time) [s].
    backend : str
        ``"cvxpy"`` or ``"clarabel"``.
    objective : str
        ``"auto"``, ``"feasibility"`` or ``"condition"`` (:data:`OBJECTIVES`).
    distinct_vertices : int
        Number of distinct vertex matrices: the LMIs of the feasibility problem
        (identical vertices give identical LMIs; the conditioned problem keeps all r,
        and the exact check always covers all of them).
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
    objective: str = "auto"
    distinct_vertices: int = 0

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


def float_decay_rate(P, vertices) -> float:
    """Largest alpha with ``A^T P + P A + 2 alpha P <= 0`` for every vertex, in floats [1/(time unit)].

    ``min_rho lambda_min(-(A_rho^T P + P A_rho), 2 P)``: the generalized eigenvalue
    problem of Boyd et al. (1994), Sec. 5.1.1, for a fixed P, computed as
    ``lambda_min(L^-1 Q_rho L^-T) / 2`` with ``P = L L^T`` (Cholesky). The units are
    those of the vertices (1/s for SI vertices, the scaled unit for ``At``). A float
    estimate that chooses where the exact check is made, never a certificate; NaN if
    P is not positive definite in floats.
    """
    V = np.asarray(vertices, dtype=np.float64)
    try:
        Li = scipy.linalg.solve_triangular(np.linalg.cholesky(P), np.eye(P.shape[0]), lower=True)
    except np.linalg.LinAlgError:
        return float("nan")
    PA = np.einsum("ij,pjk->pik", P, V)
    M = Li @ -(PA + np.swapaxes(PA, 1, 2)) @ Li.T
    lam = np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, 1, 2)))[:, 0]
    return float(0.5 * np.min(lam))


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
    """One compiled cvxpy problem per (r, n, objective): vertices, alpha and eps are Parameters."""

    def __init__(self, r, n, objective="condition"):
        import cvxpy as cp

        self.cp = cp
        I = np.eye(n)
        self.P = cp.Variable((n, n), symmetric=True, name="Pt")
        self.alpha = cp.Parameter(nonneg=True, name="alpha_t")
        self.eps = cp.Parameter(nonneg=True, name="eps")
        self.A = [cp.Parameter((n, n), name=f"A{p}") for p in range(r)]
        cons = [self.P >> I]
        if objective == "condition":
            self.t = cp.Variable(name="t")
            cons.append(self.P << self.t * I)
        for a in self.A:
            cons.append(a.T @ self.P + self.P @ a + 2.0 * self.alpha * self.P + self.eps * I << 0)
        goal = cp.Minimize(self.t) if objective == "condition" else cp.Minimize(0)
        self.problem = cp.Problem(goal, cons)
        if not self.problem.is_dpp():  # pragma: no cover - structural guarantee
            raise RuntimeError("internal error: CQLF problem is not DPP")

    def solve(self, At, alpha_t, eps, opts):
        for a, v in zip(self.A, At):
            a.value = v
        self.alpha.value = float(alpha_t)
        self.eps.value = float(eps)
        status, info = solve_cvxpy(self.problem, opts, warm_start=False)     # no history: conic.solve_cvxpy
        if status == "solver_error":
            return status, None, info
        Pt = None if self.P.value is None else np.array(self.P.value, dtype=np.float64)
        return status, Pt, info


@functools.lru_cache(maxsize=16)
def _cvxpy_lmi(r, n, objective="condition"):
    return _CvxpyLMI(r, n, objective)


def solve_scaled(At, alpha_t, eps, opts, objective="condition"):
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
    objective : {"condition", "feasibility"}, optional
        ``"condition"`` (default): minimize ``t`` with ``Pt <= t I``; ``"feasibility"``:
        no objective and no ``t``.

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
    bld.lmi([(p, B.S_id)], -np.eye(n))                                # Pt - I >= 0
    if objective == "condition":
        t = bld.scalar_var()
        bld.lmi([(p, -B.S_id), (t, B.s_I[:, None])], np.zeros((n, n)))   # t I - Pt >= 0
    for L in B.lyap(At, alpha_t):                                      # -(At^T Pt + Pt At + 2 alpha_t Pt) - eps I >= 0
        bld.lmi([(p, -L)], -eps * np.eye(n))
    c = np.zeros(bld.nvar)
    if objective == "condition":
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
               max_bisection=DEFAULT_MAX_BISECTION, solver_opts=None, backend="cvxpy", radius=None,
               objective="auto", warm_start=True):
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
        Default 1e-2.
    max_bisection : int, optional
        Maximum number of bisection levels after the first one (a level may take two
        solves with ``objective="auto"``). Default 30.
    solver_opts : dict, optional
        Clarabel settings overriding :data:`DEFAULT_SOLVER_OPTS` (e.g. ``tol_feas``,
        ``max_iter``, ``verbose``), and :data:`FEASIBILITY_SOLVER_OPTS` for the
        feasibility problem.
    backend : {"cvxpy", "clarabel"}, optional
        ``"cvxpy"`` (reference) or ``"clarabel"`` (direct assembly, faster).
    objective : {"auto", "feasibility", "condition"}, optional
        ``"auto"`` (default): at each level the feasibility problem, then the
        conditioned one (minimize the bound t of ``Pt <= t I``) if the first gave no
        exactly verified P and ended neither ``infeasible`` nor, at a bisection level
        after the first, without any candidate P (a solver error). ``"feasibility"``
        or ``"condition"``: that problem only (``"condition"`` is the behaviour before
        issue 14). See the module docstring.
    warm_start : bool, optional
        True (default): each verified P is also checked exactly at its own decay rate
        :func:`float_decay_rate` (rounded down), and the bisection's lower end jumps
        there. False: the lower end is the level solved (the behaviour before issue
        14). Ignored when `decay_rate` is given.

    Returns
    -------
    CQLFResult

    Raises
    ------
    ValueError
        For vertices not of shape (r, n, n) with r, n >= 1, non-finite entries,
        non-positive `eps` or `bisection_tol`, negative `decay_rate`,
        ``max_bisection < 0``, an unknown backend or objective, or a non-bool
        `warm_start`.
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
    if objective not in OBJECTIVES:
        raise ValueError(f"`objective` must be one of {OBJECTIVES}, got {objective!r}")
    if not isinstance(warm_start, (bool, np.bool_)):
        raise ValueError(f"`warm_start` must be True or False, got {warm_start!r}")
    lift = bool(warm_start) and decay_rate is None
    opts = conic.solver_options(solver_opts)
    opts_of = {"condition": opts,
               "feasibility": {**opts, **{kk: vv for kk, vv in FEASIBILITY_SOLVER_OPTS.items()
                                          if kk not in (solver_opts or {})}}}

    At, e, k = scale_vertices(V)
    sc = Scaling(e, k)
    exact_sim = bool(np.array_equal(np.ldexp(At, k) * sc.s[:, None] / sc.s[None, :], V))
    scaling = {"state_exponents": [int(x) for x in e], "time_exponent": int(k),
               "scaled_norm": float(max(np.linalg.norm(a, 2) for a in At)),
               "exact_similarity": exact_sim}
    alpha_bound, worst = spectral_abscissa_bound(V)
    # identical vertices give identical LMIs: the feasibility problem is solved on the distinct ones
    # (first occurrence order); the conditioned problem on all r, as before issue 14 (measured: on
    # the 4 distinct vertices of a frozen Table 3 corner it ends optimal_inaccurate far more often
    # than on the 64 copies, docs/lmi.md). Every exact check runs on all r vertices.
    keep = np.sort(np.unique(At.reshape(r, -1), axis=0, return_index=True)[1])
    A_of = {"feasibility": At[keep], "condition": At}

    def solver(obj):
        """The backend's solve for one objective (a cvxpy problem is compiled on first use only)."""
        if backend == "cvxpy":
            return _cvxpy_lmi(len(A_of[obj]), n, obj).solve
        return functools.partial(solve_scaled, objective=obj)
    sequence = ("feasibility", "condition") if objective == "auto" else (objective,)

    levels, seconds = [], []
    last_P = [None]

    def check(P_si, alpha_si, Pt):
        """Exact check at the warm-start rate alpha(P) if above `alpha_si`, else (or if that fails) at `alpha_si`."""
        if lift:
            a_t = float_decay_rate(Pt, At) * (1.0 - _WARM_SHRINK)
            cand = math.ldexp(a_t, k) if math.isfinite(a_t) else -1.0
            if cand > alpha_si:
                ver = verify_cqlf(P_si, V, decay_rate=cand, symmetrize=False, radius=radius)
                if ver.ok and ver.decay_rate_verified:
                    return ver, cand
        ver = verify_cqlf(P_si, V, decay_rate=alpha_si, symmetrize=False, radius=radius)
        return ver, (alpha_si if ver.ok and ver.decay_rate_verified else float("nan"))

    def attempt(alpha_si, obj):
        """One solve; returns (proved rate or NaN, P_SI, Verification, solver status, reason)."""
        alpha_t = math.ldexp(alpha_si, -k)
        t0 = time.perf_counter()
        status, Pt, info = solver(obj)(A_of[obj], alpha_t, eps, opts_of[obj])
        dt = time.perf_counter() - t0
        seconds.append(dt)
        P_si, ver, proved = None, None, float("nan")
        if Pt is not None and np.all(np.isfinite(Pt)):
            Pt = conic.mirror(Pt)
            P_si = sc.P_si(Pt)
            last_P[0] = P_si
        if status != "optimal":
            why = f"solver returned {status} at alpha={alpha_si:g}"
            if "error" in info:
                why += f": {info['error']}"
        elif P_si is None:
            why = f"solver returned optimal but no finite P at alpha={alpha_si:g}"
        else:
            ver, proved = check(P_si, alpha_si, Pt)
            why = "" if not math.isnan(proved) else f"P failed exact verification at alpha={alpha_si:g}: {ver.reason}"
        levels.append({"alpha": alpha_si, "objective": obj, "solver_status": status,
                       "verified": (not math.isnan(proved) if ver is not None else None), "alpha_verified": proved,
                       "reason": why, "seconds": dt, **{kk: vv for kk, vv in info.items() if kk != "error"}})
        return proved, P_si, ver, status, why

    def level(alpha_si, first):
        """The objectives of `sequence` in turn until one gives an exactly verified P or there is no
        reason to go on: a clean ``infeasible``, or (bisection levels) no candidate P at all."""
        for obj in sequence:
            out = attempt(alpha_si, obj)
            st = out[3]
            if not math.isnan(out[0]) or st == "infeasible" or (not first and st not in conic.SOLUTION_STATUSES):
                break
        return out

    settings = {"solver": "CLARABEL", "backend": backend, "objective": objective, "warm_start": bool(warm_start),
                **opts, "feasibility": {kk: vv for kk, vv in opts_of["feasibility"].items() if opts.get(kk) != vv}}

    def result(status, reason, P, decay, ver):
        return CQLFResult(P=P, status=status, reason=reason, decay_rate=decay, alpha_bound=alpha_bound,
                          eps=eps, scaling=scaling, verification=ver, n_solves=len(seconds),
                          solve_seconds=seconds, solver_settings=settings, levels=levels, backend=backend,
                          objective=objective, distinct_vertices=len(keep))

    hurwitz_note = ""
    if alpha_bound <= 0.0:
        hurwitz_note = (f"; vertex {worst} (rho = {worst + 1}) has max Re eig = {-alpha_bound:.6g} >= 0 [1/s] "
                        f"(float eigenvalues), so no CQLF can exist")

    first = 0.0 if decay_rate is None else decay_rate
    proved, P0, ver0, st0, why0 = level(first, True)
    if math.isnan(proved):
        status = "infeasible" if st0 == "infeasible" else "unverified"
        if decay_rate is not None and decay_rate >= alpha_bound > 0.0:
            why0 += f"; requested decay rate {decay_rate:g} >= spectral-abscissa bound {alpha_bound:g} [1/s]"
        return result(status, why0 + hurwitz_note, last_P[0], float("nan"), ver0)
    if decay_rate is not None:
        return result("certified", "", P0, decay_rate, ver0)

    # bisection on [lo, hi] in SI units; lo is always an exactly verified rate
    lo, hi = proved, alpha_bound
    best_P, best_ver = P0, ver0
    count = 0
    while count < max_bisection and hi - lo > bisection_tol * alpha_bound:
        mid_t = 0.5 * (math.ldexp(lo, -k) + math.ldexp(hi, -k))
        mid = math.ldexp(mid_t, k)                    # exact: the solver sees alpha_t = mid / 2**k
        count += 1
        proved, P_mid, ver_mid, _st, _why = level(mid, False)
        if not math.isnan(proved):
            lo, best_P, best_ver = proved, P_mid, ver_mid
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
        "objective": res.objective,
        "distinct_vertices": res.distinct_vertices,
    }
    return Certificate(
        P=P, vertices=V, kind="cqlf", status=res.status, state_names=names, model=str(model.model),
        ranges=ranges, sector=_plain(dict(model.sector)), preset=str(model.preset),
        decay_rate=float(res.decay_rate), eps=float(res.eps),
        min_eig_P=float(ver.min_eig_P) if ver is not None else float("nan"),
        max_vertex_eig=float(ver.max_vertex_eig) if ver is not None else float("nan"),
        reason=res.reason, extra=_plain(extra), recipe=_plain(recipe), verification=ver)
