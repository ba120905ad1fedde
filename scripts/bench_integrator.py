#!/usr/bin/env python
"""Work-precision and throughput benchmark of hsim's Rodas5P kernel, all solvers in one run.

Usage::

    .venv/bin/python scripts/bench_integrator.py [--quick] [--out runs/bench]

Writes ``<out>/integrator.json`` (every raw number, machine and version facts) and
``<out>/integrator.md`` (the markdown tables, also printed).

What is measured, and how
-------------------------
The machine is shared and noisy, so solvers are compared only *within this run*:
every timing is a median over rounds, and in each round every solver of a group
runs once, in a rotated order (:func:`_bench_common.interleaved`); ratios are
medians of per-round ratios. One warm-up call per solver (JIT compilation,
dispatcher specialisation) is excluded. Fast calls are batched so one timing
sample lasts at least ``target`` seconds.

**Problem A** - the nominal closed-loop step: full model (Eq. 52, 9 states),
nominal parameters, QFT controller, ``x_pd = 0.04 m`` from rest, ``t in [0, 1] s``.

* Reference: scipy ``solve_ivp(method="Radau", rtol=1e-11,
  atol=default_atol(rtol=1e-11))`` with the analytic Jacobian, cross-checked
  against hsim's own solver at the same tolerances (their difference is reported).
* Error measures, against the reference: (1) final time ``|x_p(1) - x_p,ref(1)| / x_pd``;
  (2) final time ``max_i |y_i(1) - y_ref,i(1)| / scale_i``; (3) the same scaled
  maximum over a uniform output grid on [0, 1] s, where
  ``scale = default_atol(model, controller, rtol) / rtol`` = 1 mm, 1 cm/s, 1e5 Pa,
  1e5 Pa, 1 um, 1 mm/s and the controller-state scales (rtol independent).
  The system has settled by t = 1 s, so (3) is the more telling measure.
* Solvers, each for every rtol of the sweep with ``atol = default_atol(rtol)``:

  - ``ours-kernel``: :func:`hsim.ode.rosenbrock.integrate` (the kernel that
    :func:`hsim.ode.solve.solve` calls) with preallocated arrays: the integrator alone;
  - ``ours-solve``: :func:`hsim.ode.solve.solve` with ``MODELS["full"]``,
    ``autonomous=True``, ``t_eval=[1.0]`` (adds argument validation);
  - ``simulate``: ``hsim.simulate(x_pd=0.04, rtol=rtol)`` end to end, as a user
    calls it (default 1001 outputs, default atol, nominal params, QFT built per call);
  - ``numbalsoda``: numbalsoda's LSODA (C++ port of ODEPACK LSODA; it has no
    Jacobian input, so it builds the Jacobian by finite differences, jt = 2).
    Its rhs is a ``numba.cfunc`` that calls :func:`hsim.model.closed_loop.full_rhs`.
    numbalsoda takes a *scalar* atol only, so it integrates ``u = y / scale`` with
    ``atol = rtol``: its error weights ``rtol |u_i| + rtol`` are exactly
    ``(rtol |y_i| + default_atol_i) / scale_i``, the same per-component
    tolerances as everyone else. Work arrays for the cfunc live in the
    per-trajectory data vector (no allocation per rhs call, thread-safe);
  - ``scipy-LSODA`` / ``scipy-Radau`` / ``scipy-BDF``: ``scipy.integrate.solve_ivp``
    with a Python rhs that wraps the numba ``full_rhs`` (one fresh output array per
    call: scipy keeps references to returned arrays, so reusing one buffer would
    corrupt its state) and the analytic ``full_jac`` via ``jac=``. Timed with
    ``t_eval=[1.0]``; step counts from an untimed run with ``t_eval=None``.

  Counters: steps (rejected), rhs calls, Jacobians; numbalsoda's rhs calls are
  counted in the cfunc.
* Equal accuracy: log-log interpolation of each solver's (error, time) curve at
  the errors ours reaches at each rtol (no extrapolation).

**Problem B** - N samples uniform over ``ranges("table3")`` (``numpy.random.default_rng(seed)``,
one ``uniform(lo, hi, N)`` per name in :data:`hsim.model.params.UNCERTAIN` order),
``x_pd = 0.04 m``, 1 s, rtol = 1e-6, default atol: ours via ``solve_batch`` (one
output, t = 1 s) and ``simulate_batch`` (end to end, 1001 outputs) with numba
threads = 1 and 2; numbalsoda in an ``njit`` loop (1 thread) and a ``prange``
loop (2 threads; thread safety checked by comparing to the serial results
bit for bit), also at the rtol where it matches ours' problem-A accuracy; scipy
LSODA on the first few samples, extrapolated per trajectory. Accuracy of every
batch: final-state scaled error against ours at rtol = 1e-10.

**Compile time / caching** - fresh subprocesses (``sys.executable -c``) timing
``import hsim`` and the first ``simulate()``: once with ``NUMBA_CACHE_DIR`` pointed
at an empty temporary directory (first-ever compile), then twice more with the
same directory (numba's on-disk cache). Plus the import time of the dependencies
alone and ``python -X importtime`` of ``import hsim`` with a warm cache.

**Per-step cost** - njit micro-loops over hsim's own kernels (rhs, Jacobian,
W = I/(h gamma) - J with LU, one LU solve) at a mid-transient state, combined
with ours' counters at rtol = 1e-6 to split the kernel's time per step.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bench_common as bc  # noqa: E402

import numba  # noqa: E402
from numba import njit, prange  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import hsim  # noqa: E402
from hsim import models  # noqa: E402
from hsim.ode.common import STATS_FIELDS, lu_factor, lu_solve  # noqa: E402
from hsim.model.controller import qft  # noqa: E402
from hsim.model.params import UNCERTAIN, nominal, ranges  # noqa: E402
from hsim.ode.rosenbrock import integrate  # noqa: E402
from hsim.ode.solve import solve, solve_batch  # noqa: E402
from hsim.ode.tableau import RODAS5P  # noqa: E402

# `hsim.simulate` is the function (hsim/__init__ re-exports it); the module is:
hsim_sim = importlib.import_module("hsim.simulate")

MODEL = "full"
XPD = 0.04          # step [m]
T_END = 1.0         # [s]
MAX_STEPS = 200_000
BATCH_RTOL = 1e-6
BATCH_REF_RTOL = 1e-10
SCIPY_METHODS = ("LSODA", "Radau", "BDF")
#: Problem A timing groups: the fast solvers get more rounds (``repeats_fast``); the slow
#: scipy solvers are timed in their own rounds together with ours-kernel (``repeats``).
SLOW_SOLVERS = ("scipy-Radau", "scipy-BDF")
#: Tighter tolerances run only for the cheap LSODA solvers, to extend their work-precision
#: curves to the errors ours reaches (for the equal-accuracy comparison).
EXTRA_RTOLS = (1e-9, 1e-10, 1e-11)
EXTRA_SOLVERS = ("numbalsoda", "scipy-LSODA")

CONFIGS = {
    "full": dict(rtols=[1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8], repeats=7, repeats_fast=15, target=0.02, n_batch=1000,
                 n_scipy_batch=20, batch_repeats=7, ref_rtol=1e-11, n_grid=201, breakdown_n=200_000),
    "quick": dict(rtols=[1e-4, 1e-6, 1e-8], repeats=3, repeats_fast=5, target=0.005, n_batch=100,
                  n_scipy_batch=5, batch_repeats=3, ref_rtol=1e-11, n_grid=101, breakdown_n=50_000),
}

INSTALL_HINT = ("numbalsoda is an optional, bench-only dependency. Install it into the venv with\n"
                "    apt-get install -y gfortran   # it builds from source on Python 3.11\n"
                f"    {sys.executable} -m pip install numbalsoda")


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------
# problem set-up
# ---------------------------------------------------------------------------


class ProblemA:
    """The nominal closed-loop step and everything the solvers share."""

    def __init__(self, x_pd: float = XPD):
        self.params = nominal()
        self.ctrl = qft()
        self.x_pd = float(x_pd)
        self.p = models.pack(self.params, self.ctrl, self.x_pd)
        self.y0 = models.initial_state(MODEL, self.params, self.ctrl.order)
        self.n = self.y0.size
        self.scale = hsim_sim.default_atol(MODEL, self.ctrl, 1.0)   # = atol / rtol
        self.rhs, self.jac, self.guard = models.MODELS[MODEL]
        self.names = models.STATE_NAMES(MODEL, self.ctrl.order)

    def atol(self, rtol: float) -> np.ndarray:
        return hsim_sim.default_atol(MODEL, self.ctrl, rtol)


def scipy_functions(p: np.ndarray, n: int):
    """Python rhs / Jacobian for solve_ivp wrapping the numba kernels (the 'scipy user' baseline)."""
    rhs = models.full_rhs
    jac = models.full_jac

    def fun(t, y):
        dy = np.empty(n)
        rhs(t, y, p, dy)
        return dy

    def jacf(t, y):
        J = np.empty((n, n))
        jac(t, y, p, J)
        return J

    return fun, jacf


# ---------------------------------------------------------------------------
# numbalsoda (optional)
# ---------------------------------------------------------------------------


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
    """numbalsoda's LSODA on the scaled state ``u = y / scale`` (see the module docstring).

    The data vector of one trajectory is ``[p (k), scale (n), y work (n), dy work (n), nfev (1)]``.
    """

    def __init__(self, nbl, n: int, k: int):
        self.nbl = nbl
        self.n, self.k = n, k
        self.width = k + 3 * n + 1
        full_rhs = models.full_rhs
        ip, isc, iy, idy, icnt = 0, k, k + n, k + 2 * n, k + 3 * n
        width = self.width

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

        self.cfunc = rhs
        self.address = rhs.address
        lsoda = nbl.lsoda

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

        self.serial, self.parallel = serial, parallel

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


# ---------------------------------------------------------------------------
# Problem A: work-precision sweep
# ---------------------------------------------------------------------------


def errors(y_final, y_grid, ref_final, ref_grid, pa: ProblemA) -> dict:
    y_final = np.asarray(y_final, float)
    ok = y_final.shape == ref_final.shape and np.all(np.isfinite(y_final))
    return {
        "err_xp_final": float(abs(y_final[0] - ref_final[0]) / pa.x_pd) if ok else float("nan"),
        "err_scaled_final": bc.scaled_error(y_final, ref_final, pa.scale),
        "err_scaled_grid": bc.scaled_error(y_grid, ref_grid, pa.scale) if y_grid is not None else float("nan"),
    }


def reference(pa: ProblemA, cfg: dict, t_grid: np.ndarray) -> dict:
    """Radau at rtol = ref_rtol, and ours at the same tolerances as a cross-check."""
    rtol = cfg["ref_rtol"]
    atol = pa.atol(rtol)
    fun, jacf = scipy_functions(pa.p, pa.n)
    log(f"reference: scipy Radau rtol={rtol:g} ...")
    t = time.perf_counter()
    r = solve_ivp(fun, (0.0, T_END), pa.y0, method="Radau", rtol=rtol, atol=atol, jac=jacf, t_eval=t_grid)
    t_radau = time.perf_counter() - t
    if r.status != 0:
        raise RuntimeError(f"reference Radau failed: {r.message}")
    ref_grid = r.y.T.copy()
    ref_final = ref_grid[-1].copy()
    t = time.perf_counter()
    s = solve(pa.rhs, pa.jac, pa.y0, (0.0, T_END), t_eval=t_grid, p=pa.p, rtol=rtol, atol=atol, guard=pa.guard,
              autonomous=True, max_steps=MAX_STEPS)
    t_ours = time.perf_counter() - t
    cross = errors(s.y[-1], s.y, ref_final, ref_grid, pa)
    per_comp = (np.max(np.abs(s.y - ref_grid), axis=0) / pa.scale).tolist()
    return {"method": "scipy Radau", "rtol": rtol, "atol": atol, "wall_s": t_radau, "nfev": int(r.nfev),
            "njev": int(r.njev), "nlu": int(r.nlu), "t_grid": t_grid, "y_final": ref_final, "y_grid": ref_grid,
            "cross_check_ours": {"wall_s": t_ours, "status": s.message, "stats": s.stats, **cross,
                                 "scaled_grid_per_component": dict(zip(pa.names, per_comp))}}


def problem_a_cases(pa: ProblemA, rtol: float, t_grid: np.ndarray, nb: Numbalsoda | None) -> dict:
    """name -> (timed callable, accuracy function returning (y_final, y_grid, counters))."""
    atol = pa.atol(rtol)
    n = pa.n
    cases = {}

    # ours: the kernel with preallocated arrays (exactly what solve() calls)
    te1 = np.array([T_END])
    Y1 = np.empty((1, n))
    st = np.zeros(len(STATS_FIELDS), dtype=np.int64)
    cn = np.zeros(4, dtype=np.int64)
    yl = np.empty(n)

    def ours_kernel():
        st[:] = 0
        cn[:] = 0
        return integrate(pa.rhs, pa.jac, pa.guard, pa.y0, 0.0, T_END, te1, pa.p, rtol, atol, 0.0, np.inf,
                         MAX_STEPS, True, Y1, st, cn, yl)

    def ours_solve(t_eval=te1):
        return solve(pa.rhs, pa.jac, pa.y0, (0.0, T_END), t_eval=t_eval, p=pa.p, rtol=rtol, atol=atol,
                     guard=pa.guard, autonomous=True, max_steps=MAX_STEPS)

    def ours_acc():
        s = ours_solve()
        g = ours_solve(t_grid)
        status, _, _ = ours_kernel()
        same = bool(np.array_equal(Y1[0], s.y[-1]))
        return s.y[-1], g.y, {**s.stats, "status": s.message, "kernel_equals_solve": same,
                              "kernel_status": int(status)}

    cases["ours-kernel"] = (ours_kernel, None)
    cases["ours-solve"] = (ours_solve, ours_acc)

    def sim():
        return hsim.simulate(x_pd=pa.x_pd, t_end=T_END, rtol=rtol)

    def sim_acc():   # same steps as ours-solve (same kernel); only its final state is compared
        tr = sim()
        return tr.x[-1], None, {**tr.stats, "status": tr.status}

    cases["simulate"] = (sim, sim_acc)

    if nb is not None:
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

        cases["numbalsoda"] = (nbl, nbl_acc)

    fun, jacf = scipy_functions(pa.p, n)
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


def problem_a(pa: ProblemA, cfg: dict, nb: Numbalsoda | None) -> dict:
    t_grid = np.linspace(0.0, T_END, cfg["n_grid"])
    ref = reference(pa, cfg, t_grid)
    sweep = []
    for rtol in list(cfg["rtols"]) + list(EXTRA_RTOLS):
        extra = rtol not in cfg["rtols"]
        log(f"problem A: rtol={rtol:g}" + (f" (only {', '.join(EXTRA_SOLVERS)})" if extra else ""))
        cases = problem_a_cases(pa, rtol, t_grid, nb)
        if extra:
            cases = {k: v for k, v in cases.items() if k in EXTRA_SOLVERS}
        acc = {}
        for name, (_, acc_fn) in cases.items():
            if acc_fn is None:
                continue
            y_final, y_grid, counters = acc_fn()
            acc[name] = {**errors(y_final, y_grid, ref["y_final"], ref["y_grid"], pa), "counters": counters}
        if "ours-kernel" in cases:
            acc = {"ours-kernel": dict(acc["ours-solve"]), **acc}
        fast = {k: v[0] for k, v in cases.items() if k not in SLOW_SOLVERS}
        slow = {k: v[0] for k, v in cases.items() if k in SLOW_SOLVERS or k == "ours-kernel"}
        timing = bc.interleaved(fast, cfg["repeats_fast"], cfg["target"])
        timing_slow = bc.interleaved(slow, cfg["repeats"], cfg["target"]) if len(slow) > 1 else {}
        for name in cases:
            grp = timing_slow if name in SLOW_SOLVERS else timing
            tm = grp[name]
            base = grp.get("ours-kernel")
            acc[name].update({"time_s": bc.spread(tm["times"]), "times_s": tm["times"],
                              "cpu_s": bc.spread(tm["cpu"]), "cpus_s": tm["cpu"], "number": tm["number"],
                              "warmup_s": tm["warmup_s"],
                              "ratio_to_ours_kernel": bc.paired_ratio(tm["times"], base["times"]) if base else None,
                              "cpu_ratio_to_ours_kernel": bc.paired_ratio(tm["cpu"], base["cpu"]) if base else None,
                              "group": "slow" if name in SLOW_SOLVERS else "fast"})
        if "ours-kernel" in timing_slow:
            acc["ours-kernel"]["time_s_slow_group"] = bc.spread(timing_slow["ours-kernel"]["times"])
        sweep.append({"rtol": rtol, "atol": pa.atol(rtol), "solvers": acc, "extra": extra})
    return {"reference": ref, "sweep": sweep, "solvers": list(sweep[0]["solvers"])}


def equal_accuracy(a: dict, measure: str) -> list[dict]:
    """For each rtol of ours: the time every other solver needs for ours' error there."""
    solvers = a["solvers"]
    def curve(s):
        rows = [r for r in a["sweep"] if s in r["solvers"]]
        return ([r["solvers"][s][measure] for r in rows], [r["solvers"][s]["time_s"]["median"] for r in rows],
                [r["rtol"] for r in rows])

    curves = {s: curve(s) for s in solvers}
    rows = []
    for r in a["sweep"]:
        if "ours-kernel" not in r["solvers"]:
            continue
        e = r["solvers"]["ours-kernel"][measure]
        t_ours = r["solvers"]["ours-kernel"]["time_s"]["median"]
        row = {"rtol_ours": r["rtol"], "error": e, "time_ours_s": t_ours, "others": {}}
        for s in solvers:
            if s in ("ours-kernel", "ours-solve", "simulate"):
                continue
            errs, times, rtols = curves[s]
            t_s = bc.interp_loglog(errs, times, e)
            rt_s = bc.interp_loglog(errs, rtols, e)
            row["others"][s] = {"time_s": t_s, "rtol": rt_s,
                                "ratio": (t_s / t_ours) if (t_s is not None and t_ours) else None}
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------
# Problem B: batch throughput
# ---------------------------------------------------------------------------


