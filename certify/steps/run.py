"""Certify steps from rest over a parameter box: :func:`run_steps` (one record per step, resumable, Dask).

Each step gets a partition tree over the box (:mod:`certify.steps.tree`, certify cover's tree): a box whose
tube or terminal set fails is split; finished boxes are written at once (atomic rewrite), so an interrupted
run keeps them, and the same command resumes from a file of the same recipe (ranges, steps, options, loop,
minimum width). A failed box is reported with what makes it fail (time, state, radius).
"""
from __future__ import annotations

from pathlib import Path

from certify.steps.file import load
from certify.steps.solve import StepOptions, validate_steps

__all__ = ["run_steps", "validate_steps"]


def _recipe_matches(cert, steps, ranges, base, controller, opts) -> str:
    try:
        same = (cert.steps == steps and cert.box == {k: (float(a), float(b)) for k, (a, b) in ranges.items()}
                and cert.base == base and cert.controller == controller and cert.options == opts)
    except (KeyError, TypeError, ValueError) as exc:
        return f"its recipe cannot be read ({exc})"
    return "" if same else "it was written for other steps, ranges, options or loop"


def run_steps(ranges: dict, steps, out, *, base=None, controller=None, opts: StepOptions = StepOptions(),
              workers: int = 0, scheduler: str | None = None, progress: bool = True, restart: bool = False,
              max_boxes: int | None = None, time_budget: float | None = None, min_width: float | None = None):
    """Certify each step of ``steps`` [m] from rest for every constant theta in ``ranges`` (name -> (lo, hi), SI).

    One partition tree per step (:class:`certify.steps.tree.StepJob` on :func:`certify.cover.run.run_tree`):
    a box that fails is split until its sides reach ``min_width`` of the root's (default
    :data:`certify.steps.tree.DEFAULT_MIN_WIDTH`). ``max_boxes`` (a count: box solves per step) and
    ``time_budget`` [s] stop a tree early (its boxes stay pending; the same command resumes). Writes ``out``
    (kind ``steps``) after every batch and returns it loaded (re-verified). ``workers`` local Dask workers
    (0: in-process) or ``scheduler``.
    """
    from certify.cover.run import run_tree
    from certify.steps.tree import DEFAULT_MIN_WIDTH, StepJob
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    base = nominal() if base is None else base
    controller = qft() if controller is None else controller
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ValueError(f"`workers` must be an integer >= 0 (0: in-process) [worker processes], got {workers!r}")
    steps = validate_steps(list(steps), base)
    if opts.model == "full" and (float(base.alpha) != 1.0 or float(base.p_lam) != 0.0):
        raise ValueError(f"`base`: the full model's step certificate needs the double-rod actuator (alpha = 1) with the "
                         f"turbulent orifice law (p_lam = 0 Pa), got alpha = {base.alpha!r}, p_lam = {base.p_lam!r} "
                         "(docs/steps.md Sec. 6)")
    ranges = {k: (float(a), float(b)) for k, (a, b) in dict(ranges).items()}
    min_width = DEFAULT_MIN_WIDTH if min_width is None else float(min_width)
    out = Path(out)
    records = {s: [] for s in steps}
    if out.exists() and not restart:
        old = load(out, workers=max(1, workers))
        why = _recipe_matches(old, steps, ranges, base, controller, opts)
        if not why and old.extra.get("min_width", min_width) != min_width:
            why = "it was written with another --min-width"
        if why:
            raise ValueError(f"{out} exists and {why}; use --restart to overwrite it or choose another --out")
        reasons = {(f["x_pd"], tuple(f.get("node", (0, 0)))): f["reason"] for f in old.extra.get("failures", [])}
        for i in range(len(old.rec_head)):
            rec = old.record(i)
            if rec["status"] == "certified" and not old.is_verified(i):
                rec = {k: rec[k] for k in ("x_pd", "level", "index", "theta")} | {"status": "pending"}
            rec.setdefault("reason", reasons.get((rec["x_pd"], (rec["level"], rec["index"])), ""))
            records[rec["x_pd"]].append(rec)
    for s in steps:
        others = [r for s2 in steps if s2 != s for r in records[s2]]
        job = StepJob(s, ranges, base=base, controller=controller, opts=opts, steps=steps, min_width=min_width,
                      others=others, existing=records[s])
        run_tree(job, out, workers=workers, scheduler=scheduler, time_budget=time_budget, max_boxes=max_boxes,
                 progress=progress, restart=False, desc=f"certify steps {1e3 * s:g} mm")
        records[s] = [dict(r, x_pd=s) for r in job.nodes]
    return load(out, workers=max(1, workers))
