"""Sweep of the validity region: the largest certified step against X and f (certify.roa).

For each validity region ``Region(xp=(-X, X), pl_frac=f)`` the vertex model is rebuilt
(:func:`certify.model.tsmodel.qft_vertices`: a wider X widens the h sector, a wider f the g
sector), a common P is chosen by the ROA LMI (:func:`certify.roa.design_roa`), verified
exactly and analysed exactly. Parameter sets:

* ``nominal``: the frozen nominal point (Table 3 nominal values), physical preset;
* ``box05``: the +-0.5 % box around nominal, physical preset;
* ``table4`` / ``table3``: a common P with the physical preset (reported: infeasible);
* ``paper-table4``: the paper preset on Table 4 (printed Eq. 61 sectors: NOT A PROOF;
  with this preset the sectors do not depend on the region);
* frozen corners of Table 4 and Table 3 (physical): a numerical upper bound on what any
  quadratic certificate, even a parameter-dependent one (coverage), can certify there. Only the 8
  corners in (P_s, beta, k), with m, d, k_sp at mid-range, each also in its own best region: a loose
  bound. For a coverage in one region, over all 64 corners: ``scripts/reproduce/roa_frozen_bound.py``
  (docs/roa.md Sec. 5).

Then a Monte Carlo cross-check of the best ``box05`` certificate (reduced model,
``hsim.simulate_batch``; V non-increasing and the state inside the region for steps
inside the certified step; the Fig. 2 steps reported as outside), and plots.

Outputs ``runs/roa/sweep.md``, ``sweep.json``, ``sweep.png``, ``ellipse.png`` and the
certificates ``runs/roa/*.h5`` (usable with ``certify roa FILE``).

Usage::

    .venv/bin/python -m scripts.reproduce.roa_sweep [--out runs/roa] [--quick] [--seed 20261214]
"""
from __future__ import annotations

import argparse
import itertools
import json
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from certify.bounds import quadratic_step_bound
from certify.certificate import package_version
from certify.kinds import save
from certify.lmi import solve_cqlf
from certify.model.sector import Region
from certify.model.tsmodel import qft_vertices
from certify.roa import check_trajectory, design_roa, nominal_ranges, relative_box
from hsim.model import params as hp
from hsim.simulation import simulate_batch
from hsim_certify.roa_plot import plot_roa

ROOT = Path(__file__).resolve().parents[2]

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

FIG2_STEPS = (0.02, 0.03, 0.04)
FULL = {"nominal": ((0.03, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.10, 0.12), (0.3, 0.4, 0.5, 0.6, 2 / 3, 0.8, 0.9)),
        "box05": ((0.03, 0.04, 0.05, 0.07, 0.09), (0.3, 0.5, 2 / 3, 0.8)),
        "paper-table4": ((0.05, 0.1, 0.2, 0.3), (2 / 3, 0.9, 0.99))}
QUICK = {"nominal": ((0.03, 0.05, 0.07, 0.09), (0.3, 0.5, 2 / 3, 0.9)),
         "box05": ((0.05,), (0.5, 2 / 3)),
         "paper-table4": ((0.05, 0.2), (2 / 3, 0.99))}


def _fmt_f(f):
    return "2/3" if abs(f - 2 / 3) < 1e-12 else f"{f:g}"


def run_design(ranges, X, f, preset="physical", **kw):
    region = Region(xp=(-X, X), pl_frac=f)
    t0 = time.perf_counter()
    try:
        d = design_roa(ranges, region=region, preset=preset, **kw)
    except ValueError as exc:
        return {"X": X, "f": f, "preset": preset, "error": str(exc), "max_step": 0.0}, None
    row = {"X": X, "f": f, "preset": preset, "max_step": d.max_step, "n_solves": len(d.solves),
           "seconds": time.perf_counter() - t0, "quadratic_bound": quadratic_step_bound(region, d.model.ranges,
                                                                                        hp.nominal().A)}
    if d.analysis is None:
        row.update(certified_P=False, last_status=d.solves[-1]["solver_status"] if d.solves else None)
        return row, d
    rep = d.analysis.report()
    row.update(certified_P=True, c_star=rep["c_star"], V0=rep["V0"], binding=rep["binding"]["face"],
               proof=rep["proof"], decay_rate=d.certificate.decay_rate,
               fig2={str(s): bool(d.analysis.ok(s) and d.analysis.proof) for s in FIG2_STEPS},
               fig2_inside={str(s): bool(d.analysis.ok(s)) for s in FIG2_STEPS})
    return row, d


