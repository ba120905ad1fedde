"""The ``hsim`` command line (also ``python -m hsim``). Every command accepts ``--json`` (one JSON
object on stdout); ``hsim --version`` prints the installed version. Options shared with ``certify``
(``--ranges``, ``--seed``, ``--time-budget``, ``--param``) mean the same in both command lines
(:mod:`hsim_certify.cli.commands._common`).

Exit codes: 0 success; 1 ran but not certified / trajectories failed (``simulate``: the
integration did not succeed; ``mc``: some trajectories failed to integrate); 2 bad input
(``ValueError``; an unreadable, missing or unwritable file or directory, ``OSError``, with
the path in the message; ``MemoryError``); 3 a certificate was contradicted (``mc``,
``reproduce``); 130 interrupted (``--json``: ``{"status": "interrupted", ...}`` on stdout,
the resume hint on stderr).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from hsim.io import check_output, json_default, same_path
from hsim_certify.cli.commands import _common as common

__all__ = ["main"]


_emit = common.emit       # strict JSON with --json (non-finite floats become null), as in certify


def _controller(args, toml=None):
    """The controller of ``--controller SPEC`` or of the ``[controller]`` table of the run configuration
    ``toml``; None (Eq. 53) if neither names one; both: ``ValueError`` (one source for the loop)."""
    from hsim.model.controller import load_controller, parse_controller
    ctrl = parse_controller(args.controller) if args.controller is not None else None
    in_file = load_controller(toml) if toml is not None else None
    if ctrl is not None and in_file is not None:
        raise ValueError(f"the controller is given twice: by --controller {args.controller!r} and by the "
                         f"[controller] table of {str(toml)!r}; give one")
    return ctrl if in_file is None else in_file


def _params_from(args):
    from hsim.model.params import apply_overrides, load_config, nominal, parse_overrides
    params = nominal()
    if getattr(args, "config", None):
        params, _ = load_config(args.config, allow_controller=True)   # the [controller] table: _controller
    return apply_overrides(params, parse_overrides(args.param))


def _add_common(p):
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _check_outputs(args, inputs):
    """hsim simulate: --out / --plot must not be an input or each other; existing files need --force."""
    outs = [(o, getattr(args, o.lstrip("-").replace("-", "_"))) for o in ("--out", "--plot")]
    outs = [(o, v) for o, v in outs if v]
    for o, v in outs:
        check_output(v, inputs, force=args.force, option=o)
    if len(outs) == 2 and same_path(outs[0][1], outs[1][1]):
        raise ValueError(f"`--out` and `--plot` are the same file {outs[0][1]!r}; give two different paths")


def _nonneg_int(option, value, unit, minimum=0):
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"`{option}` must be an integer >= {minimum} [{unit}], got {value!r}")
    return int(value)


#: Units of the step metrics of :meth:`hsim.simulation.Trajectory.step_info` (python-control's names).
_METRIC_UNITS = {"RiseTime": "s", "SettlingTime": "s", "SettlingMin": "m", "SettlingMax": "m", "Overshoot": "%",
                 "Undershoot": "%", "Peak": "m", "PeakTime": "s", "SteadyStateValue": "m"}


def cmd_simulate(args):
    from hsim.plots import plot_step
    from hsim.simulation import simulate
    _check_outputs(args, [args.config] if args.config else [])
    _nonneg_int("--n-eval", args.n_eval, "output points", 2)
    params = _params_from(args)
    ctrl = _controller(args, args.config)
    t0 = time.perf_counter()
    t_eval = np.linspace(0.0, args.t_end, args.n_eval)
    traj = simulate(params, args.x_pd, args.t_end, t_eval=t_eval, model=args.model, rtol=args.rtol,
                    atol=args.atol, controller=ctrl)
    seconds = time.perf_counter() - t0
    if args.out:
        traj.to_hdf5(args.out)
    if args.plot:
        plot_step(traj, args.plot)
    xp = traj.x[:, 0]
    info = traj.step_info() if xp.size else {}
    res = {"status": traj.status, "message": traj.message, "model": traj.model, "x_pd": traj.x_pd,
           "controller": traj.controller.name,
           "x_p_final": float(xp[-1]) if xp.size else None,
           "x_p_max": float(xp.max()) if xp.size else None, "step_info": info,
           "stats": traj.stats, "rtol": traj.rtol, "seconds": seconds,
           "out": args.out, "plot": args.plot, "params": params.to_dict()}
    metrics = ", ".join(f"{k} {v:.4g} {_METRIC_UNITS[k]}" for k, v in info.items())
    _emit(args, res, f"{traj.status}: {traj.message}\n  x_p(t_end) = {res['x_p_final']!r} m, "
                     f"max x_p = {res['x_p_max']!r} m, {traj.stats['nsteps']} steps, {seconds * 1e3:.1f} ms"
                     + (f"\n  step metrics (python-control step_info, final value x_pd): {metrics}" if info else "")
                     + (f"\n  wrote {args.out}" if args.out else "") + (f"\n  wrote {args.plot}" if args.plot else ""))
    return 0 if traj.success else 1


def _check_reproduce_args(args):
    """Everything ``reproduce`` takes from the command line, checked before it starts (it runs for minutes)."""
    _nonneg_int("--n", args.n, "Monte Carlo samples")
    _nonneg_int("--seed", args.seed, "-")
    _nonneg_int("--workers", args.workers, "Dask worker processes; 0: in-process")
    args.time_budget = common.time_budget(args.time_budget)
    if isinstance(args.max_boxes, bool) or not isinstance(args.max_boxes, int) or args.max_boxes < 1:
        raise ValueError(f"`--max-boxes` must be an integer >= 1 (box solves per coverage stage), got "
                         f"{args.max_boxes!r}")
    out = Path(args.out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"`--out-dir` {args.out_dir!r} exists and is not a directory")


def _roa_cover(item: str):
    """``RANGES=STEP`` or ``RANGES=STEP:X:F`` (``--roa-cover``) -> :class:`hsim_certify.reproduce.RoaCover`; X [m] the
    half-stroke of the validity region (|x_p| <= X), F its load-pressure fraction (|P_L| <= F P_s)."""
    from hsim_certify.reproduce import RoaCover

    name, sep, val = item.partition("=")
    parts = val.split(":")
    try:
        nums = [float(v) for v in parts]
    except ValueError:
        nums = []
    ok = (sep and name in ("table3", "table4") and len(nums) in (1, 3) and all(map(math.isfinite, nums))
          and nums[0] > 0.0)
    if ok and len(nums) == 3:
        ok = nums[1] > nums[0] and 0.0 < nums[2] < 1.0
    if not ok:
        raise ValueError(f"--roa-cover takes RANGES=STEP or RANGES=STEP:X:F with RANGES table3 or table4, STEP a "
                         f"finite step > 0 [m] and, for a validity region |x_p| <= X, |P_L| <= F P_s of its own, "
                         f"X > STEP [m] and 0 < F < 1 [-]; or 'none'; got {item!r}")
    if len(nums) == 1:
        return RoaCover(name, nums[0])
    return RoaCover(name, nums[0], (-nums[1], nums[1]), nums[2])


def cmd_reproduce(args):
    _check_reproduce_args(args)
    args.interrupt_message = (f"the main job did not finish ({args.out_dir}); run the same command again (the "
                              "coverage runs resume, the other stages are recomputed)")
    log = (lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print
    roa_cover = None if args.roa_cover is None else [_roa_cover(item) for item in args.roa_cover if item != "none"]
    from hsim_certify.reproduce import reproduce
    from hsim_certify.reproduce.stages import STEP_BOXES
    keys = [sb.key for sb in STEP_BOXES]
    tube_boxes = None
    if args.tube_boxes is not None:
        tube_boxes = [b for b in args.tube_boxes.split(",") if b and b != "none"]
        bad = [b for b in tube_boxes if b not in keys]
        if bad:
            raise ValueError(f"--tube-boxes takes a comma-separated list of {', '.join(keys)}, or 'none'; got {bad!r}")
    if args.full_tube_rel is not None and not (math.isfinite(args.full_tube_rel) and 0.0 < args.full_tube_rel < 1.0):
        raise ValueError(f"--full-tube-rel must be a relative half-width with 0 < R < 1 [-], got {args.full_tube_rel!r}")
    if args.full_tube_defect_split is not None and not 1 <= args.full_tube_defect_split <= 4:
        raise ValueError(f"--full-tube-defect-split must be an integer in 1..4 (pieces per parameter side), got "
                         f"{args.full_tube_defect_split!r}")
    tube_steps = None
    if args.tube_steps is not None:
        from certify.steps.solve import validate_steps
        from hsim.model.params import nominal

        try:
            tube_steps = validate_steps(list(args.tube_steps), nominal())
        except ValueError as exc:
            raise ValueError(str(exc).replace("`steps`", "--tube-steps")) from None
    summary = reproduce(args.out_dir, n=args.n, seed=args.seed, workers=args.workers, max_boxes=args.max_boxes,
                        time_budget=args.time_budget, progress=not args.no_progress, log=log, roa_cover=roa_cover,
                        tube_boxes=tube_boxes, full_tube_rel=args.full_tube_rel,
                        full_tube_split=args.full_tube_defect_split, tube_steps=tube_steps)
    v = summary["mc_table3"]["verdicts"]
    _emit(args, summary, f"report: {Path(args.out_dir) / 'report.md'} ({summary['timings_s']['total']:.0f} s); "
                         f"Monte Carlo verdicts {v}")
    if v["violation"]:
        print(f"VIOLATION: {v['violation']} trajectories contradict their certificate", file=sys.stderr)
        return 3
    return 0


def _mc_box(args, box, base, overrides):
    """The box of --ranges with --param applied: a parameter the box varies cannot be overridden."""
    from hsim.model.params import UNCERTAIN, UNITS
    box = dict(box)
    for name in overrides:
        if name not in UNCERTAIN:
            continue
        lo, hi = box[name]
        v = getattr(base, name)
        if hi > lo:
            raise ValueError(f"--param {name}={v!r} [{UNITS[name]}] overrides a parameter the box {args.ranges!r} "
                             f"varies over [{lo!r}, {hi!r}]: an uncertain parameter is sampled from its range, not "
                             f"fixed; drop --param {name} or give `{name}` one value in a run configuration")
        box[name] = (v, v)      # a fixed side of the box is the base value
    return box


def cmd_mc(args):
    from certify.lookup import CertificateSet
    from hsim import ensemble as mc
    from hsim.model.params import apply_overrides, parse_overrides
    box, base, _ = common.resolve_ranges(args.ranges, allow_controller=True)  # a file's [params]: the base point
    ctrl = _controller(args, args.ranges if str(args.ranges) not in common.RANGE_NAMES else None)
    overrides = parse_overrides(args.param)
    base = apply_overrides(base, overrides)
    box = _mc_box(args, box, base, overrides)
    _nonneg_int("--workers", args.workers, "Dask worker processes; 0: numba threads here")
    cfg = mc.MCConfig(ranges=box, n=args.n, seed=args.seed, method=args.method, steps=tuple(args.steps),
                      t_end=args.t_end, n_eval=args.n_eval, rtol=args.rtol, chunk=args.chunk, store=args.store,
                      range_spec=str(args.ranges), base=base, max_steps=args.max_steps,
                      **({} if ctrl is None else {"controller": ctrl}))
    certs = CertificateSet.from_paths(args.cert)
    if not args.cert and not args.json:
        print("note: no --cert given: every trajectory is 'uncertified' (simulation and metrics only)",
              file=sys.stderr)
    args.interrupt_message = f"finished chunks are kept; run the same command again to resume ({args.out})"
    args.interrupt_info = {"out": args.out}
    summary = mc.run(cfg, args.out, certificates=certs, scheduler=args.scheduler, workers=args.workers or None,
                     progress=not args.no_progress, force=args.force)
    args.interrupt_message = (f"the run is complete ({summary['out']})" + (
        f"; the figures under {args.plots} may be incomplete: run the same command again to redraw them"
        if args.plots else ""))
    if args.plots:
        from hsim import plots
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
    if summary["n_failed"]:
        why = ", ".join(f"{k} {n}" for k, n in summary["failed"].items())
        print(f"FAILED: {summary['n_failed']} of {summary['n_trajectories']} trajectories did not reach t_end = "
              f"{cfg.t_end!r} s because the integration failed ({why}); see `status` in {summary['out']} "
              f"(max steps {cfg.max_steps}, rtol {cfg.rtol!r})", file=sys.stderr)
        return 1
    return 0


def _add_controller(p, toml_option: str, note: str = "") -> None:
    from hsim.model.controller import SPEC_SYNTAX
    p.add_argument("--controller", default=None, metavar="SPEC",
                   help=f"the loop's controller, input e = x_pd - x_p [m], output u_v [V]: {SPEC_SYNTAX}; default "
                        f"qft (Eq. 53), or the [controller] table of the {toml_option} file" + note)


def build_parser():
    ap = argparse.ArgumentParser(prog="hsim", allow_abbrev=False,
                                 description="Simulate the QFT-controlled hydraulic actuator.")
    common.add_version(ap)
    sub = common.subparsers(ap)

    p = sub.add_parser("simulate", help="one closed-loop step response and its step metrics")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help=common.param_help())
    p.add_argument("--config", help="run configuration (TOML) with a [params] table")
    p.add_argument("--x-pd", type=float, default=0.04, help="position step x_pd [m] (default 0.04)")
    p.add_argument("--t-end", type=float, default=1.0, help="final time [s] (default 1)")
    p.add_argument("--n-eval", type=int, default=1001, help="number of output points (default 1001)")
    _add_controller(p, "--config")
    p.add_argument("--model", choices=("full", "reduced"), default="full",
                   help="full (Eq. 52, default) or reduced (Eq. 11, the model the certificates are about)")
    p.add_argument("--rtol", type=float, default=1e-6, help="relative tolerance [-], in [100 eps, 0.1) (default 1e-6)")
    p.add_argument("--atol", type=float, default=None,
                   help="one absolute tolerance for every state [SI units of each state: m, m/s, Pa, ...] "
                        "(default: rtol times per-state scales, README)")
    p.add_argument("--out", help="HDF5 output file (an existing file needs --force)")
    p.add_argument("--plot", help="PNG/PDF plot file (an existing file needs --force)")
    p.add_argument("--force", action="store_true", help="overwrite existing --out / --plot files")
    _add_common(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("mc", help="Monte Carlo ensemble with Lyapunov cross-check")
    common.add_ranges(p, "table3")
    p.add_argument("--n", type=int, default=2000, help="random parameter samples (default 2000); corners are added")
    common.add_seed(p, "the random parameter samples")
    p.add_argument("--method", choices=("sobol", "lhs", "uniform"), default="sobol",
                   help="sampling: scrambled Sobol (default), Latin hypercube or uniform")
    p.add_argument("--steps", type=float, nargs="+", default=[0.02, 0.03, 0.04],
                   help="position steps x_pd [m] (default 0.02 0.03 0.04, Fig. 2)")
    p.add_argument("--t-end", type=float, default=1.0, help="final time [s] (default 1)")
    p.add_argument("--n-eval", type=int, default=1001, help="number of output points (default 1001)")
    p.add_argument("--rtol", type=float, default=1e-6, help="relative tolerance [-], in [100 eps, 0.1) (default 1e-6)")
    p.add_argument("--max-steps", type=int, default=200_000,
                   help="integrator step limit per trajectory (default 200000)")
    p.add_argument("--chunk", type=int, default=1024, help="trajectories per chunk (default 1024)")
    p.add_argument("--store", type=int, default=40,
                   help="random samples whose decimated trajectories are stored (default 40)")
    p.add_argument("--cert", action="append", default=[], help="certificate file (repeatable)")
    _add_controller(p, "--ranges", "; with --cert it must be the controller the certificates record")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help=common.param_help("override a parameter the box does not vary"))
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (default: run here on numba threads)")
    p.add_argument("--workers", type=int, default=0,
                   help="local Dask worker processes (default 0: run here on numba threads)")
    p.add_argument("--out", default="runs/mc/mc.h5",
                   help="output HDF5 (work files in <out>.parts/) or directory; the same configuration resumes, "
                        "another one is refused unless --force")
    p.add_argument("--force", action="store_true",
                   help="discard an existing result / work files of another configuration in --out")
    p.add_argument("--plots", default=None, help="directory for the figures (PNG and PDF)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_common(p)
    p.set_defaults(func=cmd_mc)

    p = sub.add_parser("reproduce", help="run the paper end to end on its defaults (the main job)")
    p.add_argument("--out-dir", default="runs/paper", help="output directory (default runs/paper)")
    p.add_argument("--n", type=int, default=2000, help="Monte Carlo parameter samples over Table 3 (default 2000)")
    common.add_seed(p, "the Monte Carlo samples")
    p.add_argument("--workers", type=int, default=2, help="Dask workers for the coverage run (default 2)")
    p.add_argument("--max-boxes", type=int, default=64,
                   help="count budget of each coverage stage [box solves] (default 64; the stages need 1-6)")
    common.add_time_budget(p, "each coverage stage")
    p.add_argument("--cover-budget", dest="time_budget", action=common.Deprecated, new="--time-budget")
    p.add_argument("--roa-cover", action="append", default=None, metavar="RANGES=STEP[:X:F]",
                   help="ROA-targeted coverage to run: RANGES table3 or table4, STEP the step x_pd [m] it must "
                        "prove, in the paper's validity region or, with :X:F, in |x_p| <= X [m], |P_L| <= F P_s; "
                        "e.g. table4=0.0105 or table4=0.012:0.03:0.5 (repeatable; default table4=0.011, "
                        "table3=0.006, table4=0.012:0.03:0.5 and table3=0.007:0.03:0.5; 'none' runs none)")
    p.add_argument("--tube-boxes", default=None, metavar="B1,B2",
                   help="parameter boxes of the reachable-tube stage (certify steps): nominal_0p5pct (the +-0.5 %% box), "
                        "table4 (Table 4, partitioned, zonotope engine: ~20 min on 2 workers); default both; 'none' "
                        "runs none")
    p.add_argument("--tube-steps", type=float, nargs="+", default=None, metavar="X_PD",
                   help="steps x_pd [m] of the reachable-tube stage (default the Monte Carlo steps 0.02 0.03 0.04)")
    p.add_argument("--full-tube-rel", type=float, default=None, metavar="R",
                   help="relative half-width of the parameter box of the full model's tubes [-] (default 0.005: the "
                        "+-0.5 %% box around nominal)")
    p.add_argument("--full-tube-defect-split", type=int, default=None, metavar="N",
                   help="defect grid of the full model's tubes (certify steps --defect-split; default 2, which the "
                        "+-0.5 %% box's 40 mm step needs)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_common(p)
    p.set_defaults(func=cmd_reproduce)
    return ap


def _error_message(exc: BaseException) -> str:
    """The message of a bad-input exception, with the path of an OSError if it does not name it."""
    if isinstance(exc, MemoryError):
        return (f"not enough memory for this run ({exc or 'MemoryError'}); reduce --n, --chunk or --n-eval")
    msg = str(exc)
    if isinstance(exc, OSError):
        for fn in (exc.filename, getattr(exc, "filename2", None)):
            if fn is not None and str(fn) not in msg:
                msg += f": {fn}"
    return msg


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError, MemoryError) as exc:
        msg = _error_message(exc)
        if getattr(args, "json", False):
            print(json.dumps({"error": msg}))
        else:
            print(f"error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        msg = getattr(args, "interrupt_message", None) or "the command did not finish"
        print(f"interrupted: {msg}", file=sys.stderr)
        if getattr(args, "json", False):
            print(json.dumps({"status": "interrupted", "command": args.command, "message": msg,
                              **(getattr(args, "interrupt_info", None) or {})}, default=json_default))
        return 130


if __name__ == "__main__":
    sys.exit(main())
