"""When do the simulated Fig. 2 steps of the full model enter its certified terminal set? (docs/steps.md Sec. 6)

For a box around nominal and each step, :func:`certify.steps.terminal.full_terminal` gives the exactly verified
set ``S_f = {V <= c_f, |sigma| <= sigma_T}`` of the full model (Eq. 52). This script simulates the full model
from rest (hsim, rtol 1e-9) at the box's 64 corners and ``--n`` uniform random parameters of the box, finds the
first output time at which the state is in ``S_f`` (a float test, evidence, not a proof), and checks what the
theorem says must follow: ``V(t) <= V(t_in) exp(-2 alpha (t - t_in))`` and ``|sigma(t) - sigma(t_in)| <= D``
up to ``--t-end``. A trajectory that never enters, or that contradicts the theorem after entering, is
reported (a contradiction would be a bug or a finding).

Usage: ``.venv/bin/python -m scripts.reproduce.full_terminal_entry [--rel 0.005] [--steps 0.02 0.03 0.04]
[--n 64] [--t-end 2] [--seed 1] [--out runs/steps]`` -> ``full_terminal_entry.{md,json}`` (~1 min).
"""
from __future__ import annotations

import argparse
import itertools

import numpy as np

from certify.roa.design import relative_box
from certify.steps import terminal as term
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, nominal
from hsim.simulation import simulate_batch
from scripts.reproduce.common import write_outputs


def entry(box, x_pd, n, t_end, seed):
    base, ctrl = nominal(), qft()
    ft = term.full_terminal(box, x_pd, base=base, controller=ctrl)
    if not ft.ok:
        return {"x_pd": x_pd, "ok": False, "reason": ft.reason}
    rng = np.random.default_rng(seed)
    thetas = [{k: box[k][b] for k, b in zip(UNCERTAIN, bits)} for bits in itertools.product((0, 1), repeat=6)]
    thetas += [{k: float(rng.uniform(*box[k])) for k in UNCERTAIN} for _ in range(n)]
    samples = {k: np.array([th[k] for th in thetas]) for k in UNCERTAIN}
    t = np.linspace(0.0, t_end, int(round(t_end * 1000)) + 1)
    res = simulate_batch(samples, x_pd, t_end, t_eval=t, model="full", rtol=1e-9, base=base, controller=ctrl)
    P, c, alpha = np.array(ft.P), float(ft.c), float(ft.alpha)
    sT, drift = float(ft.sigma_T), float(ft.drift)
    t_in, bad, never, worst_v, worst_s = [], 0, 0, 0.0, 0.0
    for i, th in enumerate(thetas):
        Y = res.x[i]
        pl_eq = th["k"] * x_pd / base.A
        E = np.column_stack([Y[:, 0] - x_pd, Y[:, 1], Y[:, 2] - Y[:, 3] - pl_eq, Y[:, 4:]])
        V = np.einsum("ti,ij,tj->t", E, P, E)
        sig = Y[:, 2] + Y[:, 3] - th["Ps"] - base.Pr
        inside = np.flatnonzero((V <= c) & (np.abs(sig) <= sT))
        if inside.size == 0:
            never += 1
            continue
        k = int(inside[0])
        t_in.append(float(t[k]))
        ratio = V[k:] / (V[k] * np.exp(-2.0 * alpha * (t[k:] - t[k])))
        ds = np.abs(sig[k:] - sig[k])
        worst_v = max(worst_v, float(np.max(ratio)))
        worst_s = max(worst_s, float(np.max(ds)))
        bad += int(np.max(ratio) > 1.0 + 1e-6 or np.max(ds) > drift)
    return {"x_pd": x_pd, "ok": True, "c_over_c_reduced": float(ft.c / ft.c_reduced), "alpha": alpha,
            "sigma_T": sT, "drift_bound": drift, "n_trajectories": len(thetas), "never_entered": never,
            "t_in_min": min(t_in) if t_in else None, "t_in_max": max(t_in) if t_in else None,
            "max_V_ratio_after_entry": worst_v, "max_sigma_drift_after_entry": worst_s, "contradictions": bad,
            "max_abs_sigma": float(np.nanmax(np.abs(res.x[:, :, 2] + res.x[:, :, 3] - samples["Ps"][:, None]
                                                     - base.Pr)))}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m scripts.reproduce.full_terminal_entry",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--rel", type=float, default=0.005, help="relative half-width of every side of the box [-]")
    ap.add_argument("--steps", type=float, nargs="+", default=[0.02, 0.03, 0.04], help="steps [m]")
    ap.add_argument("--n", type=int, default=64, help="random parameter samples besides the 64 corners")
    ap.add_argument("--t-end", type=float, default=2.0, help="simulated time [s]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    if not (0.0 <= a.rel < 1.0) or a.n < 0 or not a.t_end > 0.0:
        raise SystemExit("--rel must be in [0, 1), --n >= 0, --t-end > 0 [s]")
    box = relative_box(a.rel)
    rows = [entry(box, s, a.n, a.t_end, a.seed) for s in a.steps]
    data = {"rel": a.rel, "n": a.n, "seed": a.seed, "t_end": a.t_end, "rows": rows}
    lines = [f"# Full-model steps entering the certified full terminal set, ±{100 * a.rel:g} % box (evidence)", "",
             "| step | c_f / c | sigma_T [MPa] | D [MPa] | trajectories | never entered | entry time [s] | "
             "max V ratio after | max sigma drift after [MPa] | max abs sigma [MPa] | contradictions |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if not r["ok"]:
            lines.append(f"| {1e3 * r['x_pd']:g} mm | set not verified: {r['reason']} |")
            continue
        tin = "-" if r["t_in_min"] is None else f"{r['t_in_min']:.3f}-{r['t_in_max']:.3f}"
        lines.append(f"| {1e3 * r['x_pd']:g} mm | {r['c_over_c_reduced']:.3g} | {r['sigma_T'] / 1e6:.2f} | "
                     f"{r['drift_bound'] / 1e6:.2f} | {r['n_trajectories']} | {r['never_entered']} | {tin} | "
                     f"{r['max_V_ratio_after_entry']:.4f} | {r['max_sigma_drift_after_entry'] / 1e6:.3f} | "
                     f"{r['max_abs_sigma'] / 1e6:.3f} | {r['contradictions']} |")
    write_outputs(a.out, "full_terminal_entry", data, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
