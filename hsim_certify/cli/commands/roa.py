"""``certify roa`` and ``certify roa-design``: which reference steps are proven to converge.

``roa FILE`` reads a certificate (a common-P ``cqlf`` file or a ``pdlf-cover``
coverage file), computes in exact arithmetic the largest sublevel set of
``V = e^T P e`` inside the validity region and the largest step from rest whose
initial error lies in it (:mod:`certify.roa`, :mod:`certify.bounds`). With ``--x-pd S`` it answers
yes/no for that step. ``--json`` prints
``{"c_star": ..., "max_step": ..., "certified": true|false, ...}``.

``roa-design`` chooses P for the region (the ROA LMI of :func:`certify.roa.design_roa`)
and saves a normal ``cqlf`` certificate with ``extra["purpose"] = "roa"``.

Exit codes: 0 certified, 1 not certified, 2 bad input.
"""
from __future__ import annotations

import math
from pathlib import Path

from hsim_certify.cli.commands._common import (add_json, add_region, add_seed, emit, ranges_help, region_kwargs,
                                               resolve_ranges)

__all__ = ["register"]


def _g(x, d=6):
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{float(x):.{d}g}"


def _text(an, rep, path, x_pd) -> str:
    reg = an.region
    lines = [f"certificate {path}: kind {an.kind}, preset {an.preset}"
             + (f", {len(an.boxes)} certified box(es), coverage {an.coverage:.6g}" if an.kind != "cqlf" else "")]
    lines += [f"  {n}" for n in an.notes]
    lines.append(f"validity region: {reg.xp[0]:g} <= x_p <= {reg.xp[1]:g} m, |P_L| <= {reg.pl_frac:.6g} P_s")
    lines.append("parameter box: " + ", ".join(f"{k} [{a:g}, {b:g}]" for k, (a, b) in an.ranges.items()))
    b = rep["binding"] or {}
    if x_pd is not None:
        verdict = "CERTIFIED" if rep["certified"] else (
            "inside the sublevel set, but NOT A PROOF" if rep["step_inside_sublevel_set"] else "NOT certified")
        lines.append(f"step x_pd = {x_pd:g} m: {verdict}")
        lines.append(f"  V(e0) = {_g(rep['V0'])} (worst over the box, rounded up), "
                     f"c*(x_pd) = {_g(rep['c_star'])} (worst over the box, rounded down)")
        if b:
            lines.append(f"  binding face: {b['face']} at k = {b['theta'].get('k'):g} N/m, "
                         f"P_s = {b['theta'].get('Ps'):g} Pa ({b['box']})")
    label = ("largest certified step" if an.coverage >= 1.0 else
             f"largest step certified over the certified boxes only (volume fraction {an.coverage:.6g} of the box; "
             f"NOT for the whole box)")
    lines.append(f"{label}: {rep['max_step']:.6g} m (negative direction {rep['max_step_negative']:.6g} m;"
                 f" no centred quadratic sublevel set can exceed {rep['quadratic_bound']:.6g} m)")
    if x_pd is None:
        lines.append(f"  c* at that step = {_g(rep['c_star'])}, V(e0) = {_g(rep['V0'])}"
                     + (f"; binding face {b['face']}" if b else ""))
    if rep["proof"]:
        lines.append("what is proven: " + rep["scope"])
    else:
        lines.append("NOT A PROOF: " + "; ".join(rep["reasons"]))
    return "\n".join(lines)


def _roa(args) -> int:
    from certify.roa import analyze
    from hsim_certify.roa_plot import plot_roa

    if args.x_pd is not None and not math.isfinite(args.x_pd):
        raise ValueError(f"`--x-pd` must be a finite step [m], got {args.x_pd!r}")
    if not Path(args.file).exists():
        raise ValueError(f"certificate file not found: {args.file}")
    an = analyze(args.file)
    direction = -1 if args.negative else 1
    rep = an.report(args.x_pd, direction=direction)
    if args.plot:
        steps = [float(s) for s in args.steps.split(",")] if args.steps else []
        res = plot_roa(an, args.plot, x_pd=args.x_pd, n_traj=args.n_traj, seed=args.seed, extra_steps=steps)
        rep["plot"] = {"path": str(args.plot), "seed": args.seed,
                       "trajectories": [{k: v for k, v in t.items()} for t in res["trajectories"]]}
    text = _text(an, rep, args.file, args.x_pd)
    if args.plot:
        bad = [t for t in rep["plot"]["trajectories"] if t["certified"] and
               (t["max_rel_increase"] > 1e-6 or not t["inside_region"])]
        text += (f"\nplot: {args.plot} ({len(rep['plot']['trajectories'])} reduced-model trajectories, seed "
                 f"{args.seed}; certified ones with V increasing or leaving the region: {len(bad)})")
    emit(args, rep, text)
    return 0 if rep["certified"] else 1


