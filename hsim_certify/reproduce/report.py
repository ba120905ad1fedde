"""The report of the main job: ``<out>/report.md`` (glossary, verdict table with every stage that did
not complete, audit, certificates, coverage, Monte Carlo, region of attraction with its figure,
figures, timings) and ``<out>/summary.json``.

Written for a reader who has not read the code: the terms are explained once at the top, results are
tables, and a long audit text is cut at a word boundary with a link to the full audit. Every number in
the report is taken from the run's summary, configuration or results.
"""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import numpy as np

__all__ = ["write_report", "write_summary", "fmt", "shorten", "GLOSSARY"]

#: The terms a reader of the report needs, in the order they are used (term, meaning).
GLOSSARY = (
    ("validity region", "the states the proofs are about: x_p in [-0.05, 0.05] m and |P_L| <= (2/3) P_s "
                        "(recorded in every certificate); outside it a certificate claims nothing"),
    ("sector bounds", "intervals [g2, g1] and [h2, h1] that must contain the nonlinear valve and "
                      "compressibility terms z1, z2 over the validity region and the parameter box (Eqs. 13-22); "
                      "with them the reduced model (Eq. 11) is exactly a blend of 64 linear vertex systems (the "
                      "T-S model, Eqs. 58-66)"),
    ("preset physical / paper", "where the sector bounds come from: `physical` computes them from the physics; "
                                "`paper` uses the values printed in the paper (Eq. 61), which do not contain the "
                                "physical z1, z2 (audit), so a `paper` certificate is a claim about that T-S model "
                                "and not about the actuator"),
    ("common P", "one quadratic Lyapunov function V = e^T P e for all 64 vertices (Eq. 32, the paper's method); "
                 "it also holds for parameters that vary in time within the box"),
    ("PDLF", "parameter-dependent Lyapunov function V = e^T P(theta) e with P affine in (beta, 1/m, k); it "
             "proves stability for every constant parameter vector theta of a box, not for time-varying ones"),
    ("coverage", "the fraction of the parameter box's volume lying in boxes whose PDLF passed the exact "
                 "verification"),
    ("certified", "an LMI solution whose inequalities were re-verified in exact rational arithmetic on a model "
                  "rebuilt from the file's recipe, with a margin covering the rounding of the stored floats; "
                  "nothing else makes a result certified"),
    ("partial", "a coverage with boxes that are not proven: the claim holds on the certified boxes only"),
    ("infeasible / unverified", "the solver found no P / a stored claim failed the exact re-verification"),
    ("decay rate", "a rate alpha [1/s] with dV/dt <= -2 alpha V: the error decays at least like exp(-alpha t)"),
    ("c*", "the largest level c for which the sublevel set {V <= c} lies inside the validity region; a step "
           "x_pd from rest is proven to converge when V of its initial error is <= c* (region of attraction)"),
    ("decreasing (vs certified)", "a Monte Carlo verdict: along one simulated full-model trajectory V decreased "
                                  "at every output point inside the region. It is an observation about that "
                                  "trajectory, not a proof; `certified` is a proof about the reduced model"),
    ("left-region / uncertified / violation", "Monte Carlo verdicts: the trajectory left the certificate's "
                                              "validity region (no claim there) / no certificate covers its "
                                              "parameters / V increased inside the region of a certificate that "
                                              "covers it: a contradiction of that certificate"),
)

#: Longest text of a table cell before it is cut at a word boundary [characters].
CELL_CHARS = 160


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


def shorten(text, limit: int = CELL_CHARS, more: str = "") -> str:
    """``text`` if it has at most ``limit`` characters, else cut at the last word boundary before
    ``limit`` with an ellipsis and ``more`` (e.g. a link to the full text) appended."""
    text = " ".join(str(text or "").split())
    if len(text) <= limit:
        return text
    cut = text[:limit + 1].rsplit(" ", 1)[0] if " " in text[:limit + 1] else text[:limit]
    return cut.rstrip(" ,;:(") + " …" + (f" {more}" if more else "")


def _glossary() -> list[str]:
    return (["## How to read this report", ""]
            + [f"* **{term}**: {meaning}." for term, meaning in GLOSSARY] + [""])


