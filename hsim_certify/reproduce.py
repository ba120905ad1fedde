"""The main job: the paper end to end on its defaults (``hsim reproduce``).

1. the audit of the paper's printed numbers (``certify audit``),
2. common-P certificates (Eq. 32) for the Table 4 box with the ``physical`` and the
   ``paper`` sector presets, and for a +-0.5 % box around the nominal point,
3. the Table 3 coverage by parameter-dependent certificates (``certify cover``),
4. a Monte Carlo ensemble over Table 3 x the three steps of Fig. 2 with the
   Lyapunov cross-check against the applicable certificates (``hsim mc``), and a
   smaller one over Table 4 checked against the paper-preset certificate,
5. the region of attraction: the largest step each certificate proves (``certify roa``),
6. the figures and ``<out>/report.md`` with a verdict table.

Every number in the report comes from this run; the seed and versions are recorded.
"""
from __future__ import annotations

import json
import os
import platform
import shutil
import time
from pathlib import Path

import numpy as np

from hsim.io import code_version

__all__ = ["reproduce"]


def _md_table(rows, header):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(str(c).replace("|", "\\|").replace("\n", " ") for c in r) + " |")
    return "\n".join(out)


def _fmt(v, spec=".4g"):
    if v is None:
        return "-"
    try:
        if isinstance(v, float) and not np.isfinite(v):
            return "nan"
        return format(v, spec)
    except (TypeError, ValueError):
        return str(v)


#: Count budget of every coverage stage of the main job [box solves]. The stages need 1 (Table 3),
#: 2 (Table 4 at 10.5 mm) and 6 (Table 3 at 6 mm) boxes (docs/roa.md Sec. 8); the budget only guards
#: against a configuration that partitions without end. A count, not a time: the main job gives the
#: same answer on a slow or loaded machine.
MAX_BOXES = 64


