"""The ``hsim`` command line. Every command accepts ``--json`` (one JSON object on stdout)."""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from .io import json_default

__all__ = ["main"]


def _emit(args, result: dict, text: str) -> None:
    if getattr(args, "json", False):
        print(json.dumps(result, default=json_default))
    else:
        print(text)


def _params_from(args):
    from .params import apply_overrides, load_config, nominal, parse_overrides
    params = nominal()
    if getattr(args, "config", None):
        params, _ = load_config(args.config)
    return apply_overrides(params, parse_overrides(args.param))


def _add_common(p):
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def cmd_simulate(args):
    from .plots import plot_step
    from .simulate import simulate
    params = _params_from(args)
    t0 = time.perf_counter()
    t_eval = np.linspace(0.0, args.t_end, args.n_eval)
    traj = simulate(params, args.x_pd, args.t_end, t_eval=t_eval, model=args.model, rtol=args.rtol,
                    atol=args.atol)
    seconds = time.perf_counter() - t0
    if args.out:
        traj.to_hdf5(args.out)
    if args.plot:
        plot_step(traj, args.plot)
    xp = traj.x[:, 0]
    res = {"status": traj.status, "message": traj.message, "model": traj.model, "x_pd": traj.x_pd,
           "x_p_final": float(xp[-1]) if xp.size else None,
           "x_p_max": float(xp.max()) if xp.size else None,
           "stats": traj.stats, "rtol": traj.rtol, "seconds": seconds,
           "out": args.out, "plot": args.plot, "params": params.to_dict()}
    _emit(args, res, f"{traj.status}: {traj.message}\n  x_p(t_end) = {res['x_p_final']!r} m, "
                     f"max x_p = {res['x_p_max']!r} m, {traj.stats['nsteps']} steps, {seconds * 1e3:.1f} ms"
                     + (f"\n  wrote {args.out}" if args.out else "") + (f"\n  wrote {args.plot}" if args.plot else ""))
    return 0 if traj.success else 1


