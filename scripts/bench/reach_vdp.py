"""ARCH-COMP nonlinear (NLN) Van der Pol benchmark run with the rigorous tube engine (certify.tube).

The benchmark (ARCH-COMP NLN category, the single 2-D oscillator of the 2018/2019 editions; from 2020 on the
category runs two coupled oscillators, CVDP20, which this script does not run)::

    x' = y,   y' = mu (1 - x^2) y - x
    mu = 1:  x(0) in [1.25, 1.55], y(0) in [2.35, 2.45], horizon T = 7, safe iff y(t) < 2.75 on [0, T]
    mu = 2:  x(0) in [1.55, 1.85], y(0) in [2.35, 2.45], horizon T = 8, safe iff y(t) < 4.05 on [0, T]

as encoded in the participants' repeatability packages: JuliaReach ``ARCH2020_NLN_RE``
(``models/VanDerPol/vanderpol_benchmark.jl``: X0, T = 7, ``x[2] < 2.75``; its mu = 2 case checks the
stricter ``x[2] < 4.0``) and CORA's ``example_nonlinear_reach_ARCH21_vanDerPol.m`` (the coupled 4-D version:
each oscillator starts in the set above, same horizons, unsafe ``y_i >= 2.75`` / ``y_i >= 4.05``; the mu = 2
threshold 4.05 used here is CORA's). Reports: F. Immler, M. Althoff, L. Benet, A. Chapoutot,
X. Chen, M. Forets, L. Geretti, N. Kochdumper, D. P. Sanders, C. Schilling, "ARCH-COMP19 Category Report:
Continuous and Hybrid Systems with Nonlinear Dynamics", ARCH19, EPiC Series in Computing 61, pp. 41-61
(2019), doi:10.29007/m75b (https://easychair.org/publications/paper/4FSh, where JuliaReach's
``ReachabilityBenchmarks/models/ARCH/NLN/README.md`` points for the published results) - the Van der Pol
section and its table of computation times (tools Ariadne, CORA, DynIbex, Flow*, Isabelle/HOL, JuliaReach); F. Immler et al., "ARCH-COMP18 Category Report: ... Nonlinear Dynamics", ARCH18,
EPiC 54, pp. 53-70 (2018), doi:10.29007/mskf; L. Geretti et al., "ARCH-COMP21 ...", EPiC 80, pp. 32-54 (2021)
for the coupled version.

**Published figures: not retrieved.** The tables of these reports were not readable in the sources this
script was written from (only the reports' title pages and the tools' benchmark code were); the JSON and the
markdown say so and leave the published columns empty instead of quoting numbers from memory. Fill them from
the report's table before drawing a comparison.

How the engine is used (no tuning beyond what is listed here; every setting is in the output):

* the initial set as parameters: ``theta = (x0, y0)``, ``X[0] = theta_c`` exactly, ``S[0] = I``
  (:data:`certify.tube.testmodels.VANDERPOL`);
* the float center and its sensitivities: scipy DOP853 (rtol = atol = 1e-12) of the state and the
  variational equation ``S' = J S`` at the box center; ``Sd = J S`` at the nodes; ``K`` uniform segments;
* one metric for all runs: Van der Pol is not contracting, so ``design_metric(lam_target=lam)`` along the
  center of the whole initial set, ``lam`` the smallest feasible rate found by bisection on ``[0, 4]``
  (8 steps) times 1.25 (a margin, as the engine's own design backs off by 0.8 on contracting systems);
  the kernel certifies its own bound of the matrix measure on every segment, so the metric is only a proposal;
* splitting: the initial box cut into an ``nx x ny`` grid, one tube per sub-box (standard in the competition;
  e.g. JuliaReach splits the mu = 2 set). The union of the sub-tubes encloses the reachable set. Each grid of
  ``--splits`` is run and reported (``1x1`` is the unsplit box).

Measured per grid: the horizon reached (the first segment any sub-tube failed on, or T), the safety verdict
(verified iff every sub-tube reached T and the largest upper bound of y is below the threshold), the width per
state of the hull of the last segment's boxes (an enclosure of x(t) for t in [T - T/K, T]), the wall time split
into center (scipy), kernel and metric (numba compilation excluded: one warm-up call first, its time reported).
For scale, the sampled true set: 240 trajectories from the boundary of the initial set (DOP853, rtol 1e-11),
whose hull at T and largest y are *lower* bounds of the true ones.

Usage::

    .venv/bin/python -m scripts.bench.reach_vdp [--mu 1] [--splits 1x1,10x5,20x10,40x20,60x30]
        [--segments-per-s 500] [--engine contraction|zonotope] [--max-gens 200] [--out runs/bench]

Writes ``reach_vdp.json`` and ``reach_vdp.md`` under ``--out`` (``reach_vdp_zonotope.*`` with ``--engine zonotope``:
the zonotope engine, :mod:`certify.tube.zonotope`, one zonotope per sub-box, steps of 1 / segments-per-s).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from scripts.bench.common import RUNS_BENCH, fmt, jsonable, machine_info, md_table

#: mu -> (x0 box, y0 box, horizon T, safety threshold on y) (see the module docstring for the sources).
BENCHMARKS = {
    1.0: ((1.25, 1.55), (2.35, 2.45), 7.0, 2.75),
    2.0: ((1.55, 1.85), (2.35, 2.45), 8.0, 4.05),
}

TOOLS_2019 = ("Ariadne", "CORA", "DynIbex", "Flow*", "Isabelle/HOL", "JuliaReach")

PUBLISHED = {
    "status": "not retrieved",
    "note": ("The computation times of the ARCH-COMP19 NLN report (Immler et al., EPiC 61, pp. 41-61, Van der Pol "
             "section, table of computation times) could not be read in the sources available to this script; "
             "no number is quoted from memory. Fill in 'seconds' and 'verified' per tool from that table."),
    "report": "F. Immler et al., ARCH-COMP19 Category Report: Continuous and Hybrid Systems with Nonlinear Dynamics, "
              "ARCH19, EPiC Series in Computing 61, pp. 41-61, 2019, doi:10.29007/m75b",
    "tools": {tool: {"seconds": None, "verified": None} for tool in TOOLS_2019},
    "participants_code": (
        "What the tools' own benchmark code shows (not a published time): JuliaReach's repeatability package "
        "(ARCH2020_NLN_RE, models/VanDerPol/vanderpol_benchmark.jl) runs TMJets (Taylor models, orderT = 10, "
        "orderQ = 2, abs_tol = 1e-10) on the unsplit mu = 1 initial set and asserts y < 2.75 on every reach set; "
        "for mu = 2 it splits the initial set into 8 boxes along x. CORA's ARCH21 example (the coupled 4-D version) "
        "runs each mu's initial set as one zonotope with a pseudo-invariant guard (time step 0.01 for mu = 1, "
        "0.001 for mu = 2)."),
}


def center(thc, t, mu):
    """Float center at theta_c: X, F = f(X), S (d x / d theta, theta = x(0)), Sd = J S (DOP853, rtol 1e-12)."""
    from certify.tube import testmodels as tm

    def rhs(tt, z):
        x = z[:2]
        S = z[2:].reshape(2, 2)
        return np.concatenate([tm.vanderpol_rhs(tt, x, mu), (tm.vanderpol_jac(tt, x, mu) @ S).ravel()])

    sol = solve_ivp(rhs, (float(t[0]), float(t[-1])), np.concatenate([thc, np.eye(2).ravel()]), method="DOP853",
                    rtol=1e-12, atol=1e-12, t_eval=t)
    if sol.status != 0:
        raise RuntimeError(f"center failed: {sol.message}")
    X = np.ascontiguousarray(sol.y[:2].T)
    S = np.ascontiguousarray(sol.y[2:].T.reshape(-1, 2, 2))
    X[0] = thc                  # exact: x(0) = theta
    S[0] = np.eye(2)            # exact: d x(0) / d theta = I
    F = np.array([tm.vanderpol_rhs(0.0, x, mu) for x in X])
    Sd = np.array([tm.vanderpol_jac(0.0, x, mu) @ s for x, s in zip(X, S)])
    return X, F, S, Sd


def design(t, xb, yb, mu):
    """A metric for the whole run: the smallest feasible rate lam on [0, 4] (bisection) x 1.25."""
    from certify.tube import testmodels as tm
    from certify.tube.engine import design_metric

    thc = np.array([0.5 * (xb[0] + xb[1]), 0.5 * (yb[0] + yb[1])])
    X, _, _, _ = center(thc, t, mu)
    Js = [tm.vanderpol_jac(0.0, x, mu) for x in X[:: max(1, X.shape[0] // 200)]]
    d = np.ones(2)
    lo, hi = 0.0, 4.0
    if design_metric(Js, d, lam_target=hi)[0] is None:
        raise RuntimeError("no metric with rate <= 4 along the center")
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        if design_metric(Js, d, lam_target=mid)[0] is None:
            lo = mid
        else:
            hi = mid
    lam = 1.25 * hi
    M, _ = design_metric(Js, d, lam_target=lam)
    if M is None:
        M, lam = design_metric(Js, d, lam_target=hi)
    return M, d, float(hi), float(lam)


def run_grid(nx, ny, t, xb, yb, mu, L, d):
    """One tube per sub-box of an nx x ny grid; the union's horizon, max y, final hull and timings."""
    from certify.tube import kernel as kern
    from certify.tube import testmodels as tm
    from certify.tube.engine import run_kernel

    xe = np.linspace(xb[0], xb[1], nx + 1)
    ye = np.linspace(yb[0], yb[1], ny + 1)
    xe[0], xe[-1], ye[0], ye[-1] = xb[0], xb[1], yb[0], yb[1]
    p = np.array([mu])
    K = t.size - 1
    t_center = t_kernel = 0.0
    reached = K
    y_max = -np.inf
    fin_lo = np.full(2, np.inf)
    fin_hi = np.full(2, -np.inf)
    failures = {}
    for i in range(nx):
        for j in range(ny):
            box = {"x0": (float(xe[i]), float(xe[i + 1])), "y0": (float(ye[j]), float(ye[j + 1]))}
            thc = np.array([0.5 * (xe[i] + xe[i + 1]), 0.5 * (ye[j] + ye[j + 1])])
            c0 = time.perf_counter()
            X, F, S, Sd = center(thc, t, mu)
            c1 = time.perf_counter()
            st, at, lo, hi, *_ = run_kernel(tm.VANDERPOL, t, X, F, S, Sd, thc, box, p, d, L)
            c2 = time.perf_counter()
            t_center += c1 - c0
            t_kernel += c2 - c1
            if st != kern.OK:
                failures[kern.FAIL[st]] = failures.get(kern.FAIL[st], 0) + 1
                reached = min(reached, at)
            if at > 0:
                y_max = max(y_max, float(np.max(hi[:at, 1])))
            if st == kern.OK:
                fin_lo = np.minimum(fin_lo, lo[-1])
                fin_hi = np.maximum(fin_hi, hi[-1])
    complete = reached == K
    return {
        "splits": [nx, ny], "sub_boxes": nx * ny, "segments": K,
        "horizon_reached": float(t[reached]), "complete": bool(complete),
        "failures": failures,
        "y_max_upper_bound": y_max if np.isfinite(y_max) else None,
        "final_box": [[float(a), float(b)] for a, b in zip(fin_lo, fin_hi)] if complete else None,
        "final_width": [float(b - a) for a, b in zip(fin_lo, fin_hi)] if complete else None,
        "seconds": {"center": t_center, "kernel": t_kernel},
    }


