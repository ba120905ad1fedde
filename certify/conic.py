r"""The conic layer: semidefinite programs assembled directly for Clarabel.

Every LMI solved without cvxpy (:mod:`certify.lmi` with ``backend="clarabel"``,
:mod:`certify.pdlf`) goes through this module, so the conventions live in one place:

* **svec** (:class:`SvecBasis`): a symmetric ``n x n`` matrix ``X`` is the vector of its
  upper triangle column by column, off-diagonal entries times ``sqrt 2`` (Clarabel's
  ``PSDTriangleConeT``), so that ``svec(X) . svec(Y) = trace(X Y)``. A matrix variable is
  the vector of its upper-triangle entries *without* the weights (``smat`` reads it back).
* **Rows** (:class:`Builder`): Clarabel's form ``A x + s = b``, ``s`` in a product of cones.
  A constraint ``const + sum_k G_k(x_k) >= 0`` is stored as ``b = svec(const)``,
  ``A = -[svec images of the G_k]``; scalar rows go to non-negative cones.
* **Settings** (:func:`solver_options`, :data:`DEFAULT_SOLVER_OPTS`): Clarabel's own
  defaults made explicit; an unknown setting is an error, never ignored.
* **Status** (:data:`STATUS`): Clarabel's status names mapped to cvxpy's vocabulary
  (``"optimal"``, ``"optimal_inaccurate"``, ``"infeasible"``, ...), the words every caller
  tests, whichever backend produced them. A status is only a hint: a solution is
  *certified* only by an exact check of :mod:`certify.exact`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import scipy.sparse as sp

__all__ = ["SvecBasis", "Builder", "basis", "solve", "solve_cvxpy", "solver_options", "mirror",
           "DEFAULT_SOLVER_OPTS", "STATUS", "SOLUTION_STATUSES"]

#: Clarabel settings used unless overridden (Clarabel's own defaults, made explicit).
DEFAULT_SOLVER_OPTS = {
    "tol_gap_abs": 1e-8,
    "tol_gap_rel": 1e-8,
    "tol_feas": 1e-8,
    "tol_infeas_abs": 1e-8,
    "tol_infeas_rel": 1e-8,
    "max_iter": 200,
}

#: Clarabel status -> cvxpy's name for it; any other status is reported as "solver_error (<name>)".
STATUS = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate",
          "PrimalInfeasible": "infeasible", "AlmostPrimalInfeasible": "infeasible_inaccurate",
          "DualInfeasible": "unbounded", "AlmostDualInfeasible": "unbounded_inaccurate"}

#: Statuses that come with a solution (a candidate for the exact check, not a proof).
SOLUTION_STATUSES = ("optimal", "optimal_inaccurate")


class SvecBasis:
    """svec / smat for symmetric ``n x n`` matrices and the svec images of linear maps.

    Attributes
    ----------
    n, m : int
        Matrix size and ``m = n (n + 1) / 2``.
    I, J : (m,) int arrays
        Row and column of each svec entry (upper triangle, column by column).
    w : (m,) array
        1 on the diagonal, ``sqrt 2`` off it.
    E : (m, n, n) array
        ``E[q]``: the symmetric matrix with ones at ``(I[q], J[q])`` and ``(J[q], I[q])``
        (the matrix of a variable's q-th entry).
    S_id : (m, m) array
        svec image of the identity map (rows: svec entries, columns: variable entries).
    s_I : (m,) array
        ``svec(eye(n))``.
    """

    def __init__(self, n: int):
        iu = [(i, j) for j in range(n) for i in range(j + 1)]
        self.n, self.m = n, len(iu)
        self.I = np.array([i for i, _ in iu])
        self.J = np.array([j for _, j in iu])
        self.w = np.where(self.I == self.J, 1.0, math.sqrt(2.0))
        E = np.zeros((self.m, n, n))
        for q, (i, j) in enumerate(iu):
            E[q, i, j] = 1.0
            E[q, j, i] = 1.0
        self.E = E
        self.S_id = self.svec(E).T
        self.s_I = self.svec(np.eye(n))

    def svec(self, X):
        """svec of the last two axes of ``X``."""
        return X[..., self.I, self.J] * self.w

    def smat(self, x) -> np.ndarray:
        """The symmetric matrix of a variable's ``m`` entries (exactly symmetric)."""
        X = np.zeros((self.n, self.n))
        X[self.I, self.J] = x
        X[self.J, self.I] = x
        return X

    def lyap(self, G, alpha: float = 0.0):
        """svec images of ``X -> G^T X + X G + 2 alpha X`` for a stack of G: (..., rows m, vars m)."""
        G = np.asarray(G)
        L = np.einsum("...ji,qjk->...qik", G, self.E) + np.einsum("qij,...jk->...qik", self.E, G) \
            + 2.0 * alpha * self.E
        return np.swapaxes(self.svec(L), -1, -2)


_BASES: dict = {}


def basis(n: int) -> SvecBasis:
    """The (cached) :class:`SvecBasis` of size n."""
    if n not in _BASES:
        _BASES[n] = SvecBasis(n)
    return _BASES[n]


def mirror(X) -> np.ndarray:
    """The exactly symmetric matrix with the upper triangle of X (the triangle svec stores)."""
    return np.triu(X) + np.triu(X, 1).T


class Builder:
    """Rows ``s = b - A x`` in PSD cones of size n, non-negative cones and zero cones (equalities).

    Variables are symmetric ``n x n`` matrices (``m`` entries each, :meth:`matrix_var`) and
    scalars (:meth:`scalar_var`); a block ``(offset, G)`` applies the dense ``(rows, k)``
    array ``G`` to the ``k`` variable entries from ``offset`` on.
    """

    def __init__(self, n: int):
        self.B = basis(n)
        self.n, self.m = n, self.B.m
        self.nvar = 0
        self.rows = []          # (blocks [(offset, dense block)], b vector, "psd" | "nn")

    def matrix_var(self) -> int:
        off = self.nvar
        self.nvar += self.m
        return off

    def scalar_var(self) -> int:
        off = self.nvar
        self.nvar += 1
        return off

    def lmi(self, blocks, const) -> None:
        """``const + sum_blocks (block @ x_var) >= 0`` (PSD); blocks: ``[(offset, (m, k) array)]``."""
        self.rows.append((blocks, self.B.svec(const), "psd"))

    def nonneg(self, blocks, const: float) -> None:
        """Scalar ``const + sum_blocks (block @ x_var) >= 0``; blocks: ``[(offset, (1, k) array)]``."""
        self.rows.append(([(off, np.asarray(blk, dtype=np.float64).reshape(1, -1)) for off, blk in blocks],
                          np.array([float(const)]), "nn"))

    def eq(self, blocks, k: int) -> None:
        """``sum_blocks (block @ x_var) = 0`` (k rows); blocks: ``[(offset, (k, j) array)]``."""
        self.rows.append(([(off, np.asarray(blk, dtype=np.float64)) for off, blk in blocks], np.zeros(int(k)), "eq"))

    def assemble(self):
        """``(A, b, cones)``: sparse A, vector b and the cones in row order, a list of
        ``("psd", n)`` / ``("nn", k)`` / ``("zero", k)`` (consecutive rows of the same scalar kind merged
        into one cone)."""
        ri, ci, vals, b = [], [], [], []
        r0 = 0
        cones = []
        for blocks, bvec, kind in self.rows:
            for off, blk in blocks:
                blk = np.asarray(blk)
                nz = np.nonzero(blk)
                ri.append(nz[0] + r0)
                ci.append(nz[1] + off)
                vals.append(-blk[nz])
            b.append(bvec)
            r0 += len(bvec)
            if kind in ("nn", "eq") and cones and cones[-1][0] == ("zero" if kind == "eq" else "nn"):
                cones[-1] = (cones[-1][0], cones[-1][1] + len(bvec))
            elif kind == "eq":
                cones.append(("zero", len(bvec)))
            else:
                cones.append(("psd", self.n) if kind == "psd" else ("nn", 1))
        A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(ri), np.concatenate(ci))),
                          shape=(r0, self.nvar))
        return A, np.concatenate(b), cones