def cmd_reproduce(args):
    from .reproduce import reproduce
    log = (lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print
    roa_cover = None
    if args.roa_cover is not None:
        roa_cover = {}
        for item in args.roa_cover:
            if item == "none":
                continue
            name, sep, val = item.partition("=")
            try:
                step = float(val)
            except ValueError:
                step = math.nan
            if not sep or name not in ("table3", "table4") or not (math.isfinite(step) and step > 0.0):
                raise ValueError(f"--roa-cover takes RANGES=STEP with RANGES table3 or table4 and STEP a finite "
                                 f"step > 0 [m], or 'none'; got {item!r}")
            roa_cover[name] = step
    summary = reproduce(args.out_dir, n=args.n, seed=args.seed, workers=args.workers, cover_budget=args.cover_budget,
                        progress=not args.no_progress, log=log, roa_cover=roa_cover)
    v = summary["mc_table3"]["verdicts"]
    _emit(args, summary, f"report: {Path(args.out_dir) / 'report.md'} ({summary['timings_s']['total']:.0f} s); "
                         f"Monte Carlo verdicts {v}")
    if v["violation"]:
        print(f"VIOLATION: {v['violation']} trajectories contradict their certificate", file=sys.stderr)
        return 3
    return 0


def cmd_mc(args):
    from . import montecarlo as mc
    from .params import apply_overrides, load_config, nominal, parse_overrides
    from .params import ranges as get_ranges
    base = nominal()
    if str(args.ranges).endswith(".toml"):
        base, _ = load_config(args.ranges)   # a run configuration's [params] are the base point
    base = apply_overrides(base, parse_overrides(args.param))
    box = get_ranges(args.ranges, base=base)
    cfg = mc.MCConfig(ranges=box, n=args.n, seed=args.seed, method=args.method, steps=tuple(args.steps),
                      t_end=args.t_end, n_eval=args.n_eval, rtol=args.rtol, chunk=args.chunk, store=args.store,
                      range_spec=str(args.ranges), base=base)
    certs = mc.CertificateSet.from_paths(args.cert)
    if not args.cert and not args.json:
        print("note: no --cert given: every trajectory is 'uncertified' (simulation and metrics only)",
              file=sys.stderr)
    try:
        summary = mc.run(cfg, args.out, certificates=certs, scheduler=args.scheduler, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"interrupted: finished chunks are kept; run the same command again to resume ({args.out})",
              file=sys.stderr)
        return 130
    if args.plots:
        from . import plots
        res = mc.load_results(summary["out"])
        base_dir = Path(args.plots)
        summary["plots"] = (plots.plot_fig2(res, base_dir / "fig2") + plots.plot_lyapunov(res, base_dir / "lyapunov")
                            + plots.plot_histograms(res, base_dir / "metrics") + plots.plot_samples(res, base_dir / "samples"))
    v = summary["verdicts"]
    text = (f"{summary['n_trajectories']} trajectories ({summary['n']} samples x {len(cfg.steps)} steps + corners), "
            f"seed {summary['seed']}: " + ", ".join(f"{k} {n}" for k, n in v.items())
            + f"\n  envelope fraction {summary['envelope_fraction']:.4f}; status {summary['status']}"
            + (f"; {summary['trajectories_per_s']:.0f} trajectories/s" if summary["trajectories_per_s"] else "")
            + f"\n  wrote {summary['out']}")
    _emit(args, summary, text)
    if v["violation"]:
        print(f"VIOLATION: {v['violation']} trajectories contradict their certificate (Vdot >= 0 inside the "
              f"validity region); see verdict == 3 in {summary['out']}", file=sys.stderr)
        return 3
    return 0


def build_parser():
    ap = argparse.ArgumentParser(prog="hsim", description="Simulate the QFT-controlled hydraulic actuator.")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="one closed-loop step response")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter (SI units), repeatable, e.g. --param k=60e3")
    p.add_argument("--config", help="run configuration (TOML) with a [params] table")
    p.add_argument("--x-pd", type=float, default=0.04, help="position step [m] (default 0.04)")
    p.add_argument("--t-end", type=float, default=1.0, help="final time [s] (default 1)")
    p.add_argument("--n-eval", type=int, default=1001, help="number of output points (default 1001)")
    p.add_argument("--model", choices=("full", "reduced"), default="full")
    p.add_argument("--rtol", type=float, default=1e-6)
    p.add_argument("--atol", type=float, default=None, help="scalar absolute tolerance (default: per-state scales)")
    p.add_argument("--out", help="HDF5 output file")
    p.add_argument("--plot", help="PNG/PDF plot file")
    _add_common(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("mc", help="Monte Carlo ensemble with Lyapunov cross-check")
    p.add_argument("--ranges", default="table3", help="table3 (default), table4 or a TOML file with [ranges]")
    p.add_argument("--n", type=int, default=2000, help="random parameter samples (default 2000); corners are added")
    p.add_argument("--seed", type=int, required=True, help="random seed (recorded with the results)")
    p.add_argument("--method", choices=("sobol", "lhs", "uniform"), default="sobol")
    p.add_argument("--steps", type=float, nargs="+", default=[0.02, 0.03, 0.04], help="steps x_pd [m]")
    p.add_argument("--t-end", type=float, default=1.0)
    p.add_argument("--n-eval", type=int, default=1001)
    p.add_argument("--rtol", type=float, default=1e-6)
    p.add_argument("--chunk", type=int, default=1024, help="trajectories per chunk")
    p.add_argument("--store", type=int, default=40, help="random samples whose decimated trajectories are stored")
    p.add_argument("--cert", action="append", default=[], help="certificate file (repeatable)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="override a fixed parameter")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (default: run here on numba threads)")
    p.add_argument("--out", default="runs/mc/mc.h5", help="output HDF5 (work files in <out>.parts/) or directory")
    p.add_argument("--plots", default=None, help="directory for the figures (PNG and PDF)")
    p.add_argument("--no-progress", action="store_true")
    _add_common(p)
    p.set_defaults(func=cmd_mc)

    p = sub.add_parser("reproduce", help="run the paper end to end on its defaults (the main job)")
    p.add_argument("--out-dir", default="runs/paper")
    p.add_argument("--n", type=int, default=2000, help="Monte Carlo parameter samples over Table 3 (default 2000)")
    p.add_argument("--seed", type=int, default=1, help="Monte Carlo seed (default 1)")
    p.add_argument("--workers", type=int, default=2, help="Dask workers for the coverage run (default 2)")
    p.add_argument("--cover-budget", type=float, default=240.0, help="time budget of the coverage run [s]")
    p.add_argument("--roa-cover", action="append", default=None, metavar="RANGES=STEP",
                   help="ROA-targeted coverage to run, e.g. table4=0.0105 (repeatable; default table4=0.0105 "
                        "and table3=0.006; 'none' runs none)")
    p.add_argument("--no-progress", action="store_true")
    _add_common(p)
    p.set_defaults(func=cmd_reproduce)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        if getattr(args, "json", False):
            print(json.dumps({"error": str(exc)}))
        else:
            print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
