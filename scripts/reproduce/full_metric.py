"""Does the full model (Eq. 52) admit a contraction metric along the step? (docs/steps.md Sec. 6, issue 11 goal 3)

The full model has a line of equilibria (sealed chambers leave sigma = P_1 + P_2 - P_s - P_r free), so at the
target its Jacobian has a zero eigenvalue along sigma and no metric contracts there (rate <= 0 at best). This
probe measures, in floats (nothing here is a proof), what rate a metric can reach in each time window of the
nominal step of a box, in the coordinates (x_p, v_p, P_L, sigma, x_v, v_v, x_c) with sigma scaled by
``--sigma-scale`` [Pa]:

* the float Jacobians of Eq. 52 (``hsim.model.closed_loop.full_jac``) along the full model's trajectory at the
  box's centre, at the two extreme corners of the box (all parameters low, all high; both one-sided
  Jacobians where x_v changes sign) at ``--points`` nodes per window;
* the metric LMI of the tube engine (:func:`certify.tube.engine.design_metric`: M >= I,
  J~^T M + M J~ <= 2 lam M, lam bisected) on those Jacobians;
* the worst float measure of that metric over every corner of the box at the same nodes (what the tube's
  rigorous loop would have to bound).

For comparison the same design on the reduced model (Eq. 11) along its own trajectory.

Usage: ``.venv/bin/python -m scripts.reproduce.full_metric [--rel 0.005] [--x-pd 0.04] [--edges 0 0.03 0.2 1]
[--sigma-scale 1e5,1e6,1e7] [--points 20] [--out runs/steps]`` -> ``full_metric.md`` / ``.json`` (~1-2 min).
"""
from __future__ import annotations

import argparse
import itertools

import numpy as np

from certify.roa.design import relative_box
from certify.tube import engine as E
from hsim.model import closed_loop as cl
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, nominal
from hsim.simulation import simulate
from scripts.reproduce.common import write_outputs

#: Scales of the states other than sigma and the controller's [SI] (those of the tube engine).
_SCALE = {"x_p": 1e-3, "v_p": 1e-2, "P_L": 1e5, "x_v": 1e-6, "v_v": 1e-3}


def _jacobian(model, x, p):
    n = x.size
    J = np.zeros((n, n))
    cl.MODELS[model][1](0.0, x, p, J)
    return J


def _to_pl_sigma(J):
    """The full Jacobian in (x_p, v_p, P_L, sigma, ...) with P_L = P1 - P2, sigma = P1 + P2 (+ const)."""
    T = np.eye(J.shape[0])
    T[2, 2], T[2, 3], T[3, 2], T[3, 3] = 1.0, -1.0, 1.0, 1.0
    return T @ J @ np.linalg.inv(T)


def _jacobians(model, X, nodes, box, base, ctrl, x_pd, corners):
    """Float Jacobians at the nodes for the given corners (indices into the 2^q corner list), both one-sided
    ones where x_v changes sign."""
    kink = 4 if model == "full" else 3
    out = []
    allc = list(itertools.product((0, 1), repeat=len(UNCERTAIN)))
    for k in nodes:
        x = X[k].copy()
        near = k + 1 < X.shape[0] and X[k, kink] * X[k + 1, kink] <= 0.0
        for c in corners:
            th = {n: box[n][b] for n, b in zip(UNCERTAIN, allc[c])}
            p = cl.pack(base.replace(**th), ctrl, x_pd)
            for s in ((1.0, -1.0) if near else (0.0,)):
                y = x.copy()
                if s:
                    y[kink] = s * 1e-12
                J = _jacobian(model, y, p)
                out.append(_to_pl_sigma(J) if model == "full" else J)
    return np.array(out)


def _scale(model, X, sig_scale):
    names = cl.state_names(model, 3)
    d = []
    for i, nm in enumerate(names):
        if model == "full" and nm == "P_1":
            d.append(_SCALE["P_L"])
        elif model == "full" and nm == "P_2":
            d.append(sig_scale)
        elif nm in _SCALE:
            d.append(_SCALE[nm])
        else:
            d.append(E._pow2(float(np.max(np.abs(X[:, i]))) or 1.0))
    return np.array(d)


def probe(model, box, x_pd, edges, points, sig_scale):
    base, ctrl = nominal(), qft()
    thc = {n: 0.5 * sum(box[n]) for n in UNCERTAIN}
    t = np.linspace(0.0, edges[-1], 2001)
    tr = simulate(base.replace(**thc), x_pd=x_pd, t_end=edges[-1], t_eval=t, model=model, rtol=1e-10,
                  controller=ctrl)
    X = np.array(tr.x)
    d = _scale(model, X, sig_scale)
    rows = []
    for a, b in zip(edges[:-1], edges[1:]):
        ks = np.flatnonzero((t >= a) & (t <= b))
        nodes = np.unique(np.linspace(ks[0], ks[-1], points).astype(int))
        Js = _jacobians(model, X, nodes, box, base, ctrl, x_pd, (0, 2 ** len(UNCERTAIN) - 1))
        M, lam = E.design_metric(Js, d)
        row = {"window": [float(a), float(b)], "lam_design": float(lam), "lam_worst_corner": float("nan")}
        if M is not None:
            Jall = _jacobians(model, X, nodes, box, base, ctrl, x_pd, range(2 ** len(UNCERTAIN)))
            row["lam_worst_corner"] = float(np.max(E.float_measures(Jall, d, M)))
        rows.append(row)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m scripts.reproduce.full_metric", description=__doc__.split("\n")[0])
    ap.add_argument("--rel", type=float, default=0.005, help="relative half-width of every side of the box [-]")
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--edges", type=float, nargs="+", default=[0.0, 0.03, 0.2, 1.0], help="window edges [s]")
    ap.add_argument("--sigma-scale", default="1e5,1e6,1e7", help="comma-separated scales of sigma [Pa]")
    ap.add_argument("--points", type=int, default=20, help="Jacobian nodes per window")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    if not (0.0 <= a.rel < 1.0) or a.points < 2 or sorted(a.edges) != a.edges or len(a.edges) < 2:
        raise SystemExit("--rel must be in [0, 1), --points >= 2, --edges increasing (at least two)")
    box = relative_box(a.rel)
    rates = {"reduced": probe("reduced", box, a.x_pd, a.edges, a.points, 0.0)}
    for s in (float(v) for v in a.sigma_scale.split(",")):
        rates[f"full, sigma scale {s:g} Pa"] = probe("full", box, a.x_pd, a.edges, a.points, s)
    data = {"rel": a.rel, "x_pd": a.x_pd, "edges": a.edges, "points": a.points, "rates": rates}
    lines = [f"# Contraction rates per window, ±{100 * a.rel:g} % box, {1e3 * a.x_pd:g} mm (floats, not a proof)", "",
             "| model | " + " | ".join(f"[{w0:g}, {w1:g}] s design / worst corner" for w0, w1 in
                                      zip(a.edges[:-1], a.edges[1:])) + " |",
             "|---|" + "---|" * (len(a.edges) - 1)]
    for k, rows in rates.items():
        lines.append(f"| {k} | " + " | ".join(f"{r['lam_design']:.3g} / {r['lam_worst_corner']:.3g}" for r in rows)
                     + " |")
    write_outputs(a.out, "full_metric", data, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
