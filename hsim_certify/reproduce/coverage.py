"""The coverage stages of the main job: run (or resume) a coverage, summarize it, and for the
ROA-targeted coverages confirm the step with the exact ROA analysis (:func:`certify.roa.analyze`).

They sit in the application because they combine two rooms of certify (the coverage driver and
the region-of-attraction analysis); certify.cover itself never imports certify.roa.
"""
from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path

from certify import roa as _roa
from certify.cover import ConfigMismatch, CoverConfig, incomplete_note, load_cover, run_cover

__all__ = ["reproduce_coverage", "reproduce_roa_coverage"]


def _run_or_replace(cfg: CoverConfig, out: Path, **kw):
    """:func:`run_cover`, resuming ``out``; a file of another configuration is replaced.
    Returns ``(result, restarted)``."""
    try:
        return run_cover(cfg, out, **kw), False
    except ConfigMismatch:
        return run_cover(cfg, out, restart=True, **kw), True


def reproduce_coverage(out, *, ranges_spec="table3", preset: str = "physical", workers: int = 2,
                       time_budget: float | None = None, max_boxes: int | None = 64, progress: bool = True,
                       maps_dir=None, scheduler: str | None = None, **config) -> dict:
    """The coverage run of the main job (``hsim reproduce``): run (or resume) and summarize.

    Parameters
    ----------
    out : path
        Coverage file. An existing file for the same configuration is resumed; one written
        for another configuration is replaced (recorded as ``"restarted"``).
    ranges_spec : str, path or mapping
        Covered box (default Table 3).
    preset : {"physical", "paper"}
    workers, time_budget, max_boxes, progress, scheduler
        As for :func:`run_cover` (``time_budget`` in seconds, None: none; ``max_boxes`` a count).
    maps_dir : path, optional
        Directory of the coverage map PNG (``<stem>_map.png``); default next to ``out``.
    **config
        Further :class:`CoverConfig` fields (defaults: those of ``certify cover``).

    Returns
    -------
    dict
        ``out``, ``status``, ``coverage``, ``counts``, ``lmi_solves``, ``seconds``,
        ``complete``, ``decay_rate_min``, ``decay_rate_max``, ``maps`` (list of PNG paths),
        ``preset``, ``ranges``, ``workers``, ``time_budget``, ``reason``, ``restarted``.
    """
    out = Path(out)
    cfg = CoverConfig.make(ranges_spec, preset=preset, **config)
    maps_dir = out.parent if maps_dir is None else Path(maps_dir)
    plot = maps_dir / f"{out.stem}_map.png"
    res, restarted = _run_or_replace(cfg, out, workers=workers, scheduler=scheduler, time_budget=time_budget,
                                     max_boxes=max_boxes, progress=progress, plot=plot)
    cert = load_cover(out)
    decays = [b.decay_rate for b in cert.boxes if b.status == "certified"]
    return {"out": str(out), "status": cert.status, "coverage": cert.coverage, "counts": cert.counts,
            "lmi_solves": cert.counts["lmi_solves"], "seconds": res.seconds, "complete": res.complete,
            "decay_rate_min": min(decays) if decays else None, "decay_rate_max": max(decays) if decays else None,
            "maps": [str(plot)], "preset": preset, "ranges": str(ranges_spec) if not isinstance(ranges_spec, Mapping)
            else {k: list(v) for k, v in cfg.ranges.items()}, "workers": scheduler or workers,
            "time_budget": time_budget, "max_boxes": max_boxes, "stopped_by": res.stopped_by,
            "incomplete": incomplete_note(res.stopped_by), "reason": cert.reason, "restarted": restarted,
            "p_coords": list(cfg.p_coords), "resumed_boxes": res.resumed, "scope": cert.scope()}


def reproduce_roa_coverage(out, ranges_spec="table4", step: float = 0.0105, *, workers: int = 2,
                           time_budget: float | None = None, max_boxes: int | None = 64, progress: bool = False,
                           scheduler: str | None = None, plot=None, **config) -> dict:
    """ROA-targeted coverage (``CoverConfig(roa_step=step)``), confirmed by :func:`certify.roa.analyze`.

    Runs (or resumes) the coverage of ``ranges_spec`` in which every box must certify the step
    ``step`` [m] from rest, then loads the file (exact PDLF and ROA re-verification) and runs the
    exact ROA analysis on it. The step is *certified* only if the loaded file is ``certified``
    with coverage 1 and ``analyze(file).ok(step)`` holds with ``proof`` True.

    Parameters
    ----------
    out : path
        Coverage file (an existing file for another configuration is replaced).
    ranges_spec : str, path or mapping
        Covered box (default Table 4).
    step : float
        Target step [m]; default 10.5 mm (Table 4: 1 box, 1 LMI solve, ~13 s on 2 workers; the main job runs
        11 mm: 9 boxes, 17 solves, ~110 s).
    workers, time_budget, max_boxes, progress, scheduler
        As for :func:`run_cover`.
    plot : path, optional
        Coverage map PNG.
    **config
        Further :class:`CoverConfig` fields (ROA defaults: ``p_coords =`` :data:`ROA_P_COORDS`,
        ``decay_steps = 0``, ``rule = "roa"``).

    Returns
    -------
    dict
        ``out``, ``status`` (of the loaded file), ``coverage``, ``step``, ``certified`` (the
        step is proven for the whole box), ``max_step`` (:meth:`certify.roa.RoaAnalysis.max_step`,
        exact, rounded down), ``proof``, ``reasons``, ``seconds``, ``boxes`` (certified),
        ``counts``, ``lmi_solves``, ``complete``, ``restarted``, ``config``.
    """
    t0 = time.perf_counter()
    out = Path(out)
    cfg = CoverConfig.make(ranges_spec, roa_step=step, **config)
    res, restarted = _run_or_replace(cfg, out, workers=workers, scheduler=scheduler, time_budget=time_budget,
                                     max_boxes=max_boxes, progress=progress, plot=plot)
    cert = load_cover(out)
    an = _roa.analyze(cert)
    ok = bool(an.proof and an.ok(step))
    return {"out": str(out), "status": cert.status, "coverage": cert.coverage, "step": float(step),
            "certified": ok, "max_step": an.max_step(1) if an.boxes else 0.0, "proof": bool(an.proof),
            "reasons": list(an.reasons), "seconds": time.perf_counter() - t0, "run_seconds": res.seconds,
            "boxes": cert.counts["certified"], "counts": cert.counts, "lmi_solves": cert.counts["lmi_solves"],
            "complete": res.complete, "restarted": restarted, "reason": cert.reason,
            "ranges": str(ranges_spec) if not isinstance(ranges_spec, Mapping)
            else {k: list(v) for k, v in cfg.ranges.items()},
            "config": cfg.to_dict(), "workers": scheduler or workers, "time_budget": time_budget,
            "max_boxes": max_boxes, "stopped_by": res.stopped_by, "incomplete": incomplete_note(res.stopped_by)}