def run_grid_zonotope(nx, ny, xb, yb, mu, T, h, max_gens):
    """The same grid with the zonotope engine (certify.tube.zonotope): one zonotope per sub-box, the initial set as
    parameters (``x(0) = theta``, ``S0 = I``), steps of ``h``; the keys of :func:`run_grid`."""
    from certify.tube import testmodels as tm
    from certify.tube.zonotope import reach_zonotope

    xe = np.linspace(xb[0], xb[1], nx + 1)
    ye = np.linspace(yb[0], yb[1], ny + 1)
    xe[0], xe[-1], ye[0], ye[-1] = xb[0], xb[1], yb[0], yb[1]
    reached, y_max, failures, steps = T, -np.inf, {}, 0
    fin_lo, fin_hi = np.full(2, np.inf), np.full(2, -np.inf)
    c0 = time.perf_counter()
    for i in range(nx):
        for j in range(ny):
            lo, hi = np.array([xe[i], ye[j]]), np.array([xe[i + 1], ye[j + 1]])
            z = reach_zonotope(tm.VANDERPOL, np.array([mu]), 0.5 * (lo + hi), lo, hi, T, h, S0=np.eye(2),
                               max_gens=max_gens)
            steps = max(steps, len(z.t) - 1)
            if len(z.hi):
                y_max = max(y_max, float(z.hi[:, 1].max()))
            if z.status != "ok":
                failures[z.status] = failures.get(z.status, 0) + 1
                reached = min(reached, z.failed_at)
                continue
            flo, fhi = z.final.hull()
            fin_lo, fin_hi = np.minimum(fin_lo, flo[:2]), np.maximum(fin_hi, fhi[:2])
    complete = not failures
    return {"splits": [nx, ny], "sub_boxes": nx * ny, "segments": steps, "horizon_reached": float(reached),
            "complete": complete, "failures": failures, "y_max_upper_bound": y_max if np.isfinite(y_max) else None,
            "final_box": [[float(a), float(b)] for a, b in zip(fin_lo, fin_hi)] if complete else None,
            "final_width": [float(b - a) for a, b in zip(fin_lo, fin_hi)] if complete else None,
            "seconds": {"center": 0.0, "kernel": time.perf_counter() - c0}}