def solver_options(overrides=None) -> dict:
    """:data:`DEFAULT_SOLVER_OPTS` updated by ``overrides`` (a dict of Clarabel settings).

    Raises
    ------
    ValueError
        ``overrides`` is not a dict, or names a setting Clarabel does not have.
    """
    opts = dict(DEFAULT_SOLVER_OPTS)
    if overrides:
        if not isinstance(overrides, dict):
            raise ValueError(f"`solver_opts` must be a dict of Clarabel settings, got {type(overrides).__name__}")
        _check_settings(overrides)
        opts.update(overrides)
    return opts


def _check_settings(opts):
    import clarabel

    known = clarabel.DefaultSettings()
    unknown = [key for key in opts if key != "verbose" and not hasattr(known, key)]
    if unknown:
        raise ValueError(f"`solver_opts` has unknown Clarabel setting(s) {unknown}")


def _settings(opts: Mapping):
    import clarabel

    _check_settings(opts)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, val in opts.items():
        setattr(settings, key, bool(val) if key == "verbose" else val)
    return settings


def solve(A, b, c, cones, opts: Mapping):
    """Minimize ``c . x`` subject to ``A x + s = b``, ``s`` in ``cones``, with Clarabel.

    Parameters
    ----------
    A : scipy.sparse matrix, b, c : 1-d arrays
    cones : list of ("psd", n), ("nn", k) or ("zero", k) (equality rows)
    opts : mapping
        Clarabel settings (:func:`solver_options`).

    Returns
    -------
    (status, x, info)
        ``status`` in cvxpy's vocabulary (:data:`STATUS`; ``"solver_error"`` if Clarabel
        raised), ``x`` the float64 solution or None, ``info`` with ``iterations`` and
        ``solver_seconds`` [s] (or ``error``).
    """
    import clarabel

    settings = _settings(opts)
    Pq = sp.csc_matrix((A.shape[1], A.shape[1]))
    make = {"psd": clarabel.PSDTriangleConeT, "nn": clarabel.NonnegativeConeT, "zero": clarabel.ZeroConeT}
    cl = [make[kind](k) for kind, k in cones]
    try:
        sol = clarabel.DefaultSolver(Pq, c, A, b, cl, settings).solve()
    except (RuntimeError, ValueError, ArithmeticError) as exc:
        return "solver_error", None, {"error": str(exc)}
    raw = str(sol.status)
    status = STATUS.get(raw, f"solver_error ({raw})")
    x = np.asarray(sol.x, dtype=np.float64) if sol.x is not None else None
    return status, x, {"iterations": int(sol.iterations), "solver_seconds": float(sol.solve_time)}


