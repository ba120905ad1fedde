"""Benchmark of ``certify cover`` (certify.cover): time to the final coverage with 1 and 2 Dask workers.

Configurations (Table 3 box unless noted):

* ``default``   - the command-line defaults: physical sectors, P affine in (beta, 1/m, k),
  decay rate 0 required, 4 decay-rate bisection solves per certified box;
* ``decay3``    - every box must have a certified decay rate of 3 1/s (the tree must split);
* ``paper``     - the paper's printed sector values (Eq. 61), P affine in (1/m, k).

For every configuration and worker count the script runs :func:`certify.cover.run_cover`
with its own ``LocalCluster`` (``--restart``: nothing is resumed) and records the wall
time to the final file (cluster start-up included, measured separately too), the
coverage, the boxes per status and the number of LMI solves. Results go to
``runs/bench/<stem>.md`` / ``.json``: ``cover`` for the configurations, ``cover_roa`` for the ROA
runs alone, ``cover_relax_roa`` etc. for what else ran (``--name STEM`` to choose), so one section's
run does not overwrite another's.

With ``--relaxations`` it adds one LMI solve per (box, relaxation) on sub-boxes of
Table 3 (common P, plain multi-convexity, slack, P coordinates); with ``--rules 3,4`` the
full coverage with those required decay rates for both split rules.

With ``--roa table4:0.012,table3:0.007`` the ROA-targeted coverage (``CoverConfig(roa_step=S)``,
docs/roa.md Sec. 8) of each box and step (``RANGES:STEP:X:F``: in the validity region ``|x_p| <= X`` [m],
``|P_L| <= F P_s`` instead of the paper's) under the time budget ``--roa-budget`` for each variant
of ``--roa-variants`` (``peer``: rule ``roa``, Clarabel defaults, level-by-level scheduling - the
code before the change; ``eager``: the same with eager scheduling; ``tol``: + ``solver_tol = 1e-5``;
``resolve``: + rule ``resolve``; ``resolve4``: rule ``resolve`` with ``solver_tol = 1e-4``; ``half``, ``half4``: rule ``resolve-half`` with
``solver_tol`` 1e-5, 1e-4). ``--roa-parallel`` runs the variants of one box at the same time
(the same load for all: compare them within one such group). Each row: coverage, LMI solves,
boxes per status, the summed per-box seconds (SDP solve, exact checks, split scoring) and the
load average.

Usage::

    .venv/bin/python -m scripts.bench.cover [--configs default,decay3,paper] [--workers 1,2] [--out runs/bench] [--name STEM]
        [--relaxations] [--rules 3,4] [--rule-workers 2]
        [--roa table4:0.012,table3:0.007] [--roa-variants peer,tol,resolve] [--roa-budget 600] [--roa-parallel]

(``--configs ""`` skips the default configurations, e.g. for the ROA runs alone.)
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from hsim.model.params import UNCERTAIN
from scripts.bench.common import RUNS_BENCH, jsonable, machine_info, md_table

CONFIGS = {
    "default": dict(decay_steps=4),
    "decay3": dict(decay_rate=3.0, decay_steps=0),
    "paper": dict(preset="paper", decay_steps=4),
}


def _cluster_startup(n):
    from distributed import Client, LocalCluster
    t = time.perf_counter()
    cl = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None)
    c = Client(cl)
    c.wait_for_workers(n)
    up = time.perf_counter() - t
    t = time.perf_counter()
    c.close()
    cl.close()
    return up, time.perf_counter() - t


def run(configs, workers, out_dir):
    from certify import cover

    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_cover_"))
    for name in configs:
        kw = dict(CONFIGS[name])
        cfg = cover.CoverConfig.make("table3", **kw)
        for w in workers:
            up, down = _cluster_startup(w)
            out = tmp / f"{name}_{w}.h5"
            load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
            t = time.perf_counter()
            cover.run_cover(cfg, out, workers=w, progress=False, restart=True, time_budget=None)
            wall = time.perf_counter() - t
            cert = cover.load_cover(out)
            decays = [b.decay_rate for b in cert.boxes if b.status == "certified"]
            solve_s = sum(nd.info.get("solve_seconds", 0.0) for nd in cert.nodes
                          if nd.info.get("solve_seconds") == nd.info.get("solve_seconds"))
            rows.append({"config": name, "settings": cfg.to_dict(), "workers": w, "wall_seconds": wall,
                         "cluster_startup_seconds": up, "cluster_shutdown_seconds": down,
                         "coverage": cert.coverage, "status": cert.status, "counts": cert.counts,
                         "lmi_solves": cert.counts["lmi_solves"], "sum_task_solve_seconds": solve_s,
                         "decay_rate_min": min(decays) if decays else None,
                         "decay_rate_max": max(decays) if decays else None,
                         "loadavg_at_start": load0})
            print(json.dumps({k: v for k, v in rows[-1].items() if k != "settings"}), flush=True)
    return rows


# ---------------------------------------------------------------------------
# relaxations on single boxes (one LMI solve each) and split rules
# ---------------------------------------------------------------------------
RELAX_BOXES = {
    "beta (T3), others nominal": ("beta",),
    "m (T3), others nominal": ("m",),
    "beta, m (T3), others nominal": ("beta", "m"),
    "Ps, d, k_sp, k (T3), beta, m nominal": ("Ps", "d", "ksp", "k"),
    "Table 3": ("Ps", "beta", "m", "d", "ksp", "k"),
}
RELAX_METHODS = {
    "common P": dict(p_coords=(), slack="free"),
    "P(beta, 1/m), plain multi-convexity": dict(p_coords=("beta", "minv"), slack="plain"),
    "P(beta, 1/m, k), plain multi-convexity": dict(p_coords=("beta", "minv", "k"), slack="plain"),
    "P(beta, 1/m), slack": dict(p_coords=("beta", "minv"), slack="free"),
    "P(beta, 1/m, k), slack": dict(p_coords=("beta", "minv", "k"), slack="free"),
    "P(all 6), slack": dict(p_coords=("sqrtPs", "beta", "k", "d", "minv", "ksp"), slack="free"),
}


def relaxations():
    """One PDLF solve per (box, method): status, solver status, cones, seconds."""
    from certify import pdlf
    from certify.model import coords
    from hsim.model import params as hp

    model = pdlf.qft_poly_model()
    nom = hp.nominal()
    t3 = hp.ranges("table3")
    rows = []
    for bname, free in RELAX_BOXES.items():
        tb = {n: (t3[n] if n in free else (getattr(nom, n), getattr(nom, n))) for n in hp.UNCERTAIN}
        box = coords.phi_box(tb, model.base.Pr, model.coords)
        for mname, kw in RELAX_METHODS.items():
            t = time.perf_counter()
            r = pdlf.solve_pdlf(model, box, **kw)
            rows.append({"box": bname, "method": mname, "status": r.status, "solver_status": r.solver_status,
                         "cones": r.scaling["n_cones"], "variables": r.scaling["n_vars"],
                         "seconds": time.perf_counter() - t, "solver_seconds": r.solver_seconds,
                         "verify_seconds": r.verify_seconds, "decay_rate": r.decay_rate})
            print(json.dumps(rows[-1]), flush=True)
    return rows


def split_rules(decays, workers):
    """Full coverage of Table 3 with a required decay rate, for each split rule."""
    from certify import cover

    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_rules_"))
    for a in decays:
        for rule in ("lyapunov", "widest"):
            cfg = cover.CoverConfig.make("table3", decay_rate=float(a), rule=rule, decay_steps=0)
            out = tmp / f"rule_{a}_{rule}.h5"
            t = time.perf_counter()
            cover.run_cover(cfg, out, workers=workers, progress=False, restart=True, time_budget=None)
            cert = cover.load_cover(out)
            splits = {}
            for nd in cert.nodes:
                if nd.status == "split":
                    name = UNCERTAIN[int(nd.info["split_dim"])]
                    splits[name] = splits.get(name, 0) + 1
            rows.append({"decay_rate": a, "rule": rule, "coverage": cert.coverage, "counts": cert.counts,
                         "lmi_solves": cert.counts["lmi_solves"], "wall_seconds": time.perf_counter() - t,
                         "workers": workers, "splits": splits})
            print(json.dumps(rows[-1]), flush=True)
    return rows


ROA_VARIANTS = {
    "peer": ({}, False),
    "eager": ({}, True),
    "tol": ({"solver_tol": 1e-5}, True),
    "resolve": ({"solver_tol": 1e-5, "rule": "resolve"}, True),
    "resolve4": ({"solver_tol": 1e-4, "rule": "resolve"}, True),
    "half": ({"solver_tol": 1e-5, "rule": "resolve-half"}, True),
    "half4": ({"solver_tol": 1e-4, "rule": "resolve-half"}, True),
}


def _roa_one(ranges, step, variant, budget, workers, out, region=None):
    """One ROA-targeted coverage run; the row of the table. ``region``: (X, F) of ``|x_p| <= X`` [m],
    ``|P_L| <= F P_s`` (None: the paper's)."""
    from certify import cover

    kw, eager = ROA_VARIANTS[variant]
    if region is not None:
        kw = {**kw, "xp": (-region[0], region[0]), "pl_frac": region[1]}
    cfg = cover.CoverConfig.make(ranges, roa_step=step, **kw)
    load0 = os.getloadavg()[0]
    t = time.perf_counter()
    res = cover.run_cover(cfg, out, workers=workers, progress=False, restart=True, time_budget=budget, eager=eager)
    wall = time.perf_counter() - t
    cert = cover.load_cover(out)
    done = [nd for nd in cert.nodes if nd.status in ("certified", "split", "undecided")]
    tot = {k: sum(float(nd.info.get(k, 0.0)) for nd in done)
           for k in ("solve_seconds", "verify_seconds", "wall_seconds")}
    return {"ranges": ranges, "step": step, "variant": variant, "region": cfg.region().to_dict(), "workers": workers,
            "budget_seconds": budget,
            "wall_seconds": wall, "coverage": cert.coverage, "complete": res.complete, "counts": cert.counts,
            "lmi_solves": cert.counts["lmi_solves"], "sum_solve_seconds": tot["solve_seconds"],
            "sum_verify_seconds": tot["verify_seconds"],
            "sum_other_seconds": tot["wall_seconds"] - tot["solve_seconds"] - tot["verify_seconds"],
            "loadavg_start": load0, "loadavg_end": os.getloadavg()[0]}


def roa_runs(specs, variants, budget, workers, parallel):
    """ROA coverage per (box, step) and variant; ``parallel``: the variants of a box side by side."""
    from concurrent.futures import ProcessPoolExecutor

    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_roa_"))
    for spec in specs:
        ranges, step, *reg = spec.split(":")
        try:
            vals = [float(v) for v in reg]
        except ValueError:
            vals = []
        if len(reg) not in (0, 2) or len(vals) != len(reg) or (vals and not (vals[0] > 0.0 and 0.0 < vals[1] < 1.0)):
            raise SystemExit(f"--roa takes RANGES:STEP or RANGES:STEP:X:F with X > 0 [m] (|x_p| <= X) and 0 < F < 1 "
                             f"[-] (|P_L| <= F P_s), got {spec!r}")
        region = tuple(vals) if reg else None
        jobs = [(ranges, float(step), v, budget, workers, tmp / f"{ranges}_{step}_{v}_{'_'.join(reg)}.h5", region)
                for v in variants]
        if parallel:
            with ProcessPoolExecutor(len(jobs)) as ex:
                got = list(ex.map(_roa_one, *zip(*jobs)))
        else:
            got = [_roa_one(*j) for j in jobs]
        for r in got:
            print(json.dumps(r), flush=True)
        rows += got
    return rows


def stem(rows, relax=None, rules=None, roa=None) -> str:
    """The output files' name for what ran: ``cover`` plus ``_relax``, ``_rules``, ``_roa`` for the sections
    run (``cover_roa`` for the ROA runs alone), so a run of one section does not overwrite another's tables."""
    parts = [name for name, ran in (("relax", relax), ("rules", rules), ("roa", roa)) if ran]
    return "_".join(["cover", *parts]) if parts or not rows else "cover"


def write(rows, machine, out_dir, relax=None, rules=None, roa=None, name=None) -> Path:
    """Write ``<name>.md`` and ``<name>.json`` (default :func:`stem`) under ``out_dir``; returns the .md path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    name = name or stem(rows, relax, rules, roa)
    data = {"machine": machine, "rows": rows, "loadavg_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
    (out_dir / f"{name}.json").write_text(json.dumps(jsonable(data), indent=2))
    head = ["config", "workers", "wall [s]", "cluster start [s]", "coverage [%]", "certified / refuted / undecided",
            "LMI solves", "sum of solve times [s]", "min certified decay rate [1/s]"]
    body = [[r["config"], r["workers"], r["wall_seconds"], r["cluster_startup_seconds"], 100 * r["coverage"],
             f"{r['counts']['certified']} / {r['counts']['refuted']} / "
             f"{r['counts']['undecided'] + r['counts']['pending']}",
             r["lmi_solves"], r["sum_task_solve_seconds"], r["decay_rate_min"]] for r in rows]
    la = machine.get("loadavg_start")
    md = ["# `certify cover` benchmark (scripts/bench/cover.py)", "",
          f"{machine.get('cpu_model') or platform.processor()}, {machine.get('os_cpu_count')} CPUs, "
          f"Python {machine.get('python')}; load average at start {la[0] if la else '-'} "
          f"(other jobs share this machine: wall times are indicative).", ""]
    if rows:
        md += ["Table 3 box (Ps, beta, m, d, k_sp, k); every run starts its own `LocalCluster` "
               "(start-up included in the wall time) and nothing is resumed.", "",
               md_table(head, body), "",
               "* `default`: physical sector bounds, P affine in (beta, 1/m, k), decay rate 0 required, "
               "4 decay-rate bisection solves per certified box (the `certify cover` defaults).",
               "* `decay3`: every box must carry a certified decay rate of 3 1/s.",
               "* `paper`: the printed sector values of Eq. 61, P affine in (1/m, k)."]
    if relax:
        methods = list(dict.fromkeys(r["method"] for r in relax))
        boxes = list(dict.fromkeys(r["box"] for r in relax))
        cell = {(r["box"], r["method"]): r for r in relax}

        def c(r):
            if r is None:
                return "-"
            s = "**certified**" if r["status"] == "certified" else f"{r['status']} ({r['solver_status']})"
            return f"{s}, {r['cones']} cones, {r['seconds']:.1f} s"
        md += ["", "## Relaxations: one LMI solve per box (alpha = 0 required)", "",
               "| box | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
        md += ["| " + b + " | " + " | ".join(c(cell.get((b, m))) for m in methods) + " |" for b in boxes]
        data["relaxations"] = relax
    if rules:
        md += ["", "## Split rules: full Table 3 coverage with a required decay rate, P(beta, 1/m, k)", "",
               md_table(["required decay rate [1/s]", "rule", "coverage [%]", "certified boxes", "LMI solves",
                         "wall [s]", "workers", "splits per dimension"],
                        [[r["decay_rate"], r["rule"], 100 * r["coverage"], r["counts"]["certified"], r["lmi_solves"],
                          r["wall_seconds"], r["workers"], ", ".join(f"{k}: {v}" for k, v in r["splits"].items())]
                         for r in rules])]
        data["split_rules"] = rules
    if roa:
        md += ["", "## ROA-targeted coverage under a time budget (docs/roa.md Sec. 8)", "",
               md_table(["box", "step [mm]", "region", "variant", "workers", "budget [s]", "wall [s]", "coverage [%]",
                         "LMI solves",
                         "certified / pending", "sum solve [s]", "sum exact checks [s]", "sum other (split) [s]",
                         "load start / end"],
                        [[r["ranges"], 1e3 * r["step"],
                          f"|x_p| <= {r['region']['xp'][1]:g} m, |P_L| <= {r['region']['pl_frac']:.3g} P_s",
                          r["variant"], r["workers"], r["budget_seconds"], r["wall_seconds"],
                          100 * r["coverage"], r["lmi_solves"],
                          f"{r['counts']['certified']} / {r['counts']['pending']}",
                          r["sum_solve_seconds"], r["sum_verify_seconds"], r["sum_other_seconds"],
                          f"{r['loadavg_start']:.1f} / {r['loadavg_end']:.1f}"] for r in roa])]
        data["roa"] = roa
    if relax or rules or roa:
        (out_dir / f"{name}.json").write_text(json.dumps(jsonable(data), indent=2))
    (out_dir / f"{name}.md").write_text("\n".join(md) + "\n")
    return out_dir / f"{name}.md"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m scripts.bench.cover", description=__doc__.split("\n")[0])
    ap.add_argument("--configs", default="default,decay3,paper")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--out", default=str(RUNS_BENCH))
    ap.add_argument("--name", default=None, help="output file stem (default: cover, cover_roa, ... by what runs)")
    ap.add_argument("--relaxations", action="store_true", help="also one solve per (box, relaxation)")
    ap.add_argument("--rules", default="", help="comma-separated required decay rates for the split-rule comparison")
    ap.add_argument("--rule-workers", type=int, default=2)
    ap.add_argument("--roa", default="",
                    help="comma-separated RANGES:STEP or RANGES:STEP:X:F of ROA-targeted coverages (X, F: the region "
                         "|x_p| <= X [m], |P_L| <= F P_s), e.g. table4:0.012 or table4:0.012:0.03:0.5")
    ap.add_argument("--roa-variants", default="peer,tol,resolve", help=f"among {sorted(ROA_VARIANTS)}")
    ap.add_argument("--roa-budget", type=float, default=600.0, help="time budget per ROA run [s]")
    ap.add_argument("--roa-workers", type=int, default=2)
    ap.add_argument("--roa-parallel", action="store_true", help="run the variants of one box at the same time")
    args = ap.parse_args(argv)
    configs = [c.strip() for c in args.configs.split(",") if c.strip()]
    bad = [c for c in configs if c not in CONFIGS]
    if bad:
        raise SystemExit(f"unknown config(s) {bad}; choose from {sorted(CONFIGS)}")
    workers = [int(w) for w in args.workers.split(",")]
    machine = machine_info()
    rows = run(configs, workers, Path(args.out)) if configs else []
    relax = relaxations() if args.relaxations else None
    rules = split_rules([float(a) for a in args.rules.split(",") if a.strip()], args.rule_workers) \
        if args.rules else None
    roa = None
    if args.roa:
        variants = [v.strip() for v in args.roa_variants.split(",") if v.strip()]
        bad = [v for v in variants if v not in ROA_VARIANTS]
        if bad:
            raise SystemExit(f"unknown ROA variant(s) {bad}; choose from {sorted(ROA_VARIANTS)}")
        roa = roa_runs([x.strip() for x in args.roa.split(",") if x.strip()], variants, args.roa_budget,
                       args.roa_workers, args.roa_parallel)
    md = write(rows, machine, Path(args.out), relax, rules, roa, name=args.name)
    print(f"wrote {md} and {md.with_suffix('.json').name}")


if __name__ == "__main__":
    main()
