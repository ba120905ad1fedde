"""Piecewise families (cells) for the tube, and what limits a Table 4 root's metric (docs/steps.md Sec. 2, 4; issue 11).

Two tables:

* ``cells``: the rigorous tube (:func:`certify.tube.engine.run_kernel`) of the box around Table 4's center with
  every side 1/G of Table 4's, one metric (the box's own ``corners`` design), with one center or with a grid of
  cells each with its own center (:func:`certify.steps.solve.cell_centers`): outcome, radius, the defect bound at
  0.02 / 0.1 / 0.3 s and the time of the tube loop;
* ``--widen G2``: the 1/8 box (k_sp in 4 cells) with one side at a time at 1/G2 of Table 4's: how wide each side
  may be with cells (``--widen-cells``: the widened side in cells of the base side's width as well);
* ``metric``: the cutting-plane metric design (30 points) on Table 4 with one side halved (its lower half), for
  each side: which parameters keep one metric from contracting over all of Table 4.

Usage: ``.venv/bin/python -m scripts.reproduce.steps_cells [--x-pd 0.04] [--cases 8:- 8:ksp=2 8:ksp=4 ...]
[--metric] [--widen 4 2] [--out runs/steps]`` -> ``steps_cells.md`` / ``steps_cells.json`` (~2 min; ``--metric`` ~3 min more).
A case is ``G:CELLS`` with CELLS ``-`` (one center) or ``NAME=N,...`` as ``certify steps --cells``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from certify.steps.solve import cell_centers, parse_cells
from certify.tube import engine as E
from certify.tube.kernel import FAIL
from hsim.model.controller import qft
from hsim.model.params import nominal, ranges
from scripts.reproduce.common import centred_subbox, write_outputs

T_END = 1.0
SEGMENTS = 5000
DEFAULT_CASES = ("8:-", "8:ksp=2", "8:ksp=4", "4:Ps=2,ksp=8,k=2", "4:Ps=4,ksp=8,k=2")


def _case(G: int, spec: str, x_pd: float, widen: tuple | None = None) -> dict:
    box = centred_subbox(ranges("table4"), G)
    if widen is not None:       # one side at 1/G2 of Table 4's instead
        nm, G2 = widen
        box[nm] = centred_subbox(ranges("table4"), G2)[nm]
    names = E.MODELS["reduced"].theta
    t = np.linspace(0.0, T_END, SEGMENTS + 1)
    t0 = time.perf_counter()
    info = {}
    X, F, S, Sd, thc, p, d, M = E.propose("reduced", nominal(), qft(), x_pd, t, box, jac_points=30, metric="corners",
                                          info=info)
    L = E.metric_factor(M)
    corners = E.select_corners("reduced", X, thc, box, p, d, L)
    t1 = time.perf_counter()
    counts = parse_cells(spec)
    cellular = int(np.prod(counts)) > 1
    data = cell_centers(box, x_pd, t, counts, base=nominal(), controller=qft()) if cellular else (X, F, S, Sd, thc)
    t2 = time.perf_counter()
    st, at, lo, hi, r, lam, eps, sd = E.run_kernel("reduced", t, *data, box, p, d, L, corner_params=corners,
                                                   cells=counts if cellular else None)
    t3 = time.perf_counter()
    end = at if st else SEGMENTS
    k = {tt: min(int(round(tt / T_END * SEGMENTS)), max(0, end - 1)) for tt in (0.02, 0.1, 0.3)}
    return {"G": G, "widen": None if widen is None else list(widen), "cells": dict(zip(names, counts)), "n_cells": int(np.prod(counts)), "metric_rate": info["rate"],
            "outcome": "certified to t_end" if st == 0 else f"fails at t = {t[at]:.4g} s: {FAIL[st]}",
            "max_r": float(np.nanmax(r[:end + 1])), "eps": {str(tt): float(eps[kk]) for tt, kk in k.items()},
            "lam_0.3": float(lam[k[0.3]]),
            "seconds": {"metric": t1 - t0, "centers": t2 - t1, "tube": t3 - t2}}


def _metric_table(x_pd: float) -> list:
    full = ranges("table4")
    t = np.linspace(0.0, T_END, SEGMENTS + 1)

    def rate(box):      # the box's own center and cutting-plane design, as certify steps makes it
        info = {}
        E.propose("reduced", nominal(), qft(), x_pd, t, box, jac_points=30, metric="corners", info=info)
        return float(info["rate"])

    rows = [{"halved": "-", "worst": rate(full)}]
    for nm in E.MODELS["reduced"].theta:
        lo, hi = full[nm]
        rows.append({"halved": nm, "worst": rate(dict(full, **{nm: (lo, 0.5 * (lo + hi))}))})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--cases", nargs="*", default=list(DEFAULT_CASES), metavar="G:CELLS")
    ap.add_argument("--metric", action="store_true", help="also the metric table (one side of Table 4 halved)")
    ap.add_argument("--widen", type=int, nargs="*", default=[], metavar="G2",
                    help="also: the 1/8 box with k_sp in 4 cells and one side at a time at 1/G2 of Table 4's (k_sp: 8 cells)")
    ap.add_argument("--widen-cells", action="store_true",
                    help="with --widen: the widened side in 8/G2 cells too (each cell 1/8 of Table 4's side)")
    ap.add_argument("--widen-skip", nargs="*", default=["ksp"], metavar="NAME",
                    help="with --widen-cells: sides not run (default ksp, which has its cells already)")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    rows = []
    for case in a.cases:
        G, _, spec = case.partition(":")
        rows.append(_case(int(G), spec or "-", a.x_pd))
        print(rows[-1], flush=True)
    for G2 in a.widen:
        for nm in E.MODELS["reduced"].theta:
            if nm == "ksp":
                spec = "ksp=8"
            elif a.widen_cells:     # the widened side in cells of 1/8 of Table 4's, as the base box's side
                spec = f"ksp=4,{nm}={max(1, 8 // G2)}"
            else:
                spec = "ksp=4"
            if a.widen_cells and nm in a.widen_skip:
                continue
            rows.append(_case(8, spec, a.x_pd, widen=(nm, G2)))
            print(rows[-1], flush=True)
    lines = [f"# Piecewise families on boxes of Table 4 ({a.x_pd} m, reduced model, {SEGMENTS} segments over {T_END} s)", "",
             "`python -m scripts.reproduce.steps_cells`", "",
             "| box (sides 1/G of Table 4's) | cells | metric rate [1/s] | outcome | max r | defect bound 0.02 / 0.1 / 0.3 s "
             "| certified measure at 0.3 s [1/s] | metric / centers / tube [s] |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = ", ".join(f"{k} {v}" for k, v in r["cells"].items() if v > 1) or "one center"
        shape = f"1/{r['G']}" + (f", {r['widen'][0]} 1/{r['widen'][1]}" if r.get("widen") else "")
        lines.append(f"| {shape} | {cells} ({r['n_cells']}) | {r['metric_rate']:.3g} | {r['outcome'][:40]} | "
                     f"{r['max_r']:.3g} | " + " / ".join(f"{v:.3g}" for v in r["eps"].values()) + f" | {r['lam_0.3']:.3g} | "
                     + " / ".join(f"{v:.1f}" for v in r["seconds"].values()) + " |")
    data = {"cases": rows, "x_pd": a.x_pd}
    if a.metric:
        mt = _metric_table(a.x_pd)
        data["metric"] = mt
        lines += ["", "Cutting-plane metric design on Table 4 (30 points): worst float measure over every corner "
                  "candidate [1/s], with one side halved (its lower half):", "", "| halved side | worst measure |",
                  "|---|---|"] + [f"| {r['halved']} | {r['worst']:.3g} |" for r in mt]
    write_outputs(a.out, "steps_cells", data, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
