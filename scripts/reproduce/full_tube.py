"""The full model's Fig. 2 steps by a rigorous tube into its certified terminal set (docs/steps.md Sec. 7).

For a box around nominal (every side ``x (1 +- rel)``) and each step, :func:`certify.steps.full.certify_full_box`
runs the two-block tube of the full model (Eq. 52, the tube's coordinates of :mod:`certify.tube.full`) from rest
and decides exactly, every ``check_every`` seconds, whether its node box lies in the full terminal set ``S_f``.
Reports, per step: certified or not, the entry time T, the terminal set's level and band, the tube's radii at
T (the first eight states / psi, in the metric), the largest certified matrix-measure bound of the first block
after 0.1 s, and the time; for a failure, where and why.

Usage: ``.venv/bin/python -m scripts.reproduce.full_tube [--rel 0.0025] [--steps 0.02 0.03 0.04]
[--defect-split 1] [--out runs/steps]`` -> ``full_tube.{md,json}`` (~2 min per step on this machine).
"""
from __future__ import annotations

import argparse

import numpy as np

from certify.roa.design import relative_box
from certify.steps.full import certify_full_box
from certify.steps.solve import StepOptions
from scripts.reproduce.common import write_outputs


def main(argv=None):
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    ap = argparse.ArgumentParser(prog="python -m scripts.reproduce.full_tube", description=__doc__.split("\n")[0])
    ap.add_argument("--rel", type=float, default=0.0025, help="relative half-width of every side of the box [-]")
    ap.add_argument("--steps", type=float, nargs="+", default=[0.02, 0.03, 0.04], help="steps [m]")
    ap.add_argument("--defect-split", type=int, default=1, help="defect grid pieces per side (StepOptions)")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    if not 0.0 <= a.rel < 1.0:
        raise SystemExit(f"--rel must be in [0, 1), got {a.rel!r}")
    box = relative_box(a.rel)
    opts = StepOptions(defect_split=a.defect_split)
    rows = []
    for s in a.steps:
        rec = certify_full_box(box, s, base=nominal(), controller=qft(), opts=opts)
        row = {k: rec.get(k) for k in ("x_pd", "status", "reason", "T", "ratio", "c", "sigma_T", "seconds",
                                       "fail_time")}
        if rec.get("lam") is not None and len(rec["lam"]):
            t = np.asarray(rec["t"])
            late = t[:-1] >= 0.1
            row["max_lam_after_0.1s"] = float(np.max(rec["lam"][late, 0])) if late.any() else None
        if rec.get("couplings") is not None and len(rec["couplings"]):
            row["max_c12"], row["max_c21"] = (float(v) for v in np.max(rec["couplings"], axis=0))
        if rec.get("r") is not None and len(rec["r"]):
            row["r_end"] = [float(v) for v in np.asarray(rec["r"])[-1]]
        rows.append(row)
    data = {"rel": a.rel, "defect_split": a.defect_split, "rows": rows}
    lines = [f"# Full-model steps by a rigorous tube into the full terminal set, ±{100 * a.rel:g} % box", "",
             "| step | result | T [s] | c_f | sigma_T [MPa] | radii at the end (8 states / psi) | "
             "max mu_1 after 0.1 s [1/s] | max c_12 / c_21 [1/s] | time [s] |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        res = "certified" if r["status"] == "certified" else f"failed: {r['reason']}"
        rad = "-" if r.get("r_end") is None else f"{r['r_end'][0]:.3g} / {r['r_end'][1]:.3g}"
        mu = "-" if r.get("max_lam_after_0.1s") is None else f"{r['max_lam_after_0.1s']:.3g}"
        c = "-" if r.get("c") is None else f"{r['c']:.3g}"
        sig = "-" if r.get("sigma_T") is None else f"{r['sigma_T'] / 1e6:.3g}"
        cp = "-" if r.get("max_c21") is None else f"{r['max_c12']:.3g} / {r['max_c21']:.3g}"
        lines.append(f"| {1e3 * r['x_pd']:g} mm | {res} | {r['T']:.3g} | {c} | {sig} | {rad} | {mu} | {cp} | "
                     f"{r['seconds']:.0f} |")
    write_outputs(a.out, "full_tube", data, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
