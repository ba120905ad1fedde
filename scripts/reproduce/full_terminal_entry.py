"""When do the simulated Fig. 2 steps of the full model enter its certified terminal set? (docs/steps.md Sec. 6)

For a box around nominal and each step, :func:`certify.steps.terminal.full_terminal` gives the exactly verified
set ``S_f = {V <= c_f, |sigma| <= sigma_T}`` of the full model (Eq. 52). This script simulates the full model
from rest (hsim, rtol 1e-9) at the box's 64 corners and ``--n`` uniform random parameters of the box, finds the
first output time at which the state is in ``S_f`` (a float test, evidence, not a proof), and checks what the
theorem says must follow: ``V(t) <= V(t_in) exp(-2 alpha (t - t_in))`` and ``|sigma(t) - sigma(t_in)| <= D``
up to ``--t-end``. A trajectory that never enters, or that contradicts the theorem after entering, is
reported (a contradiction would be a bug or a finding).

Usage: ``.venv/bin/python -m scripts.reproduce.full_terminal_entry [--rel 0.005] [--steps 0.02 0.03 0.04]
[--n 64] [--t-end 2] [--seed 1] [--out runs/steps]`` -> ``full_terminal_entry.{md,json}`` (~10 s). The
computation is :func:`hsim_certify.reproduce.stages.full_terminal_evidence`, which the main job's report also runs.
"""
from __future__ import annotations

import argparse

from certify.roa.design import relative_box
from hsim_certify.reproduce.stages import full_terminal_evidence
from scripts.reproduce.common import write_outputs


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
    rows = [full_terminal_evidence(box, s, n=a.n, t_end=a.t_end, seed=a.seed) for s in a.steps]
    data = {"rel": a.rel, "n": a.n, "seed": a.seed, "t_end": a.t_end, "rows": rows}
    lines = [f"# Full-model steps entering the certified full terminal set, ±{100 * a.rel:g} % box (evidence)", "",
             "| step | c_f / c | sigma_T [MPa] | D [MPa] | trajectories | never entered | entry time [s] | "
             "max V ratio after | max sigma drift after [MPa] | max abs sigma [MPa] | contradictions |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if not r["ok"]:
            lines.append(f"| {1e3 * r['x_pd']:g} mm | set not verified: {r['reason']} |")
            continue
        tin = "-" if r["t_in"] is None else f"{r['t_in'][0]:.3f}-{r['t_in'][1]:.3f}"
        lines.append(f"| {1e3 * r['x_pd']:g} mm | {r['c_over_c_reduced']:.3g} | {r['sigma_T'] / 1e6:.2f} | "
                     f"{r['drift_bound'] / 1e6:.2f} | {r['n_trajectories']} | {r['never_entered']} | {tin} | "
                     f"{r['max_V_ratio_after_entry']:.4f} | {r['max_sigma_drift_after_entry'] / 1e6:.3f} | "
                     f"{r['max_abs_sigma'] / 1e6:.3f} | {r['contradictions']} |")
    write_outputs(a.out, "full_terminal_entry", data, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
