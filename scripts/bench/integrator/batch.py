"""Problem B: batch throughput of ours (1 and 2 numba threads), numbalsoda and scipy LSODA.

Every batch's accuracy is its final-state scaled error against ours at rtol = 1e-10;
the OpenBLAS probe runs the same batch calls in fresh subprocesses.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numba
import numpy as np
from scipy.integrate import solve_ivp

import hsim
from hsim.model.params import ranges
from hsim.ode.common import STATS_FIELDS
from hsim.ode.solve import solve_batch
from hsim.simulation import DEFAULT_N_EVAL
from scripts.bench import common as bc
from scripts.bench.integrator.problems import (BATCH_REF_RTOL, BATCH_RTOL, MAX_STEPS, T_END, ProblemA,
                                               batch_inputs, log, scipy_functions, status_counts)
from scripts.bench.integrator.solvers import Numbalsoda


def matched_rtol(a: dict, target_rtol: float, solver: str, measure: str = "err_scaled_grid"):
    """rtol at which ``solver`` reaches ours' problem-A error at ``target_rtol`` (None if out of range)."""
    row = next((r for r in a["sweep"] if math.isclose(r["rtol"], target_rtol)), None)
    if row is None or solver not in row["solvers"]:
        return None, None
    e = row["solvers"]["ours-kernel"][measure]
    errs = [r["solvers"][solver][measure] for r in a["sweep"] if solver in r["solvers"]]
    rtols = [r["rtol"] for r in a["sweep"] if solver in r["solvers"]]
    return bc.interp_loglog(errs, rtols, e), e


@dataclass
class Batch:
    """The problem-B inputs, ours' calls on them, and the cases to time (name -> callable, setup, meta)."""

    pa: ProblemA
    n: int
    samples: dict
    P: np.ndarray
    Y0: np.ndarray
    rtol: float = BATCH_RTOL

    def __post_init__(self):
        self.atol = self.pa.atol(self.rtol)
        self.nmax = numba.config.NUMBA_NUM_THREADS
        self.threads = [1, 2] if self.nmax >= 2 else [1]
        self.cases, self.setup, self.meta = {}, {}, {}

    def solve_batch(self, t_eval=None, rtol=None, atol=None):
        t_eval = [T_END] if t_eval is None else t_eval
        return solve_batch(self.pa.rhs, self.pa.jac, self.Y0, (0.0, T_END), self.P, t_eval=t_eval,
                           rtol=self.rtol if rtol is None else rtol, atol=self.atol if atol is None else atol,
                           guard=self.pa.guard, autonomous=True, max_steps=MAX_STEPS, specialize=True)

    def simulate_batch(self):
        pa = self.pa
        return hsim.simulate_batch(self.samples, pa.x_pd, T_END, rtol=self.rtol, base=pa.params, controller=pa.ctrl)

    def add(self, name: str, fn, threads: int, **meta) -> None:
        self.cases[name] = fn
        self.setup[name] = (lambda th=threads: numba.set_num_threads(th))
        self.meta[name] = {"threads": threads, **meta}


def _accuracy(Y, ok, ref: dict, scale) -> dict:
    """Final-state scaled errors of the rows of Y against the reference batch (both successful)."""
    ref_y = ref["y"][:, -1, :]
    fin = np.all(np.isfinite(Y), axis=1)
    ok = fin if ok is None else ok & fin
    e = np.max(np.abs(Y - ref_y[:Y.shape[0]]) / scale, axis=1)
    e = e[ok & (ref["status"][:Y.shape[0]] == 0)]
    return {"scaled_final_median": float(np.median(e)) if e.size else None,
            "scaled_final_p95": float(np.percentile(e, 95)) if e.size else None,
            "scaled_final_max": float(np.max(e)) if e.size else None, "n_compared": int(e.size)}


