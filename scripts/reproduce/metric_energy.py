"""Why m and beta spoil the contraction metric of wide boxes, and which coordinates would not (docs/steps.md Sec. 5).

A probe, not a proof. The tube engine designs one metric M for a whole parameter box from the float
Jacobians at every corner of the box along the center (:func:`certify.tube.engine.design_metric_cut`, as
``certify steps`` does). On Table 4 that design does not contract (worst float measure > 0), although m and
beta vary by only +-1.8 % and +-1.4 %: they set the hydraulic natural frequency
``omega_h = A sqrt(beta (1/V_1 + 1/V_2) / m)`` (~440 rad/s at the nominal point), and a fixed quadratic metric
cannot contract a lightly damped oscillator over a band of frequencies much wider than its damping rate
(1 % of omega_h is 4 rad/s, the size of the rates the tubes need).

In the energy coordinates ``z_v = sqrt(m) v_p`` and ``z_P = P_L / sqrt(beta)`` the piston-oil coupling is a
skew pair ``+-A sqrt(beta / m) (...)``: omega_h moves only its magnitude, which a metric that weighs the two
states alike does not see. For constant parameters such a theta-dependent change of coordinates is exact
(``z = S(theta)^-1 x``, ``J~ = S^-1 J S``, no dS/dt term), so one metric in z serves the box. This script
designs the metric on the same corner Jacobians twice: as they are, and mapped to scaled coordinates
``S(theta) = diag(s_i(theta) / s_i(theta_c))`` (so the center is unchanged) with the scalings

* ``m+beta``: ``v_p`` by ``sqrt(m_c / m)``, ``P_L`` by ``sqrt(beta / beta_c)``;
* ``+k``: also ``x_p`` by ``sqrt(k_c / k)`` (spring energy; only where ``k > 0`` on the box);
* ``+ksp``: also ``x_v``, ``v_v`` by ``ksp / ksp_c`` (the valve opening per volt);

and prints the design rate and the worst float measure [1/s] over all candidates (< 0: contracts).

Usage: ``.venv/bin/python -m scripts.reproduce.metric_energy [--x-pd 0.04] [--points 10] [--out runs/steps]``
(~2 min) -> ``metric_energy.md`` / ``metric_energy.json``.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from certify.tube import engine as E
from hsim.model.controller import qft
from hsim.model.params import nominal, ranges
from scripts.reproduce.common import centred_subbox, write_outputs

NAMES = E.MODELS["reduced"].theta
IX = {nm: i for i, nm in enumerate(NAMES)}
# state indices of the reduced model: x_p, v_p, P_L, x_v, v_v, x_c...
XP, VP, PL, XV, VV = range(5)
VARIANTS = {"none": (), "m+beta": ("m", "beta"), "m+beta+k": ("m", "beta", "k"),
            "m+beta+k+ksp": ("m", "beta", "k", "ksp")}
#: (label, ranges, G): the box around the range's centre with every side 1/G of the range's
BOXES = (("Table 4", "table4", 1), ("Table 4, sides 1/4", "table4", 4), ("Table 4, sides 1/8", "table4", 8),
         ("Table 3", "table3", 1))
T_END, SEGMENTS = 1.0, 5000


def scalings(ths, thc, which, n: int) -> np.ndarray | None:
    """s (n_cand, n): x = diag(s) z per candidate corner (1 at theta_c); None if a scaling is undefined there."""
    s = np.ones((ths.shape[0], n))
    if "m" in which:
        s[:, VP] = np.sqrt(thc[IX["m"]] / ths[:, IX["m"]])
    if "beta" in which:
        s[:, PL] = np.sqrt(ths[:, IX["beta"]] / thc[IX["beta"]])
    if "k" in which:
        if not np.all(ths[:, IX["k"]] > 0.0):
            return None
        s[:, XP] = np.sqrt(thc[IX["k"]] / ths[:, IX["k"]])
    if "ksp" in which:
        s[:, XV] = s[:, VV] = ths[:, IX["ksp"]] / thc[IX["ksp"]]
    return s


def probe(box: dict, x_pd: float, points: int) -> dict:
    t = np.linspace(0.0, T_END, SEGMENTS + 1)
    X, F, S, Sd, thc, p, d, _ = E.propose("reduced", nominal(), qft(), x_pd, t, box, jac_points=None)
    Js, _, ext, ths = E.corner_jacobians("reduced", X, p, box, points, thetas=True)
    out = {}
    for name, which in VARIANTS.items():
        s = scalings(ths, thc, which, Js.shape[1])
        if s is None:
            out[name] = None
            continue
        Jz = Js * s[:, None, :] / s[:, :, None]       # S^-1 J S per candidate
        t0 = time.perf_counter()
        _, lam, worst, used = E.design_metric_cut(np.ascontiguousarray(Jz), d, np.flatnonzero(ext), iters=5, rounds=3)
        out[name] = {"design_rate": lam, "worst": worst, "working_set": used, "seconds": time.perf_counter() - t0}
    out["n_candidates"] = int(Js.shape[0])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--points", type=int, default=10, help="nodes along the center (times every corner)")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    rows = []
    for label, rng, G in BOXES:
        box = centred_subbox(ranges(rng), G)
        rows.append({"box": label, **probe(box, a.x_pd, a.points)})

    def cell(v):
        return "-" if v is None else (f"{v['worst']:+.2f}" if math.isfinite(v["worst"]) else "no metric")

    md = [f"# Contraction metric in energy coordinates (x_pd = {a.x_pd * 1e3:g} mm, {a.points} nodes x every corner)",
          "", "Worst float measure [1/s] of the cutting-plane metric over all candidate Jacobians (< 0: contracts).", "",
          "| box | candidates | " + " | ".join(VARIANTS) + " |", "|---|---|" + "---|" * len(VARIANTS)]
    for r in rows:
        md.append(f"| {r['box']} | {r['n_candidates']} | " + " | ".join(cell(r[v]) for v in VARIANTS) + " |")
    write_outputs(a.out, "metric_energy", {"x_pd": a.x_pd, "points": a.points, "rows": rows}, "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