def _not_complete(summary) -> list[list[str]]:
    """Verdict-table rows for every stage that did not complete (``summary["stages"]``, stages.py)."""
    return [[f"stage: {s['stage']}", f"**{s['status']}**", s["why"]]
            for s in summary.get("stages", []) if s["status"] != "complete"]


def _coverage_table(ci: dict, out: Path) -> str:
    c = ci["counts"]
    budget = (f"count {ci['max_boxes']} box solves" if ci.get("max_boxes") else "no count budget") + "; " + (
        f"time {fmt(ci['time_budget'])} s" if ci.get("time_budget") else "no time budget")
    rows = [
        ["status", ci["status"] + (f" ({ci['reason']})" if ci.get("reason") else "")],
        ["certified volume fraction", fmt(ci["coverage"])],
        ["boxes: certified / refuted / undecided / pending",
         f"{c['certified']} / {c['refuted']} / {c['undecided']} / {c['pending']}"],
        ["LMI solves", ci["lmi_solves"]],
        ["certified decay rate, min - max [1/s]", f"{fmt(ci['decay_rate_min'])} - {fmt(ci['decay_rate_max'])}"],
        ["sector bounds (preset)", ci["preset"]],
        ["P(theta) affine in", ", ".join(ci["p_coords"]) or "nothing (common P)"],
        ["parameter box", ci["ranges"] if isinstance(ci["ranges"], str) else
         ", ".join(f"{k} [{fmt(a)}, {fmt(b)}]" for k, (a, b) in ci["ranges"].items())],
        ["budgets", budget],
        ["complete", "yes" if ci["complete"] else f"**no**: {ci['incomplete'] or ci['stopped_by']}"],
        ["boxes resumed from an earlier run", ci["resumed_boxes"]],
        ["run time [s]", f"{ci['seconds']:.1f} ({ci['workers']} workers)"],
        ["file", f"`{_rel(ci['out'], out)}`"],
    ]
    return md_table(rows, ["coverage of Table 3", "value"])


def _rel(path, out: Path) -> str:
    p = Path(path)
    try:
        return str(p.relative_to(out))
    except ValueError:
        return str(p)


def _mm(rows) -> str:
    """The steps of a stage's rows (each with ``x_pd`` [m]) as "20, 30, 40" [mm]."""
    return ", ".join(f"{1e3 * r['x_pd']:g}" for r in rows)


#: Failed boxes listed per step of a tube row that is not certified (the rest are counted).
TUBE_FAILURES_LISTED = 5


def _tube_failures(row) -> list[str]:
    """Lines on a tube-stage row's failed boxes: for a certified step one line (how many boxes were split on the
    way: a partition's normal work), for a step not certified the first :data:`TUBE_FAILURES_LISTED` reasons."""
    lines = []
    for st in row["steps"]:
        fs = [f for f in row["failures"] if f["x_pd"] == st["x_pd"]]
        if not fs:
            continue
        head = f"- {row['box']}, {1e3 * st['x_pd']:g} mm: "
        if st["certified"]:
            lines.append(head + f"certified with {st['boxes']} boxes; {len(fs)} larger boxes failed and were split "
                                "on the way (each reason: the file's `failures`)")
            continue
        lines += [head + f["reason"] for f in fs[:TUBE_FAILURES_LISTED]]
        if len(fs) > TUBE_FAILURES_LISTED:
            lines.append(head + f"and {len(fs) - TUBE_FAILURES_LISTED} more failed boxes (the file's `failures`)")
    return lines