def batch_inputs(pa: ProblemA, n: int, seed: int):
    rng = np.random.default_rng(seed)
    box = ranges("table3")
    samples = {name: rng.uniform(box[name][0], box[name][1], n) for name in UNCERTAIN}
    P = hsim_sim.pack_batch(samples, n, np.full(n, pa.x_pd), pa.params, pa.ctrl)
    Y0 = np.tile(models.initial_state(MODEL, pa.params, pa.ctrl.order), (n, 1))
    Y0[:, 2] = Y0[:, 3] = 0.5 * (samples["Ps"] + pa.params.Pr)   # as simulate_batch does
    return samples, P, Y0


def matched_rtol(a: dict, target_rtol: float, solver: str, measure: str = "err_scaled_grid"):
    """rtol at which ``solver`` reaches ours' problem-A error at ``target_rtol`` (None if out of range)."""
    row = next((r for r in a["sweep"] if math.isclose(r["rtol"], target_rtol)), None)
    if row is None or solver not in row["solvers"]:
        return None, None
    e = row["solvers"]["ours-kernel"][measure]
    errs = [r["solvers"][solver][measure] for r in a["sweep"] if solver in r["solvers"]]
    rtols = [r["rtol"] for r in a["sweep"] if solver in r["solvers"]]
    return bc.interp_loglog(errs, rtols, e), e


