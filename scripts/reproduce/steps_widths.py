"""How wide may one parameter range be for one tube to certify a step? (docs/steps.md Sec. 3, issue 11)

Each row widens one parameter of the ±0.5 % box around nominal (the others stay at ±0.5 %) and runs
:func:`certify.steps.solve.certify_box` (the same call as ``certify steps``, one box, no split) for
the step ``--x-pd``; it reports the outcome, the entry time T or the reason of the failure, and the
wall time. Together with the Table 4 half-widths this estimates how many boxes a partition of Table 4
would need (the product over the parameters of Table 4's width over the certifiable width).

Usage: ``.venv/bin/python -m scripts.reproduce.steps_widths [--x-pd 0.04]
[--specs "Ps=0.05 k=0.1 ..."] [--t-max 1.0] [--metric corners] [--defect-split 1] [--out runs/steps]`` -> ``steps_widths.md`` / ``steps_widths.json``.
"""
from __future__ import annotations

import argparse
import time

from certify.steps import StepOptions
from certify.steps.solve import certify_box
from hsim.model.controller import qft
from hsim.model.params import nominal
from scripts.reproduce.common import widened_box, write_outputs

DEFAULT_SPECS = "none Ps=0.05 Ps=0.15 k=0.1 k=0.27 d=0.2 m=0.018 beta=0.014 ksp=0.01"


def run(spec: str, x_pd: float, t_max: float = 1.0, metric: str = StepOptions.metric,
        defect_split: int = StepOptions.defect_split) -> dict:
    box, rel = widened_box(spec)
    t = time.perf_counter()
    rec = certify_box(box, x_pd, base=nominal(), controller=qft(),
                      opts=StepOptions(t_max=t_max, metric=metric, defect_split=defect_split))
    return {"spec": spec, "x_pd": x_pd, "t_max": t_max, "metric": metric, "defect_split": defect_split,
            "relative_half_widths": rel,
            "status": rec["status"], "T": rec["T"],
            "reason": rec["reason"], "seconds": time.perf_counter() - t}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--specs", default=DEFAULT_SPECS, help="'none' or NAME=REL (relative half-width), space-separated")
    ap.add_argument("--t-max", type=float, default=1.0, help="tube horizon [s] (StepOptions.t_max)")
    ap.add_argument("--metric", default=StepOptions.metric, help="StepOptions.metric: corners | extremes")
    ap.add_argument("--defect-split", type=int, default=StepOptions.defect_split, help="StepOptions.defect_split")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    rows = [run(s, a.x_pd, a.t_max, a.metric, a.defect_split) for s in a.specs.split()]
    lines = ["# One widened parameter range, one tube (reduced model, the other ranges ±0.5 %)", "",
             f"Step {a.x_pd} m, `certify_box` with StepOptions(t_max={a.t_max}, metric={a.metric!r}, "
             f"defect_split={a.defect_split}) "
             "(`python -m scripts.reproduce.steps_widths`).",
             "", "| widened | status | T [s] | reason | wall [s] |", "|---|---|---|---|---|"]
    lines += [f"| {r['spec']} | {r['status']} | {r['T']:.3g} | {r['reason'][:140]} | {r['seconds']:.1f} |" for r in rows]
    write_outputs(a.out, "steps_widths", rows, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