def write_report(out, summary, findings, certs, cover_info, res, volfrac) -> None:
    """Write ``<out>/report.md``; ``volfrac(box, of)`` is the volume fraction of a box in another."""
    from hsim.ensemble import METRIC_INDEX, METRICS
    from hsim.model.params import ranges
    out = Path(out)
    t = summary["timings_s"]
    s3 = summary["mc_table3"]
    lines = [
        "# Esfandiari & Sepehri (2015) reproduced: QFT hydraulic position loop",
        "",
        f"Produced by `hsim reproduce` (version {summary['version']}, seed {summary['seed']}) on "
        f"{platform.node() or 'this machine'} ({os.cpu_count()} CPUs, Python {platform.python_version()}) "
        f"in {t['total']:.0f} s. Every number below comes from this run.",
        "",
    ] + _glossary() + ["## Verdict", ""]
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
    not_complete = _not_complete(summary)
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
         if summary.get("roa") else [])
      + [[f"Fig. 2 steps ({_mm(r['steps'])} mm) proven by reachable tubes into a terminal set (reduced model, constant "
          f"parameters), {r['box']}", "yes" if r["status"] == "certified" else "**no**",
          "; ".join(f"{1e3 * st['x_pd']:g} mm: " + (f"certified, T = {st['T'][1]:.3g} s" if st["certified"] else
                                                     next((f"not certified ({f['reason']})" for f in r["failures"]
                                                           if f["x_pd"] == st["x_pd"]), "not certified"))
                    for st in r["steps"])]
         for r in summary.get("steps_tubes", [])]
      + [[f"Full model (Eq. 52): a terminal set around each Fig. 2 step proven, with a band on P_1 + P_2 "
          f"(constant parameters), {r['box']}", "yes" if all(f["ok"] for f in r["full_terminal"]) else "**no**",
          "; ".join(f"{1e3 * f['x_pd']:g} mm: " + (f"band ±{f['sigma_T'] / 1e6:.2f} MPa, simulated steps enter at "
                                                     f"{f['t_in'][0]:.3g}-{f['t_in'][1]:.3g} s" if f["ok"] and f["t_in"]
                                                     else f["reason"] or "no simulated step entered")
                    for f in r["full_terminal"])]
         for r in summary.get("steps_tubes", []) if r.get("full_terminal")]
      + [[f"Fig. 2 steps ({_mm(r[key]['rows'])} mm) of the **full model** (Eq. 52) proven by rigorous tubes into its terminal set "
          f"(constant parameters, {r[key].get('engine', 'contraction')} engine), {r[key]['box']}",
          "yes" if all(x["certified"] for x in r[key]["rows"]) else "**no**",
          "; ".join(f"{1e3 * x['x_pd']:g} mm: " + (f"certified, T = {x['T']:.3g} s" if x["certified"]
                                                     else f"not certified ({x['reason']})")
                    for x in r[key]["rows"])
          + (" (docs/steps.md Sec. 9)" if key == "full_tubes_zonotope" else " (docs/steps.md Sec. 7)")]
         for r in summary.get("steps_tubes", []) for key in ("full_tubes", "full_tubes_zonotope") if r.get(key)]
      + not_complete, ["claim", "result", "detail"]), ""]
    if "stages" in summary:
        lines += [(f"{len(not_complete)} of {len(summary['stages'])} stages did not complete (the `stage:` rows "
                   "above say why)." if not_complete else f"All {len(summary['stages'])} stages completed."), ""]

    audit_link = "([full text](audit/audit.md), finding {})"
    lines += ["## Audit of the paper", "",
              f"{summary['audit']['n_findings']} findings, {summary['audit']['n_not_holding']} checks that do not hold "
              "(full report with every detail: [audit/audit.md](audit/audit.md), `audit/audit.json`).", "",
              md_table([[i, f["item"], f["check"], "yes" if f["holds"] else "**no**",
                         shorten(f.get("detail", ""), more=audit_link.format(i))]
                        for i, f in enumerate(findings, 1)], ["#", "item", "check", "holds", "detail"]), ""]

    lines += ["## Certificates", "",
              md_table([[k, c.preset, c.status, fmt(c.decay_rate), fmt(getattr(c, "min_eig_P", None)),
                         shorten(c.reason, 100), f"`{p.relative_to(out)}`"] for k, (p, c) in certs.items()],
                       ["certificate", "preset", "status", "decay rate [1/s]", "min eig P", "reason", "file"]), "",
              f"Table 4 is {100 * volfrac(ranges('table4'), ranges('table3')):.3f} % of the Table 3 volume.", ""]

    if cover_info:
        lines += ["## Coverage of Table 3", "", f"Proven: {cover_info['scope']['claim']}.", "",
                  _coverage_table(cover_info, out), ""]
        for m in cover_info.get("maps", []):
            lines.append(f"![coverage map]({_rel(m, out)})")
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
        fig = summary.get("roa_figure")
        if fig:
            lines += [f"![certified sublevel sets at the nominal point]({_rel(fig['path'], out)})", "",
                      "The common P designed for the nominal point (the row above): its certified sublevel set "
                      f"{{V <= c*}} for its largest certified step, {1e3 * fig['x_pd']:.2f} mm, projected on "
                      "(x_p, P_L) inside the validity region, with reduced-model trajectories from rest of that "
                      f"step and of the Fig. 2 steps ({steps_mm} mm), which this P does not prove (seed "
                      f"{fig['seed']}). Trajectories of a certified step along which V increased or that left the region: "
                      f"{fig['n_contradicting']} of {fig['n_certified']}. The trajectories are an observation, not "
                      "part of the proof.", ""]
    if summary.get("steps_tubes"):
        lines += ["## The Fig. 2 steps proven by reachable tubes (`certify steps`)", "",
                  "A step is certified on a box when a rigorous tube of the reduced model (Eq. 11) from rest, valid "
                  "for every constant theta in the box (outward-rounded interval arithmetic), stays in the model's "
                  "domain and enters a sublevel set of an exactly verified common P around the target by time T "
                  "(docs/steps.md).", "",
                  md_table([[r["box"], f"{1e3 * st['x_pd']:g}", "yes" if st["certified"] else "**no**",
                             str(st["boxes"]), f"{st['T'][1]:.3g}" if st["T"] else "-", f"`{_rel(r['path'], out)}`"]
                            for r in summary["steps_tubes"] for st in r["steps"]],
                           ["box", "step [mm]", "certified", "certified boxes", "T [s] (largest)", "file"]), ""]
        for r in summary["steps_tubes"]:
            lines += _tube_failures(r)
            for pth in r["plots"]:
                lines.append(f"![tube]({_rel(pth, out)})")
        lines.append("")
        for r in summary["steps_tubes"]:
            if not r.get("full_terminal"):
                continue
            f0 = next(f for f in r["full_terminal"])
            lines += [f"### The full model's terminal set ({r['box']})", "",
                      "The full model (Eq. 52) has a line of equilibria (sealed chambers leave P_1 + P_2 free), so its "
                      "terminal set S_f = {V <= c_f, |sigma| <= sigma_T}, sigma = P_1 + P_2 - P_s - P_r, bounds sigma "
                      "instead of fixing it; every condition of its theorem is verified exactly (docs/steps.md "
                      "Sec. 6). "
                      "The trajectories are full-model simulations from rest at the box's 64 corners and "
                      f"{f0.get('n_trajectories', 64) - 64} random parameters (seed {f0.get('seed', '-')}): when "
                      "they enter S_f (a float test) and, after that, the largest V / (V(t_in) exp(-2 alpha (t - "
                      "t_in))) and sigma drift; an observation, not a proof. The proof of the steps themselves (tubes "
                      "that end in S_f) follows the table.", "",
                      md_table([[f"{1e3 * f['x_pd']:g}", "yes" if f["ok"] else f"**no** ({f['reason']})"]
                                + ([f"{f['c_over_c_reduced']:.3g}", f"{f['alpha']:.3g}", f"{f['sigma_T'] / 1e6:.3g}",
                                    f"{f['drift_bound'] / 1e6:.3g}",
                                    f"{f['t_in'][0]:.3g}-{f['t_in'][1]:.3g}" if f["t_in"] else "-",
                                    f"{f['never_entered']} of {f['n_trajectories']}",
                                    f"{f['max_V_ratio_after_entry']:.4f}",
                                    f"{f['max_sigma_drift_after_entry'] / 1e3:.3g}",
                                    f"{f['max_abs_sigma'] / 1e3:.3g}", str(f["contradictions"])]
                                   if f["ok"] else ["-"] * 10)
                                for f in r["full_terminal"]],
                               ["step [mm]", "set proven", "c_f / c", "alpha [1/s]", "sigma_T [MPa]",
                                "drift bound [MPa]", "entry time [s]", "never entered", "max V ratio after entry",
                                "max sigma drift after entry [kPa]", "max abs sigma [kPa]", "contradictions"]), ""]
            for key in ("full_tubes", "full_tubes_zonotope"):
                ftb = r.get(key)
                if ftb:
                    lines += _full_tube_section(ftb, summary, out)
    lines += ["## Figures", ""]
    for f in summary["figures"]:
        if f.endswith(".png"):
            lines.append(f"![{Path(f).stem}]({_rel(f, out)})")
    lines += ["", "## Timings [s]", "", md_table([[k, f"{v:.1f}"] for k, v in t.items()], ["stage", "seconds"]), ""]
    (out / "report.md").write_text("\n".join(lines))