def problem_b(pa: ProblemA, cfg: dict, nb: Numbalsoda | None, seed: int, a: dict) -> dict:
    n = cfg["n_batch"]
    samples, P, Y0 = batch_inputs(pa, n, seed)
    rtol = BATCH_RTOL
    atol = pa.atol(rtol)
    te1 = [T_END]
    nmax = numba.config.NUMBA_NUM_THREADS
    threads = [1, 2] if nmax >= 2 else [1]

    def ours_batch(rt=rtol, at=atol):
        return solve_batch(pa.rhs, pa.jac, Y0, (0.0, T_END), P, t_eval=te1, rtol=rt, atol=at, guard=pa.guard,
                           autonomous=True, max_steps=MAX_STEPS)

    t_dense = np.linspace(0.0, T_END, hsim_sim.DEFAULT_N_EVAL)

    def ours_batch_dense():
        return solve_batch(pa.rhs, pa.jac, Y0, (0.0, T_END), P, t_eval=t_dense, rtol=rtol, atol=atol,
                           guard=pa.guard, autonomous=True, max_steps=MAX_STEPS)

    def sim_batch():
        return hsim.simulate_batch(samples, pa.x_pd, T_END, rtol=rtol, base=pa.params, controller=pa.ctrl)

    log(f"problem B: reference batch (ours, rtol={BATCH_REF_RTOL:g}, {n} samples)")
    numba.set_num_threads(nmax)
    ref = ours_batch(BATCH_REF_RTOL, pa.atol(BATCH_REF_RTOL))
    ref_y = ref["y"][:, -1, :]

    def acc_of(Y, ok=None):
        ok = np.all(np.isfinite(Y), axis=1) if ok is None else ok & np.all(np.isfinite(Y), axis=1)
        e = np.max(np.abs(Y - ref_y[:Y.shape[0]]) / pa.scale, axis=1)
        e = e[ok & (ref["status"][:Y.shape[0]] == 0)]
        return {"scaled_final_median": float(np.median(e)) if e.size else None,
                "scaled_final_p95": float(np.percentile(e, 95)) if e.size else None,
                "scaled_final_max": float(np.max(e)) if e.size else None, "n_compared": int(e.size)}

    out = {"n": n, "seed": seed, "rtol": rtol, "ref_rtol": BATCH_REF_RTOL,
           "sampling": "numpy.random.default_rng(seed).uniform(lo, hi, n) per name in UNCERTAIN order",
           "ranges": ranges("table3"), "ref_status_counts": _counts(ref["status"]), "cases": {}}

    cases, setup, meta = {}, {}, {}
    for th in threads:
        cases[f"ours solve_batch {th}t"] = ours_batch
        setup[f"ours solve_batch {th}t"] = (lambda th=th: numba.set_num_threads(th))
        meta[f"ours solve_batch {th}t"] = {"threads": th, "kind": "ours", "outputs": 1}
    for th in threads:
        cases[f"ours solve_batch 1001 outputs {th}t"] = ours_batch_dense
        setup[f"ours solve_batch 1001 outputs {th}t"] = (lambda th=th: numba.set_num_threads(th))
        meta[f"ours solve_batch 1001 outputs {th}t"] = {"threads": th, "kind": "ours", "outputs": 1001}
    for th in threads:
        cases[f"ours simulate_batch {th}t"] = sim_batch
        setup[f"ours simulate_batch {th}t"] = (lambda th=th: numba.set_num_threads(th))
        meta[f"ours simulate_batch {th}t"] = {"threads": th, "kind": "ours", "outputs": 1001}

    # correctness of the set-up: solve_batch with these P, Y0 == simulate_batch's last row
    numba.set_num_threads(nmax)
    r_sb = ours_batch()
    r_sim = sim_batch()
    same_as_sim = bool(np.array_equal(r_sb["y"][:, -1, :], r_sim.x[:, -1, :], equal_nan=True))
    out["solve_batch_equals_simulate_batch"] = same_as_sim
    out["ours_status_counts"] = _counts(r_sb["status"])
    attempts = r_sb["stats"][:, 0] + r_sb["stats"][:, 1]
    half = n // 2
    out["work_balance_static_2"] = float(attempts.sum() / (2 * max(attempts[:half].sum(), attempts[half:].sum())))
    out["ours_stats_mean"] = dict(zip(STATS_FIELDS, r_sb["stats"].mean(axis=0).tolist()))
    out["ours_accuracy"] = acc_of(r_sb["y"][:, -1, :], r_sb["status"] == 0)

    nb_rt, nb_e = (None, None)
    if nb is not None:
        U0 = Y0 / pa.scale
        D = nb.data(P, pa.scale)
        nb_rt, nb_e = matched_rtol(a, rtol, "numbalsoda") if a else (None, None)
        out["numbalsoda_matched"] = {"rtol": nb_rt, "ours_problem_a_err_scaled_grid": nb_e,
                                     "note": "rtol at which numbalsoda's problem-A grid error equals ours' at "
                                             f"rtol={rtol:g} (log-log interpolation); None: outside the sweep"}
        # thread-safety check: prange (2 threads) vs serial, bit for bit
        Dn = D.copy()
        Us, oks = nb.batch(U0, Dn, rtol, parallel=False)
        nfev_serial = Dn[:, -1].copy()
        numba.set_num_threads(nmax)
        Up, okp = nb.batch(U0, D.copy(), rtol, parallel=True)
        out["numbalsoda_thread_safe_check"] = {
            "threads": nmax, "identical_to_serial": bool(np.array_equal(Us, Up) and np.array_equal(oks, okp)),
            "note": "numbalsoda's lsoda_wrapper builds a local LSODA object per call (no static state in "
                    "LSODA.cpp of 0.3.4); checked here by comparing prange and serial results bit for bit"}
        out["numbalsoda_success"] = int(oks.sum())
        out["numbalsoda_nfev_mean"] = float(nfev_serial.mean())
        out["numbalsoda_accuracy"] = acc_of(Us * pa.scale, oks)
        rts = [("same rtol", rtol)]
        if nb_rt is not None:
            rts.append(("matched accuracy", nb_rt))
        for label, rt in rts:
            for par, th in ((False, 1), (True, nmax)):
                if par and nmax < 2:
                    continue
                name = f"numbalsoda {'prange' if par else 'loop'} {th}t" + (" @matched" if label != "same rtol" else "")
                cases[name] = (lambda rt=rt, par=par: nb.batch(U0, D, rt, parallel=par))
                setup[name] = (lambda th=th: numba.set_num_threads(th))
                meta[name] = {"threads": th, "kind": "numbalsoda", "rtol": rt, "outputs": 1}
            if label != "same rtol":
                Um, okm = nb.batch(U0, D.copy(), rt, parallel=True)
                out["numbalsoda_matched"]["accuracy"] = acc_of(Um * pa.scale, okm)

    # scipy LSODA on a subset
    n_sub = min(cfg["n_scipy_batch"], n)
    funs = [scipy_functions(P[j], pa.n) for j in range(n_sub)]

    def scipy_subset():
        Ys = np.empty((n_sub, pa.n))
        for j in range(n_sub):
            fun, jacf = funs[j]
            r = solve_ivp(fun, (0.0, T_END), Y0[j], method="LSODA", rtol=rtol, atol=atol, jac=jacf, t_eval=te1)
            Ys[j] = r.y[:, -1] if r.status == 0 else np.nan
        return Ys

    cases["scipy LSODA subset"] = scipy_subset
    meta["scipy LSODA subset"] = {"threads": 1, "kind": "scipy", "n": n_sub, "outputs": 1}
    out["scipy_accuracy"] = acc_of(scipy_subset())

    log(f"problem B: timing {len(cases)} cases x {cfg['batch_repeats']} rounds")
    timing = bc.interleaved(cases, cfg["batch_repeats"], 0.0, setup=setup, pause=0.25)
    numba.set_num_threads(nmax)
    for name, tm in timing.items():
        m = meta[name]
        n_traj = m.get("n", n)
        med = bc.median(tm["times"])
        out["cases"][name] = {**m, "n_traj": n_traj, "time_s": bc.spread(tm["times"]), "times_s": tm["times"],
                              "per_traj_s": med / n_traj, "traj_per_s": n_traj / med,
                              "cores_used": bc.median([cp / w for cp, w in zip(tm["cpu"], tm["times"]) if w > 0]),
                              "cpu_s": bc.spread(tm["cpu"]), "cpus_s": tm["cpu"]}
    out["threading_layer"] = bc.threading_layer()
    c = out["cases"]
    t = {k: v["times_s"] for k, v in c.items()}

    def per_traj_times(name):
        return [x / c[name]["n_traj"] for x in t[name]]

    ratios = {}

    class _R(dict):   # name -> {"median": paired median ratio, "min": ratio of the best rounds}
        def __setitem__(self, key, pair):
            num, den = pair
            super().__setitem__(key, {"median": bc.paired_ratio(num, den), "min": min(num) / min(den)})

    ratios = _R()
    o1, o2 = "ours solve_batch 1t", "ours solve_batch 2t"
    sp = "scipy LSODA subset"
    ratios["ours 1t vs scipy LSODA, per trajectory"] = (per_traj_times(sp), per_traj_times(o1))
    if o2 in c:
        ratios["ours 2t throughput vs scipy LSODA (1 core)"] = (per_traj_times(sp), per_traj_times(o2))
        ratios["parallel efficiency ours solve_batch t1/(2 t2)"] = (t[o1], [2 * x for x in t[o2]])
        for s1, s2, label in (("ours solve_batch 1001 outputs 1t", "ours solve_batch 1001 outputs 2t",
                               "solve_batch 1001 outputs"),
                              ("ours simulate_batch 1t", "ours simulate_batch 2t", "simulate_batch")):
            ratios[f"parallel efficiency ours {label} t1/(2 t2)"] = (t[s1], [2 * x for x in t[s2]])
    if nb is not None:
        ratios["ours 1t vs numbalsoda loop 1t, same rtol"] = (t["numbalsoda loop 1t"], t[o1])
        if o2 in c:
            ratios["ours 2t vs numbalsoda prange 2t, same rtol"] = (t[f"numbalsoda prange {nmax}t"], t[o2])
            ratios["parallel efficiency numbalsoda prange t1/(2 t2)"] = (
                t["numbalsoda loop 1t"], [2 * x for x in t[f"numbalsoda prange {nmax}t"]])
        if "numbalsoda loop 1t @matched" in c:
            ratios["ours 1t vs numbalsoda loop 1t, equal accuracy"] = (t["numbalsoda loop 1t @matched"], t[o1])
            if o2 in c:
                ratios["ours 2t vs numbalsoda prange 2t, equal accuracy"] = (
                    t[f"numbalsoda prange {nmax}t @matched"], t[o2])
    out["ratios"] = dict(ratios)
    return out


