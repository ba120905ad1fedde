"""Benchmark of the CQLF LMI (certify.lmi) and its exact verification (certify.exact.checks).

Vertex sets: the QFT closed loop of Eq. 66 (64 vertices, 8 x 8) with the controller of
Eq. 53 (``hsim.model.controller.qft``), for

* ``table4``: g in {0.58, 1.52} m^2/s, h in {5.89e12, 6.18e12} Pa/m^3, k in {20e3, 36e3} N/m,
  d in {200, 300} N s/m, m in {11, 11.4} kg, ksp in {25.1e-6, 30.7e-6} m/V;
* ``box``: a +-0.5 % box around g = 1.0, h = 5.9e12, k = 30e3, d = 250, m = 12.3, ksp = 28e-6;
* ``shrunk``: the table4 box shrunk towards its midpoint by the largest factor (found by
  bisection) for which Eq. 32 is certified.

Measured: one feasibility solve (cvxpy after the first compile, and the direct Clarabel
backend), the decay-rate bisection, and the exact verification of 64 8 x 8 vertices.
Results go to ``runs/bench/bench_lmi.json`` and ``runs/bench/bench_lmi.md``.

Section ``--corners`` (separate run): the decay-rate bisection at every one of the 64
corners of the Table 3 box (frozen parameters: ``certify.model.tsmodel.qft_vertices`` with
degenerate ranges, 64 vertices of which 4 are distinct, physical preset) and on case
study 1 (``certify.model.cases.alleyne_vertices()``), for both backends: status, decay rate,
alpha_bound, number of ``optimal_inaccurate`` and error levels. Results go to
``runs/bench/bench_lmi_corners.json`` / ``.md``.

The vertex matrices are the library's Eq. 66 (:func:`certify.model.tsmodel.premise_vertices`, the one
place it is written) evaluated at the corners of the premise box (g, h, k, d, m, k_sp).

Usage::

    .venv/bin/python -m scripts.bench.lmi [--repeats 5] [--shrink-steps 8] [--out runs/bench]
    .venv/bin/python -m scripts.bench.lmi --corners [--jobs 2] [--out runs/bench] [--tag after]
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import certify.lmi as lmi
from certify.exact.checks import verify_cqlf
from certify.lmi import solve_cqlf, spectral_abscissa_bound
from certify.model.tsmodel import QFT_PREMISES as NAMES
from certify.model.tsmodel import premise_vertices
from scripts.bench.common import RUNS_BENCH

UNITS = {"g": "m^2/s", "h": "Pa/m^3", "k": "N/m", "d": "N s/m", "m": "kg", "ksp": "m/V"}
TABLE4 = {"g": (0.58, 1.52), "h": (5.89e12, 6.18e12), "k": (20e3, 36e3), "d": (200.0, 300.0),
          "m": (11.0, 11.4), "ksp": (25.1e-6, 30.7e-6)}
BOX_CENTER = {"g": 1.0, "h": 5.9e12, "k": 30e3, "d": 250.0, "m": 12.3, "ksp": 28e-6}


def qft_vertices(ranges):
    """Eq. 66 at the corners of premise ranges (:func:`certify.model.tsmodel.premise_vertices`)."""
    return premise_vertices(ranges)


def shrink(ranges, f):
    """Ranges shrunk towards their midpoints: half-width times f."""
    out = {}
    for n, (lo, hi) in ranges.items():
        c, w = 0.5 * (lo + hi), 0.5 * (hi - lo)
        out[n] = (c - f * w, c + f * w)
    return out


def stats(xs):
    return {"min": min(xs), "median": statistics.median(xs), "max": max(xs), "n": len(xs)}


def timed_solves(V, backend, repeats, alpha):
    """Wall time per feasibility solve at ``alpha`` [1/s]; the first call (compile) reported apart."""
    t0 = time.perf_counter()
    first = solve_cqlf(V, decay_rate=alpha, backend=backend)
    first_s = time.perf_counter() - t0
    walls, inner, iters = [], [], []
    for _ in range(repeats):
        res = solve_cqlf(V, decay_rate=alpha, backend=backend)
        assert res.status == first.status
        walls.append(res.solve_seconds[0])
        inner.append(res.levels[0].get("solver_seconds"))
        iters.append(res.levels[0].get("iterations"))
    return {"status": first.status, "first_call_seconds": first_s, "solve_seconds": stats(walls),
            "clarabel_seconds": stats(inner), "iterations": stats(iters)}


def find_shrink(ranges, steps, backend):
    """Largest f in [0, 1] (bisection) for which the shrunk box is certified (Eq. 32, alpha = 0)."""
    lo, hi = 0.0, 1.0
    if solve_cqlf(qft_vertices(ranges), decay_rate=0.0, backend=backend).certified:
        return 1.0, []
    hist = []
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        res = solve_cqlf(qft_vertices(shrink(ranges, mid)), decay_rate=0.0, backend=backend)
        hist.append({"f": mid, "status": res.status})
        lo, hi = (mid, hi) if res.certified else (lo, mid)
    return lo, hist


# ---------------------------------------------------------------------------
# --corners: Table 3 corners and case study 1
# ---------------------------------------------------------------------------
def table3_corners():
    """The 64 corners of Table 3 as ``[(label, {name: value})]`` (label: l/h per parameter)."""
    from hsim.model import params

    t3 = params.ranges("table3")
    names = list(t3)
    out = []
    for bits in itertools.product((0, 1), repeat=len(names)):
        pt = {n: t3[n][b] for n, b in zip(names, bits)}
        out.append(("".join("lh"[b] for b in bits), pt))
    return names, out


def corner_vertices(point):
    from certify.model.tsmodel import qft_vertices as ts_qft

    return ts_qft({n: (v, v) for n, v in point.items()}, preset="physical").vertices


def _summarize(res, seconds):
    lv = res.levels
    return {"status": res.status, "decay_rate": float(res.decay_rate), "alpha_bound": float(res.alpha_bound),
            "n_solves": res.n_solves, "seconds": seconds,
            "n_inaccurate": sum("inaccurate" in lv_["solver_status"] for lv_ in lv),
            "n_error": sum(lv_["solver_status"].startswith("solver_error") for lv_ in lv),
            "n_unverified_optimal": sum(lv_["solver_status"] == "optimal" and lv_["verified"] is False for lv_ in lv),
            "scaling": res.scaling}


def _corner_job(job):
    label, point, backend = job
    V = corner_vertices(point) if point is not None else None
    if V is None:
        from certify.model.cases import alleyne_vertices
        V = alleyne_vertices().vertices
    t0 = time.perf_counter()
    res = solve_cqlf(V, backend=backend)
    return label, backend, _summarize(res, time.perf_counter() - t0)


def corners_main(args, out):
    names, corners = table3_corners()
    jobs = [(lab, pt, be) for be in ("cvxpy", "clarabel") for lab, pt in corners]
    jobs += [("case1", None, be) for be in ("cvxpy", "clarabel")]
    t0 = time.perf_counter()
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(args.jobs) as ex:
            rows = list(ex.map(_corner_job, jobs))
    else:
        rows = [_corner_job(j) for j in jobs]
    wall = time.perf_counter() - t0
    rep = {"names": names, "points": {lab: pt for lab, pt in corners}, "wall_seconds": wall, "jobs": args.jobs,
           "results": {}}
    for lab, be, summ in rows:
        rep["results"].setdefault(lab, {})[be] = summ
    tag = f"_{args.tag}" if args.tag else ""
    (out / f"bench_lmi_corners{tag}.json").write_text(json.dumps(rep, indent=2, default=float))
    md = render_corners_md(rep)
    (out / f"bench_lmi_corners{tag}.md").write_text(md)
    print(md)


def render_corners_md(rep):
    res = rep["results"]
    labs = [lab for lab in res if lab != "case1"]
    lines = ["# CQLF decay rate at the 64 Table 3 corners and case study 1 (scripts/bench/lmi.py --corners)", "",
             f"Corner label: l/h (lower/upper end) for {', '.join(rep['names'])}. Wall time {rep['wall_seconds']:.0f} s "
             f"with {rep['jobs']} process(es).", ""]
    lines += ["| backend | certified | decay rate min / median / max [1/s] | decay / bound min / median | "
              "inaccurate levels | error levels | solves | seconds per corner (median) |", "|---|---|---|---|---|---|---|---|"]
    for be in ("cvxpy", "clarabel"):
        rows = [res[lab][be] for lab in labs]
        dr = [r["decay_rate"] if r["status"] == "certified" else 0.0 for r in rows]
        frac = [d / r["alpha_bound"] for d, r in zip(dr, rows)]
        lines.append(f"| {be} | {sum(r['status'] == 'certified' for r in rows)}/{len(rows)} | "
                     f"{min(dr):.3f} / {statistics.median(dr):.3f} / {max(dr):.3f} | "
                     f"{min(frac):.3f} / {statistics.median(frac):.3f} | {sum(r['n_inaccurate'] for r in rows)} | "
                     f"{sum(r['n_error'] for r in rows)} | {sum(r['n_solves'] for r in rows)} | "
                     f"{statistics.median(r['seconds'] for r in rows):.2f} |")
    lines += ["", "| corner | alpha_bound [1/s] | cvxpy status | cvxpy decay [1/s] | inacc/err | "
              "clarabel status | clarabel decay [1/s] | inacc/err |", "|---|---|---|---|---|---|---|---|"]
    for lab in labs + ["case1"]:
        a, b = res[lab]["cvxpy"], res[lab]["clarabel"]
        lines.append(f"| {lab} | {a['alpha_bound']:.4f} | {a['status']} | {a['decay_rate']:.4f} | "
                     f"{a['n_inaccurate']}/{a['n_error']} | {b['status']} | {b['decay_rate']:.4f} | "
                     f"{b['n_inaccurate']}/{b['n_error']} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m scripts.bench.lmi", description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="repeated solves / verifications per timing")
    ap.add_argument("--shrink-steps", type=int, default=8, help="bisection steps for the table4 shrink factor")
    ap.add_argument("--out", default=str(RUNS_BENCH), help="output directory")
    ap.add_argument("--corners", action="store_true", help="run only the Table 3 corner / case 1 section")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for --corners")
    ap.add_argument("--tag", default="", help="suffix of the --corners output files")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.corners:
        corners_main(args, out)
        return

    report = {"machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                          "cpus": os.cpu_count(), "loadavg_start": os.getloadavg()}}
    import clarabel
    import cvxpy
    report["machine"].update({"cvxpy": cvxpy.__version__, "clarabel": clarabel.__version__, "numpy": np.__version__})

    # --- feasibility of the table4 set, and the largest certified shrink of it ---------------
    Vt = qft_vertices(TABLE4)
    t4 = {}
    for backend in ("cvxpy", "clarabel"):
        r = solve_cqlf(Vt, decay_rate=0.0, backend=backend)
        t4[backend] = {"status": r.status, "reason": r.reason}
    t4["alpha_bound"] = spectral_abscissa_bound(Vt)[0]
    f, hist = find_shrink(TABLE4, args.shrink_steps, "clarabel")
    shrunk = shrink(TABLE4, f)
    Vs = qft_vertices(shrunk)
    rs = solve_cqlf(Vs, backend="clarabel")
    t4["shrink"] = {"factor": f, "history": hist, "ranges": shrunk, "status": rs.status,
                    "decay_rate": rs.decay_rate, "alpha_bound": rs.alpha_bound}
    t4["decay_vs_shrink"] = []
    for fs in (0.25, 0.5, 0.75):
        r = solve_cqlf(qft_vertices(shrink(TABLE4, fs)), backend="clarabel")
        t4["decay_vs_shrink"].append({"factor": fs, "status": r.status, "decay_rate": r.decay_rate,
                                      "alpha_bound": r.alpha_bound})
    report["table4"] = t4

    # --- +-0.5 % box ------------------------------------------------------------------------
    Vb = qft_vertices({n: (c * 0.995, c * 1.005) for n, c in BOX_CENTER.items()})
    box = {"alpha_bound": spectral_abscissa_bound(Vb)[0]}
    lmi._cvxpy_lmi.cache_clear()      # so that the first cvxpy call includes the compile
    for backend in ("cvxpy", "clarabel"):
        box[f"feasibility_{backend}"] = timed_solves(Vb, backend, args.repeats, alpha=5.0)
    for backend in ("cvxpy", "clarabel"):
        t0 = time.perf_counter()
        r = solve_cqlf(Vb, backend=backend)
        box[f"bisection_{backend}"] = {
            "seconds": time.perf_counter() - t0, "status": r.status, "decay_rate": r.decay_rate,
            "n_solves": r.n_solves, "bisection_tol": 1e-2,
            "levels": [{k: lv[k] for k in ("alpha", "solver_status", "verified", "iterations", "seconds")}
                       for lv in r.levels]}
        best = r
    ver_s = []
    for _ in range(args.repeats):
        v = verify_cqlf(best.P, Vb, decay_rate=best.decay_rate)
        ver_s.append(v.seconds)
    box["exact_verification"] = {"seconds": stats(ver_s), "ok": v.ok, "decay_rate_verified": v.decay_rate_verified,
                                 "min_eig_P": v.min_eig_P, "max_vertex_eig": v.max_vertex_eig}
    ver_plain = [verify_cqlf(best.P, Vb).seconds for _ in range(args.repeats)]
    box["exact_verification_alpha0"] = {"seconds": stats(ver_plain)}
    report["box"] = box
    report["machine"]["loadavg_end"] = os.getloadavg()

    (out / "bench_lmi.json").write_text(json.dumps(report, indent=2, default=float))
    md = render_md(report)
    (out / "bench_lmi.md").write_text(md)
    print(md)


def _ms(s):
    return f"{1e3 * s:.0f} ms"


def render_md(rep):
    m, b, t = rep["machine"], rep["box"], rep["table4"]
    lines = ["# CQLF LMI benchmark (scripts/bench/lmi.py)", "",
             f"Python {m['python']}, cvxpy {m['cvxpy']}, Clarabel {m['clarabel']}, {m['cpus']} CPUs, "
             f"load average at start {m['loadavg_start'][0]:.2f}, at end {m['loadavg_end'][0]:.2f}.", "",
             "## 64-vertex 8 x 8 QFT box (+-0.5 %), feasibility at alpha = 5 1/s", "",
             "| backend | first call (incl. compile) | solve wall min / median / max | Clarabel time median | iterations |",
             "|---|---|---|---|---|"]
    for be in ("cvxpy", "clarabel"):
        f = b[f"feasibility_{be}"]
        s = f["solve_seconds"]
        lines.append(f"| {be} | {_ms(f['first_call_seconds'])} | {_ms(s['min'])} / {_ms(s['median'])} / "
                     f"{_ms(s['max'])} | {_ms(f['clarabel_seconds']['median'])} | {f['iterations']['median']:.0f} |")
    lines += ["", "## Decay-rate bisection (bisection_tol = 1e-2)", "",
              "| backend | total | solves | certified decay rate [1/s] | alpha_bound [1/s] |", "|---|---|---|---|---|"]
    for be in ("cvxpy", "clarabel"):
        r = b[f"bisection_{be}"]
        lines.append(f"| {be} | {r['seconds']:.2f} s | {r['n_solves']} | {r['decay_rate']:.4f} | {b['alpha_bound']:.4f} |")
    ev, e0 = b["exact_verification"], b["exact_verification_alpha0"]
    lines += ["", "## Exact verification, 64 vertices 8 x 8", "",
              f"* with decay rate: min {_ms(ev['seconds']['min'])}, median {_ms(ev['seconds']['median'])} "
              f"(ok = {ev['ok']}, decay verified = {ev['decay_rate_verified']})",
              f"* Eq. 32 only: min {_ms(e0['seconds']['min'])}, median {_ms(e0['seconds']['median'])}",
              f"* min eig P = {ev['min_eig_P']:.3e}, max vertex eig = {ev['max_vertex_eig']:.3e} (float estimates)",
              "", "## Table 4 ranges", "",
              f"* cvxpy: {t['cvxpy']['status']} ({t['cvxpy']['reason']}); clarabel: {t['clarabel']['status']}; "
              f"alpha_bound = {t['alpha_bound']:.4f} 1/s (every vertex Hurwitz)",
              f"* largest certified shrink towards the midpoints: factor {t['shrink']['factor']:.4f} "
              f"(status {t['shrink']['status']}, max decay rate {t['shrink']['decay_rate']:.4f} 1/s: "
              "at the edge of feasibility)", ""]
    lines += ["| shrink factor | status | max certified decay rate [1/s] | alpha_bound [1/s] |", "|---|---|---|---|"]
    for row in t["decay_vs_shrink"]:
        lines.append(f"| {row['factor']} | {row['status']} | {row['decay_rate']:.4f} | {row['alpha_bound']:.4f} |")
    lines += ["", f"Ranges at the largest certified shrink factor {t['shrink']['factor']:.4f}:", ""]
    lines.append("| parameter | range [unit] |")
    lines.append("|---|---|")
    for n in NAMES:
        lo, hi = t["shrink"]["ranges"][n]
        lines.append(f"| {n} | {lo:.6g} .. {hi:.6g} {UNITS[n]} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