def _add_ours(b: Batch) -> None:
    t_dense = np.linspace(0.0, T_END, DEFAULT_N_EVAL)
    for th in b.threads:
        b.add(f"ours solve_batch {th}t", b.solve_batch, th, kind="ours", outputs=1)
    for th in b.threads:
        b.add(f"ours solve_batch 1001 outputs {th}t", lambda: b.solve_batch(t_dense), th, kind="ours", outputs=1001)
    for th in b.threads:
        b.add(f"ours simulate_batch {th}t", b.simulate_batch, th, kind="ours", outputs=1001)


def _check_ours(b: Batch, ref: dict, out: dict) -> None:
    """solve_batch with these P, Y0 reproduces simulate_batch's last row; ours' statuses, work, accuracy."""
    numba.set_num_threads(b.nmax)
    r_sb = b.solve_batch()
    r_sim = b.simulate_batch()
    out["solve_batch_equals_simulate_batch"] = bool(np.array_equal(r_sb["y"][:, -1, :], r_sim.x[:, -1, :],
                                                                   equal_nan=True))
    out["ours_status_counts"] = status_counts(r_sb["status"])
    attempts = r_sb["stats"][:, 0] + r_sb["stats"][:, 1]
    half = b.n // 2
    out["work_balance_static_2"] = float(attempts.sum() / (2 * max(attempts[:half].sum(), attempts[half:].sum())))
    out["ours_stats_mean"] = dict(zip(STATS_FIELDS, r_sb["stats"].mean(axis=0).tolist()))
    out["ours_accuracy"] = _accuracy(r_sb["y"][:, -1, :], r_sb["status"] == 0, ref, b.pa.scale)


def _add_numbalsoda(b: Batch, nb: Numbalsoda, a: dict | None, ref: dict, out: dict) -> None:
    """Thread-safety check, accuracy, and the loop / prange cases at the same and the matched rtol."""
    scale, nmax = b.pa.scale, b.nmax
    U0 = b.Y0 / scale
    D = nb.data(b.P, scale)
    nb_rt, nb_e = matched_rtol(a, b.rtol, "numbalsoda") if a else (None, None)
    out["numbalsoda_matched"] = {"rtol": nb_rt, "ours_problem_a_err_scaled_grid": nb_e,
                                 "note": "rtol at which numbalsoda's problem-A grid error equals ours' at "
                                         f"rtol={b.rtol:g} (log-log interpolation); None: outside the sweep"}
    Dn = D.copy()
    Us, oks = nb.batch(U0, Dn, b.rtol, parallel=False)
    nfev_serial = Dn[:, -1].copy()
    numba.set_num_threads(nmax)
    Up, okp = nb.batch(U0, D.copy(), b.rtol, parallel=True)
    out["numbalsoda_thread_safe_check"] = {
        "threads": nmax, "identical_to_serial": bool(np.array_equal(Us, Up) and np.array_equal(oks, okp)),
        "note": "numbalsoda's lsoda_wrapper builds a local LSODA object per call (no static state in "
                "LSODA.cpp of 0.3.4); checked here by comparing prange and serial results bit for bit"}
    out["numbalsoda_success"] = int(oks.sum())
    out["numbalsoda_nfev_mean"] = float(nfev_serial.mean())
    out["numbalsoda_accuracy"] = _accuracy(Us * scale, oks, ref, scale)
    rts = [("same rtol", b.rtol)] + ([("matched accuracy", nb_rt)] if nb_rt is not None else [])
    for label, rt in rts:
        suffix = " @matched" if label != "same rtol" else ""
        for par, th in ((False, 1), (True, nmax)):
            if par and nmax < 2:
                continue
            b.add(f"numbalsoda {'prange' if par else 'loop'} {th}t{suffix}",
                  (lambda rt=rt, par=par: nb.batch(U0, D, rt, parallel=par)), th, kind="numbalsoda", rtol=rt,
                  outputs=1)
        if suffix:
            Um, okm = nb.batch(U0, D.copy(), rt, parallel=True)
            out["numbalsoda_matched"]["accuracy"] = _accuracy(Um * scale, okm, ref, scale)