_BLAS_PROBE_SNIPPET = r"""
import json, sys
import numpy as np, numba
sys.path.insert(0, {scripts!r})
import bench_integrator as B, _bench_common as bc
import hsim
pa = B.ProblemA()
samples, P, Y0 = B.batch_inputs(pa, {n}, {seed})
atol = pa.atol(B.BATCH_RTOL)
t_dense = np.linspace(0.0, B.T_END, 1001)
def so():
    return hsim.solve_batch(pa.rhs, pa.jac, Y0, (0.0, B.T_END), P, t_eval=t_dense, rtol=B.BATCH_RTOL, atol=atol,
                            guard=pa.guard, autonomous=True, max_steps=B.MAX_STEPS)
def sb():
    return hsim.simulate_batch(samples, pa.x_pd, B.T_END, rtol=B.BATCH_RTOL, base=pa.params, controller=pa.ctrl)
cases, setup = {{}}, {{}}
for th in (1, 2):
    for name, f in (("solve_batch 1001 outputs", so), ("simulate_batch", sb)):
        cases[f"{{name}} {{th}}t"] = f
        setup[f"{{name}} {{th}}t"] = (lambda th=th: numba.set_num_threads(th))
res = bc.interleaved(cases, {repeats}, 0.0, setup=setup, pause=0.25)
out = {{k: {{"times": v["times"], "cpu": v["cpu"]}} for k, v in res.items()}}
print("BENCH_JSON " + json.dumps(out))
"""


def blas_probe(cfg: dict, seed: int) -> dict:
    """simulate_batch vs solve_batch (same 1001 outputs), 1 and 2 threads, with OpenBLAS threads as
    configured by default and with ``OPENBLAS_NUM_THREADS=1`` (fresh subprocesses, default numba cache)."""
    n = min(cfg["n_batch"], 300)
    code = _BLAS_PROBE_SNIPPET.format(scripts=str(Path(__file__).resolve().parent), n=n, seed=seed,
                                      repeats=cfg["batch_repeats"])
    out = {"n": n, "runs": {}}
    for label, extra in (("default", {}), ("OPENBLAS_NUM_THREADS=1", {"OPENBLAS_NUM_THREADS": "1"})):
        log(f"problem B: BLAS-thread probe ({label}, {n} samples)")
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
        env.update(extra)
        r = _run_snippet(code, env)
        r.pop("_stderr", None)
        cases = {k: v for k, v in r.items() if isinstance(v, dict)}
        row = {"returncode": r["returncode"], "stderr_tail": r.get("stderr_tail")}
        for k, v in cases.items():
            row[k] = {"median_s": bc.median(v["times"]), "min_s": min(v["times"]),
                      "cpu_per_wall": bc.median([c / w for c, w in zip(v["cpu"], v["times"]) if w > 0])}
        for name in ("solve_batch 1001 outputs", "simulate_batch"):
            if f"{name} 1t" in cases:
                row[f"efficiency {name}"] = bc.paired_ratio(cases[f"{name} 1t"]["times"],
                                                            [2 * x for x in cases[f"{name} 2t"]["times"]])
        out["runs"][label] = row
    return out