def solve_cvxpy(problem, opts: Mapping, *, warm_start: bool = True) -> tuple[str, dict]:
    """Solve a (compiled, parametrized) cvxpy problem with Clarabel: the one cvxpy call of the project.

    Returns ``(status, info)``: cvxpy's status word (``"solver_error"`` if Clarabel raised) and
    ``{"iterations", "solver_seconds"}`` or ``{"error": message}``. cvxpy's "Solution may be
    inaccurate" warning is not repeated: the status says it, and no status certifies anything
    (only the exact check does).

    ``warm_start`` is cvxpy's flag (its default True): cvxpy then hands the new data of a
    re-solved problem to the Clarabel solver object of the previous solve (``update``) instead of
    building a new one, so the result depends on what that problem solved before in the process
    (measured: the Table 4 paper-preset CQLF decay rate 2.7859 or 2.7883 1/s depending on whether
    another vertex set was solved first). False builds a new solver each time, as the direct
    Clarabel path does; :mod:`certify.lmi` passes False.
    """
    import warnings

    import cvxpy as cp

    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            problem.solve(solver=cp.CLARABEL, warm_start=bool(warm_start), **opts)
    except cp.error.SolverError as exc:
        return "solver_error", {"error": str(exc)}
    stats = problem.solver_stats
    return str(problem.status), {"iterations": getattr(stats, "num_iters", None),
                                 "solver_seconds": getattr(stats, "solve_time", None)}
