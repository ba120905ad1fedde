"""Does the contraction metric limit the tube? Metric designed at 2 box corners vs at all 64 (docs/steps.md Sec. 3).

:func:`certify.tube.engine.propose` designs the metric M from Jacobians along the center at the two
extreme corners of the box (all parameters low, all high). The rigorous loop then bounds mu_M(J) at
every corner of the multi-affine parameters. This probe runs the same rigorous tube
(:func:`certify.tube.engine.reach`, from rest, the reduced model) twice for one box:

* ``extremes``: the metric of ``propose`` (``jac_points`` points, 2 corners each);
* ``all``: a metric designed at ``--points`` points along the center times all 64 corners of the box
  (both one-sided Jacobians near x_v = 0), the LMI of :func:`certify.tube.engine.design_metric`;

and prints the radius r (metric units), the certified matrix-measure bound lam [1/s] and the
defect bound eps over time. Only the metric differs; both tubes are equally rigorous.

Usage: ``.venv/bin/python -m scripts.reproduce.metric_corners [--widen d=0.2] [--x-pd 0.04] [--t-end 2]
[--points 20] [--out runs/steps]`` -> ``metric_corners.md`` / ``metric_corners.json``. The ``all`` LMI
is slow (2 560 Jacobians: ~5 min on this machine).
"""
from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from certify.tube import engine as E
from hsim.model.controller import qft
from hsim.model.params import nominal
from scripts.reproduce.common import widened_box, write_outputs

TIMES = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0, 1.2, 1.5, 1.9)


def all_corner_jacobians(X, p, box, points: int):
    tm = E.MODELS["reduced"]
    names = tm.theta
    n, q = X.shape[1], len(names)
    Jl, Jh, Tl, Th = np.empty((n, n)), np.empty((n, n)), np.empty((n, q)), np.empty((n, q))
    lo = np.array([box[nm][0] for nm in names])
    hi = np.array([box[nm][1] for nm in names])
    K = X.shape[0] - 1
    out = []
    for k in sorted(set(range(0, K + 1, max(1, K // points))) | {K}):
        x = X[k].copy()
        for c in itertools.product((0, 1), repeat=q):
            th = np.where(np.array(c) == 1, hi, lo)
            for b in ((1, 2) if abs(x[tm.kink]) <= 5e-6 else (0,)):
                tm.jac_box(x, x, th, th, p, b, Jl, Jh, Tl, Th)
                out.append(0.5 * (Jl + Jh))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widen", default="d=0.2", help="'none' or NAME=REL: one range widened, the others +-0.5 %%")
    ap.add_argument("--x-pd", type=float, default=0.04)
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--segments", type=int, default=10000)
    ap.add_argument("--points", type=int, default=20, help="points along the center for the all-corner metric")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    box, _ = widened_box(a.widen)
    t = np.linspace(0.0, a.t_end, a.segments + 1)
    X, F, S, Sd, thc, p, d, _ = E.propose("reduced", nominal(), qft(), a.x_pd, t, box, jac_points=None)
    rows = {}
    for name in ("extremes", "all"):
        t0 = time.perf_counter()
        if name == "extremes":
            tube = E.reach(box, a.x_pd, t_end=a.t_end, segments=a.segments, jac_points=30)
        else:
            M, _ = E.design_metric(all_corner_jacobians(X, p, box, a.points), d, iters=6)
            if M is None:
                raise SystemExit("the all-corner metric LMI has no solution")
            tube = E.reach(box, a.x_pd, t_end=a.t_end, segments=a.segments, metric=(M, d))
        ok = tube.status == 0
        end = len(tube.r) - 1 if ok else tube.failed_at
        rows[name] = {"status": "reached t_end" if ok else f"failed at t = {tube.t[tube.failed_at]:.4g} s",
                      "seconds": time.perf_counter() - t0,
                      "samples": [{"t": tt, "r": float(tube.r[int(tt / a.t_end * a.segments)]),
                                   "lam": float(tube.lam[int(tt / a.t_end * a.segments)]),
                                   "eps": float(tube.eps[int(tt / a.t_end * a.segments)])}
                                  for tt in TIMES if int(tt / a.t_end * a.segments) < end]}
    lines = [f"# Metric at 2 corners vs all 64 (box: {a.widen}, others ±0.5 %; {a.x_pd} m; reduced model)", "",
             "`python -m scripts.reproduce.metric_corners`: the same rigorous tube, only the metric differs.", "",
             "| metric | outcome | wall [s] | " + " | ".join(f"t = {tt}" for tt in TIMES) + " |",
             "|---|---|---|" + "---|" * len(TIMES)]
    for name, r in rows.items():
        cells = {s["t"]: f"r {s['r']:.3g}, lam {s['lam']:.3g}" for s in r["samples"]}
        lines.append(f"| {name} | {r['status']} | {r['seconds']:.0f} | " + " | ".join(cells.get(tt, "-") for tt in TIMES) + " |")
    write_outputs(a.out, "metric_corners", rows, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