def _counts(status) -> dict:
    names = hsim_sim.STATUS_NAMES
    vals, cnt = np.unique(np.asarray(status), return_counts=True)
    return {names.get(int(v), str(int(v))): int(c) for v, c in zip(vals, cnt)}


# ---------------------------------------------------------------------------
# compile time and caching (fresh subprocesses)
# ---------------------------------------------------------------------------

_READY_SNIPPET = r"""
import time, json, sys
t0 = time.perf_counter()
import hsim
t1 = time.perf_counter()
sig_after_import = "scipy.signal" in sys.modules
tr = hsim.simulate()
t2 = time.perf_counter()
tr = hsim.simulate()
t3 = time.perf_counter()
print("BENCH_JSON " + json.dumps({"import_hsim_s": t1 - t0, "first_simulate_s": t2 - t1,
      "second_simulate_s": t3 - t2, "ready_s": t2 - t0, "status": tr.status,
      "scipy_signal_loaded_by_import": sig_after_import,
      "scipy_signal_loaded_by_first_simulate": "scipy.signal" in sys.modules}))
"""

_DEPS_SNIPPET = r"""
import time, json
r = {}
t = time.perf_counter(); import numpy; r["numpy"] = time.perf_counter() - t
t = time.perf_counter(); import numba; r["numba"] = time.perf_counter() - t
t = time.perf_counter(); import scipy.signal; r["scipy.signal"] = time.perf_counter() - t
t = time.perf_counter(); import scipy.integrate; r["scipy.integrate"] = time.perf_counter() - t
print("BENCH_JSON " + json.dumps(r))
"""

_IMPORTTIME_TOP = 14


def _run_snippet(code: str, env: dict, extra_args=()) -> dict:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, *extra_args, "-c", code], env=env, capture_output=True, text=True,
                       cwd=bc.REPO, timeout=600)
    wall = time.perf_counter() - t
    res = {"process_wall_s": wall, "returncode": r.returncode}
    for line in r.stdout.splitlines():
        if line.startswith("BENCH_JSON "):
            res.update(json.loads(line[len("BENCH_JSON "):]))
    if r.returncode != 0:
        res["stderr_tail"] = r.stderr[-2000:]
    res["_stderr"] = r.stderr
    return res


_PURE_SNIPPET = r"""
import json, time
import numpy as np
from scipy.integrate import solve_ivp
from hsim.model import closed_loop as models
from hsim.model import params
from hsim.model.controller import qft
from hsim.simulate import default_atol
# NUMBA_DISABLE_JIT=1: models.full_rhs / full_jac are the plain-Python functions (what a scipy user writes)
c = qft(); par = params.nominal(); p = models.pack(par, c, 0.04)
y0 = models.initial_state("full", par, 3)
def fun(t, y):
    dy = np.empty(9); models.full_rhs(t, y, p, dy); return dy
def jac(t, y):
    J = np.empty((9, 9)); models.full_jac(t, y, p, J); return J
out = {}
for rtol in (1e-6,):
    ts = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        r = solve_ivp(fun, (0.0, 1.0), y0, method="LSODA", rtol=rtol, atol=default_atol("full", c, rtol),
                      jac=jac, t_eval=[1.0])
        ts.append(time.perf_counter() - t)
    out[str(rtol)] = {"median_s": float(np.median(ts)), "min_s": float(np.min(ts)), "nfev": int(r.nfev),
                      "status": int(r.status), "x_p_final": float(r.y[0, -1])}
print("BENCH_JSON " + json.dumps(out))
"""