def _ranges(spec, rel):
    from certify.roa import relative_box

    if rel and spec != "nominal":
        raise ValueError("`--rel-width` applies only to `--ranges nominal`")
    if rel:
        return relative_box(rel), None, f"nominal+-{rel:g}"
    return resolve_ranges(spec)


def _design(args) -> int:
    from certify.kinds import save
    from certify.roa import design_roa
    from certify.model.sector import Region

    box, base, label = _ranges(args.ranges, args.rel_width)
    region = Region(**region_kwargs(args))
    d = design_roa(box, region=region, preset=args.preset, base=base, x_pd=args.x_pd, max_solves=args.max_solves)
    out = Path(args.out) if args.out else Path("runs/roa") / f"roa_{args.preset}_{label}.h5"
    res = {"out": None, "certified": d.certified, "max_step": d.max_step, "target": d.target,
           "n_solves": len(d.solves), "seconds": d.seconds, "preset": args.preset, "ranges": label,
           "region": region.to_dict()}
    if d.certificate is None:
        text = (f"no P passed the exact verification ({len(d.solves)} solves); last solver status "
                f"{d.solves[-1]['solver_status'] if d.solves else 'n/a'}")
        emit(args, res, text)
        return 1
    d.certificate.extra["command"] = {"ranges": args.ranges, "rel_width": args.rel_width, "xp_range": args.xp_range,
                                      "pl_frac": args.pl_frac, "preset": args.preset, "x_pd": args.x_pd}
    save(d.certificate, out)
    rep = d.analysis.report(args.x_pd)
    res.update(out=str(out), c_star=rep["c_star"], proof=rep["proof"], reasons=rep["reasons"],
               decay_rate=d.certificate.decay_rate)
    tgt = "" if args.x_pd is None else (f"; design step {args.x_pd:g} m "
                                         f"{'certified' if d.analysis.ok(args.x_pd) else 'NOT certified'}")
    text = (f"saved {out}: exactly verified common P ({len(d.solves)} SDP solves, {d.seconds:.1f} s), "
            f"largest certified step {d.max_step:.6g} m{tgt}"
            + ("" if rep["proof"] else "\nNOT A PROOF: " + "; ".join(rep["reasons"])))
    emit(args, res, text)
    return 0 if (d.certified and rep["proof"]) else 1


def register(sub) -> None:
    p = sub.add_parser("roa", help="certified region of attraction: which steps are proven to converge")
    p.add_argument("file", help="certificate file (cqlf or pdlf-cover)")
    p.add_argument("--x-pd", type=float, default=None, metavar="S",
                   help="step x_pd to decide [m] (default: report the largest certified step)")
    p.add_argument("--negative", action="store_true", help="largest step in the negative direction")
    p.add_argument("--plot", default=None, metavar="PNG",
                   help="plot the sublevel sets on (x_p, P_L) with reduced-model trajectories (common P only)")
    p.add_argument("--steps", default=None, metavar="S1,S2",
                   help="with --plot: further steps x_pd to simulate [m], e.g. 0.02,0.03,0.04 (Fig. 2)")
    p.add_argument("--n-traj", type=int, default=6, help="with --plot: random parameter points (default 6)")
    add_seed(p, "the random parameter points of --plot")
    add_json(p)
    p.set_defaults(func=_roa)

    q = sub.add_parser("roa-design", help="choose a common P that certifies the largest step (ROA LMI)")
    q.add_argument("--ranges", default="nominal", metavar="RANGES",
                   help=ranges_help("nominal", "one common P proves the largest step at a single parameter point; "
                                               "for a whole box use certify cover --roa-step; docs/roa.md"))
    q.add_argument("--rel-width", type=float, default=None, metavar="R",
                   help="with --ranges nominal: box v (1 -+ R) around the nominal value v of every uncertain "
                        "parameter [-], e.g. 0.005")
    q.add_argument("--preset", default="physical", help="sector bounds: physical (default) | paper")
    add_region(q)
    q.add_argument("--x-pd", type=float, default=None, metavar="S",
                   help="design step x_pd [m] (default: maximize the certified step)")
    q.add_argument("--max-solves", type=int, default=24, help="SDP solve budget [solves] (default 24)")
    q.add_argument("--out", default=None, help="certificate file (default runs/roa/roa_<preset>_<ranges>.h5)")
    add_json(q)
    q.set_defaults(func=_design)