def write_summary(out, summary) -> None:
    """Write ``<out>/summary.json``."""
    (Path(out) / "summary.json").write_text(json.dumps(summary, indent=1, default=str))


def _full_tube_section(ftb: dict, summary: dict, out) -> list[str]:
    """The report's section of one full-model steps file (contraction engine, docs/steps.md Sec. 7, or zonotope
    engine, Sec. 9): how the tube is built, the file, the per-step table and the figures."""
    if ftb.get("engine") == "zonotope":
        how = ("A zonotope tube of the full model by conservative linearization (outward-rounded, the parameters as "
               "states) from rest, for every constant parameter of the box, in the coordinates (x_p, v_p, P_L, x_v, "
               "v_v, x_c, psi = sigma - rho(x_p) P_L), into the terminal set S_psi = {V <= c_f, |psi| <= psi_T} "
               "(docs/steps.md Sec. 9.1: a band on psi, whose drift bound is smaller than sigma's); the step is "
               "certified at the first check time T at which the zonotope lies in S_psi (decided exactly). "
               "`certify steps --model full --engine zonotope`")
    else:
        how = ("A rigorous tube of the full model from rest, for every constant parameter of the box, in the "
               "coordinates (x_p, v_p, P_L, x_v, v_v, x_c, psi = sigma - rho(x_p) P_L): the first eight states "
               "contract in a metric, psi is a second block that only has to stay bounded (a two-block comparison "
               "system, docs/steps.md Sec. 7); the step is certified at the first check time T at which the tube's "
               f"box lies in S_f (decided exactly). `certify steps --model full` (defect grid "
               f"{ftb.get('defect_split', 1)})")
    lines = [f"### The full model's steps proven by tubes ({ftb['box']}, {ftb.get('engine', 'contraction')} engine)",
             "", how + f" wrote the file `{_rel(ftb['path'], out)}` (status `{ftb['status']}`), re-verified when it "
             "was loaded: the terminal set re-derived exactly from the stored P, decay rate and level, every tube re-run "
             "(`certify steps FILE` does it again).", "",
             md_table([[f"{1e3 * x['x_pd']:g}", "yes" if x["certified"] else f"**no** ({x['reason']})",
                        f"{x['T']:.3g}" if x["certified"] else "-",
                        f"{x['c']:.3g}" if x.get("c") is not None else "-",
                        f"{x['alpha']:.3g}" if x.get("alpha") is not None else "-",
                        f"{x['band']} {x['band_T'] / 1e6:.3g}" if x.get("band_T") is not None else "-",
                        f"{x['boxes']} of {x['records']}", f"{x['seconds']:.0f}"] for x in ftb["rows"]],
                      ["step [mm]", "certified", "T [s]", "c_f", "alpha [1/s]", "entry band [MPa]",
                       "certified boxes of tree nodes", "box solves [s]"]), ""]
    if ftb.get("plots"):
        lines += [f"Each certified step's tube against 8 full-model trajectories at random parameters of the "
                  f"box (seed {summary.get('seed', '-')}; an observation, not part of the proof): samples "
                  f"outside the tube: {ftb.get('outside', 0)}"
                  + (" -- **A CONTRADICTION: a bug or a finding**" if ftb.get("outside") else "") + ".",
                  ""] + [f"![full-model tube]({_rel(pth, out)})" for pth in ftb["plots"]] + [""]
    return lines
