"""Would a contraction metric per time window shrink the tube? (docs/steps.md Sec. 5, issue 11)

The tube engine (:mod:`certify.tube.kernel`) carries one metric M for the whole step. A piecewise-constant
metric M_i on time windows would contract at each window's own rate, at the price of a change of norm at each
switch: ``|y|_{M_i+1} <= kappa_i |y|_{M_i}`` with ``kappa_i = ||L_{i+1}^T L_i^-T||_2`` (M = L L^T, scaled
states). This probe measures, per box (reduced model, the step ``--x-pd``, float, nothing here is a proof):

* ``one metric``: the cutting-plane design (:func:`certify.tube.engine.design_metric_cut`) on every box
  corner along the center, 0..1 s, and the worst float measure of that metric inside each window;
* ``window``: the same design on the candidates of each window alone (its worst float measure), and the
  factor kappa from the previous window's metric;
* ``gain``: the homogeneous growth factor of the tube radius over 0..1 s with the window metrics divided
  by the one with one metric, ``exp(sum_i (mu_i - mu_one,i) dt_i) * prod kappa_i`` (< 1: windows help).

Usage: ``.venv/bin/python -m scripts.reproduce.metric_windows [--boxes 0.02,t4/8] [--x-pd 0.04]
[--edges 0 0.03 0.2 1] [--out runs/steps]`` -> ``metric_windows.md`` / ``metric_windows.json`` (~1 min a box).
A box is ``REL`` (every side +-REL around the nominal point), ``t4/G`` or ``t3/G`` (Table 4's or Table 3's sides
/ G, centred). A box with no contracting metric over 0..1 s (the design infeasible at rate 0) shows ``none`` and only its windows.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from certify.tube import engine as E
from hsim.model.controller import qft
from hsim.model.params import nominal, ranges
from scripts.reproduce.common import centred_subbox, widened_box, write_outputs

T_END = 1.0
SEGMENTS = 5000
JAC_POINTS = 100


def parse_box(spec: str) -> dict:
    if spec.startswith(("t3/", "t4/")):
        G = float(spec[3:])
        if not G >= 1.0:
            raise SystemExit(f"box {spec!r}: G must be >= 1")
        return centred_subbox(ranges("table3" if spec[1] == "3" else "table4"), G)
    rel = float(spec)
    if not 0.0 < rel < 0.5:
        raise SystemExit(f"box {spec!r}: REL must lie in (0, 0.5)")
    return widened_box("none", rel)[0]


def probe(box: dict, x_pd: float, edges) -> dict:
    base, ctrl = nominal(), qft()
    t = np.linspace(0.0, T_END, SEGMENTS + 1)
    X, F, S, Sd, thc, p, d, _ = E.propose("reduced", base, ctrl, x_pd, t, box, jac_points=None)
    Js, at, ext = E.corner_jacobians("reduced", X, p, box, JAC_POINTS)
    tn = t[at]
    M1, lam1, worst1, _ = E.design_metric_cut(Js, d, np.flatnonzero(ext))
    rows, log_gain, Lprev = [], 0.0 if M1 is not None else math.nan, None
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (tn >= a) & ((tn < b) if b < edges[-1] else (tn <= b))
        Jw = Js[sel]
        start = np.flatnonzero(ext[sel])
        Mw, lw, ww, _ = E.design_metric_cut(Jw, d, start if start.size else np.arange(min(4, len(Jw))))
        mu1 = float(E.float_measures(Jw, d, M1).max()) if M1 is not None else math.nan
        if Mw is None:
            rows.append({"window": [a, b], "one_metric_worst": mu1, "window_worst": math.nan, "kappa": math.nan})
            log_gain = math.nan
            continue
        Lw = np.linalg.cholesky(0.5 * (Mw + Mw.T))
        kap = 1.0 if Lprev is None else float(np.linalg.norm(Lw.T @ np.linalg.inv(Lprev.T), 2))
        Lprev = Lw
        log_gain += (ww - mu1) * (b - a) + math.log(kap)
        rows.append({"window": [a, b], "one_metric_worst": mu1, "window_worst": float(ww), "kappa": kap})
    return {"one_metric_rate": float(lam1), "one_metric_worst": float(worst1), "windows": rows,
            "gain": math.exp(log_gain) if math.isfinite(log_gain) else math.nan}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--boxes", default="0.02,t4/8", help="comma-separated boxes: REL, t4/G or t3/G")
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--edges", type=float, nargs="+", default=[0.0, 0.03, 0.2, 1.0],
                    help="window edges [s], increasing, from 0 to 1")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    e = [float(v) for v in a.edges]
    if len(e) < 2 or e[0] != 0.0 or e[-1] != T_END or any(y <= x for x, y in zip(e, e[1:])):
        raise SystemExit(f"--edges must increase from 0 to {T_END} s, got {e}")
    res = {spec: probe(parse_box(spec), a.x_pd, e) for spec in a.boxes.split(",")}
    lines = ["# One contraction metric against one per time window (float probe)", "",
             f"Reduced model, step {a.x_pd * 1e3:g} mm, {SEGMENTS} segments over 0..{T_END:g} s, the box corners at "
             f"{JAC_POINTS} nodes (`python -m scripts.reproduce.metric_windows`). Rates are worst float matrix "
             "measures [1/s]; kappa the change of norm entering the window.", "",
             "| box | one-metric rate | window [s] | one metric, worst in window | own metric, worst | kappa |",
             "|---|---|---|---|---|---|"]
    for spec, r in res.items():
        for w in r["windows"]:
            one = "none (infeasible at rate 0)" if not math.isfinite(r["one_metric_rate"]) else f"{r['one_metric_rate']:.2f}"
            lines.append(f"| {spec} | {one} | {w['window'][0]:g}-{w['window'][1]:g} | "
                         f"{w['one_metric_worst']:.2f} | {w['window_worst']:.2f} | {w['kappa']:.2f} |")
    lines += ["", "| box | radius growth factor over 0..1 s, windows / one metric |", "|---|---|"]
    lines += [f"| {spec} | {r['gain']:.3g} |" for spec, r in res.items()]
    write_outputs(a.out, "metric_windows", {"x_pd": a.x_pd, "edges": e, "boxes": res}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
