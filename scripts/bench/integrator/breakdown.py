"""Per-step cost of ours (generic kernel): njit micro-loops over hsim's kernels (rhs, Jacobian, W = I/(h gamma) - J
with LU, one LU solve) at a mid-transient state, combined with ours' counters at rtol = 1e-6."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from hsim.ode.common import lu_factor, lu_solve
from hsim.ode.solve import solve
from hsim.ode.tableau import RODAS5P
from scripts.bench import common as bc
from scripts.bench.integrator.problems import T_END, ProblemA
from scripts.bench.integrator.solvers import problem_a_cases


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
        lu_factor(W, piv, n)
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
    lu_factor(W, piv, n)
    b = np.empty(n)
    acc = 0.0
    for k in range(n_iter):
        for i in range(n):
            b[i] = 1.0 + i + 1e-15 * k
        lu_solve(W, piv, b, n)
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
    cases = problem_a_cases(pa, rtol, np.array([T_END]), None)
    # the pieces run with a run-time size, as in the generic kernel: they add up to that one
    pieces = {
        "kernel": cases["ours-generic"][0],
        "kernel (specialized)": cases["ours-kernel"][0],
        "rhs": lambda: _loop_rhs(pa.rhs, y, pa.p, N),
        "jac": lambda: _loop_jac(pa.jac, y, pa.p, N),
        "W + lu_factor": lambda: _loop_lu(J, inv, N),
        "lu_solve": lambda: _loop_solve(J, inv, N),
    }
    res = bc.interleaved(pieces, cfg["repeats"], cfg["target"])
    # process CPU time (single-threaded code): less sensitive to preemption than wall time
    ns = {k: bc.median(v["cpu"]) / N * 1e9 for k, v in res.items() if not k.startswith("kernel")}
    c = row["solvers"]["ours-kernel"]["counters"]
    attempts = c["nsteps"] + c["nreject"]
    stages = RODAS5P.stages
    parts_ns = {"rhs": c["nfev"] * ns["rhs"], "jac": c["njev"] * ns["jac"],
                "W + lu_factor": c["nlu"] * ns["W + lu_factor"], "lu_solve": c["nlu"] * stages * ns["lu_solve"]}
    total_ns = bc.median(res["kernel"]["cpu"]) * 1e9
    return {"rtol": rtol, "counters": c, "attempts": attempts, "stages": stages, "ns_per_call": ns,
            "kernel_ns": total_ns, "kernel_ns_per_attempt": total_ns / attempts,
            "specialized_ns_per_attempt": bc.median(res["kernel (specialized)"]["cpu"]) * 1e9 / attempts,
            "parts_ns_per_solve": parts_ns,
            "other_ns_per_solve": total_ns - sum(parts_ns.values()),
            "jacobian_nonzeros": int(np.count_nonzero(J)), "n": pa.n}
