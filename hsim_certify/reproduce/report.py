"""The report of the main job: ``<out>/report.md`` (verdict table, audit, certificates, coverage,
Monte Carlo, region of attraction, figures, timings) and ``<out>/summary.json``.

Every number in the report is taken from the run's summary, configuration or results.
"""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import numpy as np

__all__ = ["write_report", "write_summary", "fmt"]


def md_table(rows, header):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(str(c).replace("|", "\\|").replace("\n", " ") for c in r) + " |")
    return "\n".join(out)


def fmt(v, spec=".4g"):
    if v is None:
        return "-"
    try:
        if isinstance(v, float) and not np.isfinite(v):
            return "nan"
        return format(v, spec)
    except (TypeError, ValueError):
        return str(v)


def write_report(out, summary, findings, certs, cover_info, res, volfrac) -> None:
    """Write ``<out>/report.md``; ``volfrac(box, of)`` is the volume fraction of a box in another."""
    from hsim.ensemble import METRIC_INDEX, METRICS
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
    mcc = summary["mc_config"]
    steps_mm = ", ".join(f"{1e3 * x:g}" for x in mcc["steps"])
    cov = cover_info["coverage"]
    common = "scope: reduced model (Eq. 11), validity region, parameters constant or time-varying in the box"
    cover_detail = (f"certified volume fraction {fmt(cov)} (the paper certified 0.108 % of Table 3 with its common "
                    f"P); scope: reduced model (Eq. 11), validity region, CONSTANT parameters only - the paper's "
                    f"common P would also hold for time-varying ones")
    if cover_info["incomplete"]:
        cover_detail = f"**{cover_info['incomplete']}**; " + cover_detail
    if cover_info["status"] != "certified" and cover_info["reason"]:
        cover_detail += f"; {cover_info['reason']}"
    lines += [md_table([
        ["Paper's Table 4 certificate (printed sector values, `paper` preset)",
         certs["qft_table4_paper"][1].status,
         "reproduced; but its sector values do not bound the physical z1, z2 (see audit Eq. 61): a claim about "
         "that T-S model, not the actuator"],
        ["Table 4 with physically correct sectors (`physical` preset), common P",
         certs["qft_table4_physical"][1].status, certs["qft_table4_physical"][1].reason or common],
        ["+-0.5 % box around nominal, `physical`, common P", certs["qft_nominal_0p5pct_physical"][1].status,
         f"decay rate {fmt(certs['qft_nominal_0p5pct_physical'][1].decay_rate)} 1/s; {common}"],
        ["Table 3 coverage by parameter-dependent P (`physical`)", cover_info["status"], cover_detail],
        ["Monte Carlo over Table 3 (full model, Eq. 52)", "violation" if v["violation"] else "no contradiction",
         ", ".join(f"{k}: {n}" for k, n in v.items()) + " (observed, not proven)"],
    ] + ([[f"Fig. 2 steps ({steps_mm} mm) proven to converge from the LMIs alone (reduced model, constant "
           "parameters)",
           "yes" if any(all(r["fig2_steps"].values()) and r["proof"] for r in summary["roa"]) else "no",
           "largest certified step: " + "; ".join(f"{r['certificate']}: {1e3 * r['max_step_m']:.2f} mm"
                                                  for r in summary["roa"] if r["proof"])
           + "".join(f"; {r['certificate']}: **{r['incomplete']}**" for r in summary["roa"] if r.get("incomplete"))]]
         if summary.get("roa") else []), ["claim", "result", "detail"]), ""]

    lines += ["## Audit of the paper", "",
              f"{summary['audit']['n_findings']} findings, {summary['audit']['n_not_holding']} checks that do not hold "
              f"(full report: `audit/audit.md`).", "",
              md_table([[f["item"], f["check"], "yes" if f["holds"] else "**no**", f.get("detail", "")[:160]]
                         for f in findings], ["item", "check", "holds", "detail"]), ""]

    lines += ["## Certificates", "",
              md_table([[k, c.preset, c.status, fmt(c.decay_rate), fmt(getattr(c, "min_eig_P", None)),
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
        stats_rows.append([name, METRICS[METRIC_INDEX[name]].unit, col.size,
                           fmt(np.min(col)) if col.size else "-", fmt(np.median(col)) if col.size else "-",
                           fmt(np.max(col)) if col.size else "-"])
    lines += ["## Monte Carlo over Table 3", "",
              f"{s3['n_trajectories']} trajectories = ({s3['n']} {mcc['method']} samples + "
              f"{s3['n_trajectories'] // len(mcc['steps']) - s3['n']} box corners) x steps {mcc['steps']} m, seed "
              f"{s3['seed']}, full model (Eq. 52), rtol {mcc['rtol']:g}, {mcc['t_end']:g} s, {mcc['n_eval']} output "
              "points; "
              f"{fmt(s3['trajectories_per_s'], '.0f')} trajectories/s including metrics and the Lyapunov check.", "",
              md_table([[k, n] for k, n in v.items()], ["verdict", "trajectories"]), "",
              f"Integration status: {s3['status']}. Fraction inside the (assumed) envelope: "
              f"{fmt(s3['envelope_fraction'])}.", "",
              "Step metrics (python-control `step_info` definitions, final value x_pd):", "",
              md_table(stats_rows, ["metric", "unit", "n", "min", "median", "max"]), "",
              "`sum_pressure_drift` = max |P1 + P2 - Ps| / Ps: how far the full model departs from the reduced "
              "model's assumption (Eq. 11).", ""]
    s4 = summary.get("mc_table4_paper_cert")
    if s4:
        lines += ["### The paper's Table 4 certificate on physical trajectories", "",
                  f"{s4['n_trajectories']} full-model trajectories over Table 4 checked against the `paper`-preset "
                  f"certificate: verdicts {s4['verdicts']}; bound by which they left its region: "
                  f"{s4.get('exit_bounds')} (latest first exit at t = {fmt(s4.get('exit_time_max'))} s). "
                  "Its sector values exclude the physical z2 = beta (1/V1 + 1/V2) >= 2 beta_min / V0, so its "
                  "region contains no physical state: the certificate proves nothing about the actuator.", ""]
    if summary.get("roa"):
        lines += ["## Region of attraction: which steps are proven to converge", "",
                  "Largest step x_pd from rest whose initial error lies in a sublevel set of V inside the validity "
                  "region, decided in exact arithmetic (`certify roa`). Proven for the reduced model (Eq. 11) and "
                  "constant parameters in the certificate's box; no centred quadratic V can exceed the bound "
                  "X/2 of the region (docs/roa.md). A certificate of the `paper` preset is no proof.", "",
                  md_table([[r["certificate"], f"{1e3 * r['max_step_m']:.3f}"
                              + ("" if r["coverage"] >= 1.0 else " (over the certified boxes only)"),
                              "yes" if r["proof"] else "**no**" + (f" ({r['incomplete']})" if r.get("incomplete")
                                                                   else ""),
                              ", ".join(f"{float(k) * 1e3:g} mm: {'yes' if v else 'no'}" for k, v in r["fig2_steps"].items()),
                              fmt(1e3 * r["bound_m"]) if r.get("bound_m") else "-"]
                             for r in summary["roa"]],
                            ["certificate", "largest certified step [mm]", "proof", "Fig. 2 steps certified",
                             "bound X/2 [mm]"]), ""]
    lines += ["## Figures", ""]
    for f in summary["figures"]:
        if f.endswith(".png"):
            lines.append(f"![{Path(f).stem}]({Path(f).relative_to(out)})")
    lines += ["", "## Timings [s]", "", md_table([[k, f"{v:.1f}"] for k, v in t.items()], ["stage", "seconds"]), ""]
    (out / "report.md").write_text("\n".join(lines))


def write_summary(out, summary) -> None:
    """Write ``<out>/summary.json``."""
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
