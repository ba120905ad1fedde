"""``python -m scripts.bench.integrator``: run the sections, write integrator.json / integrator.md."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from scripts.bench import common as bc
from scripts.bench.integrator import __doc__ as DOC
from scripts.bench.integrator.batch import blas_probe, problem_b
from scripts.bench.integrator.breakdown import per_step_breakdown
from scripts.bench.integrator.problems import CONFIGS, ProblemA, log
from scripts.bench.integrator.render import render
from scripts.bench.integrator.solvers import Numbalsoda, load_numbalsoda
from scripts.bench.integrator.startup import compile_and_cache, pure_python_scipy
from scripts.bench.integrator.sweep import equal_accuracy, overhead, problem_a

SECTIONS = ("a", "pure", "b", "compile", "breakdown")


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="python -m scripts.bench.integrator", description=DOC.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="~1 minute smoke version (3 tolerances, 3 repeats, "
                                                         "100-sample batch)")
    ap.add_argument("--out", default=str(bc.RUNS_BENCH), help="output directory (default: runs/bench)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the problem-B samples (default 0)")
    ap.add_argument("--skip", default="", help="comma-separated sections to skip: " + ", ".join(SECTIONS))
    return ap.parse_args(argv)


def run(mode: str, cfg: dict, seed: int, skip: set) -> dict:
    """Every section not in ``skip``, with the 1-min load average at the start of each."""
    res = {"mode": mode, "config": cfg, "command": " ".join([Path(sys.executable).name, *sys.argv]),
           "machine": bc.machine_info()}
    nbl, res["numbalsoda_missing"] = load_numbalsoda()
    pa = ProblemA()
    res["scale"] = pa.scale
    res["state_names"] = pa.names
    nb = Numbalsoda(nbl, pa.n, pa.p.size) if nbl is not None else None
    res["loadavg_1min"] = {}

    def mark(section):
        if hasattr(os, "getloadavg"):
            res["loadavg_1min"][section] = os.getloadavg()[0]

    if "a" not in skip:
        mark("problem A")
        res["problem_a"] = problem_a(pa, cfg, nb)
        res["equal_accuracy"] = {m: equal_accuracy(res["problem_a"], m) for m in ("err_scaled_grid", "err_scaled_final")}
        res["equal_accuracy_simulate"] = {m: equal_accuracy(res["problem_a"], m, "simulate")
                                          for m in ("err_scaled_grid", "err_scaled_final")}
        log("overhead of the Python layer")
        res["overhead"], res["overhead_min"] = overhead(pa, cfg)
    if "pure" not in skip:
        log("scipy LSODA with a plain-Python rhs (NUMBA_DISABLE_JIT=1 subprocess)")
        mark("pure python")
        res["pure_python_scipy"] = pure_python_scipy(3 if mode == "quick" else 5)
    if "b" not in skip:
        mark("problem B")
        res["problem_b"] = problem_b(pa, cfg, nb, seed, res.get("problem_a"))
        if mode == "full":   # two extra subprocesses; the smoke run skips them
            res["problem_b"]["blas_probe"] = blas_probe(cfg, seed)
    if "breakdown" not in skip and "problem_a" in res:
        log("per-step breakdown")
        mark("breakdown")
        res["breakdown"] = per_step_breakdown(pa, res["problem_a"], cfg)
    if "compile" not in skip:
        mark("compile")
        res["compile"] = compile_and_cache()
    mark("end")
    return res


def main(argv=None) -> int:
    args = parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    mode = "quick" if args.quick else "full"
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    res = run(mode, dict(CONFIGS[mode]), args.seed, skip)
    res["threading_layer"] = bc.threading_layer()
    res["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    res["wall_s"] = time.perf_counter() - t_start
    md = render(res)
    (out_dir / "integrator.json").write_text(json.dumps(bc.jsonable(res), indent=1) + "\n")
    (out_dir / "integrator.md").write_text(md)
    print(md)
    log(f"wrote {out_dir / 'integrator.json'} and {out_dir / 'integrator.md'} in {res['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