def _add_scipy(b: Batch, n_sub: int, ref: dict, out: dict) -> None:
    """scipy LSODA on the first ``n_sub`` samples (one Python loop, 1 core)."""
    pa = b.pa
    funs = [scipy_functions(b.P[j], pa.n) for j in range(n_sub)]

    def scipy_subset():
        Ys = np.empty((n_sub, pa.n))
        for j in range(n_sub):
            fun, jacf = funs[j]
            r = solve_ivp(fun, (0.0, T_END), b.Y0[j], method="LSODA", rtol=b.rtol, atol=b.atol, jac=jacf,
                          t_eval=[T_END])
            Ys[j] = r.y[:, -1] if r.status == 0 else np.nan
        return Ys

    b.cases["scipy LSODA subset"] = scipy_subset
    b.meta["scipy LSODA subset"] = {"threads": 1, "kind": "scipy", "n": n_sub, "outputs": 1}
    out["scipy_accuracy"] = _accuracy(scipy_subset(), None, ref, pa.scale)


def _case_record(meta: dict, tm: dict, n: int) -> dict:
    n_traj = meta.get("n", n)
    med = bc.median(tm["times"])
    return {**meta, "n_traj": n_traj, "time_s": bc.spread(tm["times"]), "times_s": tm["times"],
            "per_traj_s": med / n_traj, "traj_per_s": n_traj / med,
            "cores_used": bc.median([cp / w for cp, w in zip(tm["cpu"], tm["times"]) if w > 0]),
            "cpu_s": bc.spread(tm["cpu"]), "cpus_s": tm["cpu"]}


def _ratio(num, den) -> dict:
    """Speed-up: the paired median ratio and the ratio of the best rounds."""
    return {"median": bc.paired_ratio(num, den), "min": min(num) / min(den)}


def _ratios(c: dict, nmax: int, with_numbalsoda: bool) -> dict:
    """Speed-ups (time of the other / time of ours) and parallel efficiencies t1 / (2 t2)."""
    t = {k: v["times_s"] for k, v in c.items()}

    def per_traj(name):
        return [x / c[name]["n_traj"] for x in t[name]]

    def twice(name):
        return [2 * x for x in t[name]]

    o1, o2, sp = "ours solve_batch 1t", "ours solve_batch 2t", "scipy LSODA subset"
    pr = f"numbalsoda prange {nmax}t"
    r = {"ours 1t vs scipy LSODA, per trajectory": _ratio(per_traj(sp), per_traj(o1))}
    if o2 in c:
        r["ours 2t throughput vs scipy LSODA (1 core)"] = _ratio(per_traj(sp), per_traj(o2))
        r["parallel efficiency ours solve_batch t1/(2 t2)"] = _ratio(t[o1], twice(o2))
        for label in ("solve_batch 1001 outputs", "simulate_batch"):
            r[f"parallel efficiency ours {label} t1/(2 t2)"] = _ratio(t[f"ours {label} 1t"],
                                                                       twice(f"ours {label} 2t"))
    if with_numbalsoda:
        r["ours 1t vs numbalsoda loop 1t, same rtol"] = _ratio(t["numbalsoda loop 1t"], t[o1])
        if o2 in c:
            r["ours 2t vs numbalsoda prange 2t, same rtol"] = _ratio(t[pr], t[o2])
            r["parallel efficiency numbalsoda prange t1/(2 t2)"] = _ratio(t["numbalsoda loop 1t"], twice(pr))
        if "numbalsoda loop 1t @matched" in c:
            r["ours 1t vs numbalsoda loop 1t, equal accuracy"] = _ratio(t["numbalsoda loop 1t @matched"], t[o1])
            if o2 in c:
                r["ours 2t vs numbalsoda prange 2t, equal accuracy"] = _ratio(t[f"{pr} @matched"], t[o2])
    return r