def sampled_truth(xb, yb, T, mu, n_side=60):
    """Trajectories from the boundary of the initial box (the flow map keeps the boundary on the boundary):
    their hull at T and the largest y on [0, T] are lower bounds of the true set's."""
    xs = np.linspace(*xb, n_side)
    ys = np.linspace(*yb, n_side)
    pts = [(x, yb[0]) for x in xs] + [(x, yb[1]) for x in xs] + [(xb[0], y) for y in ys] + [(xb[1], y) for y in ys]
    te = np.linspace(0.0, T, 7001)

    def f(_t, z):
        return [z[1], mu * (1.0 - z[0] ** 2) * z[1] - z[0]]

    y_max = -np.inf
    fin = []
    for x0 in pts:
        s = solve_ivp(f, (0.0, T), x0, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=te)
        y_max = max(y_max, float(s.y[1].max()))
        fin.append(s.y[:, -1])
    fin = np.array(fin)
    return {"trajectories": len(pts), "y_max": y_max, "final_hull": [[float(a), float(b)] for a, b in
                                                                     zip(fin.min(0), fin.max(0))],
            "final_width": [float(w) for w in fin.max(0) - fin.min(0)]}


def run(mu, grids, segments_per_s, engine="contraction", max_gens=200):
    from certify.tube import testmodels as tm
    from certify.tube.engine import metric_factor, run_kernel

    xb, yb, T, y_safe = BENCHMARKS[mu]
    K = round(segments_per_s * T)
    t = np.linspace(0.0, T, K + 1)
    if engine == "zonotope":
        rows = []
        for nx, ny in grids:
            r = run_grid_zonotope(nx, ny, xb, yb, mu, T, 1.0 / segments_per_s, max_gens)
            r["seconds"]["metric"] = 0.0
            r["seconds"]["total"] = r["seconds"]["kernel"]
            r["verified"] = bool(r["complete"] and r["y_max_upper_bound"] is not None and r["y_max_upper_bound"] < y_safe)
            rows.append(r)
            print(f"mu={mu:g} {nx}x{ny} (zonotope): reached t = {r['horizon_reached']:.4g} of {T:g}, "
                  f"max y <= {fmt(r['y_max_upper_bound'], 5)}, verified {r['verified']}, "
                  f"{r['seconds']['total']:.1f} s", flush=True)
        return {"mu": mu, "x0": list(xb), "y0": list(yb), "T": T, "safety": f"y(t) < {y_safe} for t in [0, {T:g}]",
                "y_safe": y_safe, "segments": K, "h": T / K, "engine": "zonotope", "max_gens": max_gens,
                "compile_or_cache_load_s": 0.0, "metric": None, "grids": rows,
                "sampled_truth": sampled_truth(xb, yb, T, mu)}
    # warm-up: compile (or load from numba's cache) the kernel for this model
    c = time.perf_counter()
    X, F, S, Sd = center(np.array([1.4, 2.4]), t[:3], mu)
    run_kernel(tm.VANDERPOL, t[:3], X, F, S, Sd, np.array([1.4, 2.4]), {"x0": (1.4, 1.4), "y0": (2.4, 2.4)},
               np.array([mu]), np.ones(2), np.eye(2))
    compile_s = time.perf_counter() - c
    c = time.perf_counter()
    M, d, lam_min, lam = design(t, xb, yb, mu)
    metric_s = time.perf_counter() - c
    L = metric_factor(M)
    rows = []
    for nx, ny in grids:
        r = run_grid(nx, ny, t, xb, yb, mu, L, d)
        r["seconds"]["metric"] = metric_s
        r["seconds"]["total"] = metric_s + r["seconds"]["center"] + r["seconds"]["kernel"]
        r["verified"] = bool(r["complete"] and r["y_max_upper_bound"] is not None and r["y_max_upper_bound"] < y_safe)
        rows.append(r)
        print(f"mu={mu:g} {nx}x{ny}: reached t = {r['horizon_reached']:.4g} of {T:g}, "
              f"max y <= {fmt(r['y_max_upper_bound'], 5)}, verified {r['verified']}, "
              f"{r['seconds']['total']:.1f} s", flush=True)
    return {
        "mu": mu, "x0": list(xb), "y0": list(yb), "T": T, "safety": f"y(t) < {y_safe} for t in [0, {T:g}]",
        "y_safe": y_safe, "segments": K, "h": T / K, "compile_or_cache_load_s": compile_s,
        "metric": {"M": M.tolist(), "lam_smallest_feasible": lam_min, "lam_target": lam, "d": d.tolist()},
        "grids": rows, "sampled_truth": sampled_truth(xb, yb, T, mu),
    }