def reproduce(out_dir="runs/paper", *, n=2000, seed=1, workers=2, max_boxes=MAX_BOXES, cover_budget=None,
              fresh=False, progress=True, log=print, roa_cover=None) -> dict:
    """Run the main job; returns a summary dict (also written as ``<out>/summary.json``).

    ``max_boxes``: count budget of each coverage stage (box solves, :data:`MAX_BOXES`).
    ``cover_budget``: optional time budget of each coverage stage [s] (default None: none); a stage
    it stops is reported as "incomplete: stopped by its time budget; rerun to resume".
    ``roa_cover``: mapping range-set name -> design step [m] of the ROA-targeted coverages
    (default :data:`ROA_COVER_STEPS`; ``{}`` runs none).
    """
    import certify
    from certify.lmi import certify_cqlf
    from certify.model.tsmodel import qft_vertices

    from hsim import montecarlo as mc
    from hsim import plots
    from hsim.model.params import UNCERTAIN, nominal, range_box_volume_fraction, ranges

    out = Path(out_dir)
    if fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    timings = {}
    summary = {"seed": seed, "n": n, "version": code_version(), "max_boxes": max_boxes, "cover_budget_s": cover_budget}

    # 1. audit
    t0 = time.perf_counter()
    from certify.audit import run_audit
    findings = run_audit(out / "audit")
    timings["audit"] = time.perf_counter() - t0
    summary["audit"] = {"n_findings": len(findings), "n_not_holding": sum(1 for f in findings if not f["holds"])}
    log(f"[reproduce] audit: {len(findings)} findings ({timings['audit']:.1f} s)")

    # 2. common-P certificates
    t0 = time.perf_counter()
    nom = nominal()
    small = {k: (getattr(nom, k) * 0.995, getattr(nom, k) * 1.005) for k in UNCERTAIN}
    cert_specs = [("qft_table4_physical", ranges("table4"), "physical"),
                  ("qft_table4_paper", ranges("table4"), "paper"),
                  ("qft_nominal_0p5pct_physical", small, "physical")]
    certs = {}
    for name, box, preset in cert_specs:
        cert = certify_cqlf(qft_vertices(box, preset=preset))
        path = out / "cert" / f"{name}.h5"
        certify.save(cert, path)
        certs[name] = (path, certify.load(path))
        log(f"[reproduce] {name}: {cert.status} (decay rate {_fmt(cert.decay_rate)} 1/s) {cert.reason}")
    timings["certificates"] = time.perf_counter() - t0

    # 3. coverage of Table 3
    t0 = time.perf_counter()
    from certify import cover as _cover
    cover_path = out / "cover" / "table3.h5"
    cover_info = _cover.reproduce_coverage(cover_path, ranges_spec="table3", preset="physical", workers=workers,
                                           time_budget=cover_budget, max_boxes=max_boxes, progress=progress,
                                           maps_dir=out / "cover")
    log(f"[reproduce] coverage of Table 3: {cover_info['status']}, volume fraction {cover_info['coverage']:.6g}"
        f"{'; ' + cover_info['incomplete'] if cover_info['incomplete'] else ''} ({time.perf_counter() - t0:.1f} s)")
    timings["coverage"] = time.perf_counter() - t0

    # 4. Monte Carlo over Table 3 with the physical certificates
    t0 = time.perf_counter()
    use = []
    if cover_info["status"] == "certified":
        use.append(Path(cover_info["out"]))
    use += [p for name, (p, c) in certs.items() if c.status == "certified" and c.preset == "physical"]
    certset = mc.CertificateSet.from_paths(use)
    cfg = mc.MCConfig(ranges=ranges("table3"), n=n, seed=seed, range_spec="table3")
    mc_dir = out / "mc_table3"
    if mc_dir.exists():
        shutil.rmtree(mc_dir)
    s3 = mc.run(cfg, mc_dir, certificates=certset, progress=progress)
    res = mc.load_results(s3["out"])
    figs = (plots.plot_fig2(res, out / "figures" / "fig2") + plots.plot_lyapunov(res, out / "figures" / "lyapunov")
            + plots.plot_histograms(res, out / "figures" / "metrics")
            + plots.plot_samples(res, out / "figures" / "samples"))
    timings["mc_table3"] = time.perf_counter() - t0
    log(f"[reproduce] Monte Carlo Table 3: {s3['verdicts']} ({timings['mc_table3']:.1f} s)")

    # 4b. Table 4 against the paper-preset certificate (what the paper's P claims physically)
    t0 = time.perf_counter()
    paper_cert = certs["qft_table4_paper"]
    s4 = None
    if paper_cert[1].status == "certified":
        cfg4 = mc.MCConfig(ranges=ranges("table4"), n=max(100, n // 10), seed=seed, range_spec="table4", store=10)
        d4 = out / "mc_table4_paper_cert"
        if d4.exists():
            shutil.rmtree(d4)
        s4 = mc.run(cfg4, d4, certificates=mc.CertificateSet.from_paths([paper_cert[0]]), progress=progress)
        r4 = mc.load_results(s4["out"])
        codes, counts = np.unique(r4["exit_code"], return_counts=True)
        s4["exit_bounds"] = {mc.EXIT_NAMES[int(c)]: int(k) for c, k in zip(codes, counts)}
        t_exit = r4["exit_time"][np.isfinite(r4["exit_time"])]
        s4["exit_time_max"] = float(t_exit.max()) if t_exit.size else None
    timings["mc_table4_paper"] = time.perf_counter() - t0

    # 5. region of attraction: which steps are proven to converge (reduced model), not just sampled
    t0 = time.perf_counter()
    roa = _roa_summary(out, certs, cover_info, log, workers=workers, progress=progress,
                       roa_cover=ROA_COVER_STEPS if roa_cover is None else roa_cover, max_boxes=max_boxes,
                       time_budget=cover_budget)
    timings["roa"] = time.perf_counter() - t0

    timings["total"] = time.perf_counter() - t_start
    summary.update({"timings_s": timings, "mc_table3": s3, "mc_table4_paper_cert": s4, "figures": figs, "roa": roa,
                    "certificates": {k: {"path": str(p), "status": c.status, "decay_rate": c.decay_rate,
                                         "reason": c.reason, "preset": c.preset} for k, (p, c) in certs.items()},
                    "coverage": cover_info, "mc_config": {"rtol": cfg.rtol, "t_end": cfg.t_end, "n_eval": cfg.n_eval,
                                                          "steps": list(cfg.steps), "method": cfg.method}})
    _write_report(out, summary, findings, certs, cover_info, res, range_box_volume_fraction)
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return summary


#: Design steps [m] of the ROA-targeted coverages of the main job (docs/roa.md Sec. 8: the largest
#: steps measured to be certified by a few boxes, so that the stage stays within about 3 minutes).
ROA_COVER_STEPS = {"table4": 0.0105, "table3": 0.006}


def _roa_summary(out, certs, cover_info, log, *, workers=2, progress=False, roa_cover=None, max_boxes=MAX_BOXES,
                 time_budget=None) -> list[dict]:
    """Largest certified step (exact, reduced model) for the certificates of this run, an ROA-designed P
    at the nominal point and ROA-targeted coverages of Table 4 and Table 3."""
    import certify
    from certify.cover import reproduce_roa_coverage
    from certify.roa import analyze, design_roa, nominal_ranges
    rows = []
    items = [(name, path, "") for name, (path, c) in certs.items() if c.status == "certified"]
    if cover_info["status"] in ("certified", "partial"):
        items.append(("coverage of Table 3", Path(cover_info["out"]), cover_info["incomplete"]))
    design = design_roa(nominal_ranges())
    dpath = out / "cert" / "roa_nominal_designed.h5"
    certify.save(design.certificate, dpath)
    items.append(("nominal point, P designed for the largest step (Boyd et al. 1994, Sec. 5.2)", dpath, ""))
    for rs, step in (roa_cover or {}).items():
        path = out / "cover" / f"{rs}_roa.h5"
        info = reproduce_roa_coverage(path, rs, step, workers=workers, time_budget=time_budget, max_boxes=max_boxes,
                                      progress=progress)
        why = "" if info["certified"] else f" - why not: {info['incomplete'] or '; '.join(info['reasons'])}"
        log(f"[reproduce] ROA-targeted coverage of {rs} for {1e3 * step:g} mm: {info['status']}, step certified: "
            f"{info['certified']} ({info['boxes']} boxes, {info['lmi_solves']} LMI solves, {info['seconds']:.1f} s)"
            f"{why}")
        items.append((f"{rs.replace('table', 'Table ')} coverage, P(theta) designed for {1e3 * step:g} mm "
                      "(docs/roa.md Sec. 8)", path, info["incomplete"]))
    for name, path, incomplete in items:
        a = analyze(path)
        rep = a.report(0.02)
        rows.append({"certificate": name, "file": str(path), "max_step_m": a.max_step(1), "proof": bool(rep["proof"]),
                     "fig2_steps": {str(x): bool(a.ok(x)) for x in (0.02, 0.03, 0.04)},
                     "bound_m": rep.get("quadratic_bound"), "incomplete": incomplete,
                     "reasons": list(rep["reasons"]), "coverage": a.coverage,
                     "parameters": "constant"})
        log(f"[reproduce] ROA {name}: largest certified step {a.max_step(1) * 1e3:.3f} mm (proof: {rep['proof']})"
            + (f" - {incomplete}" if incomplete else ""))
    return rows


def _write_report(out, summary, findings, certs, cover_info, res, volfrac):
    from hsim import montecarlo as mc
    from hsim.model.params import ranges
    t = summary["timings_s"]
    s3 = summary["mc_table3"]
    lines = [
        "# Esfandiari & Sepehri (2015) reproduced: QFT hydraulic position loop",
        "",
        f"Produced by `hsim reproduce` (version {summary['version']}, seed {summary['seed']}) on "
        f"{platform.node() or 'this machine'} ({os.cpu_count()} CPUs, Python {platform.python_version()}) "
        f"in {t['total']:.0f} s. Every number below comes from this run.",
        "",
        "## Verdict",
        "",
    ]
    v = s3["verdicts"]
    cov = cover_info["coverage"]
    common = "scope: reduced model (Eq. 11), validity region, parameters constant or time-varying in the box"
    cover_detail = (f"certified volume fraction {_fmt(cov)} (the paper certified 0.108 % of Table 3 with its common "
                    f"P); scope: reduced model (Eq. 11), validity region, CONSTANT parameters only - the paper's "
                    f"common P would also hold for time-varying ones")
    if cover_info["incomplete"]:
        cover_detail = f"**{cover_info['incomplete']}**; " + cover_detail
    if cover_info["status"] != "certified" and cover_info["reason"]:
        cover_detail += f"; {cover_info['reason']}"
    lines += [_md_table([
        ["Paper's Table 4 certificate (printed sector values, `paper` preset)",
         certs["qft_table4_paper"][1].status,
         "reproduced; but its sector values do not bound the physical z1, z2 (see audit Eq. 61): a claim about "
         "that T-S model, not the actuator"],
        ["Table 4 with physically correct sectors (`physical` preset), common P",
         certs["qft_table4_physical"][1].status, certs["qft_table4_physical"][1].reason or common],
        ["+-0.5 % box around nominal, `physical`, common P", certs["qft_nominal_0p5pct_physical"][1].status,
         f"decay rate {_fmt(certs['qft_nominal_0p5pct_physical'][1].decay_rate)} 1/s; {common}"],
        ["Table 3 coverage by parameter-dependent P (`physical`)", cover_info["status"], cover_detail],
        ["Monte Carlo over Table 3 (full model, Eq. 52)", "violation" if v["violation"] else "no contradiction",
         ", ".join(f"{k}: {n}" for k, n in v.items()) + " (observed, not proven)"],
    ] + ([["Fig. 2 steps (20, 30, 40 mm) proven to converge from the LMIs alone (reduced model, constant "
           "parameters)",
           "yes" if any(all(r["fig2_steps"].values()) and r["proof"] for r in summary["roa"]) else "no",
           "largest certified step: " + "; ".join(f"{r['certificate']}: {1e3 * r['max_step_m']:.2f} mm"
                                                  for r in summary["roa"] if r["proof"])
           + "".join(f"; {r['certificate']}: **{r['incomplete']}**" for r in summary["roa"] if r.get("incomplete"))]]
         if summary.get("roa") else []), ["claim", "result", "detail"]), ""]

    lines += ["## Audit of the paper", "",
              f"{summary['audit']['n_findings']} findings, {summary['audit']['n_not_holding']} checks that do not hold "
              f"(full report: `audit/audit.md`).", "",
              _md_table([[f["item"], f["check"], "yes" if f["holds"] else "**no**", f.get("detail", "")[:160]]
                         for f in findings], ["item", "check", "holds", "detail"]), ""]

    lines += ["## Certificates", "",
              _md_table([[k, c.preset, c.status, _fmt(c.decay_rate), _fmt(getattr(c, "min_eig_P", None)),
                          (c.reason or "")[:100], f"`{p.relative_to(out)}`"] for k, (p, c) in certs.items()],
                        ["certificate", "preset", "status", "decay rate [1/s]", "min eig P", "reason", "file"]), "",
              f"Table 4 is {100 * volfrac(ranges('table4'), ranges('table3')):.3f} % of the Table 3 volume.", ""]

    if cover_info:
        lines += ["## Coverage of Table 3", "", f"Proven: {cover_info['scope']['claim']}.", "",
                  "```", json.dumps({k: v for k, v in cover_info.items()
                                                                    if k not in ("maps",)}, indent=1, default=str),
                  "```", ""]
        for m in cover_info.get("maps", []):
            lines.append(f"![coverage map]({Path(m).relative_to(out)})")
        lines.append("")

    mets = res["metrics"]
    names = res["metric_names"]
    stats_rows = []
    for name in ("rise_time", "settling_time", "overshoot", "steady_state_error", "max_PL_over_Ps", "peak_u",
                 "sum_pressure_drift", "min_decay_observed"):
        col = mets[:, names.index(name)]
        col = col[np.isfinite(col)]
        stats_rows.append([name, mc.METRIC_UNITS[mc.METRICS.index(name)], col.size,
                           _fmt(np.min(col)) if col.size else "-", _fmt(np.median(col)) if col.size else "-",
                           _fmt(np.max(col)) if col.size else "-"])
    lines += ["## Monte Carlo over Table 3", "",
              f"{s3['n_trajectories']} trajectories = ({s3['n']} {summary['mc_config']['method']} samples + 64 box "
              f"corners) x steps {summary['mc_config']['steps']} m, seed {s3['seed']}, full model (Eq. 52), rtol "
              f"{summary['mc_config']['rtol']:g}, {summary['mc_config']['t_end']:g} s, "
              f"{summary['mc_config']['n_eval']} output points; "
              f"{_fmt(s3['trajectories_per_s'], '.0f')} trajectories/s including metrics and the Lyapunov check.", "",
              _md_table([[k, n] for k, n in v.items()], ["verdict", "trajectories"]), "",
              f"Integration status: {s3['status']}. Fraction inside the (assumed) envelope: "
              f"{_fmt(s3['envelope_fraction'])}.", "",
              "Step metrics (python-control `step_info` definitions, final value x_pd):", "",
              _md_table(stats_rows, ["metric", "unit", "n", "min", "median", "max"]), "",
              "`sum_pressure_drift` = max |P1 + P2 - Ps| / Ps: how far the full model departs from the reduced "
              "model's assumption (Eq. 11).", ""]
    s4 = summary.get("mc_table4_paper_cert")
    if s4:
        lines += ["### The paper's Table 4 certificate on physical trajectories", "",
                  f"{s4['n_trajectories']} full-model trajectories over Table 4 checked against the `paper`-preset "
                  f"certificate: verdicts {s4['verdicts']}; bound by which they left its region: "
                  f"{s4.get('exit_bounds')} (latest first exit at t = {_fmt(s4.get('exit_time_max'))} s). "
                  "Its sector values exclude the physical z2 = beta (1/V1 + 1/V2) >= 2 beta_min / V0, so its "
                  "region contains no physical state: the certificate proves nothing about the actuator.", ""]
    if summary.get("roa"):
        lines += ["## Region of attraction: which steps are proven to converge", "",
                  "Largest step x_pd from rest whose initial error lies in a sublevel set of V inside the validity "
                  "region, decided in exact arithmetic (`certify roa`). Proven for the reduced model (Eq. 11) and "
                  "constant parameters in the certificate's box; no centred quadratic V can exceed the bound "
                  "X/2 of the region (docs/roa.md). A certificate of the `paper` preset is no proof.", "",
                  _md_table([[r["certificate"], f"{1e3 * r['max_step_m']:.3f}"
                              + ("" if r["coverage"] >= 1.0 else " (over the certified boxes only)"),
                              "yes" if r["proof"] else "**no**" + (f" ({r['incomplete']})" if r.get("incomplete")
                                                                   else ""),
                              ", ".join(f"{float(k) * 1e3:g} mm: {'yes' if v else 'no'}" for k, v in r["fig2_steps"].items()),
                              _fmt(1e3 * r["bound_m"]) if r.get("bound_m") else "-"]
                             for r in summary["roa"]],
                            ["certificate", "largest certified step [mm]", "proof", "Fig. 2 steps certified",
                             "bound X/2 [mm]"]), ""]
    lines += ["## Figures", ""]
    for f in summary["figures"]:
        if f.endswith(".png"):
            lines.append(f"![{Path(f).stem}]({Path(f).relative_to(out)})")
    lines += ["", "## Timings [s]", "", _md_table([[k, f"{v:.1f}"] for k, v in t.items()], ["stage", "seconds"]), ""]
    (out / "report.md").write_text("\n".join(lines))