def pure_python_scipy(repeats: int) -> dict:
    """scipy LSODA with the model as plain Python (numba disabled): the usual scipy set-up."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = _run_snippet(_PURE_SNIPPET.replace("REPEATS", str(int(repeats))), env)
    r.pop("_stderr", None)
    return r


def compile_and_cache() -> dict:
    out = {"runs": []}
    with tempfile.TemporaryDirectory(prefix="hsim-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("first-ever compile (empty NUMBA_CACHE_DIR)", "second process (on-disk cache)",
                      "third process (on-disk cache)"):
            log(f"compile: {label}")
            r = _run_snippet(_READY_SNIPPET, env)
            r.pop("_stderr", None)
            out["runs"].append({"label": label, **r})
        out["cache_files"] = sum(len(f) for _, _, f in os.walk(cache))
        log("compile: import breakdown (-X importtime, warm cache)")
        r = _run_snippet("import hsim", env, ("-X", "importtime"))
        cum = {}
        for line in r["_stderr"].splitlines():
            if not line.startswith("import time:"):
                continue
            parts = [s.strip() for s in line[len("import time:"):].split("|")]
            if len(parts) != 3 or parts[2] in cum:
                continue
            name = parts[2]
            if name.startswith("hsim") or name.count(".") <= 1 and not name.startswith("_"):
                try:
                    cum[name] = int(parts[1]) * 1e-6
                except ValueError:
                    pass
        top = sorted(cum.items(), key=lambda kv: -kv[1])[:_IMPORTTIME_TOP]
        out["importtime_cumulative_s"] = dict(top)
        deps = _run_snippet(_DEPS_SNIPPET, env)
        deps.pop("_stderr", None)
        out["deps_import_s"] = deps
    return out


# ---------------------------------------------------------------------------
# per-step cost breakdown
# ---------------------------------------------------------------------------


@njit
def _loop_rhs(rhs, y, p, n_iter):
    dy = np.empty(y.size)
    acc = 0.0
    y0 = y[0]
    for k in range(n_iter):
        y[0] = y0 + 1e-15 * k
        rhs(0.0, y, p, dy)
        acc += dy[1]
    y[0] = y0
    return acc


@njit
def _loop_jac(jac, y, p, n_iter):
    n = y.size
    J = np.empty((n, n))
    acc = 0.0
    y0 = y[0]
    for k in range(n_iter):
        y[0] = y0 + 1e-15 * k
        jac(0.0, y, p, J)
        acc += J[2, 2]
    y[0] = y0
    return acc


@njit
def _loop_lu(J, inv, n_iter):
    """Build W = I*inv - J as the kernel does, then lu_factor."""
    n = J.shape[0]
    W = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    acc = 0.0
    for k in range(n_iter):
        for i in range(n):
            for j in range(n):
                W[i, j] = -J[i, j]
            W[i, i] += inv * (1.0 + 1e-15 * k)
        lu_factor(W, piv)
        acc += W[n - 1, n - 1]
    return acc


@njit
def _loop_solve(J, inv, n_iter):
    n = J.shape[0]
    W = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    for i in range(n):
        for j in range(n):
            W[i, j] = -J[i, j]
        W[i, i] += inv
    lu_factor(W, piv)
    b = np.empty(n)
    acc = 0.0
    for k in range(n_iter):
        for i in range(n):
            b[i] = 1.0 + i + 1e-15 * k
        lu_solve(W, piv, b)
        acc += b[0]
    return acc


def per_step_breakdown(pa: ProblemA, a: dict, cfg: dict) -> dict:
    """Cost of the kernel's pieces (ns per call) and the kernel time per step they imply."""
    row = next((r for r in a["sweep"] if math.isclose(r["rtol"], 1e-6)), a["sweep"][len(a["sweep"]) // 2])
    rtol = row["rtol"]
    # a mid-transient state (t = 5 ms: valve open, pressures moving)
    s = solve(pa.rhs, pa.jac, pa.y0, (0.0, T_END), t_eval=[0.005], p=pa.p, rtol=1e-8, atol=pa.atol(1e-8),
              guard=pa.guard, autonomous=True)
    y = s.y[0].copy()
    J = np.empty((pa.n, pa.n))
    pa.jac(0.0, y, pa.p, J)
    h_typ = T_END / max(row["solvers"]["ours-kernel"]["counters"]["nsteps"], 1)
    inv = 1.0 / (h_typ * float(RODAS5P.gamma))
    N = cfg["breakdown_n"]
    kernel = problem_a_cases(pa, rtol, np.array([T_END]), None)["ours-kernel"][0]
    pieces = {
        "kernel": kernel,
        "rhs": lambda: _loop_rhs(pa.rhs, y, pa.p, N),
        "jac": lambda: _loop_jac(pa.jac, y, pa.p, N),
        "W + lu_factor": lambda: _loop_lu(J, inv, N),
        "lu_solve": lambda: _loop_solve(J, inv, N),
    }
    res = bc.interleaved(pieces, cfg["repeats"], cfg["target"])
    # process CPU time (single-threaded code): less sensitive to preemption than wall time
    ns = {k: bc.median(v["cpu"]) / N * 1e9 for k, v in res.items() if k != "kernel"}
    c = row["solvers"]["ours-kernel"]["counters"]
    attempts = c["nsteps"] + c["nreject"]
    stages = RODAS5P.stages
    parts_ns = {"rhs": c["nfev"] * ns["rhs"], "jac": c["njev"] * ns["jac"],
                "W + lu_factor": c["nlu"] * ns["W + lu_factor"], "lu_solve": c["nlu"] * stages * ns["lu_solve"]}
    total_ns = bc.median(res["kernel"]["cpu"]) * 1e9
    return {"rtol": rtol, "counters": c, "attempts": attempts, "stages": stages, "ns_per_call": ns,
            "kernel_ns": total_ns, "kernel_ns_per_attempt": total_ns / attempts,
            "parts_ns_per_solve": parts_ns,
            "other_ns_per_solve": total_ns - sum(parts_ns.values()),
            "jacobian_nonzeros": int(np.count_nonzero(J)), "n": pa.n}


# ---------------------------------------------------------------------------
# markdown report
# ---------------------------------------------------------------------------


def _ms(x):
    return None if x is None else 1e3 * x


def render(res: dict) -> str:
    L = []
    m = res["machine"]
    cfg = res["config"]
    L.append(f"# Integrator benchmark ({res['mode']})\n")
    dirty = [f for f in m["git"]["dirty_files"] if f.startswith("hsim/")]
    L.append(f"Machine: {m['cpu_model']}, os.cpu_count() = {m['os_cpu_count']}, numba threads max = "
             f"{m['numba_num_threads_max']} (layer: {res.get('threading_layer')}), load average at start "
             f"{', '.join(f'{x:.2f}' for x in m['loadavg_start'] or [])}, at end "
             f"{', '.join(f'{x:.2f}' for x in res.get('loadavg_end') or [])} (1-min load at each section: "
             + ", ".join(f"{k} {v:.2f}" for k, v in res.get("loadavg_1min", {}).items()) + "; a load above ~0.5 "
             "means other processes shared the 2 cores and timings are inflated). "
             f"Python {m['python']}, numpy {m['versions']['numpy']}, scipy {m['versions']['scipy']}, numba "
             f"{m['versions']['numba']}, numbalsoda {m['versions']['numbalsoda'] or 'not installed'}; hsim "
             f"commit {str(m['git']['commit'])[:10]} (hsim files modified in the work tree at start: "
             f"{', '.join(dirty) if dirty else 'none'}). Total run time {res['wall_s']:.0f} s.\n")
    L.append(f"Timings: median of interleaved rounds, warm-up excluded; ratios are medians of per-round ratios. "
             f"Problem A: {cfg['repeats_fast']} rounds for ours / numbalsoda / scipy-LSODA, {cfg['repeats']} rounds "
             f"for scipy Radau and BDF (timed in their own rounds with ours-kernel); problem B: "
             f"{cfg['batch_repeats']} rounds.\n")
    if res.get("numbalsoda_missing"):
        L.append("**numbalsoda is missing**: its rows are empty.\n\n```\n" + res["numbalsoda_missing"] + "\n```\n")

    a = res.get("problem_a")
    if a:
        ref = a["reference"]
        cc = ref["cross_check_ours"]
        L.append("## Problem A: nominal 1 s step, x_pd = 0.04 m, full model, QFT\n")
        L.append(f"Reference: scipy Radau, rtol = {ref['rtol']:g}, atol = default_atol(rtol = {ref['rtol']:g}), "
                 f"analytic Jacobian ({ref['wall_s']:.2f} s, {ref['nfev']} rhs calls). Cross-check against ours at "
                 "the same tolerances:\n")
        L.append(bc.md_table(["ours vs reference", "\\|dx_p(1)\\|/x_pd", "final max_i \\|dy_i\\|/scale_i",
                              f"grid ({cfg['n_grid']} pts) max \\|dy_i\\|/scale_i", "ours steps", "ours time [s]"],
                             [["rtol " + f"{ref['rtol']:g}", cc["err_xp_final"], cc["err_scaled_final"],
                               cc["err_scaled_grid"], cc["stats"]["nsteps"], cc["wall_s"]]]))
        worst = max(cc["scaled_grid_per_component"].items(), key=lambda kv: kv[1])
        L.append(f"\n(largest grid difference in component {worst[0]}: {worst[1]:.2e}.) scale = "
                 "default_atol(model, controller, rtol) / rtol = ["
                 + ", ".join(f"{v:.3g}" for v in res["scale"]) + "] (SI, state order "
                 + ", ".join(res["state_names"]) + ").\n")
        solvers = a["solvers"]
        hdr = ["rtol"] + solvers

        L.append(f"Rows {', '.join(f'{x:g}' for x in EXTRA_RTOLS)} run only {', '.join(EXTRA_SOLVERS)} "
                 "(to extend their curves for the equal-accuracy comparison A7).\n")

        def grid(key, f=lambda x: x):
            return [[r["rtol"]] + [f(r["solvers"][s].get(key)) if s in r["solvers"] else None for s in solvers]
                    for r in a["sweep"]]

        L.append("\n### A1. Wall time per solve [ms] (median)\n")
        L.append(bc.md_table(hdr, grid("time_s", lambda x: None if x is None else _ms(x["median"]))))
        L.append("\n### A2. Time relative to ours-kernel, same rtol (> 1: slower than ours): median of per-round "
                 "wall-time ratios (in brackets: process CPU-time ratio)\n")
        L.append(bc.md_table(hdr, [[r["rtol"]] + [
            (f"{bc.fmt(r['solvers'][s]['ratio_to_ours_kernel'])} ({bc.fmt(r['solvers'][s]['cpu_ratio_to_ours_kernel'])})"
             if s in r["solvers"] and r["solvers"][s]["ratio_to_ours_kernel"] is not None else None)
            for s in solvers] for r in a["sweep"] if "ours-kernel" in r["solvers"]]))
        L.append("\n### A3. Error: final-time \\|x_p(1) - x_p,ref(1)\\| / x_pd\n")
        L.append(bc.md_table(hdr, grid("err_xp_final")))
        L.append("\n### A4. Error: final-time max_i \\|y_i(1) - y_ref,i(1)\\| / scale_i\n")
        L.append(bc.md_table(hdr, grid("err_scaled_final")))
        L.append(f"\n### A5. Error: max over a {cfg['n_grid']}-point grid on [0, 1] s of "
                 "max_i \\|y_i - y_ref,i\\| / scale_i\n")
        hdr5 = [h for h in hdr if h != "simulate"]
        L.append(bc.md_table(hdr5, [[r["rtol"]] + [r["solvers"][s]["err_scaled_grid"] if s in r["solvers"] else None
                                                    for s in solvers if s != "simulate"] for r in a["sweep"]]))
        L.append("\n### A6. Work: steps (rejected) / rhs calls / Jacobians\n")
        rows = []
        for r in a["sweep"]:
            row = [r["rtol"]]
            for s in ["ours-solve", "numbalsoda", "scipy-LSODA", "scipy-Radau", "scipy-BDF"]:
                if s not in r["solvers"]:
                    row.append(None)
                    continue
                c = r["solvers"][s]["counters"]
                steps = f"{c['nsteps']}" + (f" ({c['nreject']})" if "nreject" in c else "") if "nsteps" in c else "?"
                row.append(f"{steps} / {c.get('nfev', '?')} / {c.get('njev', 'FD')}")
            rows.append(row)
        L.append(bc.md_table(["rtol", "ours", "numbalsoda", "scipy-LSODA", "scipy-Radau", "scipy-BDF"], rows))
        L.append("\n(numbalsoda: steps not exposed; FD = finite-difference Jacobian inside LSODA.)\n")

        for measure, title in (("err_scaled_grid", "grid scaled error (A5)"),
                               ("err_scaled_final", "final-time scaled error (A4)")):
            eq = res["equal_accuracy"][measure]
            others = [s for s in solvers if s not in ("ours-kernel", "ours-solve", "simulate")]
            L.append(f"\n### A7. At equal accuracy ({title}): other solver's time / ours-kernel time at the error "
                     "ours reaches (log-log interpolation; '-' = outside the other solver's range; in brackets the "
                     "rtol it needs)\n")
            rows = []
            for r in eq:
                row = [r["rtol_ours"], r["error"], _ms(r["time_ours_s"])]
                for s in others:
                    o = r["others"][s]
                    row.append("-" if o["ratio"] is None else f"{o['ratio']:.3g} ({o['rtol']:.2g})")
                rows.append(row)
            L.append(bc.md_table(["ours rtol", "ours error", "ours [ms]"] + others, rows))

        ov = res.get("overhead")
        if ov:
            L.append("\n### A8. Python-level overhead of ours at rtol = 1e-6 [ms] (median)\n")
            L.append(bc.md_table(["call", "ms", "x kernel"],
                                 [[k, _ms(v), v / ov["ours-kernel"]] for k, v in ov.items()]))

    pp = res.get("pure_python_scipy")
    if pp and "1e-06" in pp:
        r = pp["1e-06"]
        ours = None
        if a:
            row = next((x for x in a["sweep"] if math.isclose(x["rtol"], 1e-6)), None)
            if row and "ours-kernel" in row["solvers"]:
                ours = row["solvers"]["ours-kernel"]["time_s"]["median"]
        L.append("\n### A9. scipy LSODA with the model as plain Python (NUMBA_DISABLE_JIT=1), rtol = 1e-6\n")
        L.append("The usual scipy set-up: the same model functions run by the interpreter, analytic Jacobian. "
                 "Timed in a separate process (not interleaved with ours).\n")
        L.append(bc.md_table(["solver", "median [ms]", "min [ms]", "rhs calls", "x_p(1) [m]", "ours-kernel [ms]",
                              "ratio (median / ours)"],
                             [["scipy-LSODA, pure-Python rhs", _ms(r["median_s"]), _ms(r["min_s"]), r["nfev"],
                               r["x_p_final"], _ms(ours) if ours else "-",
                               (r["median_s"] / ours) if ours else "-"]]))

    b = res.get("problem_b")
    if b:
        L.append(f"\n## Problem B: batch of {b['n']} samples uniform over table3 (seed {b['seed']}), "
                 f"x_pd = 0.04 m, 1 s, rtol = {b['rtol']:g}\n")
        L.append(f"Reference statuses (ours at rtol {b['ref_rtol']:g}): {b['ref_status_counts']}; ours at "
                 f"rtol {b['rtol']:g}: {b['ours_status_counts']}; mean per trajectory: "
                 + ", ".join(f"{k} {v:.0f}" for k, v in b["ours_stats_mean"].items())
                 + f". solve_batch set-up reproduces simulate_batch bit for bit: "
                   f"{bc.fmt(b['solve_batch_equals_simulate_batch'])}.\n")
        rows = []
        for name, c in b["cases"].items():
            rows.append([name, c["threads"], c.get("rtol", b["rtol"]), c["n_traj"], c["outputs"],
                         _ms(c["time_s"]["median"]), _ms(c["time_s"]["min"]), c["time_s"]["iqr_rel"],
                         _ms(c["per_traj_s"]), c["traj_per_s"], c["cores_used"]])
        L.append(bc.md_table(["case", "threads", "rtol", "trajectories", "outputs", "batch [ms] median",
                              "batch [ms] best", "IQR/median", "per trajectory [ms]", "trajectories/s", "CPU/wall"],
                             rows))
        L.append("\n(CPU/wall: process CPU time over wall time, the cores the case actually got; with the omp "
                 "layer it includes worker spin-waiting.)\n")
        L.append("\nAccuracy of the batches (final state vs ours at rtol 1e-10, max_i \\|dy_i\\|/scale_i over "
                 "trajectories):\n")
        arows = [["ours rtol 1e-6", *(b["ours_accuracy"][k] for k in ("scaled_final_median", "scaled_final_p95",
                                                                      "scaled_final_max", "n_compared"))]]
        if "numbalsoda_accuracy" in b:
            arows.append(["numbalsoda rtol 1e-6", *(b["numbalsoda_accuracy"][k] for k in (
                "scaled_final_median", "scaled_final_p95", "scaled_final_max", "n_compared"))])
            mt = b.get("numbalsoda_matched", {})
            if mt.get("accuracy"):
                arows.append([f"numbalsoda rtol {mt['rtol']:.3g} (matched)", *(mt["accuracy"][k] for k in (
                    "scaled_final_median", "scaled_final_p95", "scaled_final_max", "n_compared"))])
        arows.append(["scipy LSODA subset", *(b["scipy_accuracy"][k] for k in (
            "scaled_final_median", "scaled_final_p95", "scaled_final_max", "n_compared"))])
        L.append(bc.md_table(["batch", "median", "95th pct", "max", "n"], arows))
        if "numbalsoda_thread_safe_check" in b:
            ts = b["numbalsoda_thread_safe_check"]
            L.append(f"\nnumbalsoda prange ({ts['threads']} threads) identical to the serial loop bit for bit: "
                     f"{bc.fmt(ts['identical_to_serial'])}. numbalsoda succeeded on {b['numbalsoda_success']} of "
                     f"{b['n']}; mean rhs calls {b['numbalsoda_nfev_mean']:.0f}. Matched-accuracy rtol: "
                     f"{bc.fmt(b['numbalsoda_matched']['rtol'])} (problem-A grid error of ours at 1e-6: "
                     f"{bc.fmt(b['numbalsoda_matched']['ours_problem_a_err_scaled_grid'])}).\n")
        targets = {"ours 1t vs scipy LSODA, per trajectory": (">= 100", lambda v: v >= 100),
                   "ours 1t vs numbalsoda loop 1t, same rtol": ("> 1", lambda v: v > 1),
                   "ours 1t vs numbalsoda loop 1t, equal accuracy": ("> 1", lambda v: v > 1),
                   "ours 2t vs numbalsoda prange 2t, same rtol": ("> 1", lambda v: v > 1),
                   "ours 2t vs numbalsoda prange 2t, equal accuracy": ("> 1", lambda v: v > 1),
                   "parallel efficiency ours solve_batch t1/(2 t2)": (">= 0.85", lambda v: v >= 0.85),
                   "parallel efficiency ours simulate_batch t1/(2 t2)": (">= 0.85", lambda v: v >= 0.85)}
        rows = []
        for k, v in b["ratios"].items():
            tgt = targets.get(k)
            med = v["median"]
            rows.append([k, med, v["min"], tgt[0] if tgt else "",
                         (bc.fmt(bool(tgt[1](med))) if tgt and med == med else "")])
        L.append("\n### B. Ratios (speed-ups: time of the other / time of ours)\n")
        L.append(bc.md_table(["ratio", "median of per-round ratios", "from best rounds (min)", "target",
                              "met (median)"], rows))
        bp = b.get("blas_probe")
        if bp:
            L.append(f"\nOpenBLAS-thread probe ({bp['n']} samples, fresh subprocesses): do OpenBLAS worker "
                     "threads, woken by BLAS calls in the Python layer (numpy/scipy) and busy-waiting afterwards, "
                     "compete with numba's threads? Same cases with the default OpenBLAS threads and with "
                     "OPENBLAS_NUM_THREADS=1:\n")
            rows = []
            for label, r in bp["runs"].items():
                for name in ("solve_batch 1001 outputs", "simulate_batch"):
                    if f"{name} 1t" not in r:
                        continue
                    rows.append([label, name, _ms(r[f"{name} 1t"]["median_s"]), r[f"{name} 1t"]["cpu_per_wall"],
                                 _ms(r[f"{name} 2t"]["median_s"]), r[f"{name} 2t"]["cpu_per_wall"],
                                 r.get(f"efficiency {name}")])
            L.append(bc.md_table(["environment", "call", "1t [ms]", "1t CPU/wall", "2t [ms]", "2t CPU/wall",
                                  "efficiency t1/(2 t2)"], rows))
        L.append(f"\nStatic 2-way split work balance of the batch (sum of step attempts / (2 x larger half)): "
                 f"{b['work_balance_static_2']:.3f} (upper bound on efficiency from load imbalance alone, if numba "
                 f"splits the range in two contiguous halves).\n")

    c = res.get("compile")
    if c:
        L.append("\n## Compile time and caching (fresh subprocesses)\n")
        rows = [[r["label"], r.get("import_hsim_s"), r.get("first_simulate_s"), r.get("ready_s"),
                 r.get("second_simulate_s"), r["process_wall_s"],
                 "import" if r.get("scipy_signal_loaded_by_import") else
                 ("first simulate" if r.get("scipy_signal_loaded_by_first_simulate") else "no"), r["returncode"]]
                for r in c["runs"]]
        L.append(bc.md_table(["process", "import hsim [s]", "first simulate() [s]", "ready (import + first) [s]",
                              "second simulate() [s]", "process wall [s]", "scipy.signal loaded by", "rc"], rows))
        warm = [r.get("ready_s") for r in c["runs"][1:] if r.get("ready_s") is not None]
        if warm:
            L.append(f"\nTarget: second process ready in < 2 s -> {warm[0]:.2f} s "
                     f"({'met' if warm[0] < 2 else 'NOT met'}).\n")
        d = c["deps_import_s"]
        L.append("Dependencies alone (fresh process): " + ", ".join(
            f"import {k} {v:.2f} s" for k, v in d.items() if k not in ("process_wall_s", "returncode")) + ".\n")
        if c["importtime_cumulative_s"]:
            L.append("`python -X importtime -c 'import hsim'` (warm cache), largest cumulative times (hsim modules "
                     "and top-level packages):\n")
            L.append(bc.md_table(["module", "cumulative [s]"], sorted(c["importtime_cumulative_s"].items(),
                                                                    key=lambda kv: -kv[1])))

    bd = res.get("breakdown")
    if bd:
        L.append(f"\n## Per-step cost of ours (rtol = {bd['rtol']:g}, n = {bd['n']}, Jacobian nonzeros "
                 f"{bd['jacobian_nonzeros']})\n")
        L.append("njit micro-loops over hsim's kernels, interleaved with the whole kernel; process CPU time "
                 "medians.\n")
        rows = [[k, bd["ns_per_call"][k], {"rhs": bd["counters"]["nfev"], "jac": bd["counters"]["njev"],
                                           "W + lu_factor": bd["counters"]["nlu"],
                                           "lu_solve": bd["counters"]["nlu"] * bd["stages"]}[k],
                 1e-6 * bd["parts_ns_per_solve"][k], bd["parts_ns_per_solve"][k] / bd["kernel_ns"]]
                for k in bd["ns_per_call"]]
        rows.append(["other (stage sums, norm, control, dense output)", None, None, 1e-6 * bd["other_ns_per_solve"],
                     bd["other_ns_per_solve"] / bd["kernel_ns"]])
        rows.append(["kernel (measured)", None, bd["attempts"], 1e-6 * bd["kernel_ns"], 1.0])
        L.append(bc.md_table(["piece", "ns per call", "calls per solve", "ms per solve", "share"], rows))
        L.append(f"\nKernel time per step attempt: {bd['kernel_ns_per_attempt'] / 1e3:.2f} us "
                 f"({bd['stages']} stages: {bd['stages'] - 1} rhs + 1 after acceptance, 1 Jacobian, 1 LU, "
                 f"{bd['stages']} solves).\n")
    return "\n".join(L) + "\n"


# ---------------------------------------------------------------------------


def overhead(pa: ProblemA, cfg: dict) -> dict:
    """Where the Python layer spends time around the kernel (rtol = 1e-6)."""
    rtol = 1e-6
    atol = pa.atol(rtol)
    cases = problem_a_cases(pa, rtol, np.array([T_END]), None)
    tests = {
        "ours-kernel": cases["ours-kernel"][0],
        "ours-solve": cases["ours-solve"][0],
        "simulate(t_eval=[1], atol=given, params/controller given)":
            lambda: hsim.simulate(pa.params, pa.x_pd, T_END, t_eval=[T_END], rtol=rtol, atol=atol,
                                  controller=pa.ctrl),
        "simulate(t_eval=[1])": lambda: hsim.simulate(x_pd=pa.x_pd, t_end=T_END, t_eval=[T_END], rtol=rtol),
        "simulate() defaults (1001 outputs)": lambda: hsim.simulate(x_pd=pa.x_pd, t_end=T_END, rtol=rtol),
        "default_atol() alone": lambda: hsim_sim.default_atol(MODEL, pa.ctrl, rtol),
        "qft() alone": qft,
    }
    t = bc.interleaved(tests, cfg["repeats"], cfg["target"])
    return {k: bc.median(v["times"]) for k, v in t.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="~1 minute smoke version (3 tolerances, 3 repeats, "
                                                         "100-sample batch)")
    ap.add_argument("--out", default="runs/bench", help="output directory (default: runs/bench)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the problem-B samples (default 0)")
    ap.add_argument("--skip", default="", help="comma-separated sections to skip: a, pure, b, compile, breakdown")
    args = ap.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    mode = "quick" if args.quick else "full"
    cfg = dict(CONFIGS[mode])
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    res = {"mode": mode, "config": cfg, "command": " ".join([Path(sys.executable).name, *sys.argv]),
           "machine": bc.machine_info()}
    nbl, missing = load_numbalsoda()
    res["numbalsoda_missing"] = missing
    pa = ProblemA()
    res["scale"] = pa.scale
    res["state_names"] = pa.names
    nb = Numbalsoda(nbl, pa.n, pa.p.size) if nbl is not None else None

    res["loadavg_1min"] = {}

    def mark(section):
        if hasattr(os, "getloadavg"):
            res["loadavg_1min"][section] = os.getloadavg()[0]

    if "a" not in skip:
        mark("problem A")
        res["problem_a"] = problem_a(pa, cfg, nb)
        res["equal_accuracy"] = {m: equal_accuracy(res["problem_a"], m)
                                 for m in ("err_scaled_grid", "err_scaled_final")}
        log("overhead of the Python layer")
        res["overhead"] = overhead(pa, cfg)
    if "pure" not in skip:
        log("scipy LSODA with a plain-Python rhs (NUMBA_DISABLE_JIT=1 subprocess)")
        mark("pure python")
        res["pure_python_scipy"] = pure_python_scipy(3 if mode == "quick" else 5)
    if "b" not in skip:
        mark("problem B")
        res["problem_b"] = problem_b(pa, cfg, nb, args.seed, res.get("problem_a"))
        if mode == "full":   # two extra subprocesses; the smoke run skips them
            res["problem_b"]["blas_probe"] = blas_probe(cfg, args.seed)
    if "breakdown" not in skip and "problem_a" in res:
        log("per-step breakdown")
        mark("breakdown")
        res["breakdown"] = per_step_breakdown(pa, res["problem_a"], cfg)
    if "compile" not in skip:
        mark("compile")
        res["compile"] = compile_and_cache()
    mark("end")
    res["threading_layer"] = bc.threading_layer()
    res["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    res["wall_s"] = time.perf_counter() - t_start

    md = render(res)
    (out_dir / "integrator.json").write_text(json.dumps(bc.jsonable(res), indent=1) + "\n")
    (out_dir / "integrator.md").write_text(md)
    print(md)
    log(f"wrote {out_dir / 'integrator.json'} and {out_dir / 'integrator.md'} in {res['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