def grid(name, ranges, Xs, fs, preset="physical", log=print):
    rows, best = [], (None, None)
    for X, f in itertools.product(Xs, fs):
        row, d = run_design(ranges, X, f, preset=preset)
        rows.append(row)
        log(f"  {name}: X = {X:g} m, f = {_fmt_f(f)}: max step {row['max_step'] * 1e3:.3f} mm "
            f"({row.get('n_solves', 0)} solves, {row.get('seconds', 0):.1f} s)")
        if d is not None and d.analysis is not None and (best[0] is None or row["max_step"] > best[0]["max_step"]):
            best = (row, d)
    return rows, best


def table_md(rows, Xs, fs, title):
    out = [f"### {title}", "", "max certified step [mm] (validity region |x_p| <= X, |P_L| <= f P_s)", "",
           "| X [m] \\ f | " + " | ".join(_fmt_f(f) for f in fs) + " | bound X/2 [mm] |",
           "|---|" + "---|" * (len(fs) + 1)]
    for X in Xs:
        cells = []
        for f in fs:
            r = next(r for r in rows if r["X"] == X and r["f"] == f)
            cells.append("error" if "error" in r else ("no P" if not r.get("certified_P") else f"{r['max_step'] * 1e3:.3f}"))
        out.append(f"| {X:g} | " + " | ".join(cells) + f" | {X / 2 * 1e3:.1f} |")
    return out + [""]


def frozen_corners(table, region, log=print):
    box = hp.ranges(table)
    mid = {n: 0.5 * (lo + hi) for n, (lo, hi) in box.items()}
    out = []
    for ps, beta, k in itertools.product(box["Ps"], box["beta"], box["k"]):
        th = dict(mid, Ps=ps, beta=beta, k=k)
        rng = {n: (v, v) for n, v in th.items()}
        d = design_roa(rng, region=region)
        out.append({"theta": th, "max_step": d.max_step, "n_solves": len(d.solves)})
        log(f"  frozen {table} corner Ps = {ps / 1e6:g} MPa, beta = {beta / 1e6:g} MPa, k = {k / 1e3:g} kN/m: "
            f"{d.max_step * 1e3:.3f} mm")
    return out


def common_P(table, region):
    m = qft_vertices(table, region=region)
    V = np.unique(m.vertices.reshape(m.r, -1), axis=0).reshape(-1, m.n, m.n)
    r = solve_cqlf(V, decay_rate=0.0)
    return {"table": table, "status": r.status, "reason": r.reason, "region": region.to_dict()}


def monte_carlo(an, n, seed, log=print):
    rng = np.random.default_rng(seed)
    samples = {k: rng.uniform(lo, hi, n) if hi > lo else np.full(n, lo) for k, (lo, hi) in an.ranges.items()}
    s_max = an.max_step()
    steps = s_max * rng.uniform(0.1, 1.0, n)
    res = simulate_batch(samples, steps, t_end=1.0, model="reduced", rtol=1e-8)
    inside = []
    for i in range(n):
        th = {k: float(v[i]) for k, v in samples.items()}
        chk = check_trajectory(an.P, res.trajectory(i), x_pd=steps[i], k=th["k"], A=an.A, region=an.region,
                               Ps=th["Ps"], c_star=an.c_star(steps[i]))
        inside.append({"x_pd": float(steps[i]), "certified": bool(an.theta_ok(th, steps[i])),
                       "max_rel_increase": chk["max_rel_increase"], "inside_region": chk["inside_region"],
                       "max_V_over_c": chk["max_V_over_c"], "status": chk["status"]})
    outside = []
    for s in FIG2_STEPS:
        res = simulate_batch(samples, np.full(n, s), t_end=1.0, model="reduced", rtol=1e-8)
        for i in range(n):
            th = {k: float(v[i]) for k, v in samples.items()}
            chk = check_trajectory(an.P, res.trajectory(i), x_pd=s, k=th["k"], A=an.A, region=an.region, Ps=th["Ps"])
            cs = an.c_star(s)
            outside.append({"x_pd": s, "certified": bool(an.theta_ok(th, s)),
                            "V0_over_c": float(chk["V"][0] / cs) if cs > 0 else None,
                            "inside_region": chk["inside_region"], "max_rel_increase": chk["max_rel_increase"],
                            "status": chk["status"]})
    ok = all(r["certified"] and r["inside_region"] and r["max_rel_increase"] <= 1e-7 and r["max_V_over_c"] <= 1 + 1e-7
             for r in inside)
    log(f"  Monte Carlo ({n} samples, seed {seed}): inside-certified checks {'passed' if ok else 'FAILED'}; "
        f"Fig. 2 steps certified for {sum(r['certified'] for r in outside)} of {len(outside)} runs")
    return {"seed": seed, "n": n, "passed": ok, "inside": inside, "fig2": outside,
            "max_rel_increase": max(r["max_rel_increase"] for r in inside)}


