"""``certify steps``: prove that step responses from rest converge, by reachable tubes into a terminal set.

``certify steps --ranges R --steps 0.02 0.03 0.04 --out F [--model reduced|full]`` certifies each step on the
box (the reduced model Eq. 11 or the full model Eq. 52, constant parameters; :mod:`certify.steps`), writing a
``steps`` certificate; ``certify steps F`` re-verifies
and reports a file, ``--plot DIR`` draws each step's tube against simulated trajectories.
``--json``: ``{"certified", "coverage", "status", "path", "steps": [{"x_pd", "certified", "coverage",
"boxes", "T", ...}]}``.

Exit codes: 0 every step certified on the whole box; 1 not (a ``partial`` file included); 2 bad input;
130 interrupted (finished steps are kept; rerun the same command to resume).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

from hsim_certify.cli.commands._common import add_json, add_seed, emit, ranges_help, resolve_ranges

__all__ = ["register"]


def _report(cert, path) -> tuple[dict, str, int]:
    rows = cert.step_summary()
    failures = cert.extra.get("failures", [])
    res = {"path": str(path), "status": cert.status, "certified": cert.status == "certified",
           "coverage": cert.coverage, "steps": rows, "failures": failures, "reason": cert.reason,
           "ranges": cert.box, "options": cert.recipe.get("options", {})}
    lines = [f"steps certificate {path}: status {cert.status}, coverage {cert.coverage:.6g} (smallest over the steps)"]
    if cert.reason:
        lines.append(f"  {cert.reason}")
    for r in rows:
        T = f", tubes enter the terminal set by T = {r['T'][1]:.4g} s" if r["T"] else ""
        lines.append(f"  x_pd = {r['x_pd']:g} m: {'CERTIFIED' if r['certified'] else 'not certified'}"
                     f" (coverage {r['coverage']:.6g}, {r['boxes']} certified box(es){T})")
    for f in failures[:10]:
        lines.append(f"  {f['status']} box {tuple(f['node'])} of x_pd = {f['x_pd']:g} m: {f['reason']}")
    if len(failures) > 10:
        lines.append(f"  ... and {len(failures) - 10} more (--json lists them all)")
    lines.append("what is proven: " + cert.scope()["claim"] if cert.coverage > 0 else "nothing is proven")
    return res, "\n".join(lines), 0 if cert.status == "certified" else 1


def _load(path, workers: int):
    """``certify.load(path)``, a steps file re-verified in ``workers`` processes (0: one)."""
    from certify.certificate import read_file
    from certify.kinds import KINDS
    from certify.steps.file import KIND, verifying_kind

    return read_file(path, {**KINDS, KIND: verifying_kind(max(1, workers))})


def _cmd(args) -> int:
    from certify.roa.design import relative_box
    from certify.steps import StepOptions, run_steps
    from certify.steps.solve import parse_cells

    if args.plot and args.n_traj < 1:
        raise ValueError(f"`--n-traj` must be an integer >= 1 (simulated trajectories), got {args.n_traj!r}")
    if args.file and args.ranges is not None:
        raise ValueError("give either a steps certificate FILE (report / --plot) or --ranges (compute), not both")
    if isinstance(args.workers, bool) or not isinstance(args.workers, int) or args.workers < 0:
        raise ValueError(f"`--workers` must be an integer >= 0 [processes], got {args.workers!r}")
    if args.file:
        if not Path(args.file).exists():
            raise ValueError(f"certificate file not found: {args.file}")
        cert = _load(args.file, args.workers)
        if cert.kind != "steps":
            raise ValueError(f"{args.file}: not a steps certificate (kind {cert.kind!r})")
        path = Path(args.file)
    else:
        spec = "nominal" if args.ranges is None else args.ranges
        box, base, label = resolve_ranges(spec)
        if args.rel_width is not None:
            if spec != "nominal":
                raise ValueError("`--rel-width` needs --ranges nominal (a box v (1 -+ R) around the nominal point)")
            if not (math.isfinite(args.rel_width) and 0.0 < args.rel_width < 1.0):
                raise ValueError(f"`--rel-width` must satisfy 0 < R < 1 [-], got {args.rel_width!r}")
            box = relative_box(args.rel_width, base)
            label = f"nominal_{args.rel_width:g}"
        try:
            opts = StepOptions(t_max=args.t_max, rate=args.rate, half_width=args.terminal_half_width,
                               pl_frac=tuple(args.terminal_pl_frac) if len(args.terminal_pl_frac) > 1
                               else args.terminal_pl_frac[0], metric=args.metric,
                               defect_split=args.defect_split, split_rule=args.split_rule, model=args.model,
                               cells=parse_cells(args.cells), engine=args.engine, max_gens=args.max_gens,
                               shaped=False if args.no_shaped else None, terminal=args.terminal)
        except ValueError as exc:     # name the command-line option, not the field
            msg = str(exc)
            for field, opt in (("t_max", "--t-max"), ("rate", "--rate"), ("half_width", "--terminal-half-width"),
                               ("pl_frac", "--terminal-pl-frac"), ("metric", "--metric"),
                               ("defect_split", "--defect-split"), ("cells", "--cells"), ("engine", "--engine"),
                               ("max_gens", "--max-gens"), ("shaped", "--no-shaped"), ("terminal", "--terminal")):
                msg = msg.replace(f"`{field}`", f"`{opt}`")
            raise ValueError(msg) from None
        path = Path(args.out or f"runs/steps/steps_{label}.h5")
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            cert = run_steps(box, args.steps, path, base=base, opts=opts, workers=args.workers,
                             scheduler=args.scheduler, progress=not args.no_progress, restart=args.restart,
                             max_boxes=args.max_boxes, min_width=args.min_width)
        except KeyboardInterrupt:
            print(f"interrupted: finished steps are in {path}; rerun the same command to resume", file=sys.stderr)
            if args.json:
                emit(args, {"status": "interrupted", "path": str(path)}, "")
            return 130
    res, text, code = _report(cert, path)
    if args.plot:
        from hsim_certify.steps_plot import plot_steps
        res["plots"], res["samples_outside"] = plot_steps(cert, args.plot, n_traj=args.n_traj, seed=args.seed)
        res["plot_seed"] = args.seed
        text += "\nplots: " + ", ".join(res["plots"])
        if res["samples_outside"]:
            text += (f"\nCONTRADICTION: {res['samples_outside']} simulated samples lie outside the certified tube "
                     "(a bug or a finding: please report it)")
            code = 1
    emit(args, res, text)
    return code


def register(sub) -> None:
    from certify.steps.solve import StepOptions

    d = StepOptions()
    p = sub.add_parser("steps", help="prove steps from rest converge (reachable tubes into a terminal set)",
                       description="Certify step responses from rest for every constant parameter of a box: a "
                                   "rigorous reachable tube of the model ending in an exactly verified "
                                   "terminal set (docs/steps.md). With FILE: re-verify and report a steps file.")
    p.add_argument("file", nargs="?", default=None, help="an existing steps certificate (report, --plot)")
    p.add_argument("--ranges", default=None, metavar="RANGES",
                   help=ranges_help("nominal", "with --rel-width 0.005 the +-0.5 %% box of the main job"))
    p.add_argument("--rel-width", type=float, default=None, metavar="R",
                   help="with --ranges nominal: the box v (1 -+ R) around every uncertain parameter [-]")
    p.add_argument("--steps", type=float, nargs="+", default=[0.02, 0.03, 0.04], metavar="X_PD",
                   help="steps x_pd [m] (default the Fig. 2 steps 0.02 0.03 0.04)")
    p.add_argument("--model", choices=("reduced", "full"), default="reduced",
                   help="reduced (Eq. 11, default) | full (Eq. 52: both chamber pressures; the two-block tube into "
                        "the full terminal set, docs/steps.md Sec. 6-7)")
    p.add_argument("--t-max", type=float, default=d.t_max, help=f"longest tube [s] (default {d.t_max:g})")
    p.add_argument("--rate", type=int, default=d.rate, help=f"tube segments per second [1/s] (default {d.rate})")
    p.add_argument("--terminal-half-width", type=float, default=d.half_width, metavar="X",
                   help=f"terminal region x_pd - X <= x_p <= x_pd + X [m] (default {d.half_width:g})")
    p.add_argument("--terminal-pl-frac", type=float, nargs="+", default=[d.pl_frac], metavar="F",
                   help=f"terminal region |P_L| <= F P_s [-] (default {d.pl_frac:g}; not the validity region's "
                        "--pl-frac of the LMI commands); several, strictly decreasing (e.g. 0.9 0.7 0.5 0.4): each "
                        "box takes the first with an exactly verified common P (a larger F lets the tube stop "
                        "earlier; reduced model)")
    p.add_argument("--metric", choices=("corners", "extremes"), default=d.metric,
                   help=f"contraction-metric design: the LMI at every box corner by cutting planes, or at the two "
                        f"extreme corners only (default {d.metric})")
    p.add_argument("--defect-split", type=int, default=d.defect_split, metavar="N",
                   help="bound the tube's defect on an N x ... x N grid of the parameter box, each sub-box around its "
                        f"own center (tighter; N^6 sub-boxes, 2: the tube ~4x slower; default {d.defect_split})")
    p.add_argument("--cells", default=None, metavar="NAME=N[,NAME=N]",
                   help="a piecewise family: cut every box into N cells along NAME (Ps, beta, m, d, ksp, k), each with "
                        "a center of its own, one metric and one radius (e.g. ksp=4,Ps=2; default one cell)")
    p.add_argument("--engine", choices=("contraction", "zonotope"), default=d.engine,
                   help=f"tube engine (default {d.engine}): contraction plus a parameter family, or zonotopes by "
                        "conservative linearization (both models; steps of 1/--rate s; docs/steps.md Sec. 8-9)")
    p.add_argument("--max-gens", type=int, default=d.max_gens, metavar="N",
                   help=f"zonotope engine: generators kept (default {d.max_gens})")
    p.add_argument("--no-shaped", action="store_true",
                   help="zonotope engine, reduced model: do not try a terminal P (or P(theta), --terminal pdlf) shaped "
                        "for the tube's error where the first terminal set is missed (default: try it; the full model "
                        "never does, docs/steps.md Sec. 8, 10)")
    p.add_argument("--terminal", choices=("common", "pdlf"), default=d.terminal,
                   help=f"terminal set (default {d.terminal}): a sublevel set of one common P over the box, or of a "
                        "parameter-dependent P(theta) (zonotope engine, reduced model; exists on all of Table 3, "
                        "docs/steps.md Sec. 10)")
    p.add_argument("--split-rule", choices=("defect", "widest"), default=d.split_rule,
                   help="side of a failed box to halve: the parameter with the largest float defect of the tube's "
                        f"family, or the widest relative side (default {d.split_rule})")
    p.add_argument("--out", default=None, help="certificate file (default runs/steps/steps_<ranges>.h5)")
    p.add_argument("--workers", type=int, default=0,
                   help="local Dask workers, one box each (default 0: in-process); also the processes that "
                        "re-verify the file's records when it is loaded (a FILE given, or resumed)")
    p.add_argument("--max-boxes", type=int, default=64, metavar="N",
                   help="count budget: at most N box solves per step (resumed ones included; the rest stay pending "
                        "and resume with a larger N); default 64")
    p.add_argument("--min-width", type=float, default=None,
                   help="do not split a side narrower than this fraction of the box's side [-] (default 1/8)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use an existing Dask scheduler")
    p.add_argument("--restart", action="store_true", help="ignore an existing --out file (default: resume it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--plot", default=None, metavar="DIR", help="tube vs simulated trajectories, one PNG per step")
    p.add_argument("--n-traj", type=int, default=8, help="with --plot: random parameter points (default 8)")
    add_seed(p, "the random parameter points of --plot")
    add_json(p)
    p.set_defaults(func=_cmd)
