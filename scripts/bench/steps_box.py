"""Where one ``certify steps`` box solve spends its time (cProfile of :func:`certify.steps.solve.certify_box`).

One box (every side +-REL around the nominal point), one step, the options of a partition
(``--defect-split``, ``--t-max``); the kernels are compiled first (a short solve, not timed). Phases are
cProfile cumulative times of: the metric design (``design_metric_cut``); cvxpy's canonicalization
(``get_problem_data``) and Clarabel (``solve_via_data``) summed over every cvxpy solve of the box (the metric
design's and the terminal LMI's); the rigorous tube loop (``run_kernel``); the
terminal LMI (``terminal_certificate``); the exact terminal inclusion (``inclusion``); the split scores.
To compare with another commit, run this file with that commit's tree first on ``PYTHONPATH``
(``PYTHONPATH=/path/to/worktree python scripts/bench/steps_box.py``): the phases are looked up by name.

Usage: ``python -m scripts.bench.steps_box [--rel 0.01] [--x-pd 0.04] [--defect-split 2] [--t-max 2]
[--label NAME] [--out runs/bench]`` -> ``steps_box_<label>.{md,json}`` (~1 min).
"""
from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import time
from pathlib import Path

PHASES = (("metric design", "engine.py", "design_metric_cut"), ("cvxpy canonicalization (every cvxpy solve)", "problem.py", "get_problem_data"),
          ("Clarabel (every cvxpy solve)", "clarabel_conif.py", "solve_via_data"), ("tube loop", "engine.py", "run_kernel"),
          ("terminal LMI", "terminal.py", "terminal_certificate"), ("terminal inclusion", "terminal.py", "inclusion"),
          ("split scores", "solve.py", "split_scores"))


def main(argv=None):
    import certify
    from certify.roa.design import relative_box
    from certify.steps.solve import StepOptions, certify_box
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rel", type=float, default=0.01, help="relative half-width of every side [-]")
    ap.add_argument("--x-pd", type=float, default=0.04, help="step [m]")
    ap.add_argument("--defect-split", type=int, default=2)
    ap.add_argument("--t-max", type=float, default=2.0, help="[s]")
    ap.add_argument("--label", default="this")
    ap.add_argument("--out", default="runs/bench")
    a = ap.parse_args(argv)
    if not 0.0 < a.rel < 0.5:
        raise SystemExit(f"--rel must lie in (0, 0.5), got {a.rel}")
    base, ctrl = nominal(), qft()
    box = relative_box(a.rel, base)
    certify_box(box, a.x_pd, base=base, controller=ctrl, opts=StepOptions(defect_split=a.defect_split, t_max=0.05))
    opts = StepOptions(defect_split=a.defect_split, t_max=a.t_max)
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    rec = certify_box(box, a.x_pd, base=base, controller=ctrl, opts=opts)
    pr.disable()
    total = time.perf_counter() - t0
    st = pstats.Stats(pr).stats
    phases = {}
    for label, file, func in PHASES:
        phases[label] = sum(v[3] for (f, _, fn), v in st.items() if fn == func and f.endswith(file))
    res = {"label": a.label, "certify": os.path.dirname(certify.__file__), "rel": a.rel, "x_pd": a.x_pd,
           "defect_split": a.defect_split, "t_max": a.t_max, "status": rec["status"], "reason": rec["reason"],
           "T": rec.get("T"), "total_s": total, "phases_s": phases, "loadavg": os.getloadavg()}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = [f"# One `certify steps` box solve ({a.label}: `{res['certify']}`)", "",
             f"±{100 * a.rel:g} % box, {1e3 * a.x_pd:g} mm, defect split {a.defect_split}, t_max {a.t_max:g} s; "
             f"load average {res['loadavg'][0]:.2f}. Result: {rec['status']} {rec['reason']}", "",
             "| phase | seconds |", "|---|---|", f"| total | {total:.1f} |"]
    lines += [f"| {k} | {v:.2f} |" for k, v in phases.items()]
    (out / f"steps_box_{a.label}.json").write_text(json.dumps(res, indent=1))
    (out / f"steps_box_{a.label}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
