"""The solvers of problem A, each as ``name -> (timed callable, accuracy function)``.

An accuracy function returns ``(y_final, y_grid, counters)``: the state at t = 1 s, the
states on the output grid (or None) and the work counters. numbalsoda is optional
(:func:`load_numbalsoda`); the benchmark runs without it.
"""
from __future__ import annotations

import sys

import numba
import numpy as np
from numba import njit, prange
from scipy.integrate import solve_ivp

import hsim
from hsim.model import closed_loop as models
from hsim.ode.common import STATS_FIELDS
from hsim.ode.rosenbrock import generic_kernel
from hsim.ode.solve import solve
from hsim.ode.specialize import specialize
from scripts.bench.integrator.problems import MAX_STEPS, SCIPY_METHODS, T_END, ProblemA, scipy_functions

INSTALL_HINT = ("numbalsoda is an optional, bench-only dependency. Install it into the venv with\n"
                "    apt-get install -y gfortran   # it builds from source on Python 3.11\n"
                f"    {sys.executable} -m pip install numbalsoda")


def load_numbalsoda():
    """(module, None) or (None, message) - the benchmark runs without it."""
    try:
        import numbalsoda
        return numbalsoda, None
    except Exception as exc:  # ImportError, or a broken shared library
        msg = f"numbalsoda is missing ({type(exc).__name__}: {exc}).\n{INSTALL_HINT}"
        print("WARNING: " + msg, file=sys.stderr)
        return None, msg


