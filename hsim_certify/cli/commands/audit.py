"""``certify audit``: audit the paper's printed numbers (:func:`certify.audit.run_audit`).

Writes ``audit.json`` (the list of findings) and ``audit.md`` into ``--out-dir``.
Exit code 0 if every check holds, 1 if some check does not (``holds: false``:
the paper is wrong there, or a property fails; the report says which), following
the convention of :mod:`hsim_certify.cli.certify`; 2 for bad input.
"""
from __future__ import annotations

import time
from pathlib import Path

from hsim_certify.cli.commands._common import add_json, emit

__all__ = ["register"]


def cmd_audit(args):
    from certify.audit import run_audit

    if args.backend not in ("cvxpy", "clarabel"):
        raise ValueError(f"`--backend` must be one of cvxpy, clarabel, got {args.backend!r}")
    t0 = time.perf_counter()
    findings = run_audit(args.out_dir, backend=args.backend)
    seconds = time.perf_counter() - t0
    out = Path(args.out_dir)
    failed = [f for f in findings if not f["holds"]]
    res = {"findings": findings, "n_findings": len(findings), "n_failed_checks": len(failed),
           "out": {"json": str(out / "audit.json"), "md": str(out / "audit.md")}, "seconds": seconds}
    lines = [f"{len(findings)} findings, {len(failed)} checks do not hold ({seconds:.1f} s); "
             f"wrote {out / 'audit.json'} and {out / 'audit.md'}"]
    for f in failed:
        lines.append(f"  NO  {f['item']}: {f['check']}")
    emit(args, res, "\n".join(lines))
    return 1 if failed else 0


def register(subparsers) -> None:
    p = subparsers.add_parser("audit", help="audit the paper's printed numbers, certificates and Table 4")
    p.add_argument("--out-dir", default="runs/audit", help="output directory (default runs/audit)")
    p.add_argument("--backend", default="cvxpy", help="LMI backend: cvxpy (reference) | clarabel")
    add_json(p)
    p.set_defaults(func=cmd_audit)