def plot_sweep(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in ("nominal", "box05", "paper-table4") if k in results["grids"]]
    fig, axes = plt.subplots(1, len(keys) + 1, figsize=(5 * (len(keys) + 1), 4.2))
    for ax, key in zip(axes, keys):
        g = results["grids"][key]
        Xs, fs = g["X"], g["f"]
        M = np.array([[next(r for r in g["rows"] if r["X"] == X and r["f"] == f)["max_step"] * 1e3 for f in fs]
                      for X in Xs])
        im = ax.imshow(M, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(fs)), [_fmt_f(f) for f in fs])
        ax.set_yticks(range(len(Xs)), [f"{X:g}" for X in Xs])
        for i, j in itertools.product(range(len(Xs)), range(len(fs))):
            ax.text(j, i, f"{M[i, j]:.1f}", ha="center", va="center", fontsize=7,
                    color="w" if M[i, j] < 0.6 * max(M.max(), 1e-9) else "k")
        ax.set_xlabel("f (|P_L| <= f P_s)")
        ax.set_ylabel("X (|x_p| <= X) [m]")
        ax.set_title(f"{key}: max certified step [mm]" + (" (NOT A PROOF)" if key.startswith("paper") else ""),
                     fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8)
    ax = axes[-1]
    for key, sty in (("nominal", "o-"), ("box05", "s-")):
        if key not in results["grids"]:
            continue
        g = results["grids"][key]
        best = [max(r["max_step"] for r in g["rows"] if r["X"] == X) * 1e3 for X in g["X"]]
        ax.plot(g["X"], best, sty, label=f"{key} (best f)")
    Xs = results["grids"]["nominal"]["X"]
    ax.plot(Xs, [X / 2 * 1e3 for X in Xs], "k--", lw=0.8, label="X/2: bound for any centred ellipsoid")
    for s in FIG2_STEPS:
        ax.axhline(s * 1e3, color="tab:red", lw=0.6, ls=":")
    ax.text(Xs[0], FIG2_STEPS[-1] * 1e3, " Fig. 2 steps", color="tab:red", fontsize=7, va="bottom")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("max certified step [mm]")
    ax.set_title("physical preset: best over f", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scripts.reproduce.roa_sweep", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "runs" / "roa"))
    ap.add_argument("--quick", action="store_true", help="small grids (a minute)")
    ap.add_argument("--seed", type=int, default=20261214, help="seed of the Monte Carlo samples")
    ap.add_argument("--mc", type=int, default=24, help="Monte Carlo samples")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    G = QUICK if args.quick else FULL
    t_all = time.perf_counter()
    log_lines = []

    def log(msg):
        print(msg, flush=True)
        log_lines.append(msg)

    results = {"version": package_version(), "python": platform.python_version(), "seed": args.seed,
               "quick": args.quick, "fig2_steps": list(FIG2_STEPS), "grids": {}, "certificates": {}}
    default = Region()
    log("default region (paper): " + json.dumps(default.to_dict()))

    # fixed-region certificates (saved)
    saved = {}
    for name, ranges, preset in (("nominal_default", nominal_ranges(), "physical"),
                                 ("box05_default", relative_box(0.005), "physical"),
                                 ("paper_table4_default", "table4", "paper")):
        row, d = run_design(ranges, default.xp[1], default.pl_frac, preset=preset)
        results["certificates"][name] = row
        if d is not None and d.certificate is not None:
            path = out / f"{name}.h5"
            save(d.certificate, path)
            row["file"] = str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)
            saved[name] = d
        log(f"{name}: max certified step {row['max_step'] * 1e3:.3f} mm, c* = {row.get('c_star')}, "
            f"binding {row.get('binding')}, proof {row.get('proof')}")

    # the arbitrary (max decay rate) P of certify_cqlf, for comparison
    from certify.lmi import certify_cqlf
    from certify.roa import analyze
    m = qft_vertices(nominal_ranges())
    c = certify_cqlf(m)
    if c.certified:
        an = analyze(c)
        results["certificates"]["nominal_decay_rate_P"] = {"max_step": an.max_step(), "decay_rate": c.decay_rate,
                                                           "c_star": an.report()["c_star"]}
        log(f"nominal, P of certify_cqlf (max decay rate {c.decay_rate:.4g} 1/s): max step {an.max_step() * 1e3:.3f} mm")

    # common P for the tables (physical)
    results["common_P_tables"] = [common_P(t, default) for t in ("table4", "table3")]
    for r in results["common_P_tables"]:
        log(f"common P, physical, {r['table']}, default region: {r['status']} ({r['reason'][:80]})")

    # grids
    for key, ranges, preset in (("nominal", nominal_ranges(), "physical"), ("box05", relative_box(0.005), "physical"),
                                ("paper-table4", "table4", "paper")):
        Xs, fs = G[key]
        log(f"grid {key} ({preset}): X in {list(Xs)}, f in {[_fmt_f(f) for f in fs]}")
        rows, (brow, bd) = grid(key, ranges, Xs, fs, preset=preset, log=log)
        results["grids"][key] = {"X": list(Xs), "f": list(fs), "preset": preset, "rows": rows,
                                 "best": brow}
        if bd is not None:
            path = out / f"{key.replace('-', '_')}_best.h5"
            save(bd.certificate, path)
            brow["file"] = str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)
            saved[f"{key}_best"] = bd

    # frozen corners: what any quadratic (also parameter-dependent) certificate can do there
    bn = results["grids"]["nominal"]["best"]
    best_region = Region(xp=(-bn["X"], bn["X"]), pl_frac=bn["f"])
    results["frozen_corners"] = {}
    for table in ("table4", "table3"):
        results["frozen_corners"][table] = {"region": best_region.to_dict(),
                                            "corners": frozen_corners(table, best_region, log=log)}

    # the worst frozen corner of each table over a small region grid (best region per corner)
    XW, FW = ((0.03, 0.04, 0.05, 0.06, 0.08), (0.3, 0.5, 2 / 3)) if not args.quick else ((0.04, 0.05), (0.5,))
    for table, fc in results["frozen_corners"].items():
        worst = min(fc["corners"], key=lambda r: r["max_step"])
        rng = {n: (v, v) for n, v in worst["theta"].items()}
        rows = []
        for X, f in itertools.product(XW, FW):
            row, _ = run_design(rng, X, f)
            rows.append({"X": X, "f": f, "max_step": row["max_step"]})
        b = max(rows, key=lambda r: r["max_step"])
        fc["worst_corner_region_grid"] = {"theta": worst["theta"], "rows": rows, "best": b}
        log(f"  worst frozen {table} corner over the region grid: best {b['max_step'] * 1e3:.3f} mm at "
            f"X = {b['X']:g} m, f = {_fmt_f(b['f'])}")

    # Monte Carlo on the box05 certificate at the paper's region (the Fig. 2 steps stay inside that region)
    if "box05_default" in saved:
        results["monte_carlo"] = monte_carlo(saved["box05_default"].analysis, args.mc, args.seed, log=log)
        res = plot_roa(saved["box05_default"].analysis, out / "ellipse.png", n_traj=6, seed=args.seed,
                       extra_steps=FIG2_STEPS)
        results["ellipse_plot"] = {"path": "ellipse.png", "certificate": "box05_default.h5", "x_pd": res["x_pd"],
                                   "n_trajectories": len(res["trajectories"])}

    results["seconds"] = time.perf_counter() - t_all
    (out / "sweep.json").write_text(json.dumps(results, indent=1, default=float))
    plot_sweep(results, out / "sweep.png")

    # markdown
    md = ["# Certified region of attraction: sweep of the validity region (scripts/reproduce/roa_sweep.py)", "",
          f"hsim-certify {results['version']}, Python {results['python']}, seed {args.seed}, "
          f"{'quick' if args.quick else 'full'} grids, {results['seconds']:.0f} s.", "",
          "Every number is the largest step x_pd [m] from rest whose initial error lies in the largest sublevel set "
          "of an exactly verified common quadratic Lyapunov function inside the validity region, decided in exact "
          "arithmetic and rounded down (certify.roa). Proven for the reduced model (Eq. 11) only. "
          "No centred quadratic sublevel set can certify more than X/2 (Cauchy-Schwarz, docs/roa.md).", "",
          "## Certificates at the paper's region (|x_p| <= 0.05 m, |P_L| <= 2/3 P_s)", "",
          "| certificate | preset | max step [mm] | c* at max step | binding face | Fig. 2 steps certified | proof |",
          "|---|---|---|---|---|---|---|"]
    for name, row in results["certificates"].items():
        if "fig2" in row:
            f2 = ", ".join(f"{s}: {'yes' if v else 'no'}" for s, v in row["fig2"].items())
            md.append(f"| {name} | {row['preset']} | {row['max_step'] * 1e3:.3f} | {row['c_star']:.6g} | "
                      f"{row['binding']} | {f2} | {'yes' if row['proof'] else 'NO (paper preset)'} |")
        elif "decay_rate" in row:
            md.append(f"| {name} (max decay rate {row['decay_rate']:.4g} 1/s) | physical | {row['max_step'] * 1e3:.3f} "
                      f"| {row['c_star']:.6g} | | none | yes |")
    md += ["", "Common P, physical preset, paper region: " + "; ".join(
        f"{r['table']}: {r['status']}" for r in results["common_P_tables"]) + ".", ""]
    md.append("## Sweep of the validity region")
    md.append("")
    for key in ("nominal", "box05", "paper-table4"):
        g = results["grids"][key]
        title = {"nominal": "frozen nominal point (physical)", "box05": "+-0.5 % box around nominal (physical)",
                 "paper-table4": "Table 4, paper preset (NOT A PROOF; sectors do not depend on the region)"}[key]
        md += table_md(g["rows"], g["X"], g["f"], title)
        b = g["best"]
        if b:
            md += [f"best: X = {b['X']:g} m, f = {_fmt_f(b['f'])}: {b['max_step'] * 1e3:.3f} mm "
                   f"(binding face {b['binding']}), saved as {b.get('file')}", ""]
    md += ["## Frozen corners (numerical upper bound for parameter-dependent certificates)", "",
           f"Region X = {bn['X']:g} m, f = {_fmt_f(bn['f'])} (best for the nominal point). At a frozen parameter "
           "point a parameter-dependent P(theta) is a common P for the 4 sector vertices, so no coverage "
           "certificate can certify more at that point than the best common P there (SDP optimum: numerical, "
           "not exact).", "",
           "| table | P_s [MPa] | beta [MPa] | k [kN/m] | max step [mm] |", "|---|---|---|---|---|"]
    for table, fc in results["frozen_corners"].items():
        for r in fc["corners"]:
            th = r["theta"]
            md.append(f"| {table} | {th['Ps'] / 1e6:g} | {th['beta'] / 1e6:g} | {th['k'] / 1e3:g} | "
                      f"{r['max_step'] * 1e3:.3f} |")
    md.append("")
    for table, fc in results["frozen_corners"].items():
        wg = fc.get("worst_corner_region_grid")
        if wg:
            th, b = wg["theta"], wg["best"]
            md.append(f"Worst {table} corner (P_s = {th['Ps'] / 1e6:g} MPa, beta = {th['beta'] / 1e6:g} MPa, "
                      f"k = {th['k'] / 1e3:g} kN/m) over X in {sorted({r['X'] for r in wg['rows']})}, "
                      f"f in {[_fmt_f(f) for f in sorted({r['f'] for r in wg['rows']})]}: best "
                      f"{b['max_step'] * 1e3:.3f} mm (X = {b['X']:g} m, f = {_fmt_f(b['f'])}).")
    md.append("")
    if "monte_carlo" in results:
        mc = results["monte_carlo"]
        n_f2 = len(mc["fig2"])
        n_out = sum(r["V0_over_c"] is None for r in mc["fig2"])
        n_out_txt = f"; equilibrium outside the region in {n_out} runs" if n_out else ""
        fin = [r["V0_over_c"] for r in mc["fig2"] if r["V0_over_c"] is not None]
        ratio_txt = f": V(e0)/c* from {min(fin):.3g} to {max(fin):.3g}" if fin else ""
        md += ["## Monte Carlo cross-check (box05 certificate at the paper region, reduced model, rtol 1e-8)", "",
               f"{mc['n']} parameter samples in the box and steps in [0.1, 1] x max step (seed {mc['seed']}): "
               f"{'all' if mc['passed'] else 'NOT all'} certified, inside the region, V non-increasing "
               f"(largest relative increase between output points {mc['max_rel_increase']:.3g}).", "",
               f"Fig. 2 steps (0.02, 0.03, 0.04 m) on the same samples: certified in "
               f"{sum(r['certified'] for r in mc['fig2'])} of {n_f2} runs (outside the certified sublevel set"
               f"{ratio_txt}{n_out_txt}"
               f"); the simulated trajectories stayed in the validity "
               f"region in {sum(r['inside_region'] for r in mc['fig2'])} of {n_f2} runs "
               "(convergence observed, not proven).", "",
               "Plots: sweep.png (tables as heat maps, best step against X), ellipse.png (certified ellipsoids on "
               "(x_p, P_L) with the validity region and reduced-model trajectories; Fig. 2 steps dashed).", ""]
    md += ["## Log", "", "```"] + log_lines + ["```", ""]
    (out / "sweep.md").write_text("\n".join(md))
    print(f"wrote {out / 'sweep.md'}, sweep.json, sweep.png, ellipse.png ({results['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
