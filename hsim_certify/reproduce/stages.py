"""The stages of the main job that compute: audit, certificates, coverage, Monte Carlo, region of attraction.

:func:`reproduce` records in ``summary["stages"]`` every stage with its status (``complete``,
``incomplete`` or ``not run``) and, unless complete, why; the report's verdict table names them.
"""
from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hsim.io import code_version
from hsim_certify.reproduce.report import fmt, write_report, write_summary

__all__ = ["reproduce", "MAX_BOXES", "ROA_COVERS", "RoaCover", "check_roa_covers"]

#: Count budget of every coverage stage of the main job [box solves]. The stages need 1 (Table 3),
#: 17 and 11 (Table 4 at 11 mm, Table 3 at 6 mm) and, in the smaller region of :data:`ROA_COVERS`, 5 and 11
#: (Table 4 at 12 mm, Table 3 at 7 mm) box solves (docs/roa.md Sec. 8); the budget only guards
#: against a configuration that partitions without end. A count, not a time: the main job gives the
#: same answer on a slow or loaded machine.
MAX_BOXES = 64


@dataclass(frozen=True)
class RoaCover:
    """One ROA-targeted coverage of the main job (``certify cover --roa-step``): the box ``ranges`` (``"table3"`` or
    ``"table4"``), the step ``step`` [m] every box must prove from rest, and the validity region: ``xp`` [m] (the
    x_p interval) and ``pl_frac`` [-] (``|P_L| <= pl_frac P_s``); None takes the paper's (Sec. 3.3:
    ``|x_p| <= 0.05 m``, 2/3)."""

    ranges: str
    step: float
    xp: tuple | None = None
    pl_frac: float | None = None

    @property
    def region_config(self) -> dict:
        """The :class:`certify.cover.CoverConfig` fields of the region (empty: the paper's)."""
        return {k: v for k, v in (("xp", self.xp), ("pl_frac", self.pl_frac)) if v is not None}

    def region(self):
        """The validity region (:class:`certify.model.sector.Region`), the paper's where a field is None."""
        from certify.model.sector import Region

        paper = Region()
        return Region(paper.xp if self.xp is None else self.xp,
                      paper.pl_frac if self.pl_frac is None else self.pl_frac)

    def _where(self):
        """``(x_p part, f)`` of the region's name, or None in the paper's region."""
        if not self.region_config:
            return None
        r = self.region()
        (lo, hi), f = r.xp, r.pl_frac
        return (hi, None) if lo == -hi else (lo, hi), f

    @property
    def key(self) -> str:
        """File stem: ``<ranges>_roa`` in the paper's region, else with the region, e.g. ``table4_roa_x30_f50``."""
        where = self._where()
        if where is None:
            return f"{self.ranges}_roa"
        (a, b), f = where
        xs = f"{1e3 * a:g}" if b is None else f"{1e3 * a:g}_{1e3 * b:g}"
        return f"{self.ranges}_roa_x{xs}_f{100 * f:g}".replace(".", "p").replace("-", "m")

    @property
    def label(self) -> str:
        """The report's name of the coverage."""
        where = self._where()
        text = ""
        if where is not None:
            (a, b), f = where
            xs = f"|x_p| <= {a:g} m" if b is None else f"{a:g} <= x_p <= {b:g} m"
            text = f", region {xs}, |P_L| <= {f:g} P_s"
        return (f"{self.ranges.replace('table', 'Table ')} coverage, P(theta) designed for {1e3 * self.step:g} mm"
                f"{text} (docs/roa.md Sec. 8)")


#: The ROA-targeted coverages of the main job (docs/roa.md Sec. 8): in the paper's region the largest steps measured
#: to be certified by a few boxes (the frozen-corner bounds there are 11.17 / 6.65 mm), and in the smaller region
#: |x_p| <= 0.03 m, |P_L| <= 0.5 P_s issue 14's 12 mm (Table 4) and 7 mm (Table 3), above those bounds (docs/roa.md
#: Sec. 5: the region sweep of the worst corners). About 4 minutes together on 2 workers.
ROA_COVERS = (RoaCover("table4", 0.011), RoaCover("table3", 0.006),
              RoaCover("table4", 0.012, (-0.03, 0.03), 0.5), RoaCover("table3", 0.007, (-0.03, 0.03), 0.5))


