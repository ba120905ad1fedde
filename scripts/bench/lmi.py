"""Benchmark of the CQLF LMI (certify.lmi) and its exact verification (certify.exact.checks).

Vertex sets: the QFT closed loop of Eq. 66 (64 vertices, 8 x 8) with the controller of
Eq. 53 (``hsim.model.controller.qft``), for

* ``table4``: g in {0.58, 1.52} m^2/s, h in {5.89e12, 6.18e12} Pa/m^3, k in {20e3, 36e3} N/m,
  d in {200, 300} N s/m, m in {11, 11.4} kg, ksp in {25.1e-6, 30.7e-6} m/V;
* ``box``: a +-0.5 % box around g = 1.0, h = 5.9e12, k = 30e3, d = 250, m = 12.3, ksp = 28e-6;
* ``shrunk``: the table4 box shrunk towards its midpoint by the largest factor (found by
  bisection) for which Eq. 32 is certified.

Measured, old path against new path in the same run (issue 14; :data:`PATHS`: ``old`` =
``objective="condition", warm_start=False``, the solver before issue 14; ``new`` = the defaults,
feasibility first with the conditioned fallback and the warm-started bisection):

* one solve at a fixed decay rate, in interleaved rounds (every round runs every case once, in
  a rotated order): the 64-vertex Table 4 solve (paper preset, alpha = 0) and the box at
  alpha = 5 1/s, both backends: Clarabel's own time (``solve_time``), iterations, time per
  iteration, wall time with the backend's overhead;
* the decay-rate maximization of Table 4 (paper preset), the box and the +-0.5 % nominal box
  (physical preset): solves, iterations, Clarabel time, wall time, certified rate;
* the exact verification of 64 8 x 8 vertices.

Results go to ``runs/bench/bench_lmi.json`` and ``runs/bench/bench_lmi.md``.

Section ``--settings`` (separate run): Clarabel settings (tolerances, ``direct_solve_method``,
presolve, equilibration, regularization, iterative refinement, step fraction) on the 64-vertex
Table 4 solve, both objectives, interleaved rounds: iterations, Clarabel time, exact check.
Results go to ``runs/bench/bench_lmi_settings.json`` / ``.md``.

Section ``--levels`` (separate run, ~5 min): on 77 vertex sets (Table 4 paper / physical, Table 3
paper / physical, the +-0.5 % nominal box, the nominal plant, Table 4 shrunk to 0.25 / 0.5 / 0.75,
case studies 1 and 2, the 64 frozen Table 3 corners, physical preset unless named), the old
bisection, and at each of its levels the feasibility problem alone: solver status and exact check
of both (the evidence for the fallback rule of ``objective="auto"``, docs/lmi.md); then the new
path: solves, fallback solves, and the rate each exactly verified P proves above its level (the
warm start). Results go to ``runs/bench/bench_lmi_levels.json`` / ``.md``.

Section ``--corners`` (separate run): the decay-rate bisection at every one of the 64
corners of the Table 3 box (frozen parameters: ``certify.model.tsmodel.qft_vertices`` with
degenerate ranges, 64 vertices of which 4 are distinct, physical preset) and on case
study 1 (``certify.model.cases.alleyne_vertices()``), old and new path (``--backend``, default
clarabel): status, decay rate, alpha_bound, solves, iterations, Clarabel time, number of
``optimal_inaccurate`` and error levels. Results go to ``runs/bench/bench_lmi_corners.json`` / ``.md``.

The vertex matrices are the library's Eq. 66 (:func:`certify.model.tsmodel.premise_vertices`, the one
place it is written) evaluated at the corners of the premise box (g, h, k, d, m, k_sp).

Usage::

    .venv/bin/python -m scripts.bench.lmi [--repeats 7] [--shrink-steps 8] [--out runs/bench]
    .venv/bin/python -m scripts.bench.lmi --quick [--repeats 15]     # the one-solve section only
    .venv/bin/python -m scripts.bench.lmi --settings [--repeats 5]
    .venv/bin/python -m scripts.bench.lmi --levels
    .venv/bin/python -m scripts.bench.lmi --corners [--jobs 2] [--backend clarabel] [--tag after]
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

from certify import lmi
from certify.conic import DEFAULT_SOLVER_OPTS
from certify.exact.checks import verify_cqlf
from certify.lmi import solve_cqlf, spectral_abscissa_bound
from certify.model.tsmodel import QFT_PREMISES as NAMES
from certify.model.tsmodel import premise_vertices
from scripts.bench.common import RUNS_BENCH

UNITS = {"g": "m^2/s", "h": "Pa/m^3", "k": "N/m", "d": "N s/m", "m": "kg", "ksp": "m/V"}
TABLE4 = {"g": (0.58, 1.52), "h": (5.89e12, 6.18e12), "k": (20e3, 36e3), "d": (200.0, 300.0),
          "m": (11.0, 11.4), "ksp": (25.1e-6, 30.7e-6)}
BOX_CENTER = {"g": 1.0, "h": 5.9e12, "k": 30e3, "d": 250.0, "m": 12.3, "ksp": 28e-6}
#: The two solver paths compared (keyword arguments of :func:`certify.lmi.solve_cqlf`).
PATHS = {"old": {"objective": "condition", "warm_start": False}, "new": {"objective": "auto", "warm_start": True}}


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
    xs = [x for x in xs if x is not None]
    if not xs:
        return {"min": None, "median": None, "max": None, "n": 0}
    return {"min": min(xs), "median": statistics.median(xs), "max": max(xs), "n": len(xs)}


def _totals(res):
    """Solves, iterations, Clarabel time [s] and wall time of the solves [s] of one CQLFResult."""
    lv = res.levels
    return {"n_solves": res.n_solves, "iterations": sum(int(x.get("iterations") or 0) for x in lv),
            "clarabel_seconds": sum(float(x.get("solver_seconds") or 0.0) for x in lv),
            "solve_wall_seconds": sum(res.solve_seconds),
            "objectives": [x.get("objective") for x in lv]}


def rounds(cases, repeats):
    """Run every case ``repeats`` times in interleaved, rotated rounds (after one untimed warm-up
    call each: cvxpy compile, caches); returns name -> list of :func:`_totals` plus status."""
    out = {}
    for name, fn in cases.items():
        fn()
        out[name] = []
    names = list(cases)
    for r in range(repeats):
        k = r % len(names)
        for name in names[k:] + names[:k]:
            res = cases[name]()
            out[name].append({**_totals(res), "status": res.status, "decay_rate": float(res.decay_rate)})
    return out


def summarize(runs):
    """Per case: status, n_solves, iterations, Clarabel time and wall (median / min), time per iteration."""
    out = {}
    for name, rs in runs.items():
        clar = [r["clarabel_seconds"] for r in rs]
        per_it = [r["clarabel_seconds"] / r["iterations"] for r in rs if r["iterations"]]
        out[name] = {"status": sorted({r["status"] for r in rs}), "n_solves": stats([r["n_solves"] for r in rs]),
                     "iterations": stats([r["iterations"] for r in rs]), "clarabel_seconds": stats(clar),
                     "solve_wall_seconds": stats([r["solve_wall_seconds"] for r in rs]),
                     "seconds_per_iteration": stats(per_it), "objectives": rs[0]["objectives"],
                     "decay_rate": rs[0]["decay_rate"]}
    return out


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


def vertex_sets():
    """name -> (vertices, radius or None): Table 4 paper preset (the model of the main job), the
    +-0.5 % box of premise_vertices, the +-0.5 % nominal box (physical preset, main job)."""
    from certify.model.rebuild import vertex_radius
    from certify.model.tsmodel import qft_vertices as ts_qft
    from hsim.model.params import UNCERTAIN, nominal

    nom = nominal()
    small = {k: (getattr(nom, k) * 0.995, getattr(nom, k) * 1.005) for k in UNCERTAIN}
    m4 = ts_qft("table4", preset="paper")
    mn = ts_qft(small, preset="physical")
    return {"table4_paper": (m4.vertices, vertex_radius(m4)),
            "box": (qft_vertices({n: (c * 0.995, c * 1.005) for n, c in BOX_CENTER.items()}), None),
            "nominal_0p5pct": (mn.vertices, vertex_radius(mn))}


# ---------------------------------------------------------------------------
# --settings: Clarabel settings on the 64-vertex Table 4 solve
# ---------------------------------------------------------------------------
#: Each row on top of Clarabel's own defaults (certify.conic.DEFAULT_SOLVER_OPTS), for both objectives.
SETTINGS = {
    "default": {},
    "tol 1e-7": {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7},
    "tol 1e-6": {"tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-6},
    "gap 1e-5 (feasibility default)": dict(lmi.FEASIBILITY_SOLVER_OPTS),
    "gap 1e-5, feas 1e-6": {"tol_gap_abs": 1e-5, "tol_gap_rel": 1e-5, "tol_feas": 1e-6},
    "qdldl": {"direct_solve_method": "qdldl"},
    "faer": {"direct_solve_method": "faer"},
    "faer, 1 thread": {"direct_solve_method": "faer", "max_threads": 1},
    "no presolve": {"presolve_enable": False},
    "no equilibration": {"equilibrate_enable": False},
    "no static regularization": {"static_regularization_enable": False},
    "no dynamic regularization": {"dynamic_regularization_enable": False},
    "no iterative refinement": {"iterative_refinement_enable": False},
    "max_step_fraction 0.999": {"max_step_fraction": 0.999},
    "no chordal decomposition": {"chordal_decomposition_enable": False},
}


def settings_main(args, out):
    import clarabel

    V, rad = vertex_sets()["table4_paper"]
    cases = {}
    for obj in ("feasibility", "condition"):
        for name, o in SETTINGS.items():
            o = {**DEFAULT_SOLVER_OPTS, **o}       # explicit: no FEASIBILITY_SOLVER_OPTS unless the row says so
            cases[(obj, name)] = (lambda o=o, obj=obj: solve_cqlf(V, decay_rate=0.0, backend="clarabel", radius=rad,
                                                               objective=obj, solver_opts=o))
    load0 = os.getloadavg()
    runs = rounds({f"{o} | {n}": fn for (o, n), fn in cases.items()}, args.repeats)
    rep = {"clarabel": clarabel.__version__, "repeats": args.repeats, "loadavg_start": load0,
           "loadavg_end": os.getloadavg(), "settings": {k: v for k, v in SETTINGS.items()},
           "results": summarize(runs)}
    (out / "bench_lmi_settings.json").write_text(json.dumps(rep, indent=2, default=float))
    lines = ["# Clarabel settings on the 64-vertex Table 4 solve (scripts/bench/lmi.py --settings)", "",
             f"Table 4, paper preset, alpha = 0, direct Clarabel backend, Clarabel {rep['clarabel']}; "
             f"{args.repeats} interleaved rounds; load average {load0[0]:.2f} at start, "
             f"{rep['loadavg_end'][0]:.2f} at end. Clarabel time = its own `solve_time`. "
             "Certified = the exact check passed.", "",
             "| objective | settings | status | iterations | Clarabel time min / median | per iteration median |",
             "|---|---|---|---|---|---|"]
    for name, r in rep["results"].items():
        obj, sname = name.split(" | ")
        c, pi = r["clarabel_seconds"], r["seconds_per_iteration"]
        lines.append(f"| {obj} | {sname} | {', '.join(r['status'])} | {r['iterations']['median']:.0f} | "
                     f"{_ms(c['min'])} / {_ms(c['median'])} | {1e3 * pi['median']:.2f} ms |")
    md = "\n".join(lines) + "\n"
    (out / "bench_lmi_settings.md").write_text(md)
    print(md)


# ---------------------------------------------------------------------------
# --levels: feasibility vs condition at the levels of the old bisection, margins of the new path
# ---------------------------------------------------------------------------
def level_sets():
    """The 77 vertex models of ``--levels``: ``[(name, group, VertexModel)]``."""
    from certify.audit import _PS_RANGE
    from certify.model.cases import alleyne_vertices, haptic_vertices
    from certify.model.tsmodel import qft_vertices as ts_qft
    from hsim.model.params import UNCERTAIN, nominal, ranges

    nom = nominal()
    small = {k: (getattr(nom, k) * 0.995, getattr(nom, k) * 1.005) for k in UNCERTAIN}
    t4 = ranges("table4")
    out = [("table4 paper", "table4 paper", ts_qft("table4", preset="paper")),
           ("table4 physical", "other QFT boxes", ts_qft("table4")),
           ("table3 paper", "other QFT boxes", ts_qft("table3", preset="paper")),
           ("table3 physical", "other QFT boxes", ts_qft("table3")),
           ("nominal +-0.5 %", "other QFT boxes", ts_qft(small)), ("nominal plant", "other QFT boxes", ts_qft({}))]
    out += [(f"table4 shrunk {f}", "other QFT boxes", ts_qft(shrink(t4, f))) for f in (0.25, 0.5, 0.75)]
    out += [("case1 derived", "case studies", alleyne_vertices()),
            ("case1 printed", "case studies", alleyne_vertices(printed=True)),
            ("case2 derived", "case studies", haptic_vertices()),
            ("case2 derived, P_s range", "case studies", haptic_vertices(Ps_range=_PS_RANGE))]
    _, corners = table3_corners()
    out += [(f"corner {lab}", "Table 3 corners", ts_qft({n: (v, v) for n, v in pt.items()})) for lab, pt in corners]
    return out


def _lv_word(lv):
    st = lv["solver_status"]
    return f"{st}, exact check {'passed' if lv['verified'] else 'failed'}" if st == "optimal" else st


def levels_main(args, out):
    from collections import Counter

    from certify.model.rebuild import vertex_radius

    load0 = os.getloadavg()
    t0 = time.perf_counter()
    cross, rows, groups = Counter(), [], {}
    for name, group, m in level_sets():
        V, rad = m.vertices, vertex_radius(m)
        old = solve_cqlf(V, radius=rad, backend="clarabel", **PATHS["old"])
        best = max([lv["alpha"] for lv in old.levels if lv["verified"]], default=float("nan"))
        for lv in old.levels:
            f = solve_cqlf(V, radius=rad, decay_rate=lv["alpha"], backend="clarabel", objective="feasibility").levels[0]
            cross[(_lv_word(lv), _lv_word(f))] += 1
            rows.append({"set": name, "alpha": lv["alpha"], "old_best": best, "condition": _lv_word(lv),
                         "feasibility": _lv_word(f), "feasibility_above_old_best": lv["alpha"] > best})
        new = solve_cqlf(V, radius=rad, backend="clarabel", **PATHS["new"])
        g = groups.setdefault(group, {"sets": 0, "solves": 0, "fallback": 0, "certified": 0, "optimal": 0,
                                      "verified": 0, "at_warm_rate": 0, "margins": []})
        g["sets"] += 1
        g["solves"] += new.n_solves
        g["certified"] += new.certified
        g["fallback"] += sum(lv["objective"] == "condition" for lv in new.levels)
        for lv in new.levels:
            if lv["objective"] == "feasibility" and lv["solver_status"] == "optimal":
                g["optimal"] += 1
                if lv["verified"]:
                    g["verified"] += 1
                    g["at_warm_rate"] += lv["alpha_verified"] > lv["alpha"]
                    g["margins"].append((lv["alpha_verified"] - lv["alpha"]) / new.alpha_bound)
    errors = [r for r in rows if r["feasibility"].startswith("solver_error")]
    rep = {"wall_seconds": time.perf_counter() - t0, "loadavg_start": load0, "loadavg_end": os.getloadavg(),
           "crosstab": [{"condition": a, "feasibility": b, "levels": c} for (a, b), c in cross.most_common()],
           "feasibility_solver_errors": len(errors),
           "feasibility_solver_errors_above_old_best": sum(r["feasibility_above_old_best"] for r in errors),
           "groups": groups, "rows": rows}
    (out / "bench_lmi_levels.json").write_text(json.dumps(rep, indent=2, default=float))
    lines = ["# Feasibility vs conditioned problem at the levels of the old bisection (scripts/bench/lmi.py --levels)",
             "", f"{sum(g['sets'] for g in groups.values())} vertex sets, {len(rows)} levels, direct Clarabel backend; "
             f"wall {rep['wall_seconds']:.0f} s, load average {load0[0]:.2f} at start, {rep['loadavg_end'][0]:.2f} "
             "at end.", "", "| conditioned solve (old) | feasibility solve | levels |", "|---|---|---|"]
    lines += [f"| {r['condition']} | {r['feasibility']} | {r['levels']} |" for r in rep["crosstab"]]
    lines += ["", f"Feasibility solver errors: {len(errors)}, of which above the rate the old path certified: "
              f"{rep['feasibility_solver_errors_above_old_best']}.", "",
              "New path (defaults); margin = (rate proved by the P - level solved) / alpha_bound:",
              "", "| group | sets | certified | solves | fallback solves | optimal feasibility solves | exactly verified | "
              "at the warm-start rate | margin min / median / max |", "|---|---|---|---|---|---|---|---|---|"]
    for name, g in groups.items():
        mg = g["margins"] or [float("nan")]
        lines.append(f"| {name} | {g['sets']} | {g['certified']} | {g['solves']} | {g['fallback']} | {g['optimal']} | "
                     f"{g['verified']} | {g['at_warm_rate']} | {min(mg):.2g} / {statistics.median(mg):.2g} / "
                     f"{max(mg):.2g} |")
    md = "\n".join(lines) + "\n"
    (out / "bench_lmi_levels.md").write_text(md)
    print(md)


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
            "seconds": seconds, **{k: v for k, v in _totals(res).items() if k != "objectives"},
            "n_fallback": sum(x.get("objective") == "condition" for x in lv) if res.objective == "auto" else 0,
            "n_inaccurate": sum("inaccurate" in lv_["solver_status"] for lv_ in lv),
            "n_error": sum(lv_["solver_status"].startswith("solver_error") for lv_ in lv),
            "n_unverified_optimal": sum(lv_["solver_status"] == "optimal" and lv_["verified"] is False for lv_ in lv),
            "scaling": res.scaling}


def _corner_job(job):
    label, point, path, backend = job
    V = corner_vertices(point) if point is not None else None
    if V is None:
        from certify.model.cases import alleyne_vertices
        V = alleyne_vertices().vertices
    t0 = time.perf_counter()
    res = solve_cqlf(V, backend=backend, **PATHS[path])
    return label, path, _summarize(res, time.perf_counter() - t0)


def corners_main(args, out):
    names, corners = table3_corners()
    jobs = [(lab, pt, path, args.backend) for path in PATHS for lab, pt in corners]
    jobs += [("case1", None, path, args.backend) for path in PATHS]
    t0 = time.perf_counter()
    load0 = os.getloadavg()
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(args.jobs) as ex:
            rows = list(ex.map(_corner_job, jobs))
    else:
        rows = [_corner_job(j) for j in jobs]
    wall = time.perf_counter() - t0
    rep = {"names": names, "points": {lab: pt for lab, pt in corners}, "wall_seconds": wall, "jobs": args.jobs,
           "backend": args.backend, "paths": PATHS, "loadavg_start": load0, "loadavg_end": os.getloadavg(),
           "results": {}}
    for lab, path, summ in rows:
        rep["results"].setdefault(lab, {})[path] = summ
    tag = f"_{args.tag}" if args.tag else ""
    (out / f"bench_lmi_corners{tag}.json").write_text(json.dumps(rep, indent=2, default=float))
    md = render_corners_md(rep)
    (out / f"bench_lmi_corners{tag}.md").write_text(md)
    print(md)


def render_corners_md(rep):
    res = rep["results"]
    labs = [lab for lab in res if lab != "case1"]
    lines = ["# CQLF decay rate at the 64 Table 3 corners and case study 1 (scripts/bench/lmi.py --corners)", "",
             f"Corner label: l/h (lower/upper end) for {', '.join(rep['names'])}. Backend {rep['backend']}; "
             f"paths {rep['paths']}. Wall time {rep['wall_seconds']:.0f} s with {rep['jobs']} process(es), "
             f"load average {rep['loadavg_start'][0]:.2f} at start, {rep['loadavg_end'][0]:.2f} at end.", ""]
    lines += ["| path | certified | decay rate min / median / max [1/s] | decay / bound min / median | "
              "solves | iterations | Clarabel time [s] | fallback solves | inaccurate | errors | "
              "seconds per corner (median) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for path in rep["paths"]:
        rows = [res[lab][path] for lab in labs]
        dr = [r["decay_rate"] if r["status"] == "certified" else 0.0 for r in rows]
        frac = [d / r["alpha_bound"] for d, r in zip(dr, rows)]
        lines.append(f"| {path} | {sum(r['status'] == 'certified' for r in rows)}/{len(rows)} | "
                     f"{min(dr):.3f} / {statistics.median(dr):.3f} / {max(dr):.3f} | "
                     f"{min(frac):.3f} / {statistics.median(frac):.3f} | {sum(r['n_solves'] for r in rows)} | "
                     f"{sum(r['iterations'] for r in rows)} | {sum(r['clarabel_seconds'] for r in rows):.2f} | "
                     f"{sum(r['n_fallback'] for r in rows)} | {sum(r['n_inaccurate'] for r in rows)} | "
                     f"{sum(r['n_error'] for r in rows)} | {statistics.median(r['seconds'] for r in rows):.2f} |")
    lines += ["", "| corner | alpha_bound [1/s] | old status | old decay [1/s] | old solves | old inacc/err | "
              "new status | new decay [1/s] | new solves | new inacc/err |", "|---|---|---|---|---|---|---|---|---|---|"]
    for lab in labs + ["case1"]:
        a, b = res[lab]["old"], res[lab]["new"]
        lines.append(f"| {lab} | {a['alpha_bound']:.4f} | {a['status']} | {a['decay_rate']:.4f} | {a['n_solves']} | "
                     f"{a['n_inaccurate']}/{a['n_error']} | {b['status']} | {b['decay_rate']:.4f} | {b['n_solves']} | "
                     f"{b['n_inaccurate']}/{b['n_error']} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m scripts.bench.lmi", description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="interleaved rounds of each timed case")
    ap.add_argument("--shrink-steps", type=int, default=8, help="bisection steps for the table4 shrink factor")
    ap.add_argument("--out", default=str(RUNS_BENCH), help="output directory")
    ap.add_argument("--corners", action="store_true", help="run only the Table 3 corner / case 1 section")
    ap.add_argument("--settings", action="store_true", help="run only the Clarabel settings section")
    ap.add_argument("--quick", action="store_true", help="run only the one-solve section (old vs new)")
    ap.add_argument("--levels", action="store_true", help="run only the per-level study (77 vertex sets)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for --corners")
    ap.add_argument("--backend", default="clarabel", choices=("clarabel", "cvxpy"), help="backend of --corners")
    ap.add_argument("--tag", default="", help="suffix of the --corners output files")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.corners:
        corners_main(args, out)
        return
    if args.settings:
        settings_main(args, out)
        return
    if args.levels:
        levels_main(args, out)
        return

    report = {"machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                          "cpus": os.cpu_count(), "loadavg_start": os.getloadavg()}}
    import clarabel
    import cvxpy
    report["machine"].update({"cvxpy": cvxpy.__version__, "clarabel": clarabel.__version__, "numpy": np.__version__})
    sets = vertex_sets()

    # --- one solve at a fixed rate, old vs new, both backends, interleaved rounds ------------------
    fixed = {"table4_paper": 0.0, "box": 5.0}
    cases = {}
    for sname, alpha in fixed.items():
        V, rad = sets[sname]
        for backend in ("clarabel", "cvxpy"):
            for path, kw in PATHS.items():
                cases[f"{sname} | {backend} | {path}"] = (
                    lambda V=V, rad=rad, alpha=alpha, backend=backend, kw=kw:
                    solve_cqlf(V, decay_rate=alpha, backend=backend, radius=rad, **kw))
    report["single"] = {"decay_rates": fixed, "repeats": args.repeats,
                        "results": summarize(rounds(cases, args.repeats))}
    if args.quick:
        report["machine"]["loadavg_end"] = os.getloadavg()
        md = render_md(report)
        (out / "bench_lmi_quick.md").write_text(md)
        print(md)
        return

    # --- decay-rate maximization, old vs new ---------------------------------------------------------
    maxi = {}
    for sname, (V, rad) in sets.items():
        for backend in ("clarabel", "cvxpy"):
            for path, kw in PATHS.items():
                t0 = time.perf_counter()
                r = solve_cqlf(V, backend=backend, radius=rad, **kw)
                maxi[f"{sname} | {backend} | {path}"] = {
                    "seconds": time.perf_counter() - t0, "status": r.status, "decay_rate": float(r.decay_rate),
                    "alpha_bound": r.alpha_bound, **_totals(r),
                    "levels": [{k: lv.get(k) for k in ("alpha", "objective", "solver_status", "verified",
                                                       "alpha_verified", "iterations", "solver_seconds")}
                               for lv in r.levels]}
    report["maximize"] = maxi

    # --- feasibility of the table4 set (premise_vertices sectors), and the largest certified shrink ---
    Vt = qft_vertices(TABLE4)
    t4 = {}
    for backend in ("cvxpy", "clarabel"):
        r = solve_cqlf(Vt, decay_rate=0.0, backend=backend)
        t4[backend] = {"status": r.status, "reason": r.reason}
    t4["alpha_bound"] = spectral_abscissa_bound(Vt)[0]
    f, hist = find_shrink(TABLE4, args.shrink_steps, "clarabel")
    shrunk = shrink(TABLE4, f)
    rs = solve_cqlf(qft_vertices(shrunk), backend="clarabel")
    t4["shrink"] = {"factor": f, "history": hist, "ranges": shrunk, "status": rs.status,
                    "decay_rate": rs.decay_rate, "alpha_bound": rs.alpha_bound}
    t4["decay_vs_shrink"] = []
    for fs in (0.25, 0.5, 0.75):
        r = solve_cqlf(qft_vertices(shrink(TABLE4, fs)), backend="clarabel")
        t4["decay_vs_shrink"].append({"factor": fs, "status": r.status, "decay_rate": r.decay_rate,
                                      "alpha_bound": r.alpha_bound})
    report["table4"] = t4

    # --- exact verification, 64 vertices 8 x 8 ----------------------------------------------------
    Vb = sets["box"][0]
    best = solve_cqlf(Vb, backend="clarabel")
    ver_s = []
    for _ in range(args.repeats):
        v = verify_cqlf(best.P, Vb, decay_rate=best.decay_rate)
        ver_s.append(v.seconds)
    report["verification"] = {"seconds": stats(ver_s), "ok": v.ok, "decay_rate_verified": v.decay_rate_verified,
                              "min_eig_P": v.min_eig_P, "max_vertex_eig": v.max_vertex_eig,
                              "alpha0_seconds": stats([verify_cqlf(best.P, Vb).seconds for _ in range(args.repeats)])}
    report["machine"]["loadavg_end"] = os.getloadavg()

    (out / "bench_lmi.json").write_text(json.dumps(report, indent=2, default=float))
    md = render_md(report)
    (out / "bench_lmi.md").write_text(md)
    print(md)


def _ms(s):
    return "-" if s is None else f"{1e3 * s:.0f} ms"


def render_md(rep):
    m, sg = rep["machine"], rep["single"]
    lines = ["# CQLF LMI benchmark (scripts/bench/lmi.py)", "",
             f"Python {m['python']}, cvxpy {m['cvxpy']}, Clarabel {m['clarabel']}, {m['cpus']} CPUs, "
             f"load average at start {m['loadavg_start'][0]:.2f}, at end {m['loadavg_end'][0]:.2f}. "
             f"Paths: {PATHS}.", "",
             f"## One solve at a fixed decay rate, old vs new ({sg['repeats']} interleaved rounds)", "",
             "Table 4 paper preset at alpha = 0 (the 64-vertex Table 4 solve of issue 14) and the +-0.5 % box at "
             "alpha = 5 1/s. Clarabel time = Clarabel's own `solve_time`; wall = the backend call (assembly or "
             "cvxpy included, exact check excluded).", "",
             "| set | backend | path | status | solves | iterations | Clarabel time min / median | "
             "per iteration | wall median |", "|---|---|---|---|---|---|---|---|---|"]
    for name, r in sg["results"].items():
        sname, be, path = name.split(" | ")
        c = r["clarabel_seconds"]
        lines.append(f"| {sname} | {be} | {path} | {', '.join(r['status'])} | {r['n_solves']['median']:.0f} | "
                     f"{r['iterations']['median']:.0f} | {_ms(c['min'])} / {_ms(c['median'])} | "
                     f"{1e3 * r['seconds_per_iteration']['median']:.2f} ms | "
                     f"{_ms(r['solve_wall_seconds']['median'])} |")
    if "maximize" not in rep:
        return "\n".join(lines) + "\n"
    t = rep["table4"]
    lines += ["", "## Decay-rate maximization (bisection_tol = 1e-2), old vs new", "",
              "| set | backend | path | status | certified decay rate [1/s] | alpha_bound [1/s] | solves | "
              "iterations | Clarabel time | wall (solves + exact checks) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in rep["maximize"].items():
        sname, be, path = name.split(" | ")
        lines.append(f"| {sname} | {be} | {path} | {r['status']} | {r['decay_rate']:.4f} | {r['alpha_bound']:.4f} | "
                     f"{r['n_solves']} | {r['iterations']} | {r['clarabel_seconds']:.2f} s | {r['seconds']:.2f} s |")
    ev = rep["verification"]
    lines += ["", "## Exact verification, 64 vertices 8 x 8 (box)", "",
              f"* with decay rate: min {_ms(ev['seconds']['min'])}, median {_ms(ev['seconds']['median'])} "
              f"(ok = {ev['ok']}, decay verified = {ev['decay_rate_verified']})",
              f"* Eq. 32 only: min {_ms(ev['alpha0_seconds']['min'])}, median {_ms(ev['alpha0_seconds']['median'])}",
              f"* min eig P = {ev['min_eig_P']:.3e}, max vertex eig = {ev['max_vertex_eig']:.3e} (float estimates)",
              "", "## Table 4 ranges with the premise_vertices sectors", "",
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