def render(res) -> str:
    engine = res["settings"].get("engine", "contraction")
    lines = [f"# ARCH-COMP NLN Van der Pol with the {engine} tube engine (certify.tube)", "",
             (f"Machine: {res['machine'].get('cpu_model')}, load average at start "
              f"{fmt(res['machine'].get('loadavg_start', [None])[0])}; single process, numba kernel."), ""]
    for b in res["benchmarks"]:
        tr = b["sampled_truth"]
        lines += [f"## mu = {b['mu']:g}: x0 in {b['x0']}, y0 in {b['y0']}, T = {b['T']:g}, safety {b['safety']}", ""]
        if b["metric"] is None:
            lines += [(f"Zonotope engine: steps of h = {fmt(b['h'])} (halved where needed), {b['max_gens']} generators "
                       "kept; \"total\" is the engine's wall time."), ""]
        else:
            lines += [(f"{b['segments']} segments (h = {fmt(b['h'])}); metric rate: smallest feasible "
                       f"{fmt(b['metric']['lam_smallest_feasible'])}, used {fmt(b['metric']['lam_target'])}; "
                       f"kernel compile / cache load {fmt(b['compile_or_cache_load_s'])} s (not counted)."), ""]
        rows = []
        for g in b["grids"]:
            w = g["final_width"] or [None, None]
            rows.append([f"{g['splits'][0]}x{g['splits'][1]}", g["sub_boxes"], g["horizon_reached"],
                         "yes" if g["complete"] else "no", g["y_max_upper_bound"], "yes" if g["verified"] else "no",
                         w[0], w[1], g["seconds"]["total"], g["seconds"]["center"], g["seconds"]["kernel"],
                         g["seconds"]["metric"]])
        lines.append(md_table(["split", "boxes", "horizon reached [-]", "reached T", "max y (upper bound)",
                               "verified", "final width x", "final width y", "total [s]", "center [s]",
                               "kernel [s]", "metric [s]"], rows))
        lines += ["", (f"Sampled true set ({tr['trajectories']} boundary trajectories; lower bounds): max y = "
                       f"{fmt(tr['y_max'], 5)}, hull at T width x = {fmt(tr['final_width'][0])}, "
                       f"y = {fmt(tr['final_width'][1])}."), ""]
        fails = {k: v for g in b["grids"] for k, v in g["failures"].items()}
        if fails:
            lines += ["Failure reasons seen: " + "; ".join(sorted(fails)) + ".", ""]
    pub = res["published"]
    lines += ["## Published results (ARCH-COMP19 NLN report)", "", f"Source: {pub['report']}.", "",
              f"**{pub['status']}**: {pub['note']}", ""]
    lines.append(md_table(["tool", "seconds (mu = 1)", "verified"],
                          [[tool, v["seconds"], v["verified"]] for tool, v in pub["tools"].items()]))
    if pub.get("participants_code"):
        lines += ["", pub["participants_code"]]
    lines += ["", ("No published final-set widths were retrieved either: the widths above are compared only "
                   "with the sampled true set.")]
    return "\n".join(lines) + "\n"