def check_roa_covers(covers, what: str = "`roa_cover`") -> tuple:
    """``covers`` (:class:`RoaCover`) as a tuple, each box and region at most once (they share a file), else
    ``ValueError`` naming both."""
    seen = {}
    for rc in covers:
        if not isinstance(rc, RoaCover):
            raise ValueError(f"{what}: every entry must be a RoaCover(ranges, step, xp, pl_frac), got {rc!r}")
        if rc.key in seen:
            raise ValueError(f"{what}: {seen[rc.key]!r} and {rc!r} are the same box in the same region (one file, "
                             f"{rc.key}.h5); give each box and region one step")
        seen[rc.key] = rc
    return tuple(covers)


def reproduce(out_dir="runs/paper", *, n=2000, seed=1, workers=2, max_boxes=MAX_BOXES, time_budget=None,
              fresh=False, progress=True, log=print, roa_cover=None, tube_boxes=None,
              full_tube_rel=None, full_tube_split=None, tube_steps=None) -> dict:
    """Run the main job; returns a summary dict (also written as ``<out>/summary.json``).

    ``n`` random Monte Carlo samples of Table 3 (``seed``, also the seed of the trajectories of
    the ROA figure), ``workers`` Dask workers of the coverage stages. ``max_boxes``: count budget
    of each coverage stage (box solves, :data:`MAX_BOXES`). ``time_budget``: optional time budget
    of each coverage stage [s] (default None: none); a stage it stops is reported as "incomplete:
    stopped by its time budget; rerun to resume". ``roa_cover``: the ROA-targeted coverages, a sequence
    of :class:`RoaCover` (default :data:`ROA_COVERS`; ``()`` runs none).
    ``tube_boxes``: keys of :data:`STEP_BOXES` for the reachable-tube stage (default all; ``[]`` none).
    ``full_tube_rel``, ``full_tube_split``: relative half-width of the box of the full model's tubes and their
    defect grid (default :data:`FULL_TUBE_REL`, :data:`FULL_TUBE_SPLIT`). ``tube_steps``: the steps x_pd [m] the
    reachable-tube stage proves (default the Monte Carlo steps, Fig. 2's).
    """
    from hsim.model.params import range_box_volume_fraction

    roa_cover = ROA_COVERS if roa_cover is None else check_roa_covers(roa_cover)     # before anything runs
    out = Path(out_dir)
    if fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    timings = {}
    summary = {"seed": seed, "n": n, "version": code_version(), "max_boxes": max_boxes, "time_budget_s": time_budget}

    t0 = time.perf_counter()
    findings = audit(out)
    timings["audit"] = time.perf_counter() - t0
    summary["audit"] = {"n_findings": len(findings), "n_not_holding": sum(1 for f in findings if not f["holds"])}
    log(f"[reproduce] audit: {len(findings)} findings ({timings['audit']:.1f} s)")

    t0 = time.perf_counter()
    certs = common_p_certificates(out, log)
    timings["certificates"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cover_info = coverage(out, workers=workers, time_budget=time_budget, max_boxes=max_boxes, progress=progress)
    log(f"[reproduce] coverage of Table 3: {cover_info['status']}, volume fraction {cover_info['coverage']:.6g}"
        f"{'; ' + cover_info['incomplete'] if cover_info['incomplete'] else ''} ({time.perf_counter() - t0:.1f} s)")
    timings["coverage"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cfg, s3, res, figs = monte_carlo_table3(out, certs, cover_info, n=n, seed=seed, progress=progress)
    timings["mc_table3"] = time.perf_counter() - t0
    log(f"[reproduce] Monte Carlo Table 3: {s3['verdicts']} ({timings['mc_table3']:.1f} s)")

    t0 = time.perf_counter()
    s4 = monte_carlo_table4_paper(out, certs, n=n, seed=seed, progress=progress)
    timings["mc_table4_paper"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    roa, roa_fig = region_of_attraction(out, certs, cover_info, log, steps=cfg.steps, workers=workers,
                                        progress=progress, roa_cover=roa_cover, max_boxes=max_boxes,
                                        time_budget=time_budget, seed=seed)
    timings["roa"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    steps_rows = step_certificates(out, steps=cfg.steps if tube_steps is None else list(tube_steps), workers=workers, progress=progress, seed=seed,
                                   boxes=tube_boxes, full_rel=full_tube_rel, full_split=full_tube_split)
    timings["steps"] = time.perf_counter() - t0
    for r in steps_rows:
        log(f"[reproduce] steps by reachable tubes, {r['box']}: {r['status']} "
            + ", ".join(f"{1e3 * s['x_pd']:g} mm {'yes' if s['certified'] else 'no'}" for s in r["steps"]))

    timings["total"] = time.perf_counter() - t_start
    summary.update({"timings_s": timings, "mc_table3": s3, "mc_table4_paper_cert": s4, "figures": figs, "roa": roa,
                    "roa_figure": roa_fig, "steps_tubes": steps_rows,
                    "stages": stage_record(cover_info, s3, s4, roa, roa_cover),
                    "certificates": {k: {"path": str(p), "status": c.status, "decay_rate": c.decay_rate,
                                         "reason": c.reason, "preset": c.preset} for k, (p, c) in certs.items()},
                    "coverage": cover_info, "mc_config": {"rtol": cfg.rtol, "t_end": cfg.t_end, "n_eval": cfg.n_eval,
                                                          "steps": list(cfg.steps), "method": cfg.method}})
    write_report(out, summary, findings, certs, cover_info, res, range_box_volume_fraction)
    write_summary(out, summary)
    return summary


def stage_record(cover_info: dict, s3: dict, s4: dict | None, roa: list[dict], roa_cover: dict) -> list[dict]:
    """Every stage of the main job: ``{"stage", "status", "why"}`` with status ``complete``,
    ``incomplete`` (stopped by a budget, or trajectories that failed to integrate) or ``not run``;
    ``why`` is empty for a complete stage."""
    def rec(stage, why="", status=None):
        return {"stage": stage, "status": status or ("incomplete" if why else "complete"), "why": why}

    def failed(s):
        return "" if not s["n_failed"] else (f"{s['n_failed']} of {s['n_trajectories']} trajectories failed to "
                                             "integrate (" + ", ".join(f"{k} {v}" for k, v in s["failed"].items())
                                             + ")")

    rows = [rec("audit of the paper"), rec("common-P certificates (Eq. 32)"),
            rec("coverage of Table 3", cover_info["incomplete"]),
            rec("Monte Carlo over Table 3", failed(s3))]
    rows.append(rec("Monte Carlo over Table 4 against the paper's certificate",
                    "the paper-preset Table 4 certificate is not certified", "not run") if s4 is None
                else rec("Monte Carlo over Table 4 against the paper's certificate", failed(s4)))
    rows += [rec(f"region of attraction: {r['certificate']}", r["incomplete"]) for r in roa]
    if not roa_cover:
        rows.append(rec("ROA-targeted coverages", "none requested (--roa-cover none)", "not run"))
    return rows


@dataclass(frozen=True)
class StepBox:
    """One parameter box of the tube stage: its report ``label``, the ``key`` of its file and figures, the count
    budget ``max_boxes`` of its trees [box solves per step], the smallest split side ``min_width`` (a fraction of the
    root's; ``certify.steps.run.run_steps``), and its tube ``engine`` and terminal fractions ``pl_frac``."""

    label: str
    key: str
    max_boxes: int
    min_width: float | None = None
    engine: str = "contraction"
    pl_frac: float | tuple | None = None

    def box(self) -> dict:
        from certify.roa.design import relative_box
        from hsim.model.params import ranges

        return relative_box(0.005) if self.key == "nominal_0p5pct" else ranges(self.key)

    def options(self):
        from certify.steps import StepOptions

        return StepOptions(engine=self.engine, **({} if self.pl_frac is None else {"pl_frac": self.pl_frac}))


#: Parameter boxes of the tube stage: the +-0.5 % box around nominal (contraction engine, certified) and Table 4,
#: partitioned with the zonotope engine into terminal sets of the largest f with a common P over each box and, where
#: the tube misses it, a P shaped for the tube's error (docs/steps.md Sec. 8.1; Table 4 used 31 / 127 / 141 box
#: solves in the measured run).
STEP_BOXES = (StepBox("+-0.5 % box around nominal", "nominal_0p5pct", 8),
              StepBox("Table 4 (zonotope engine, partitioned)", "table4", 600, 1.0 / 16.0, "zonotope",
                      (0.9, 0.8, 0.7, 0.6, 0.5, 0.4)))


def step_certificates(out: Path, *, steps, workers, progress, seed, boxes=None, full_rel=None,
                      full_split=None) -> list[dict]:
    """The Fig. 2 steps proven by reachable tubes into a terminal set (``certify steps``, docs/steps.md);
    ``boxes``: keys of :data:`STEP_BOXES` (default all); ``full_rel``, ``full_split``: the full model's tube box
    and defect grid (default :data:`FULL_TUBE_REL`, :data:`FULL_TUBE_SPLIT`)."""
    from certify.steps import run_steps
    from hsim_certify.steps_plot import plot_steps

    rows = []
    for sb in STEP_BOXES:
        key = sb.key
        if boxes is not None and key not in boxes:
            continue
        box = sb.box()
        path = out / "steps" / f"steps_{key}.h5"
        path.parent.mkdir(parents=True, exist_ok=True)
        opts = sb.options()
        cert = run_steps(box, list(steps), path, workers=workers, progress=progress, max_boxes=sb.max_boxes,
                         min_width=sb.min_width, opts=opts)
        plots, outside = plot_steps(cert, out / "figures" / "steps" / key, seed=seed) if cert.coverage > 0 else ([], 0)
        rows.append({"box": sb.label, "engine": opts.engine, "path": str(path), "status": cert.status,
                     "coverage": cert.coverage,
                     "steps": cert.step_summary(), "failures": cert.extra.get("failures", []), "plots": plots,
                     "outside": outside,
                     "seconds": [float(cert.rec_head[i, 7]) for i in range(len(cert.rec_head))]})
        if key == "nominal_0p5pct":      # the full model: its terminal set (proven) and its steps (simulated)
            rows[-1]["full_terminal"] = [full_terminal_evidence(box, s, seed=seed) for s in steps]
            rows[-1]["full_tubes"] = full_tube_certificates(
                out, steps, FULL_TUBE_REL if full_rel is None else full_rel,
                FULL_TUBE_SPLIT if full_split is None else full_split, workers=workers, progress=progress, seed=seed)
            rows[-1]["full_tubes_zonotope"] = full_zonotope_certificates(out, steps, workers=workers,
                                                                         progress=progress, seed=seed)
    return rows


#: Relative half-width of the box on which the main job proves the full model's steps by tubes (docs/steps.md Sec. 7).
FULL_TUBE_REL = 0.005
#: The defect grid of the full model's tubes (StepOptions.defect_split): the +-0.5 % box's 40 mm step needs 2
#: as one box (with 1 it fails, max(V / c_f, |sigma| / sigma_T) = 5.4 at 1 s, and both k_sp halves miss at 1.12).
FULL_TUBE_SPLIT = 2
#: Count budget of the full model's trees [box solves per step].
FULL_TUBE_MAX_BOXES = 4


def full_tube_certificates(out: Path, steps, rel: float = FULL_TUBE_REL, defect_split: int = FULL_TUBE_SPLIT, *,
                           workers: int = 0, progress: bool = False, seed: int = 1) -> dict:
    """The full model's Fig. 2 steps by a rigorous two-block tube into its terminal set (``certify steps --model
    full``, :func:`certify.steps.run_steps`; docs/steps.md Sec. 7) on the box of every side ``x (1 +- rel)``, with
    the defect grid ``defect_split``, written to ``<out>/steps/steps_full_<rel>.h5`` (re-verified on load) and
    one figure per certified step against full-model trajectories (``seed``; samples outside the tube are counted:
    ``outside``)."""
    from certify.roa.design import relative_box
    from certify.steps import StepOptions, run_steps
    from hsim_certify.steps_plot import plot_steps

    box = relative_box(rel)
    path = out / "steps" / f"steps_full_{rel:g}.h5"
    path.parent.mkdir(parents=True, exist_ok=True)
    cert = run_steps(box, list(steps), path, opts=StepOptions(model="full", defect_split=int(defect_split)),
                     workers=workers, progress=progress, max_boxes=FULL_TUBE_MAX_BOXES)
    plots, outside = plot_steps(cert, out / "figures" / "steps" / "full", seed=seed) if cert.coverage > 0 else ([], 0)
    return {"box": f"+-{100 * rel:g} % box around nominal", "rel": rel, "defect_split": int(defect_split),
            "engine": "contraction", "path": str(path), "status": cert.status, "rows": _full_rows(cert),
            "plots": plots, "outside": outside}


def _full_rows(cert) -> list[dict]:
    """Per step of a full-model steps file: certified, boxes, T, the box solves' time and, for a certified box, its
    terminal set's level c, decay rate alpha and entry band (``band``: "sigma" or "psi", ``band_T`` [Pa])."""
    rows = []
    for st in cert.step_summary():
        s = st["x_pd"]
        ids = cert.record_ids(s)
        good = cert.record_ids(s, verified=True)
        row = {"x_pd": s, "certified": st["certified"], "boxes": st["boxes"], "records": st["records"],
               "T": st["T"][1] if st["T"] else None, "seconds": sum(float(cert.rec_head[i, 7]) for i in ids),
               "reason": "; ".join(f["reason"] for f in cert.extra.get("failures", []) if f["x_pd"] == s)}
        if good:
            term = cert.terminal({n: 0.5 * sum(v) for n, v in cert.record(good[0])["theta"].items()}, s)
            row.update(c=term["c"], band=term["band"], band_T=term[f"{term['band']}_T"], alpha=term["alpha"])
        rows.append(row)
    return rows


#: The full model with the zonotope engine in the main job (docs/steps.md Sec. 9): the box around Table 4's centre
#: with every side 1/4 of Table 4's, its terminal fractions and count budget [box solves per step].
FULL_ZONO_FRAC, FULL_ZONO_PL_FRAC, FULL_ZONO_MAX_BOXES = 0.25, (0.9, 0.8, 0.6, 0.4), 4


def full_zonotope_certificates(out: Path, steps, *, workers: int = 0, progress: bool = False, seed: int = 1) -> dict:
    """The full model's Fig. 2 steps with the zonotope engine into the psi-banded terminal set (``certify steps
    --model full --engine zonotope``; docs/steps.md Sec. 9) on the box around Table 4's centre with sides
    :data:`FULL_ZONO_FRAC` of Table 4's, written to ``<out>/steps/steps_full_zonotope_table4_quarter.h5``
    (re-verified on load) with one figure per certified step (``seed``; samples outside the tube: ``outside``)."""
    from certify.steps import StepOptions, run_steps
    from hsim.model.params import centre_box, nominal, ranges
    from hsim_certify.steps_plot import plot_steps

    box = centre_box(ranges("table4"), FULL_ZONO_FRAC)
    base = nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})
    path = out / "steps" / "steps_full_zonotope_table4_quarter.h5"
    path.parent.mkdir(parents=True, exist_ok=True)
    cert = run_steps(box, list(steps), path, base=base, workers=workers, progress=progress,
                     opts=StepOptions(model="full", engine="zonotope", pl_frac=FULL_ZONO_PL_FRAC),
                     max_boxes=FULL_ZONO_MAX_BOXES)
    plots, outside = (plot_steps(cert, out / "figures" / "steps" / "full_zonotope", seed=seed) if cert.coverage > 0
                      else ([], 0))
    return {"box": f"the box around Table 4's centre with sides {FULL_ZONO_FRAC:g} of Table 4's", "engine": "zonotope",
            "path": str(path), "status": cert.status, "rows": _full_rows(cert), "plots": plots, "outside": outside}


#: Random parameters (besides the 64 corners) of the full-model evidence for the full terminal set, and its horizon [s].
FULL_TERMINAL_SAMPLES, FULL_TERMINAL_T_END = 64, 2.0


def full_terminal_evidence(box: dict, x_pd: float, *, n: int = FULL_TERMINAL_SAMPLES,
                           t_end: float = FULL_TERMINAL_T_END, seed: int = 1) -> dict:
    """The full model's terminal set for ``box`` and the step ``x_pd`` [m]
    (:func:`certify.steps.terminal.full_terminal`, exact; docs/steps.md Sec. 6), and the evidence of the full model from rest (hsim, rtol 1e-9, ``t_end`` [s]) at
    the box's 64 corners and ``n`` uniform random parameters (``seed``): the first output time at which each
    trajectory is in the set (a float test), and whether V's decay and sigma's drift after it obey the theorem
    (``contradictions`` counts the trajectories that do not: a bug or a finding)."""
    import itertools

    import numpy as np

    from certify.steps import terminal as term
    from hsim.model.controller import qft
    from hsim.model.params import UNCERTAIN, nominal
    from hsim.simulation import simulate_batch

    base, ctrl = nominal(), qft()
    ft = term.full_terminal(box, x_pd, base=base, controller=ctrl)
    row = {"x_pd": float(x_pd), "ok": ft.ok, "reason": ft.reason}
    if not ft.ok:
        return row
    rng = np.random.default_rng(seed)
    thetas = [{k: box[k][b] for k, b in zip(UNCERTAIN, bits)} for bits in itertools.product((0, 1), repeat=6)]
    thetas += [{k: float(rng.uniform(*box[k])) for k in UNCERTAIN} for _ in range(int(n))]
    samples = {k: np.array([th[k] for th in thetas]) for k in UNCERTAIN}
    t = np.linspace(0.0, t_end, int(round(t_end * 1000)) + 1)
    res = simulate_batch(samples, x_pd, t_end, t_eval=t, model="full", rtol=1e-9, base=base, controller=ctrl)
    P, c, alpha = np.array(ft.P), float(ft.c), float(ft.alpha)
    s_T, drift = float(ft.sigma_T), float(ft.drift)
    t_in, bad, never, worst_v, worst_s = [], 0, 0, 0.0, 0.0
    for i, th in enumerate(thetas):
        Y = res.x[i]
        E = np.column_stack([Y[:, 0] - x_pd, Y[:, 1], Y[:, 2] - Y[:, 3] - th["k"] * x_pd / base.A, Y[:, 4:]])
        V = np.einsum("ti,ij,tj->t", E, P, E)
        sig = Y[:, 2] + Y[:, 3] - th["Ps"] - base.Pr
        inside = np.flatnonzero((V <= c) & (np.abs(sig) <= s_T))
        if inside.size == 0:
            never += 1
            continue
        k = int(inside[0])
        t_in.append(float(t[k]))
        ratio = V[k:] / (V[k] * np.exp(-2.0 * alpha * (t[k:] - t[k])))
        ds = np.abs(sig[k:] - sig[k])
        worst_v, worst_s = max(worst_v, float(np.max(ratio))), max(worst_s, float(np.max(ds)))
        bad += int(np.max(ratio) > 1.0 + 1e-6 or np.max(ds) > drift)
    sig_all = res.x[:, :, 2] + res.x[:, :, 3] - samples["Ps"][:, None] - base.Pr
    row.update({"c_over_c_reduced": float(ft.c / ft.c_reduced), "alpha": alpha, "sigma_T": s_T,
                "drift_bound": drift, "n_trajectories": len(thetas), "seed": int(seed), "t_end": float(t_end),
                "never_entered": never, "t_in": [min(t_in), max(t_in)] if t_in else None,
                "max_V_ratio_after_entry": worst_v, "max_sigma_drift_after_entry": worst_s, "contradictions": bad,
                "max_abs_sigma": float(np.nanmax(np.abs(sig_all)))})
    return row


def audit(out: Path) -> list[dict]:
    """1. The audit of the paper's printed numbers (``<out>/audit``)."""
    from certify.audit import run_audit
    return run_audit(out / "audit")


def common_p_certificates(out: Path, log) -> dict:
    """2. Common-P certificates, saved under ``<out>/cert`` and re-loaded: name -> (path, certificate)."""
    import certify
    from certify.lmi import certify_cqlf
    from certify.model.tsmodel import qft_vertices
    from hsim.model.params import UNCERTAIN, nominal, ranges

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
        log(f"[reproduce] {name}: {cert.status} (decay rate {fmt(cert.decay_rate)} 1/s) {cert.reason}")
    return certs


def coverage(out: Path, *, workers, time_budget, max_boxes, progress) -> dict:
    """3. The coverage of Table 3 by parameter-dependent certificates (``<out>/cover/table3.h5``)."""
    from hsim_certify.reproduce.coverage import reproduce_coverage
    return reproduce_coverage(out / "cover" / "table3.h5", ranges_spec="table3", preset="physical", workers=workers,
                              time_budget=time_budget, max_boxes=max_boxes, progress=progress,
                              maps_dir=out / "cover")


def monte_carlo_table3(out: Path, certs: dict, cover_info: dict, *, n, seed, progress):
    """4. Monte Carlo over Table 3 with the physical certificates, and its figures.

    Returns (configuration, summary, results, figure files).
    """
    from certify.lookup import CertificateSet
    from hsim import ensemble, plots
    from hsim.model.params import ranges

    use = []
    if cover_info["status"] == "certified":
        use.append(Path(cover_info["out"]))
    use += [p for name, (p, c) in certs.items() if c.status == "certified" and c.preset == "physical"]
    cfg = ensemble.MCConfig(ranges=ranges("table3"), n=n, seed=seed, range_spec="table3")
    mc_dir = out / "mc_table3"
    if mc_dir.exists():
        shutil.rmtree(mc_dir)
    s3 = ensemble.run(cfg, mc_dir, certificates=CertificateSet.from_paths(use), progress=progress)
    res = ensemble.load_results(s3["out"])
    figs = (plots.plot_fig2(res, out / "figures" / "fig2") + plots.plot_lyapunov(res, out / "figures" / "lyapunov")
            + plots.plot_histograms(res, out / "figures" / "metrics")
            + plots.plot_samples(res, out / "figures" / "samples"))
    return cfg, s3, res, figs


def monte_carlo_table4_paper(out: Path, certs: dict, *, n, seed, progress) -> dict | None:
    """4b. Table 4 against the paper-preset certificate (what the paper's P claims physically); None if that
    certificate is not certified."""
    from certify.lookup import CertificateSet
    from hsim import ensemble
    from hsim.lyapunov import EXIT_NAMES
    from hsim.model.params import ranges

    path, cert = certs["qft_table4_paper"]
    if cert.status != "certified":
        return None
    cfg4 = ensemble.MCConfig(ranges=ranges("table4"), n=max(100, n // 10), seed=seed, range_spec="table4", store=10)
    d4 = out / "mc_table4_paper_cert"
    if d4.exists():
        shutil.rmtree(d4)
    s4 = ensemble.run(cfg4, d4, certificates=CertificateSet.from_paths([path]), progress=progress)
    r4 = ensemble.load_results(s4["out"])
    codes, counts = np.unique(r4["exit_code"], return_counts=True)
    s4["exit_bounds"] = {EXIT_NAMES[int(c)]: int(k) for c, k in zip(codes, counts)}
    t_exit = r4["exit_time"][np.isfinite(r4["exit_time"])]
    s4["exit_time_max"] = float(t_exit.max()) if t_exit.size else None
    return s4


def region_of_attraction(out, certs, cover_info, log, *, steps, workers=2, progress=False, roa_cover=None,
                         max_boxes=MAX_BOXES, time_budget=None, seed=1) -> tuple[list[dict], dict]:
    """5. Largest certified step (exact, reduced model) for the certificates of this run, an ROA-designed P
    at the nominal point and ROA-targeted coverages; ``steps`` [m] (those of the Monte Carlo, Fig. 2) are
    decided one by one.

    Returns the rows and the ROA figure of the nominal ROA-designed P (:func:`roa_figure`)."""
    import certify
    from hsim_certify.reproduce.coverage import reproduce_roa_coverage
    from certify.roa import analyze, design_roa, nominal_ranges
    rows = []
    items = [(name, path, "") for name, (path, c) in certs.items() if c.status == "certified"]
    if cover_info["status"] in ("certified", "partial"):
        items.append(("coverage of Table 3", Path(cover_info["out"]), cover_info["incomplete"]))
    design = design_roa(nominal_ranges())
    dpath = out / "cert" / "roa_nominal_designed.h5"
    certify.save(design.certificate, dpath)
    items.append(("nominal point, P designed for the largest step (Boyd et al. 1994, Sec. 5.2)", dpath, ""))
    for rc in roa_cover or ():
        path = out / "cover" / f"{rc.key}.h5"
        info = reproduce_roa_coverage(path, rc.ranges, rc.step, workers=workers, time_budget=time_budget,
                                      max_boxes=max_boxes, progress=progress, **rc.region_config)
        why = "" if info["certified"] else f" - why not: {info['incomplete'] or '; '.join(info['reasons'])}"
        log(f"[reproduce] ROA-targeted {rc.label}: {info['status']}, step certified: "
            f"{info['certified']} ({info['boxes']} boxes, {info['lmi_solves']} LMI solves, {info['seconds']:.1f} s)"
            f"{why}")
        items.append((rc.label, path, info["incomplete"]))
    fig = {}
    for name, path, incomplete in items:
        a = analyze(path)
        if path == dpath:
            fig = roa_figure(a, out / "figures" / "roa_nominal.png", steps=steps, seed=seed)
        rep = a.report(min(steps))
        rows.append({"certificate": name, "file": str(path), "max_step_m": a.max_step(1), "proof": bool(rep["proof"]),
                     "fig2_steps": {str(x): bool(a.ok(x)) for x in steps},
                     "bound_m": rep.get("quadratic_bound"), "incomplete": incomplete,
                     "reasons": list(rep["reasons"]), "coverage": a.coverage,
                     "parameters": "constant"})
        log(f"[reproduce] ROA {name}: largest certified step {a.max_step(1) * 1e3:.3f} mm (proof: {rep['proof']})"
            + (f" - {incomplete}" if incomplete else ""))
    return rows, fig


def roa_figure(analysis, path: Path, *, steps, seed) -> dict:
    """The certified sublevel sets of a common-P analysis on (x_p, P_L) with reduced-model trajectories of its
    largest certified step and of ``steps`` [m] (``certify roa --plot``, :func:`hsim_certify.roa_plot.plot_roa`).

    Returns ``path``, ``x_pd`` [m], ``c_star`` and the number of trajectories drawn and of the certified ones
    that contradict the certificate (V increasing or leaving the region; 0 expected). The trajectories are an
    observation, not part of the proof.
    """
    from hsim_certify.roa_plot import plot_roa

    # a parameter point (the nominal box) needs no random parameter points: n_traj = 0
    n_traj = 0 if all(lo == hi for lo, hi in analysis.ranges.values()) else 6
    res = plot_roa(analysis, path, n_traj=n_traj, seed=seed, extra_steps=list(steps))
    trajs = res["trajectories"]
    bad = [t for t in trajs if t["certified"] and (t["max_rel_increase"] > 1e-6 or not t["inside_region"])]
    return {"path": str(path), "x_pd": res["x_pd"], "c_star": res["c_star"], "seed": seed,
            "n_trajectories": len(trajs), "n_certified": sum(1 for t in trajs if t["certified"]),
            "n_contradicting": len(bad), "steps": [res["x_pd"], *map(float, steps)]}
