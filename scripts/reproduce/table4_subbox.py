"""How small must a box of Table 4 be for one tube? One metric for all of Table 4? (docs/steps.md Sec. 3, issue 11)

Two questions about a partition of Table 4 by ``certify steps`` (reduced model, the step ``--x-pd``):

* ``root``: the cutting-plane metric design (:func:`certify.tube.engine.design_metric_cut`) on every
  corner of the whole Table 4 box along its center: the best float contraction rate lam of one metric
  for all of Table 4, and the worst float measure over the candidates (a positive value: no contracting
  metric shared by all of Table 4, so each box of a partition designs its own);
* ``split scores``: :func:`certify.steps.solve.split_scores` of the whole box (the root metric's norm,
  0..0.3 s): which side the ``defect`` split rule halves first, and how unequal the sides are;
* ``1/G``: the rigorous tube (:func:`certify.tube.engine.reach`) of the box around Table 4's center with
  every side 1/G of Table 4's, with the root metric and with its own (``corners``) metric.

Usage: ``.venv/bin/python -m scripts.reproduce.table4_subbox [--x-pd 0.04] [--fractions 8 16]
[--out runs/steps]`` -> ``table4_subbox.md`` / ``table4_subbox.json`` (~2 min).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from certify.tube import engine as E
from hsim.model.controller import qft
from hsim.model.params import nominal, ranges
from scripts.reproduce.common import centred_subbox, write_outputs

TIMES = (0.05, 0.1, 0.2, 0.4, 0.6, 0.9)
T_END = 1.0
SEGMENTS = 5000


def _tube_row(box, x_pd, metric) -> dict:
    t0 = time.perf_counter()
    if metric is None:
        t = np.linspace(0.0, T_END, SEGMENTS + 1)
        *_, d, M = E.propose("reduced", nominal(), qft(), x_pd, t, box, jac_points=30, metric="corners")
        metric = (M, d)
    tube = E.reach(box, x_pd, t_end=T_END, segments=SEGMENTS, metric=metric)
    end = len(tube.r) - 1 if tube.ok else tube.failed_at
    ks = [(tt, int(round(tt / T_END * SEGMENTS))) for tt in TIMES]
    return {"outcome": "reached t_end" if tube.ok else f"failed at t = {tube.t[tube.failed_at]:.4g} s ({tube.message})",
            "seconds": time.perf_counter() - t0, "max_r": float(np.nanmax(tube.r[:end + 1])),
            "samples": [{"t": tt, "r": float(tube.r[k]), "lam": float(tube.lam[min(k, end - 1)])} for tt, k in ks if k < end]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--fractions", type=int, nargs="+", default=[8, 16], metavar="G",
                    help="sub-boxes with every side 1/G of Table 4's, around its center")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    if any(G < 1 for G in a.fractions):
        raise SystemExit(f"--fractions: every G must be an integer >= 1, got {a.fractions}")
    box = ranges("table4")
    t = np.linspace(0.0, T_END, SEGMENTS + 1)
    X, F, S, Sd, thc, p, d, _ = E.propose("reduced", nominal(), qft(), a.x_pd, t, box, jac_points=None)
    Js, _, ext = E.corner_jacobians("reduced", X, p, box, 30)
    t0 = time.perf_counter()
    M, lam, worst, used = E.design_metric_cut(Js, d, np.flatnonzero(ext), rounds=8)
    root = {"lam": lam, "worst_candidate": worst, "working_set": used, "candidates": int(len(Js)),
            "seconds": time.perf_counter() - t0}
    from certify.steps.solve import split_scores

    kk = int(round(0.3 / T_END * SEGMENTS))
    if M is not None:
        root["split_scores"] = split_scores(X, F, S, Sd, thc, box, d, E.metric_factor(M), base=nominal(),
                                            controller=qft(), x_pd=a.x_pd, upto=kk)
    rows = {}
    for G in a.fractions:
        sub = centred_subbox(box, G)
        rows[f"1/{G}"] = {"own metric": _tube_row(sub, a.x_pd, None),
                          "root metric": _tube_row(sub, a.x_pd, (M, d)) if M is not None else None}
    lines = [f"# Table 4: one metric for the whole box, and tubes of centered sub-boxes ({a.x_pd} m, reduced model)", "",
             "`python -m scripts.reproduce.table4_subbox`", "",
             f"Root metric (cutting planes over {root['candidates']} corner Jacobians along the center): design rate "
             f"{root['lam']:.3g} 1/s, worst candidate {root['worst_candidate']:.3g} 1/s (working set {root['working_set']}, "
             f"{root['seconds']:.0f} s).", "",
             "Split scores (float defect of the family with one side at either end, 0..0.3 s, metric units): "
             + ", ".join(f"{k} {v:.3g}" for k, v in sorted(root.get("split_scores", {}).items(), key=lambda kv: -kv[1]))
             + ".", "",
             "| sub-box | metric | outcome | max r | wall [s] | " + " | ".join(f"t = {tt}" for tt in TIMES) + " |",
             "|---|---|---|---|---|" + "---|" * len(TIMES)]
    for name, per in rows.items():
        for which, r in per.items():
            if r is None:
                lines.append(f"| {name} | {which} | no root metric | - | - |" + " - |" * len(TIMES))
                continue
            cells = {s["t"]: f"r {s['r']:.3g}, lam {s['lam']:.3g}" for s in r["samples"]}
            lines.append(f"| {name} | {which} | {r['outcome'][:60]} | {r['max_r']:.3g} | {r['seconds']:.0f} | "
                         + " | ".join(cells.get(tt, "-") for tt in TIMES) + " |")
    write_outputs(a.out, "table4_subbox", {"root": root, "subboxes": rows, "x_pd": a.x_pd}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
