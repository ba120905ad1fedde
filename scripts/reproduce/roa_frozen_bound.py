"""Upper bound on the step any ROA coverage certificate can prove over a box: its frozen corners.

At a frozen parameter point theta, a parameter-dependent ``P(phi(theta))`` of a coverage certificate must be a
common P of the 4-vertex T-S model of that point (docs/roa.md Sec. 3, "Upper bound"), with the sublevel set
inside the region and the step's initial error inside it. So the largest step certified at theta by the best such
P bounds what any certificate of this kind (common or parameter-dependent, the validity region fixed) proves
on a box that contains theta. This script evaluates it at **every** corner of the box (all six parameters), in
the region the coverage uses (the paper's, unless given):

* the exactly certified largest step of the P that :func:`certify.roa.design_roa` chooses for that point (a
  lower bound of the point's optimum, exact);
* for each ``--step``, the optimum ``gamma`` of the point's ROA SDP (``certify.pdlf.solve_pdlf`` on the thin
  box, no conditioning term, margin 1e-7): ``gamma > 1`` means that no centred quadratic V of this form certifies
  that step at that point (numerical, not a proof), hence none over the box;
* for each ``--step``, the whole box as one box: the solver ``gamma`` of its box LMI with the worst-case P_L
  offsets and with the per-corner ones (docs/roa.md Sec. 8).

Usage::

    .venv/bin/python -m scripts.reproduce.roa_frozen_bound [--ranges table3 table4] [--step table3:0.007
        --step table4:0.012] [--xp X] [--pl-frac F] [--out runs/roa] [--name frozen_bound]

-> ``frozen_bound.md`` / ``.json`` (~5 min for both tables on one core).
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import time
import warnings
from pathlib import Path

from certify import cover, pdlf
from certify.cover.config import _model_of
from certify.cover.target import roa_target
from certify.model import coords as _coords
from certify.roa import design_roa

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

#: SDP margin of the infeasibility probe (smaller than the coverage's default, so the probe is not the limit).
PROBE_EPS = 1e-7


def corner_rows(spec: str, steps, region=None) -> dict:
    """Every corner of ``spec``; ``region``: CoverConfig fields ``xp``, ``pl_frac`` (empty: the paper's)."""
    region = region or {}
    cfg = cover.CoverConfig.make(spec, **region)
    model = _model_of(cfg)
    cfgs = {s: cover.CoverConfig.make(spec, roa_step=s, **region) for s in steps}
    R = cfg.ranges
    names = sorted(R)
    rows = []
    for bits in itertools.product((0, 1), repeat=len(names)):
        theta = {n: R[n][b] for n, b in zip(names, bits)}
        box = {n: (v, v) for n, v in theta.items()}
        d = design_roa(box, region=cfg.region())
        phi = _coords.phi_box(box, model.base.Pr, model.coords)
        gam = {}
        for s, c in cfgs.items():
            tg = dataclasses.replace(roa_target(box, c, model), reg=0.0)
            r = pdlf.solve_pdlf(model, phi, p_coords=(), solver_opts=c.solver_opts(1), verify=False, roa=tg,
                                eps=PROBE_EPS)
            gam[str(s)] = {"gamma": r.gamma, "solver_status": r.solver_status}
        rows.append({"theta": theta, "max_step_m": d.max_step, "certified": bool(d.certified), "probe": gam})
    rows.sort(key=lambda r: r["max_step_m"])
    return {"ranges": spec, "region": cfg.region().to_dict(), "corners": rows,
            "roots": root_rows(spec, steps, region)}


def root_rows(spec: str, steps, region=None) -> list:
    """The whole box as one box (the coverage's root) at each step: the solver gamma of the box LMI with the
    worst-case P_L offsets and with each P corner's own (``RoaTarget`` slopes; docs/roa.md Sec. 3, 8), Clarabel
    at ``solver_tol = 1e-4`` as the ``half4`` bench variant."""
    out = []
    for s in steps:
        c = cover.CoverConfig.make(spec, roa_step=s, solver_tol=1e-4, **(region or {}))
        model = _model_of(c)
        phi = _coords.phi_box(c.ranges, model.base.Pr, model.coords)
        per = roa_target(c.ranges, c, model)
        row = {"step": s}
        for name, tg in (("worst_case", dataclasses.replace(per, ps_slopes=None, kappa_slopes=None)),
                         ("per_corner", per)):
            r = pdlf.solve_pdlf(model, phi, p_coords=c.p_coords, solver_opts=c.solver_opts(1), verify=False, roa=tg)
            row[name] = r.gamma
        out.append(row)
    return out


def _parse_steps(items, parser) -> dict:
    probes = {}
    for item in items:
        spec, sep, val = item.partition(":")
        try:
            s = float(val)
        except ValueError:
            s = float("nan")
        if not sep or not spec or not (s > 0.0 and s < 1.0):
            parser.error(f"--step must be RANGES:S with a step 0 < S < 1 [m], e.g. table3:0.007; got {item!r}")
        probes.setdefault(spec, []).append(s)
    return probes


def render(results: dict) -> str:
    md = ["# Frozen-corner upper bounds of ROA coverage certificates", "",
          "Every corner of the box, in the coverage's region (`python -m scripts.reproduce.roa_frozen_bound`). "
          "`max step`: exactly certified by the point's ROA-designed common P (`design_roa`); `gamma(S)`: optimum of "
          "the point's ROA SDP for the step S without conditioning term (> 1: no centred quadratic V certifies S "
          "there; numerical).", ""]
    for spec, res in results.items():
        rows = res["corners"]
        steps = list(rows[0]["probe"])
        md += [f"## {spec} (region {res['region']})", "",
               "| P_s [MPa] | beta [MPa] | m [kg] | d [N s/m] | k_sp [m/V] | k [kN/m] | max step [mm] | "
               + " | ".join(f"gamma({1e3 * float(s):g} mm)" for s in steps) + " |",
               "|---|---|---|---|---|---|---|" + "---|" * len(steps)]
        for r in rows[:8]:
            t = r["theta"]
            md.append(f"| {t['Ps'] / 1e6:g} | {t['beta'] / 1e6:g} | {t['m']:g} | {t['d']:g} | {t['ksp']:.3g} | "
                      f"{t['k'] / 1e3:g} | {1e3 * r['max_step_m']:.3f} | "
                      + " | ".join(f"{r['probe'][s]['gamma']:.4f}" for s in steps) + " |")
        md += ["", f"Worst of the {len(rows)} corners: **{1e3 * rows[0]['max_step_m']:.3f} mm** (the 8 worst listed); "
               f"best corner {1e3 * rows[-1]['max_step_m']:.3f} mm.", "",
               "The whole box as one box (solver gamma of the box LMI, `solver_tol = 1e-4`):", "",
               "| step [mm] | worst-case P_L offsets | per-corner P_L offsets |", "|---|---|---|"]
        md += [f"| {1e3 * r['step']:g} | {r['worst_case']:.4f} | {r['per_corner']:.4f} |" for r in res["roots"]] + [""]
    return "\n".join(md) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m scripts.reproduce.roa_frozen_bound", description=__doc__.split("\n")[0])
    ap.add_argument("--ranges", nargs="+", default=["table3", "table4"])
    ap.add_argument("--step", action="append", default=None, metavar="RANGES:S",
                    help="probe step [m] for one box, e.g. table3:0.007 (repeatable; default table3:0.007, table4:0.012)")
    ap.add_argument("--xp", type=float, default=None, metavar="X",
                    help="validity region |x_p| <= X [m] (default the paper's 0.05)")
    ap.add_argument("--pl-frac", type=float, default=None, metavar="F",
                    help="validity region |P_L| <= F P_s [-] (default the paper's 2/3)")
    ap.add_argument("--out", default="runs/roa")
    ap.add_argument("--name", default="frozen_bound", help="output file stem (default frozen_bound)")
    a = ap.parse_args(argv)
    probes = _parse_steps(a.step or ["table3:0.007", "table4:0.012"], ap)
    if a.xp is not None and not (math.isfinite(a.xp) and a.xp > 0.0):
        ap.error(f"--xp must be a half-stroke X > 0 [m] (the region |x_p| <= X), got {a.xp!r}")
    if a.pl_frac is not None and not 0.0 < a.pl_frac < 1.0:
        ap.error(f"--pl-frac must satisfy 0 < F < 1 [-] (the region |P_L| <= F P_s), got {a.pl_frac!r}")
    region = {}
    if a.xp is not None:
        region["xp"] = (-a.xp, a.xp)
    if a.pl_frac is not None:
        region["pl_frac"] = a.pl_frac
    t0 = time.perf_counter()
    results = {spec: corner_rows(spec, probes.get(spec, []), region) for spec in a.ranges}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{a.name}.json").write_text(json.dumps({"results": results, "seconds": time.perf_counter() - t0},
                                                      indent=1, default=float))
    md = render(results)
    (out / f"{a.name}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
