"""How well does a polynomial family in theta follow the true step responses? (docs/steps.md Sec. 5, issue 11)

The tube engine (:mod:`certify.tube.kernel`) follows the first-order family
``x1(t, theta) = x(t, theta_c) + S(t) (theta - theta_c)``; what it cannot follow is bounded as the
family's defect, and that remainder decides how wide a parameter box one tube can cover. Would a
second-order family ``x2 = x1 + 1/2 W(t)[delta, delta]`` (``W = d^2 x / d theta^2``) be worth its
cost (interval Hessians of the vector field)? This probe measures it, without any rigour, on the
reduced model (Eq. 11) with the QFT loop:

* the center at the box midpoint and S by central differences (step 1e-3 of the half-width),
  W by second differences at +-``--w-step`` of the half-width (a fit over the box, not a local
  derivative: the response is not smooth in theta where the spool crosses x_v = 0);
* the true responses at all 64 corners of the box (hsim, rtol 1e-10, 0..0.6 s, 601 points);
* per state, the largest error of each family relative to the state's largest |value|.

Usage: ``.venv/bin/python -m scripts.reproduce.family_order [--boxes 0.005,0.01,table4] [--x-pd 0.04]
[--w-step 0.5] [--out runs/steps]`` -> ``family_order.md`` / ``family_order.json``.
"""
from __future__ import annotations

import argparse
import itertools

import numpy as np

from certify.roa.design import relative_box
from hsim.model import closed_loop as cl
from hsim.model.params import nominal, ranges
from hsim.simulation import simulate
from scripts.reproduce.common import write_outputs

NAMES = ("Ps", "beta", "m", "d", "ksp", "k")


def _box(spec: str) -> dict:
    return ranges(spec) if spec.startswith("table") else relative_box(float(spec))


def probe(spec: str, x_pd: float, w_step: float, t_end: float = 0.6, n_t: int = 601) -> dict:
    base = nominal()
    box = _box(spec)
    t = np.linspace(0.0, t_end, n_t)

    def sim(th):
        tr = simulate(base.replace(**dict(zip(NAMES, th))), x_pd=x_pd, t_end=t_end, t_eval=t, model="reduced",
                      rtol=1e-10, max_steps=2_000_000)
        if tr.status != "success":
            raise RuntimeError(f"simulation at theta = {th} failed: {tr.message}")
        return np.array(tr.x)

    thc = np.array([0.5 * (box[n][0] + box[n][1]) for n in NAMES])
    rad = np.array([0.5 * (box[n][1] - box[n][0]) for n in NAMES])
    q = len(NAMES)
    X0 = sim(thc)

    def at(h, *pairs):
        th = thc.copy()
        for j, s in pairs:
            th[j] += s * h[j]
        return sim(th)

    hS, hW = 1e-3 * rad, w_step * rad
    S = np.zeros(X0.shape + (q,))
    W = np.zeros(X0.shape + (q, q))
    for j in range(q):
        S[..., j] = (at(hS, (j, 1)) - at(hS, (j, -1))) / (2.0 * hS[j])
        W[..., j, j] = (at(hW, (j, 1)) - 2.0 * X0 + at(hW, (j, -1))) / hW[j] ** 2
        for k in range(j):
            W[..., j, k] = W[..., k, j] = (at(hW, (j, 1), (k, 1)) - at(hW, (j, 1), (k, -1)) - at(hW, (j, -1), (k, 1))
                                           + at(hW, (j, -1), (k, -1))) / (4.0 * hW[j] * hW[k])
    scale = np.maximum(np.max(np.abs(X0), axis=0), 1e-300)
    e1 = np.zeros(X0.shape[1])
    e2 = np.zeros(X0.shape[1])
    for corner in itertools.product((-1.0, 1.0), repeat=q):
        dl = np.array(corner) * rad
        Xt = sim(thc + dl)
        f1 = X0 + S @ dl
        f2 = f1 + 0.5 * np.einsum("tnjk,j,k->tn", W, dl, dl)
        e1 = np.maximum(e1, (np.abs(Xt - f1) / scale).max(axis=0))
        e2 = np.maximum(e2, (np.abs(Xt - f2) / scale).max(axis=0))
    spread = (np.abs(S) @ rad).max(axis=0) / scale
    return {"box": spec, "x_pd": x_pd, "w_step": w_step, "states": cl.state_names("reduced", 3),
            "spread": spread.tolist(), "first_order": e1.tolist(), "second_order": e2.tolist(),
            "worst_first": float(e1.max()), "worst_second": float(e2.max()), "gain": float(e1.max() / e2.max())}


def render(rows) -> str:
    states = rows[0]["states"]
    lines = ["# First- vs second-order parameter family along the step response (reduced model)", "",
             "Largest error over the 64 box corners and t in [0, 0.6] s, relative to the state's largest |value| "
             "(`python -m scripts.reproduce.family_order`).", "",
             "| box | x_pd [m] | family | " + " | ".join(states) + " | worst |", "|---|---|---|" + "---|" * (len(states) + 1)]
    for r in rows:
        for key, name in (("first_order", "first order"), ("second_order", "second order")):
            lines.append(f"| {r['box']} | {r['x_pd']} | {name} | " + " | ".join(f"{v:.2e}" for v in r[key])
                         + f" | {max(r[key]):.2e} |")
        lines.append(f"| {r['box']} | {r['x_pd']} | gain (worst first / worst second) | "
                     + " | ".join(f"{a / b:.1f}" for a, b in zip(r["first_order"], r["second_order"]))
                     + f" | **{r['gain']:.1f}** |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--boxes", default="0.005,0.01,table4", help="relative half-widths or table3/table4")
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--w-step", type=float, default=0.5, help="second-difference step, fraction of the half-width")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    rows = [probe(b.strip(), a.x_pd, a.w_step) for b in a.boxes.split(",") if b.strip()]
    write_outputs(a.out, "family_order", rows, render(rows))


if __name__ == "__main__":
    main()