def _grids(spec: str):
    out = []
    for g in spec.split(","):
        nx, ny = g.lower().split("x")
        out.append((int(nx), int(ny)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m scripts.bench.reach_vdp", description=__doc__.split("\n")[0])
    ap.add_argument("--mu", default="1", help="comma-separated mu values among 1, 2")
    ap.add_argument("--splits", default="1x1,10x5,20x10,40x20,60x30", help="grids nx x ny of the initial box")
    ap.add_argument("--segments-per-s", type=float, default=500.0, help="uniform segments per unit time")
    ap.add_argument("--engine", choices=("contraction", "zonotope"), default="contraction",
                    help="tube engine (zonotope: certify.tube.zonotope; writes reach_vdp_zonotope.*)")
    ap.add_argument("--max-gens", type=int, default=200, help="zonotope engine: generators kept")
    ap.add_argument("--out", default=str(RUNS_BENCH))
    args = ap.parse_args(argv)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    mus = [float(m) for m in args.mu.split(",")]
    for m in mus:
        if m not in BENCHMARKS:
            raise SystemExit(f"--mu must be among {sorted(BENCHMARKS)}, got {m}")
    import numba  # noqa: F401  (machine_info reads numba's configuration)
    res = {"machine": machine_info(), "settings": vars(args),
           "benchmarks": [run(m, _grids(args.splits), args.segments_per_s, args.engine, args.max_gens) for m in mus],
           "published": PUBLISHED}
    res["machine"]["loadavg_end"] = list(os.getloadavg())
    md = render(res)
    stem = "reach_vdp" if args.engine == "contraction" else "reach_vdp_zonotope"
    (out_dir / f"{stem}.json").write_text(json.dumps(jsonable(res), indent=1))
    (out_dir / f"{stem}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