class Numbalsoda:
    """numbalsoda's LSODA on the scaled state ``u = y / scale`` (see the package docstring).

    The data vector of one trajectory is ``[p (k), scale (n), y work (n), dy work (n), nfev (1)]``.
    """

    def __init__(self, nbl, n: int, k: int):
        self.nbl = nbl
        self.n, self.k = n, k
        self.width = k + 3 * n + 1
        self.cfunc = _scaled_rhs_cfunc(nbl, n, k, self.width)
        self.address = self.cfunc.address
        self.serial, self.parallel = _batch_loops(nbl.lsoda)

    def data(self, P: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """(N, width) data matrix for parameter rows ``P`` (N, k)."""
        P = np.atleast_2d(P)
        D = np.zeros((P.shape[0], self.width))
        D[:, :self.k] = P
        D[:, self.k:self.k + self.n] = scale
        return D

    def one(self, u0, teval, d, rtol, mxstep=MAX_STEPS):
        d[-1] = 0.0
        return self.nbl.lsoda(self.address, u0, teval, d, rtol, rtol, mxstep)

    def batch(self, U0, D, rtol, parallel: bool, mxstep=MAX_STEPS):
        N = U0.shape[0]
        Uout = np.empty((N, self.n))
        ok = np.zeros(N, dtype=np.bool_)
        D[:, -1] = 0.0
        fn = self.parallel if parallel else self.serial
        fn(self.address, U0, np.array([0.0, T_END]), D, float(rtol), float(rtol), mxstep, Uout, ok)
        return Uout, ok


def _scaled_rhs_cfunc(nbl, n: int, k: int, width: int):
    """numba cfunc ``du = f(u scale) / scale`` that counts its calls in the last data slot."""
    full_rhs = models.full_rhs
    ip, isc, iy, idy, icnt = 0, k, k + n, k + 2 * n, k + 3 * n

    @numba.cfunc(nbl.lsoda_sig)
    def rhs(t, u_, du_, d_):
        u = numba.carray(u_, (n,))
        du = numba.carray(du_, (n,))
        d = numba.carray(d_, (width,))
        p = d[ip:isc]
        s = d[isc:iy]
        y = d[iy:idy]
        dy = d[idy:icnt]
        for i in range(n):
            y[i] = u[i] * s[i]
        full_rhs(t, y, p, dy)
        for i in range(n):
            du[i] = dy[i] / s[i]
        d[icnt] += 1.0

    return rhs


def _batch_loops(lsoda):
    """(serial, parallel) njit loops over trajectories writing the final states and successes."""
    @njit
    def serial(addr, U0, teval, D, rtol, atol, mxstep, Uout, ok):
        for j in range(U0.shape[0]):
            us, s = lsoda(addr, U0[j], teval, D[j], rtol, atol, mxstep)
            Uout[j, :] = us[us.shape[0] - 1]
            ok[j] = s

    @njit(parallel=True)
    def parallel(addr, U0, teval, D, rtol, atol, mxstep, Uout, ok):
        for j in prange(U0.shape[0]):
            us, s = lsoda(addr, U0[j], teval, D[j], rtol, atol, mxstep)
            Uout[j, :] = us[us.shape[0] - 1]
            ok[j] = s

    return serial, parallel


def _ours(pa: ProblemA, rtol: float, t_grid: np.ndarray) -> dict:
    """ours-kernel: the kernel specialized to the model (what simulate runs), with preallocated arrays;
    ours-generic: the generic kernel (model as function values, what solve(specialize=False) runs);
    ours-solve: solve(specialize=True), the validating Python layer over ours-kernel."""
    atol = pa.atol(rtol)
    n = pa.n
    te1 = np.array([T_END])
    Y1 = np.empty((1, n))
    st = np.zeros(len(STATS_FIELDS), dtype=np.int64)
    cn = np.zeros(4, dtype=np.int64)
    yl = np.empty(n)
    fixed = specialize(pa.rhs, pa.jac, pa.guard, n)
    generic = generic_kernel()

    def ours_kernel():
        st[:] = 0
        cn[:] = 0
        return fixed(pa.y0, 0.0, T_END, te1, pa.p, rtol, atol, 0.0, np.inf, MAX_STEPS, True, Y1, st, cn, yl)

    def ours_generic():
        st[:] = 0
        cn[:] = 0
        return generic(pa.rhs, pa.jac, pa.guard, pa.y0, 0.0, T_END, te1, pa.p, rtol, atol, 0.0, np.inf,
                       MAX_STEPS, True, Y1, st, cn, yl)

    def ours_solve(t_eval=te1, specialized=True):
        return solve(pa.rhs, pa.jac, pa.y0, (0.0, T_END), t_eval=t_eval, p=pa.p, rtol=rtol, atol=atol,
                     guard=pa.guard, autonomous=True, max_steps=MAX_STEPS, specialize=specialized)

    def ours_acc():
        s = ours_solve()
        g = ours_solve(t_grid)
        status, _, _ = ours_kernel()
        same = bool(np.array_equal(Y1[0], s.y[-1]))
        gen = ours_solve(t_grid, specialized=False)
        same_generic = bool(np.array_equal(gen.y, g.y) and gen.stats == g.stats)
        return s.y[-1], g.y, {**s.stats, "status": s.message, "kernel_equals_solve": same,
                              "kernel_status": int(status), "generic_equals_specialized": same_generic}

    return {"ours-kernel": (ours_kernel, None), "ours-generic": (ours_generic, None),
            "ours-solve": (ours_solve, ours_acc)}


def _simulate(pa: ProblemA, rtol: float) -> dict:
    """``hsim.simulate`` end to end; same steps as ours-solve, only its final state is compared."""
    def sim():
        return hsim.simulate(x_pd=pa.x_pd, t_end=T_END, rtol=rtol)

    def sim_acc():
        tr = sim()
        return tr.x[-1], None, {**tr.stats, "status": tr.status}

    return {"simulate": (sim, sim_acc)}


def _numbalsoda(pa: ProblemA, rtol: float, t_grid: np.ndarray, nb: Numbalsoda) -> dict:
    d = nb.data(pa.p, pa.scale)[0]
    u0 = pa.y0 / pa.scale
    te_nb = np.array([0.0, T_END])

    def nbl():
        return nb.one(u0, te_nb, d, rtol)

    def nbl_acc():
        us, ok = nb.one(u0, te_nb, d, rtol)
        nfev = int(d[-1])
        ug, okg = nb.one(u0, t_grid, d, rtol)
        return us[-1] * pa.scale, ug * pa.scale, {"nfev": nfev, "success": bool(ok and okg)}

    return {"numbalsoda": (nbl, nbl_acc)}


def _scipy(pa: ProblemA, rtol: float, t_grid: np.ndarray) -> dict:
    """solve_ivp with every method of SCIPY_METHODS; timed with one output, counted without t_eval."""
    atol = pa.atol(rtol)
    te1 = np.array([T_END])
    fun, jacf = scipy_functions(pa.p, pa.n)
    cases = {}
    for method in SCIPY_METHODS:
        def sp(method=method):
            return solve_ivp(fun, (0.0, T_END), pa.y0, method=method, rtol=rtol, atol=atol, jac=jacf, t_eval=te1)

        def sp_acc(method=method):
            r = solve_ivp(fun, (0.0, T_END), pa.y0, method=method, rtol=rtol, atol=atol, jac=jacf)
            g = solve_ivp(fun, (0.0, T_END), pa.y0, method=method, rtol=rtol, atol=atol, jac=jacf, t_eval=t_grid)
            yg = g.y.T if g.status == 0 and g.y.shape[1] == t_grid.size else None
            return r.y[:, -1], yg, {"nsteps": int(r.t.size - 1), "nfev": int(r.nfev), "njev": int(r.njev),
                                    "nlu": int(r.nlu), "status": r.message, "success": bool(r.status == 0)}

        cases[f"scipy-{method}"] = (sp, sp_acc)
    return cases


def problem_a_cases(pa: ProblemA, rtol: float, t_grid: np.ndarray, nb: Numbalsoda | None) -> dict:
    """name -> (timed callable, accuracy function returning (y_final, y_grid, counters))."""
    cases = {**_ours(pa, rtol, t_grid), **_simulate(pa, rtol)}
    if nb is not None:
        cases.update(_numbalsoda(pa, rtol, t_grid, nb))
    cases.update(_scipy(pa, rtol, t_grid))
    return cases
