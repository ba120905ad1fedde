"""``certify cover`` (PDLF coverage of a parameter box) and ``certify eval`` (P(theta) from any certificate file).

Exit codes: ``cover`` 0 if the whole box is certified (coverage 1 and every box
re-verified), 1 otherwise; ``eval`` 0 if P(theta) is proven (``cert.contains(theta)``: a certified
common P, or theta in a certified box of a coverage file), 1 if theta is in the certificate's box
but nothing is proven there (a refuted / undecided / pending box, an infeasible or unverified
file); 2 for bad input (both; for ``eval`` also theta outside the certificate's box); ``cover``
130 if interrupted (Ctrl-C: the resume hint on stderr and, with ``--json``,
``{"status": "interrupted", ...}`` on stdout).
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from hsim.model import params as _hp

from hsim_certify.cli.commands._common import (add_json, add_region, add_time_budget, emit, ranges_help,
                                               resolve_ranges, time_budget)

#: The split rules (certify.cover.config.RULES, written out: building the parser imports no solver).
RULES = ("lyapunov", "widest", "roa", "resolve", "resolve-half")

_DEFAULTS = {"preset": "physical", "workers": 2, "time_budget": None, "min_width": 1.0 / 32.0,
             "decay_rate": 0.0, "decay_steps": 4, "slack": "free", "rule": "lyapunov", "eps": None,
             "p_coords": None, "xp": None, "pl_frac": None, "max_level": None}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "cover", help="certify a parameter box (default Table 3) with parameter-dependent Lyapunov functions",
        description="Partition the uncertainty box into boxes with exactly verified parameter-dependent "
                    "Lyapunov functions P(theta) (certify.cover); writes one HDF5 coverage certificate.")
    p.add_argument("--ranges", default=None, metavar="RANGES", help=ranges_help("table3"))
    p.add_argument("--config", default=None, help="run configuration (TOML: [ranges], [params], [run])")
    p.add_argument("--preset", choices=("physical", "paper"), default=None, help="sector bounds (default physical)")
    p.add_argument("--out", default=None, help="coverage file (default runs/cover/<ranges>[_paper].h5)")
    p.add_argument("--workers", type=int, default=None, help="local Dask workers (default 2; 0: in-process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use an existing Dask scheduler")
    p.add_argument("--min-width", type=float, default=None,
                   help="do not split a dimension narrower than this fraction of its range [-] (default 1/32)")
    p.add_argument("--max-boxes", type=int, default=None, metavar="N",
                   help="count budget: at most N box solves in the file (resumed ones included); the result then "
                        "does not depend on the machine's speed")
    add_time_budget(p, "the run (unfinished boxes are left pending)")
    p.add_argument("--decay-rate", type=float, default=None, help="decay rate every box must have [1/s] (default 0)")
    p.add_argument("--decay-steps", type=int, default=None,
                   help="bisection solves per certified box to raise its decay rate (default 4)")
    p.add_argument("--p-coords", default=None,
                   help="comma-separated coordinates P is affine in, among sqrtPs,beta,k,d,minv,ksp "
                        "(default: beta,minv,k; paper: minv,k; \"\" = a common P)")
    p.add_argument("--slack", choices=("free", "plain"), default=None, help="convexity relaxation (default free)")
    p.add_argument("--rule", choices=RULES, default=None,  # == certify.cover.RULES (tests/test_cover_roa.py)
                   help="split rule (default lyapunov; with --roa-step: roa; resolve: rank the halves by a "
                        "cheap re-solve, ROA mode only; resolve-half: re-solve only the half the box's own P "
                        "favours, both on a tie; docs/roa.md Sec. 8)")
    p.add_argument("--solver-tol", type=float, default=None, metavar="TOL",
                   help="Clarabel gap tolerance of the box SDPs [-] in (0, 1) (default Clarabel's 1e-8; the exact "
                        "check decides every box either way; 1e-5 is faster, docs/roa.md Sec. 8)")
    p.add_argument("--roa-step", type=float, default=None, metavar="X_PD",
                   help="region-of-attraction target [m]: every certified box must also prove, exactly, "
                        "convergence of the step X_PD from rest (docs/roa.md Sec. 8); changes the defaults to "
                        "--decay-steps 0, --rule roa, --p-coords sqrtPs,beta,k,minv,ksp")
    p.add_argument("--roa-reg", type=float, default=None,
                   help="weight of the condition bound in the ROA objective [-] (default 1e-5)")
    p.add_argument("--eps", type=float, default=None,
                   help="LMI margin [-] in power-of-two scaled coordinates (default 1e-5)")
    add_region(p)
    p.add_argument("--max-level", type=int, default=None, help="depth limit of the box tree (default 40)")
    p.add_argument("--plot", default=None, help="coverage map PNG (default: the --out path with .png)")
    p.add_argument("--no-plot", action="store_true", help="do not write the coverage map")
    p.add_argument("--restart", action="store_true", help="ignore an existing --out file (default: resume it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_json(p)
    p.set_defaults(func=cmd_cover)

    p = subparsers.add_parser("eval", help="P(theta) from a certificate file of any kind",
                              description="Load a certificate file (re-verified exactly) and print P(theta), the box "
                                          "and what is proven; unspecified parameters are at the certificate's base "
                                          "value. A common-P (cqlf) file has one P for its whole box.")
    p.add_argument("file", help="certificate file (certify lmi / cover / roa-design --out)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter of the certificate's box, in SI units, repeatable, e.g. --param k=45e3; NAME "
                        "is one of " + ", ".join(f"{n} [{_hp.UNITS[n]}]" for n in _hp.UNCERTAIN)
                        + " (the others at the certificate's base value)")
    add_json(p)
    p.set_defaults(func=cmd_eval)


def _settings(args) -> tuple[dict, dict]:
    """(CoverConfig.make keyword arguments, run options) from defaults < TOML [run] < command line."""
    from certify.cover import config_from_toml

    cfg = {"ranges": "table3"}
    run = {}
    if args.config:
        t = config_from_toml(args.config)
        for key in ("out", "workers", "time_budget", "max_boxes", "plot"):
            if key in t:
                run[key] = t.pop(key)
        cfg.update(t)
    if args.ranges:
        cfg["ranges"] = args.ranges
    if isinstance(cfg["ranges"], str):
        resolve_ranges(cfg["ranges"])       # an unknown name fails here, naming --ranges and the accepted names
    cli = {"preset": args.preset, "min_width": args.min_width, "decay_rate": args.decay_rate,
           "decay_steps": args.decay_steps, "p_coords": args.p_coords, "slack": args.slack, "rule": args.rule,
           "eps": args.eps, "xp": tuple(args.xp_range) if args.xp_range else None, "pl_frac": args.pl_frac,
           "max_level": args.max_level, "roa_step": args.roa_step, "roa_reg": args.roa_reg,
           "solver_tol": args.solver_tol}
    for key, val in cli.items():
        if val is not None:
            cfg[key] = val
    for key, val in _DEFAULTS.items():
        if key in ("workers", "time_budget"):
            continue
        if cfg.get("roa_step") is not None and key in ("decay_steps", "rule"):
            continue        # CoverConfig.make chooses the ROA defaults
        if key not in cfg and val is not None:
            cfg[key] = val
    for key, val in (("out", args.out), ("workers", args.workers), ("time_budget", args.time_budget),
                     ("max_boxes", args.max_boxes), ("plot", args.plot)):
        if val is not None:
            run[key] = val
    run.setdefault("workers", _DEFAULTS["workers"])
    run.setdefault("time_budget", _DEFAULTS["time_budget"])
    if run["workers"] < 0:
        raise ValueError(f"`--workers` must be >= 0, got {run['workers']!r}")
    if "out" not in run:
        stem = Path(str(cfg["ranges"])).stem if not isinstance(cfg["ranges"], dict) else "ranges"
        roa = "" if cfg.get("roa_step") is None else f"_roa{1e3 * float(cfg['roa_step']):g}mm"
        run["out"] = (f"runs/cover/{stem}{'' if cfg.get('preset', 'physical') == 'physical' else '_' + cfg['preset']}"
                      f"{roa}.h5")
    if "plot" not in run:
        run["plot"] = str(Path(run["out"]).with_suffix(".png"))
    return cfg, run


def cmd_cover(args) -> int:
    from certify.cover import CoverConfig, run_cover

    cfg_kw, run = _settings(args)
    if "decay_steps" in cfg_kw:
        cfg_kw["decay_steps"] = int(cfg_kw["decay_steps"])
    if "max_level" in cfg_kw:
        cfg_kw["max_level"] = int(cfg_kw["max_level"])
    ranges = cfg_kw.pop("ranges")
    cfg = CoverConfig.make(resolve_ranges("nominal")[0] if ranges == "nominal" else ranges, **cfg_kw)
    budget = time_budget(run["time_budget"])
    mb = run.get("max_boxes")
    if mb is not None and (isinstance(mb, bool) or not isinstance(mb, int) or mb < 1):
        raise ValueError(f"`--max-boxes` must be an integer >= 1 (box solves), got {mb!r}")
    try:
        res = run_cover(cfg, run["out"], workers=int(run["workers"]), scheduler=args.scheduler, time_budget=budget,
                        max_boxes=mb, progress=not args.no_progress and not args.json, restart=args.restart,
                        plot=None if args.no_plot else run["plot"])
    except KeyboardInterrupt:
        return _interrupted(args, run["out"])
    from certify.cover import incomplete_note, load_cover
    cert = load_cover(res.path)
    c = cert.counts
    decays = [b.decay_rate for b in cert.boxes if b.status == "certified"]
    out = dict(res.to_dict(), status=cert.status, reason=cert.reason, preset=cfg.preset,
               config=cfg.to_dict(), plot=None if args.no_plot else run["plot"],
               decay_rate_min=min(decays) if decays else None, decay_rate_max=max(decays) if decays else None,
               incomplete=incomplete_note(res.stopped_by), scope=cert.scope())
    text = (f"certify cover ({cfg.preset}, {ranges}): {100 * cert.coverage:.4g} % of the volume certified "
            f"({c['certified']} certified / {c['refuted']} refuted / {c['undecided']} undecided / "
            f"{c['pending']} pending boxes; {c['lmi_solves']} LMI solves; {res.seconds:.1f} s, workers = {res.workers})"
            + (f"; min certified decay rate {min(decays):.4g} 1/s" if decays else "")
            + (f"\n{out['incomplete']}" if out["incomplete"] else "")
            + f"\nstatus {cert.status}{': ' + cert.reason if cert.reason else ''}; wrote {res.path}"
            + ("" if args.no_plot else f", {run['plot']}"))
    if cfg.roa_step is not None:
        from certify.roa import analyze
        an = analyze(cert)
        out["roa"] = {"step": cfg.roa_step, "certified": bool(an.proof and an.ok(cfg.roa_step)),
                      "max_step": an.max_step(1) if an.boxes else 0.0, "proof": bool(an.proof)}
        text += (f"\nregion of attraction: step {1e3 * cfg.roa_step:g} mm "
                 f"{'certified' if out['roa']['certified'] else 'NOT certified'} over the box "
                 f"(largest certified step {1e3 * out['roa']['max_step']:.4g} mm, exact; proof: {an.proof})")
    emit(args, out, text)
    return 0 if (cert.status == "certified" and cert.coverage == 1.0) else 1


def _interrupted(args, out) -> int:
    """Ctrl-C during a coverage run: the resume hint on stderr, ``{"status": "interrupted"}`` with --json; 130."""
    msg = (f"the boxes written to {out} so far are kept (the file is rewritten every few seconds); run the same "
           "command again to resume")
    print(f"interrupted: {msg}", file=sys.stderr)
    if getattr(args, "json", False):
        print(json.dumps({"status": "interrupted", "command": "cover", "message": msg, "out": str(out)}))
    return 130


def cmd_eval(args) -> int:
    from certify.kinds import load

    theta = _hp.parse_overrides(args.param)
    try:
        cert = load(args.file)
    except FileNotFoundError as exc:
        raise ValueError(f"`FILE`: {exc}") from None
    if cert.kind == "steps":
        raise ValueError(f"{args.file}: a steps certificate proves step responses (tubes into terminal sets), it has "
                         "no P(theta); use `certify steps FILE` (Python: cert.tube(theta, x_pd), cert.terminal(theta, x_pd))")
    th = cert.point(theta)                    # ValueError (exit 2): unknown name, outside the certificate's box
    scope = cert.scope()
    res = {"theta": th, "kind": cert.kind, "file_status": cert.status, "coverage": cert.coverage,
           "box": {"bounds": {k: list(v) for k, v in cert.box.items()}, "status": cert.status},
           "scope": scope, "state_names": list(cert.state_names), "state_units": cert.state_units}
    where = f"{cert.kind} certificate, status {cert.status}, box " + \
        ", ".join(f"{n} in [{lo:.6g}, {hi:.6g}] {_hp.UNITS.get(n, '-')}" for n, (lo, hi) in cert.box.items())
    rate = cert.decay_rate
    if cert.kind == "pdlf-cover":
        box = cert.box_of(th)
        sb = cert.sector_bounds(th)
        res["sector_bounds"] = sb
        res["box"] = None if box is None else {"id": list(box.id), "status": box.status,
                                               "bounds": {k: list(v) for k, v in box.bounds.items()},
                                               "decay_rate": box.decay_rate, "witness": box.witness}
        if box is not None:
            rate = box.decay_rate
            where += f"\nbox {box.id} ({box.status}): " + ", ".join(
                f"{n} in [{lo:.6g}, {hi:.6g}]" for n, (lo, hi) in box.bounds.items())
        where += (f"\nsector bounds g = [{sb['g2']:.6g}, {sb['g1']:.6g}] m^2/s, "
                  f"h = [{sb['h2']:.6g}, {sb['h1']:.6g}] Pa/m^3")
    else:
        res["sector_bounds"] = {k: cert.sector[k] for k in ("g1", "g2", "h1", "h2") if k in cert.sector}
    if not cert.contains(th):
        why = ("nothing is proven by this file" if cert.coverage == 0.0 else
               "theta is not in a certified box" + ("" if res["box"] is None else f" (box is {res['box']['status']})"))
        res["error"] = f"{why}: status {cert.status!r}{' (' + cert.reason + ')' if cert.reason else ''}"
        emit(args, res, f"theta = {th}\n{where}\n{res['error']}")
        return 1
    P = cert.P(th)
    res["P"] = P.tolist()
    res["min_eig_P"] = float(np.linalg.eigvalsh(P)[0])
    res["decay_rate"] = rate
    units = cert.state_units or ["?"] * len(cert.state_names)
    order = ", ".join(f"{n} [{u}]" for n, u in zip(cert.state_names, units))
    text = (f"theta = {th}\n{where}\nproven: {scope['claim']}\n"
            + (f"decay rate {rate:.4g} 1/s\n" if math.isfinite(rate) else "(decay rate not recorded)\n")
            + f"P(theta), V = e^T P e (error state order {order}):\n"
            + np.array2string(P, precision=6, max_line_width=160))
    emit(args, res, text)
    return 0
