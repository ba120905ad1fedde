"""Where a Monte Carlo trajectory's time goes (issue 14: the >= 2x Monte Carlo target), one thread.

Measured in one process, medians of interleaved repeats (docs/montecarlo.md, "Throughput"):

* per trajectory: ``simulate_checked`` with the Table 3 coverage certificate and without any (no V
  check), ``simulate_batch`` (integration and output only); the difference is the check's cost;
* per output point: ``region_exit``, ``full_rhs`` and ``lyapunov_point`` in njit loops over stored
  trajectories (each trajectory re-read 20 times, so it is in cache as in the kernel);
* per step attempt: the pieces of the Rodas5P step at a mid-transient state, with the state size fixed
  at 9 as in the specialized kernel: ``W = I/(h gamma) - J`` and ``lu_factor``, one ``lu_solve`` (8 per
  step), ``full_rhs`` (8 per step), ``full_jac`` (1 per step); and ``lu_solve`` against a substitution
  that visits only the factors' nonzeros through index lists (the same operations, bit-identical);
* the pivot sequences of ``lu_factor`` over the steps of 20 trajectories (4 step sizes each state; fewer for ``--n`` < 10);
* over those matrices (so the pivots vary as in a run): ``W`` + ``lu_factor`` + 8 ``lu_solve`` as shipped, against
  two variants with the same operations on finite data (results compared bit for bit): without the
  branches that skip zero multipliers, and straight-line code generated for n = 9 (every loop unrolled).

Usage: ``.venv/bin/python -m scripts.bench.mc_breakdown [--n 300] [--cert runs/bench/cover_table3.h5]
[--out runs/bench]`` -> ``mc_breakdown.md`` / ``.json`` (~2 min; the certificate is computed first if missing).
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit

from certify.lookup import CertificateSet
from hsim import ensemble as mc
from hsim import simulate
from hsim.ensemble.certificates import kernel_arrays
from hsim.lyapunov import MODEL_FULL, lyapunov_point, region_exit
from hsim.model import closed_loop as m
from hsim.model.controller import qft
from hsim.model.params import nominal, ranges
from hsim.ode.common import lu_factor, lu_solve
from hsim.ode.tableau import RODAS5P
from hsim.simulation import pack_batch, simulate_batch, validate_samples
from scripts.bench.common import RUNS_BENCH, machine_info
from scripts.bench.mc import ensure_certificate

N_STATES = 9
REREAD = 20


@njit
def _points_region(Y, P, sect):
    acc = 0
    for k in range(Y.shape[0]):
        s = sect[k]
        for _ in range(REREAD):
            for i in range(Y.shape[1]):
                acc += region_exit(Y[k, i], P[k], MODEL_FULL, s[0], s[1], s[2], s[3], s[4], s[5], s[6])
    return acc


@njit
def _points_rhs(Y, P):
    acc = 0.0
    dx = np.empty(N_STATES)
    for k in range(Y.shape[0]):
        for _ in range(REREAD):
            for i in range(Y.shape[1]):
                m.full_rhs(0.0, Y[k, i], P[k], dx)
                acc += dx[2]
    return acc


@njit
def _points_lyapunov(Y, P, Pm):
    acc = 0.0
    e, xa, ed, mg, dx = np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(N_STATES)
    for k in range(Y.shape[0]):
        for _ in range(REREAD):
            for i in range(Y.shape[1]):
                V, Vd = lyapunov_point(Y[k, i], P[k], MODEL_FULL, Pm[k], e, xa, ed, mg, dx)
                acc += V + Vd
    return acc


@njit
def _w(J, inv, W):
    for i in range(N_STATES):
        for j in range(N_STATES):
            W[i, j] = -J[i, j]
        W[i, i] += inv


@njit
def _step_lu(J, inv, n_iter):
    W = np.empty((N_STATES, N_STATES))
    piv = np.empty(N_STATES, dtype=np.int64)
    acc = 0.0
    for k in range(n_iter):
        _w(J, inv + 1e-12 * k, W)
        lu_factor(W, piv, N_STATES)
        acc += W[3, 3]
    return acc


@njit
def _pattern(W, lp, li, up, ui):
    ql = 0
    qu = 0
    for j in range(N_STATES):
        lp[j] = ql
        up[j] = qu
        for i in range(j):
            if W[i, j] != 0.0:
                ui[qu] = i
                qu += 1
        for i in range(j + 1, N_STATES):
            if W[i, j] != 0.0:
                li[ql] = i
                ql += 1
    lp[N_STATES] = ql
    up[N_STATES] = qu
    return ql, qu


@njit
def _solve_listed(W, piv, b, lp, li, up, ui):
    """lu_solve visiting only the nonzeros of the factors (index lists): the same operations, in the same order."""
    for k in range(N_STATES):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for j in range(N_STATES):
        bj = b[j]
        if bj != 0.0:
            for q in range(lp[j], lp[j + 1]):
                b[li[q]] -= W[li[q], j] * bj
    for j in range(N_STATES - 1, -1, -1):
        bj = b[j] * W[j, j]
        b[j] = bj
        if bj != 0.0:
            for q in range(up[j], up[j + 1]):
                b[ui[q]] -= W[ui[q], j] * bj


@njit
def _lu_branchless(W, piv):
    """lu_factor without the ``f != 0`` skip: the same values for finite W (x - 0 * y = x)."""
    for k in range(N_STATES):
        p = k
        big = abs(W[k, k])
        for i in range(k + 1, N_STATES):
            if abs(W[i, k]) > big:
                big = abs(W[i, k])
                p = i
        if not (big > 0.0) or not np.isfinite(big):
            return False
        piv[k] = p
        if p != k:
            for j in range(N_STATES):
                W[k, j], W[p, j] = W[p, j], W[k, j]
        inv = 1.0 / W[k, k]
        for i in range(k + 1, N_STATES):
            W[i, k] *= inv
            f = W[i, k]
            for j in range(k + 1, N_STATES):
                W[i, j] -= f * W[k, j]
        W[k, k] = inv
    return True


@njit
def _solve_branchless(W, piv, b):
    """lu_solve without the ``b_j != 0`` skips."""
    for k in range(N_STATES):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for j in range(N_STATES):
        bj = b[j]
        for i in range(j + 1, N_STATES):
            b[i] -= W[i, j] * bj
    for j in range(N_STATES - 1, -1, -1):
        bj = b[j] * W[j, j]
        b[j] = bj
        for i in range(j):
            b[i] -= W[i, j] * bj


def _unrolled_source(n: int) -> str:
    """Straight-line ``lu_factor`` / ``lu_solve`` for size n: the shipped operations in the shipped order."""
    f = ["def lu_factor_u(W, piv):"]
    for k in range(n):
        f += [f"    p = {k}", f"    big = abs(W[{k}, {k}])"]
        for i in range(k + 1, n):
            f += [f"    if abs(W[{i}, {k}]) > big:", f"        big = abs(W[{i}, {k}])", f"        p = {i}"]
        f += ["    if not (big > 0.0) or not np.isfinite(big):", "        return False", f"    piv[{k}] = p",
              f"    if p != {k}:"] + [f"        W[{k}, {j}], W[p, {j}] = W[p, {j}], W[{k}, {j}]" for j in range(n)]
        f += [f"    inv = 1.0 / W[{k}, {k}]"]
        for i in range(k + 1, n):
            f += [f"    W[{i}, {k}] *= inv", f"    if W[{i}, {k}] != 0.0:"]
            f += [f"        W[{i}, {j}] -= W[{i}, {k}] * W[{k}, {j}]" for j in range(k + 1, n)] or ["        pass"]
        f += [f"    W[{k}, {k}] = inv"]
    f += ["    return True", "", "def lu_solve_u(W, piv, b):"]
    for k in range(n):
        f += [f"    if piv[{k}] != {k}:", f"        b[{k}], b[piv[{k}]] = b[piv[{k}]], b[{k}]"]
    for j in range(n - 1):
        f += [f"    if b[{j}] != 0.0:"] + [f"        b[{i}] -= W[{i}, {j}] * b[{j}]" for i in range(j + 1, n)]
    for j in range(n - 1, -1, -1):
        f += [f"    b[{j}] = b[{j}] * W[{j}, {j}]"]
        if j:
            f += [f"    if b[{j}] != 0.0:"] + [f"        b[{i}] -= W[{i}, {j}] * b[{j}]" for i in range(j)]
    return "\n".join(f) + "\n"


_ns = {"np": np}
exec(_unrolled_source(N_STATES), _ns)  # noqa: S102 (generated from the integer above, nothing external)
_lu_unrolled, _solve_unrolled = njit(_ns["lu_factor_u"]), njit(_ns["lu_solve_u"])


@njit
def _lu_set(Js, invs, B, out, variant):
    """W = I inv - J, factor and 8 solves for every (J, inv) of a run; variant 0 shipped, 1 branchless, 2 unrolled."""
    W = np.empty((N_STATES, N_STATES))
    piv = np.empty(N_STATES, dtype=np.int64)
    b = np.empty(N_STATES)
    for k in range(Js.shape[0]):
        _w(Js[k], invs[k], W)
        if variant == 0:
            lu_factor(W, piv, N_STATES)
        elif variant == 1:
            _lu_branchless(W, piv)
        else:
            _lu_unrolled(W, piv)
        for s in range(B.shape[1]):
            b[:] = B[k, s]
            if variant == 0:
                lu_solve(W, piv, b, N_STATES)
            elif variant == 1:
                _solve_branchless(W, piv, b)
            else:
                _solve_unrolled(W, piv, b)
            out[k, s] = b


@njit
def _step_solve(J, inv, n_iter, listed):
    W = np.empty((N_STATES, N_STATES))
    piv = np.empty(N_STATES, dtype=np.int64)
    _w(J, inv, W)
    lu_factor(W, piv, N_STATES)
    lp, up = np.empty(N_STATES + 1, dtype=np.int64), np.empty(N_STATES + 1, dtype=np.int64)
    li, ui = np.empty(N_STATES * N_STATES, dtype=np.int64), np.empty(N_STATES * N_STATES, dtype=np.int64)
    _pattern(W, lp, li, up, ui)
    b = np.empty(N_STATES)
    acc = 0.0
    for k in range(n_iter):
        for i in range(N_STATES):
            b[i] = 1.0 + i + 1e-12 * k
        if listed:
            _solve_listed(W, piv, b, lp, li, up, ui)
        else:
            lu_solve(W, piv, b, N_STATES)
        acc += b[4]
    return acc


@njit
def _step_rhs(y, p, n_iter):
    dy = np.empty(N_STATES)
    acc = 0.0
    y0 = y[0]
    for k in range(n_iter):
        y[0] = y0 + 1e-15 * k
        m.full_rhs(0.0, y, p, dy)
        acc += dy[2]
    y[0] = y0
    return acc


@njit
def _step_jac(y, p, n_iter):
    J = np.empty((N_STATES, N_STATES))
    acc = 0.0
    y0 = y[0]
    for k in range(n_iter):
        y[0] = y0 + 1e-15 * k
        m.full_jac(0.0, y, p, J)
        acc += J[2, 2]
    y[0] = y0
    return acc


def _timed(cases: dict, repeats: int) -> dict:
    """Median seconds per case, rounds interleaved."""
    for f in cases.values():
        f()
    t = {k: [] for k in cases}
    for _ in range(repeats):
        for k, f in cases.items():
            t0 = time.perf_counter()
            f()
            t[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in t.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="parameter samples (x 3 steps = trajectories)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cert", default=str(RUNS_BENCH / "cover_table3.h5"))
    ap.add_argument("--out", default=str(RUNS_BENCH))
    a = ap.parse_args(argv)
    if a.n < 1 or a.repeats < 1:
        raise SystemExit(f"--n and --repeats must be >= 1, got {a.n}, {a.repeats}")
    numba.set_num_threads(1)
    certs = CertificateSet.from_paths([ensure_certificate(Path(a.cert))])
    s = mc.sample(ranges("table3"), a.n, seed=1)
    samples = {k: np.repeat(v, 3) for k, v in s.items()}
    x_pd = np.tile(mc.STEPS, a.n)
    N = x_pd.size
    t_eval = np.linspace(0.0, 1.0, 1001)
    batch = simulate_batch(samples, x_pd, t_eval=t_eval)
    traj = _timed({"checked": lambda: mc.simulate_checked(samples, x_pd, certificates=certs),
                   "no check": lambda: mc.simulate_checked(samples, x_pd),
                   "batch": lambda: simulate_batch(samples, x_pd, t_eval=t_eval)}, a.repeats)
    per_traj = {k: v / N * 1e6 for k, v in traj.items()}
    stats = dict(zip(("nsteps", "nreject", "nfev", "njev", "nlu"), np.asarray(batch.stats).mean(axis=0)[:5].tolist()))
    base, c = nominal(), qft()
    smp, n = validate_samples(samples, base)
    Pm, sect, _ = kernel_arrays(certs, smp, n, base)
    P = pack_batch(smp, n, x_pd, base, c)
    Y = np.ascontiguousarray(batch.x[: min(N, 90)])
    pts = Y.shape[0] * Y.shape[1] * REREAD
    pt = _timed({"region_exit": lambda: _points_region(Y, P, sect), "full_rhs": lambda: _points_rhs(Y, P),
                 "lyapunov_point": lambda: _points_lyapunov(Y, P, Pm)}, a.repeats)
    per_point = {k: v / pts * 1e9 for k, v in pt.items()}
    # one step's pieces at t = 5 ms of the nominal 40 mm step, h ~ 1 s / steps
    y = simulate(base, 0.04, t_end=1.0, t_eval=[0.005]).x[-1].copy()
    p = m.pack(base, c, 0.04)
    J = np.empty((N_STATES, N_STATES))
    m.full_jac(0.0, y, p, J)
    h = 1.0 / max(stats["nsteps"], 1.0)
    inv = 1.0 / (h * float(RODAS5P.gamma))
    it = 200_000
    st = _timed({"W + lu_factor": lambda: _step_lu(J, inv, it), "lu_solve": lambda: _step_solve(J, inv, it, False),
                 "lu_solve, index lists": lambda: _step_solve(J, inv, it, True),
                 "full_rhs": lambda: _step_rhs(y, p, it), "full_jac": lambda: _step_jac(y, p, it)}, a.repeats)
    per_call = {k: v / it * 1e9 for k, v in st.items()}
    W = np.empty((N_STATES, N_STATES))
    _w(J, inv, W)
    piv = np.empty(N_STATES, dtype=np.int64)
    lu_factor(W, piv, N_STATES)
    lp, up = np.empty(N_STATES + 1, dtype=np.int64), np.empty(N_STATES + 1, dtype=np.int64)
    li, ui = np.empty(N_STATES * N_STATES, dtype=np.int64), np.empty(N_STATES * N_STATES, dtype=np.int64)
    nnz = _pattern(W, lp, li, up, ui)
    # pivot sequences over 20 trajectories
    seqs = collections.Counter()
    Js, invs = [], []
    for i in range(min(10, a.n)):
        pr = dataclasses.replace(base, **{k: float(v[3 * i]) for k, v in samples.items()})
        for xs in (0.02, 0.04):
            r = simulate(pr, xs, t_end=1.0, t_eval=np.linspace(0.0, 1.0, 401))
            pp = m.pack(pr, c, xs)
            for x in r.x[1:]:
                m.full_jac(0.0, x.copy(), pp, J)
                for hh in (2e-4, 1e-3, 3e-3, 1e-2):
                    _w(J, 1.0 / (hh * float(RODAS5P.gamma)), W)
                    lu_factor(W, piv, N_STATES)
                    seqs[tuple(int(v) for v in piv)] += 1
                    Js.append(J.copy())
                    invs.append(1.0 / (hh * float(RODAS5P.gamma)))
    Js, invs = np.array(Js), np.array(invs)
    B = np.random.default_rng(1).normal(size=(Js.shape[0], 8, N_STATES))
    outs = [np.empty_like(B) for _ in range(3)]
    names = ("as shipped", "no zero-skip branches", "unrolled (generated)")
    lu = _timed({nm: (lambda v=v: _lu_set(Js, invs, B, outs[v], v)) for v, nm in enumerate(names)}, a.repeats)
    lu_ns = {nm: v / Js.shape[0] * 1e9 for nm, v in lu.items()}
    lu_same = {nm: bool(np.array_equal(outs[0], outs[v])) for v, nm in enumerate(names)}
    tot = sum(seqs.values())
    top = [(list(k), v / tot) for k, v in seqs.most_common(5)]
    res = {"machine": machine_info(), "trajectories": N, "per_trajectory_us": per_traj, "integrator_stats": stats,
           "per_point_ns": per_point, "per_call_ns": per_call, "factor_strict_nonzeros_L_U": list(nnz),
           "pivot_sequences": top, "distinct_pivot_sequences": len(seqs),
           "lu_variants_ns": lu_ns, "lu_variants_bit_identical": lu_same, "lu_variant_matrices": int(Js.shape[0])}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mc_breakdown.json").write_text(json.dumps(res, indent=1))
    lines = [f"# Monte Carlo breakdown, 1 thread, {N} trajectories (full model, 1 s, 1001 outputs, rtol 1e-6)", "",
             "| per trajectory | us |", "|---|---|"]
    lines += [f"| {k} | {v:.0f} |" for k, v in per_traj.items()]
    lines += ["", f"check = checked - no check: {per_traj['checked'] - per_traj['no check']:.0f} us; integrator per "
              f"trajectory: {', '.join(f'{k} {v:.1f}' for k, v in stats.items())}", "",
              "| per output point | ns |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in per_point.items()]
    lines += ["", "| per call (state size 9, as specialized) | ns |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in per_call.items()]
    lines += ["", f"factors' strict nonzeros (L, U) at that state: {nnz[0]}, {nnz[1]} of 36 each; "
              f"{len(seqs)} distinct pivot sequences, the most frequent: "
              + "; ".join(f"{k} {100 * v:.1f} %" for k, v in top),
              "", f"| W + lu_factor + 8 lu_solve over those {Js.shape[0]} matrices | ns | bit-identical to shipped |",
              "|---|---|---|"]
    lines += [f"| {k} | {v:.0f} | {'yes' if lu_same[k] else 'NO'} |" for k, v in lu_ns.items()]
    md = "\n".join(lines) + "\n"
    (out / "mc_breakdown.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
