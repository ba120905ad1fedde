"""``certify lmi``, ``certify verify``, ``certify show``: build, check and inspect certificate files.

``lmi`` builds a vertex model (:func:`certify.model.tsmodel.qft_vertices`,
:func:`certify.model.cases.alleyne_vertices` or :func:`certify.model.cases.haptic_vertices`),
solves Eq. 32 with :func:`certify.lmi.certify_cqlf` and saves the certificate
whatever its status (an infeasible or unverified file records why). ``verify``
and ``show`` use the generic :func:`certify.load`, so they work for
every registered certificate kind.

Exit codes: 0 certified, 1 not certified, 2 bad input (a ``ValueError``, mapped
by :mod:`hsim_certify.cli.certify`).
"""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from hsim_certify.cli.commands._common import add_json, add_region, emit, ranges_help, region_kwargs, resolve_ranges

__all__ = ["register"]

CASES = ("qft", "alleyne", "haptic")
PRESETS = ("physical", "paper")
BACKENDS = ("cvxpy", "clarabel")
#: Default box of ``--case qft``: Table 4, where the paper found one common P (Table 3 has none).
QFT_RANGES = "table4"


def _num(x):
    """JSON-safe float: NaN/inf -> None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None




def _fmt(x, digits=6):
    return "nan" if x is None or not math.isfinite(float(x)) else f"{float(x):.{digits}g}"


# ---------------------------------------------------------------------------
# certify lmi

def _choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"`{name}` must be one of {', '.join(allowed)}, got {value!r}")
    return value


def _not_for(args, case, options):
    for opt, attr in options:
        if getattr(args, attr) is not None:
            raise ValueError(f"`{opt}` does not apply to --case {case}")


def _region(args):
    from certify.model.sector import Region

    try:
        return Region(**region_kwargs(args))
    except ValueError as exc:
        msg = str(exc)
        opt = "--xp-range" if msg.startswith("`xp`") else "--pl-frac"
        raise ValueError(f"`{opt}`: {msg}") from None


def _qft_model(args):
    from certify.model.tsmodel import qft_vertices

    _not_for(args, "qft", [("--uncertain-ps", "uncertain_ps")])
    region = _region(args)
    box, base, label = resolve_ranges(args.ranges or QFT_RANGES)
    try:
        model = qft_vertices(box, preset=args.preset, region=region, base=base)
    except ValueError as exc:
        msg = str(exc)
        if msg.startswith("`xp`"):
            msg = f"`--xp-range`: {msg}"
        elif msg.startswith("`pl_frac`"):
            msg = f"`--pl-frac`: {msg}"
        raise ValueError(msg) from None
    return model, label


def _alleyne_model(args):
    from certify.model.cases import CASE1, alleyne_vertices

    _not_for(args, "alleyne", [("--ranges", "ranges"), ("--xp-range", "xp_range"), ("--uncertain-ps", "uncertain_ps")])
    params = CASE1
    if args.pl_frac is not None:
        params = dataclasses.replace(CASE1, pl_frac=args.pl_frac)
    try:
        return alleyne_vertices(printed=args.preset == "paper", params=params), "case1"
    except ValueError as exc:
        raise ValueError(f"`--pl-frac`: {exc}") from None


def _haptic_model(args):
    from certify.model.cases import CASE2, haptic_vertices

    _not_for(args, "haptic", [("--ranges", "ranges"), ("--xp-range", "xp_range")])
    params = CASE2
    if args.pl_frac is not None:
        if not (math.isfinite(args.pl_frac) and 0.0 < args.pl_frac < 1.0):
            raise ValueError(f"`--pl-frac`: `pl_frac` must satisfy 0 < pl_frac < 1 [-], got {args.pl_frac!r}")
        params = dataclasses.replace(CASE2, pl_frac=args.pl_frac)
    ps = tuple(args.uncertain_ps) if args.uncertain_ps is not None else None
    try:
        model = haptic_vertices(printed=args.preset == "paper", Ps_range=ps, params=params)
    except ValueError as exc:
        raise ValueError(f"`--uncertain-ps`: {exc}") from None
    return model, "nominal-ps" if ps is None else "uncertain-ps"


def cmd_lmi(args):
    from certify.kinds import save
    from certify.lmi import certify_cqlf

    case = _choice("--case", args.case, CASES)
    _choice("--preset", args.preset, PRESETS)
    _choice("--backend", args.backend, BACKENDS)
    opts = {"backend": args.backend, "objective": args.objective, "warm_start": not args.no_warm_start}
    if args.decay_rate is not None:
        opts["decay_rate"] = args.decay_rate
    if args.eps is not None:
        opts["eps"] = args.eps
    t0 = time.perf_counter()
    model, label = {"qft": _qft_model, "alleyne": _alleyne_model, "haptic": _haptic_model}[case](args)
    try:
        cert = certify_cqlf(model, **opts)
    except ValueError as exc:
        msg = str(exc)
        for key, opt in (("`decay_rate`", "--decay-rate"), ("`eps`", "--eps")):
            if msg.startswith(key):
                msg = f"`{opt}`: {msg}"
        raise ValueError(msg) from None
    seconds = time.perf_counter() - t0
    out = Path(args.out) if args.out else Path("runs/cert") / f"{case}_{args.preset}_{label}.h5"
    cert.extra["command"] = {"case": case, "preset": args.preset, "ranges": args.ranges, "xp_range": args.xp_range,
                             "pl_frac": args.pl_frac, "uncertain_ps": args.uncertain_ps,
                             "decay_rate": args.decay_rate, "eps": args.eps, "backend": args.backend}
    save(cert, out)
    ex = cert.extra
    res = {
        "status": cert.status, "certified": cert.certified, "reason": cert.reason,
        "decay_rate": _num(cert.decay_rate), "alpha_bound": _num(ex.get("alpha_bound")),
        "min_eig_P": _num(cert.min_eig_P), "max_vertex_eig": _num(cert.max_vertex_eig),
        "eps": _num(cert.eps), "n_solves": ex.get("n_solves"), "n_vertices": int(cert.vertices.shape[0]),
        "n_states": int(cert.vertices.shape[1]), "case": case, "model": cert.model, "preset": cert.preset,
        "ranges": cert.ranges, "backend": ex.get("backend"), "seconds": seconds,
        "solve_seconds": float(sum(ex.get("solve_seconds", []))), "out": str(out),
    }
    lines = [f"{case} ({cert.model}, preset {cert.preset}, {res['n_vertices']} vertices of size {res['n_states']}): "
             f"{cert.status}"]
    if cert.certified:
        lines.append(f"  decay rate {_fmt(cert.decay_rate)} 1/s (spectral-abscissa bound "
                     f"{_fmt(ex.get('alpha_bound'))} 1/s), min eig P {_fmt(cert.min_eig_P)}, "
                     f"max eig(A^T P + P A) {_fmt(cert.max_vertex_eig)}")
    else:
        lines.append(f"  reason: {cert.reason}")
    lines.append(f"  {res['n_solves']} solve(s), {seconds:.2f} s; wrote {out}")
    emit(args, res, "\n".join(lines))
    return 0 if cert.certified else 1


# ---------------------------------------------------------------------------
# certify verify / show

def _load(path):
    """:func:`certify.load` (which rebuilds the model and re-verifies exactly), every kind."""
    from certify.kinds import load

    try:
        return load(path)
    except FileNotFoundError as exc:
        raise ValueError(f"`FILE`: {exc}") from None
    except OSError as exc:          # h5py: not an HDF5 file, unreadable
        raise ValueError(f"`FILE` {str(path)!r} is not a readable certificate file: {exc}") from None


def cmd_verify(args):
    cert = _load(args.file)
    res = {"file": str(args.file), "kind": cert.kind, "status": cert.status,
           "certified": cert.status == "certified", "reason": cert.reason,
           "min_eig_P": _num(cert.min_eig_P), "max_vertex_eig": _num(cert.max_vertex_eig),
           "decay_rate": _num(cert.decay_rate), "model": cert.model, "preset": cert.preset,
           "scope": cert.scope()}
    if cert.kind == "pdlf-cover":
        res["coverage"] = float(cert.coverage)
    if cert.verification is not None:
        res["verification"] = cert.verification.to_dict()
    text = [f"{args.file}: {cert.status} (kind {res['kind']}, model {res['model']}, preset {res['preset']})"]
    if cert.status == "certified":
        text.append(f"  exact re-verification passed; decay rate {_fmt(res['decay_rate'])} 1/s, "
                    f"min eig P {_fmt(res['min_eig_P'])}, max eig(A^T P + P A) {_fmt(res['max_vertex_eig'])}")
        text.append(f"  proven: {res['scope']['claim']}")
    elif cert.status == "partial":
        text.append(f"  NOT certified as a whole: {cert.reason}")
        text.append(f"  proven (certified boxes only): {res['scope']['claim']}")
    else:
        text.append(f"  not certified: {res['reason'] or '(no reason recorded)'}")
        text.append(f"  min eig P {_fmt(res['min_eig_P'])}, max eig(A^T P + P A) {_fmt(res['max_vertex_eig'])}")
    emit(args, res, "\n".join(text))
    return 0 if res["certified"] else 1


def _fields(cert):
    """(name, value) of every attribute of the loaded certificate, generic over kinds."""
    if dataclasses.is_dataclass(cert):
        return [(f.name, getattr(cert, f.name)) for f in dataclasses.fields(cert)]
    return sorted(vars(cert).items())


def _matrix_text(M) -> str:
    with np.printoptions(precision=6, linewidth=160, suppress=False):
        return np.array2string(np.asarray(M))


def cmd_show(args):
    cert = _load(args.file)
    attrs, datasets, matrices = {}, {}, {}
    for name, val in _fields(cert):
        if name == "verification":
            continue
        if isinstance(val, np.ndarray):
            datasets[name] = {"shape": list(val.shape), "dtype": str(val.dtype)}
            if val.ndim == 2 and max(val.shape) <= 16:
                matrices[name] = val
        elif isinstance(val, float):
            attrs[name] = _num(val)
        else:
            attrs[name] = val
    ver = getattr(cert, "verification", None)
    res = {"file": str(args.file), "attrs": attrs, "datasets": datasets,
           "matrices": {k: [[_num(x) for x in row] for row in v.tolist()] for k, v in matrices.items()},
           "verification": ver.to_dict() if ver is not None and hasattr(ver, "to_dict") else None}
    if "P" in matrices:
        res["P"] = res["matrices"]["P"]
    lines = [f"{args.file}"]
    for k, v in attrs.items():
        if isinstance(v, (dict, list)) and len(str(v)) > 200:
            v = str(v)[:200] + " ..."
        lines.append(f"  {k}: {v}")
    for k, d in datasets.items():
        lines.append(f"  dataset {k}: shape {tuple(d['shape'])}, {d['dtype']}")
    for k, M in matrices.items():
        lines.append(f"{k} =")
        lines.append(_matrix_text(M))
    emit(args, res, "\n".join(lines))
    return 0


# ---------------------------------------------------------------------------

def register(subparsers) -> None:
    p = subparsers.add_parser("lmi", help="build a vertex model, solve Eq. 32 and save the certificate")
    p.add_argument("--case", default="qft", help="qft | alleyne | haptic (default qft)")
    p.add_argument("--preset", default="physical",
                   help="physical (recomputed sector bounds / derived matrices) | paper (printed values); "
                        "default physical")
    p.add_argument("--ranges", default=None, metavar="RANGES",       # None: not given (other cases: an error)
                   help="qft only: " + ranges_help(QFT_RANGES, "the box the paper certified with one common P; "
                                                               "Table 3 has none, which is what certify cover is for"))
    p.add_argument("--out", default=None, help="certificate file (HDF5); default runs/cert/<case>_<preset>_<ranges>.h5")
    p.add_argument("--decay-rate", type=float, default=None, metavar="R",
                   help="check one decay rate R [1/s] instead of maximizing it by bisection (default: maximize)")
    p.add_argument("--eps", type=float, default=None, metavar="E",
                   help="LMI strictness margin [-] in power-of-two scaled coordinates (default 1e-6)")
    add_region(p, applies="qft only")
    p.add_argument("--uncertain-ps", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="haptic only: uncertain supply pressure range [Pa], e.g. 13.8e6 22.6e6")
    p.add_argument("--backend", default="cvxpy", help="cvxpy (reference) | clarabel (direct)")
    p.add_argument("--objective", choices=("auto", "feasibility", "condition"), default="auto",
                   help="auto (default): the feasibility LMI first, the conditioned one (min t, Pt <= t I) only "
                        "when no exactly verified P comes out; condition: the conditioned one only (before "
                        "issue 14); docs/lmi.md")
    p.add_argument("--no-warm-start", action="store_true",
                   help="do not lift the bisection's lower end to the decay rate each verified P proves "
                        "(the behaviour before issue 14)")
    add_json(p)
    p.set_defaults(func=cmd_lmi)

    p = subparsers.add_parser("verify", help="load a certificate file, re-verify it exactly, report")
    p.add_argument("file", help="certificate file (HDF5)")
    add_json(p)
    p.set_defaults(func=cmd_verify)

    p = subparsers.add_parser("show", help="print a certificate file's attributes and matrices")
    p.add_argument("file", help="certificate file (HDF5)")
    add_json(p)
    p.set_defaults(func=cmd_show)