def problem_b(pa: ProblemA, cfg: dict, nb: Numbalsoda | None, seed: int, a: dict) -> dict:
    """Batch of ``cfg["n_batch"]`` samples: accuracy of every batch, interleaved timing, ratios."""
    n = cfg["n_batch"]
    b = Batch(pa, n, *batch_inputs(pa, n, seed))
    log(f"problem B: reference batch (ours, rtol={BATCH_REF_RTOL:g}, {n} samples)")
    numba.set_num_threads(b.nmax)
    ref = b.solve_batch(rtol=BATCH_REF_RTOL, atol=pa.atol(BATCH_REF_RTOL))
    out = {"n": n, "seed": seed, "rtol": b.rtol, "ref_rtol": BATCH_REF_RTOL,
           "sampling": "numpy.random.default_rng(seed).uniform(lo, hi, n) per name in UNCERTAIN order",
           "ranges": ranges("table3"), "ref_status_counts": status_counts(ref["status"]), "cases": {}}
    _add_ours(b)
    _check_ours(b, ref, out)
    if nb is not None:
        _add_numbalsoda(b, nb, a, ref, out)
    _add_scipy(b, min(cfg["n_scipy_batch"], n), ref, out)
    log(f"problem B: timing {len(b.cases)} cases x {cfg['batch_repeats']} rounds")
    timing = bc.interleaved(b.cases, cfg["batch_repeats"], 0.0, setup=b.setup, pause=0.25)
    numba.set_num_threads(b.nmax)
    for name, tm in timing.items():
        out["cases"][name] = _case_record(b.meta[name], tm, n)
    out["threading_layer"] = bc.threading_layer()
    out["ratios"] = _ratios(out["cases"], b.nmax, nb is not None)
    return out


_BLAS_PROBE_SNIPPET = r"""
import json
import numpy as np, numba
import hsim
from scripts.bench import common as bc
from scripts.bench.integrator import problems as B
pa = B.ProblemA()
samples, P, Y0 = B.batch_inputs(pa, {n}, {seed})
atol = pa.atol(B.BATCH_RTOL)
t_dense = np.linspace(0.0, B.T_END, 1001)
def so():
    return hsim.solve_batch(pa.rhs, pa.jac, Y0, (0.0, B.T_END), P, t_eval=t_dense, rtol=B.BATCH_RTOL, atol=atol,
                            guard=pa.guard, autonomous=True, max_steps=B.MAX_STEPS, specialize=True)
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


def _probe_row(r: dict) -> dict:
    cases = {k: v for k, v in r.items() if isinstance(v, dict)}
    row = {"returncode": r["returncode"], "stderr_tail": r.get("stderr_tail")}
    for k, v in cases.items():
        row[k] = {"median_s": bc.median(v["times"]), "min_s": min(v["times"]),
                  "cpu_per_wall": bc.median([c / w for c, w in zip(v["cpu"], v["times"]) if w > 0])}
    for name in ("solve_batch 1001 outputs", "simulate_batch"):
        if f"{name} 1t" in cases:
            row[f"efficiency {name}"] = bc.paired_ratio(cases[f"{name} 1t"]["times"],
                                                        [2 * x for x in cases[f"{name} 2t"]["times"]])
    return row


def blas_probe(cfg: dict, seed: int) -> dict:
    """simulate_batch vs solve_batch (same 1001 outputs), 1 and 2 threads, with OpenBLAS threads as
    configured by default and with ``OPENBLAS_NUM_THREADS=1`` (fresh subprocesses, default numba cache)."""
    n = min(cfg["n_batch"], 300)
    code = _BLAS_PROBE_SNIPPET.format(n=n, seed=seed, repeats=cfg["batch_repeats"])
    out = {"n": n, "runs": {}}
    for label, extra in (("default", {}), ("OPENBLAS_NUM_THREADS=1", {"OPENBLAS_NUM_THREADS": "1"})):
        log(f"problem B: BLAS-thread probe ({label}, {n} samples)")
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
        env.update(extra)
        r = bc.run_snippet(code, env)
        r.pop("_stderr", None)
        out["runs"][label] = _probe_row(r)
    return out
