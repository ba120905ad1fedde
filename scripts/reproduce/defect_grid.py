"""How far is the tube's defect bound from the family's true defect, with and without the grid? (docs/steps.md Sec. 2)

For one box (one range widened, the others ±0.5 %; the reduced model, the step ``--x-pd``), the center,
sensitivities and ``corners`` metric of :func:`certify.tube.engine.propose` are computed once; then

* ``one box``: the rigorous defect bound eps of :func:`certify.tube.engine.run_kernel` (``pieces`` all 1);
* ``grid N``: the same with the defect bounded on the N^6 grid (``pieces`` all N);
* ``float corners``: the float defect |x_k' + S_k' dth - f(x_k + S_k dth, theta)|_M of the family at the 64
  box corners, at the nodes (a lower estimate of what any bound must cover there);

at the times ``--times``.

Usage: ``.venv/bin/python -m scripts.reproduce.defect_grid [--widen Ps=0.05] [--x-pd 0.04] [--grid 2]
[--times 0.02 0.04 0.1 0.2] [--out runs/steps]`` -> ``defect_grid.md`` / ``defect_grid.json`` (~1 min).
"""
from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from certify.tube import engine as E
from hsim.model import closed_loop as cl
from hsim.model.controller import qft
from hsim.model.params import nominal
from scripts.reproduce.common import widened_box, write_outputs

T_END = 1.0
SEGMENTS = 5000


def corner_defect(k, X, F, S, Sd, thc, box, d, L, base, ctrl, x_pd) -> float:
    names = E.MODELS["reduced"].theta
    rhs = cl.MODELS["reduced"][0]
    lo = np.array([box[n][0] for n in names])
    hi = np.array([box[n][1] for n in names])
    fx = np.empty(X.shape[1])
    worst = 0.0
    for c in itertools.product((0, 1), repeat=len(names)):
        th = np.where(np.array(c) == 1, hi, lo)
        dth = th - thc
        pp = cl.pack(base.replace(**dict(zip(names, th))), ctrl, x_pd)
        worst = max(worst, E.family_defect(rhs, X[k], F[k], S[k], Sd[k], dth, pp, d, L, fx))
    return worst


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widen", default="Ps=0.05", help="'none' or NAME=REL: one range widened, the others +-0.5 %%")
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--grid", type=int, default=2, help="pieces per side of the defect grid (1..4)")
    ap.add_argument("--times", type=float, nargs="+", default=[0.02, 0.04, 0.1, 0.2], help="sample times [s]")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    if not 1 <= a.grid <= 4:
        raise SystemExit(f"--grid must be an integer in 1..4 (pieces per side), got {a.grid}")
    if any(not 0.0 <= tt < T_END for tt in a.times):
        raise SystemExit(f"--times must lie in [0, {T_END}) s, got {a.times}")
    box, _ = widened_box(a.widen)
    base, ctrl = nominal(), qft()
    t = np.linspace(0.0, T_END, SEGMENTS + 1)
    X, F, S, Sd, thc, p, d, M = E.propose("reduced", base, ctrl, a.x_pd, t, box, jac_points=30, metric="corners")
    if M is None:
        raise SystemExit("no contraction metric for this box (float LMI)")
    L = E.metric_factor(M)
    corners = E.select_corners("reduced", X, thc, box, p, d, L)
    runs = {}
    for name, n in (("one box", 1), (f"grid {a.grid}", a.grid)):
        t0 = time.perf_counter()
        st, at, *_, eps, _sd = E.run_kernel("reduced", t, X, F, S, Sd, thc, box, p, d, L, corner_params=corners,
                                            pieces=(n,) * len(thc))
        runs[name] = {"eps": eps, "end": SEGMENTS if st == 0 else at, "seconds": time.perf_counter() - t0}
    rows = []
    for tt in a.times:
        k = int(round(tt / T_END * SEGMENTS))
        row = {"t": tt, "float corners": corner_defect(k, X, F, S, Sd, thc, box, d, L, base, ctrl, a.x_pd)}
        for name, r in runs.items():
            row[name] = float(r["eps"][k]) if k < r["end"] else None
        rows.append(row)
    cols = list(runs) + ["float corners"]
    fmt = lambda v: "-" if v is None else f"{v:.3g}"   # noqa: E731
    lines = [f"# Defect bound vs the family's float defect (box: {a.widen}, others ±0.5 %; {a.x_pd} m; reduced model)", "",
             "`python -m scripts.reproduce.defect_grid` (metric units; '-': the tube failed before that time)", "",
             "| t [s] | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    lines += [f"| {r['t']} | " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in rows]
    lines += ["", "Tube loop wall time: " + ", ".join(f"{k} {v['seconds']:.1f} s" for k, v in runs.items())]
    write_outputs(a.out, "defect_grid", {"widen": a.widen, "x_pd": a.x_pd, "rows": rows,
                                         "seconds": {k: v["seconds"] for k, v in runs.items()}}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
