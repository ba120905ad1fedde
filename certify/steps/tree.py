"""The partition of a step certificate: boxes that fail are split, with certify cover's tree (:func:`run_tree`).

:class:`StepJob` is the step certificates' problem for :func:`certify.cover.run.run_tree` (resume, Dask,
count and time budgets, deterministic tree): one tree per step, the task :func:`step_box` certifies one box
(:func:`certify.steps.solve.certify_box`; the full model :func:`certify.steps.full.certify_full_box`) or names
the dimension to split. Split rule (a heuristic, recorded
as ``StepOptions.split_rule``): ``defect`` the side whose parameter alone gives the family the largest float
defect along the center (:func:`certify.steps.solve.split_scores`, divided by the square of the side's cells, ``StepOptions.cells``: the
error of a cell's family; when the box's metric does not contract even at its candidate Jacobians, the side whose
halving most lowers their worst measure, :func:`certify.steps.solve.metric_scores`; after a terminal-set failure:
``widest``),
``widest`` the widest side relative to its centre value; ties broken in the order of :data:`SPLIT_PRIORITY`;
a side narrower than ``min_width`` of the root's is not split; a box with no side left is ``undecided``.
"""
from __future__ import annotations

import hashlib
import json
import math

import numpy as np

from certify.steps.solve import StepOptions, certify_box

__all__ = ["StepJob", "step_box", "child_hint", "SPLIT_PRIORITY", "DEFAULT_MIN_WIDTH"]

_NAMES = ("Ps", "beta", "m", "d", "ksp", "k")
#: Tie-break order of the split rule (k_sp, beta and m widen the tube most: docs/steps.md Sec. 3).
SPLIT_PRIORITY = ("ksp", "beta", "m", "Ps", "k", "d")
#: Smallest side, as a fraction of the root's side, that is still split [-].
DEFAULT_MIN_WIDTH = 1.0 / 8.0


def _loop(payload):
    from hsim.model.controller import Controller
    from hsim.model.params import Params

    return Params(**payload["base"]), Controller.from_dict(payload["controller"]), StepOptions(**payload["options"])


def _split_dim(theta, root, min_width, scores=None):
    """The side to halve: the largest score (``scores``: name -> float, e.g. the defect scores), or without
    scores the widest side relative to its centre value; ties in SPLIT_PRIORITY order; None if no side is left."""
    best = None
    for nm in SPLIT_PRIORITY:
        lo, hi = theta[nm]
        rlo, rhi = root[nm]
        if not rhi > rlo or (hi - lo) < min_width * (rhi - rlo) * (1.0 - 1e-12):
            continue
        if scores is not None:
            val = float(scores[nm])
            val = val if math.isfinite(val) else math.inf    # a family that leaves the model: split that side
        else:
            c = 0.5 * abs(lo + hi)
            val = (hi - lo) / c if c > 0 else (hi - lo) / (rhi - rlo)
        if best is None or val > best[0] * (1.0 + 1e-9):
            best = (val, nm)
    return None if best is None else _NAMES.index(best[1])


def child_hint(rec: dict):
    """The metric a split node passes to its two children, ``(L, d, rate)`` (:func:`certify.tube.engine.propose`'s
    ``hint``), or None: a record of another status, or one that never had a metric (a terminal-set failure)."""
    if rec.get("status") != "split" or "L" not in rec:
        return None
    L, d, rate = np.asarray(rec["L"], dtype=np.float64), np.asarray(rec["d"], dtype=np.float64), rec.get("metric_rate")
    if rate is None or not (np.all(np.isfinite(L)) and np.all(np.isfinite(d)) and math.isfinite(float(rate))):
        return None
    return L, d, float(rate)


def step_box(payload: dict, level: int, index: int, theta: dict, threads: int = 0, hint=None) -> dict:
    """The tree task: certify the step on one box, or choose how to split it (a node record). ``hint``: the
    parent's metric (:func:`child_hint` of the parent's record, passed by ``run_tree``), which the box inherits
    when it suits it (docs/steps.md Sec. 4)."""
    base, controller, opts = _loop(payload)
    theta = {nm: (float(theta[nm][0]), float(theta[nm][1])) for nm in _NAMES}
    if opts.model == "full" and opts.engine == "contraction":
        from certify.steps.full import certify_full_box

        rec = certify_full_box(theta, payload["x_pd"], base=base, controller=controller, opts=opts, hint=hint)
    else:
        rec = certify_box(theta, payload["x_pd"], base=base, controller=controller, opts=opts, hint=hint)
    rec.update(level=int(level), index=int(index), theta=theta)
    scores = rec.pop("split_scores", None)
    basis = rec.pop("split_basis", "defect")
    if rec["status"] == "certified":
        return rec
    if scores is not None and basis == "defect":   # with cells: the error of a cell's family, 1 / m^2 of the side's
        scores = {nm: float(scores[nm]) / m ** 2 for nm, m in zip(_NAMES, opts.cells_of(theta))}
    d = _split_dim(theta, payload["ranges"], payload["min_width"], scores if opts.split_rule == "defect" else None)
    rec["status"] = "undecided" if d is None else "split"
    rec["split_dim"] = -1 if d is None else d
    return rec


class StepJob:
    """One step's tree (the :class:`certify.cover.run.CoverJob` protocol); ``others``: the records of the
    other steps, kept in the file when this tree rewrites it."""

    name = "steps"
    task = staticmethod(step_box)
    child_hint = staticmethod(child_hint)     # run_tree hands a split box's metric to its children

    def __init__(self, x_pd, ranges, *, base, controller, opts: StepOptions, steps, min_width=DEFAULT_MIN_WIDTH,
                 others=(), existing=()):
        if not (isinstance(min_width, float) and 0.0 < min_width <= 1.0):
            raise ValueError(f"`min_width` must be a fraction in (0, 1] [-], got {min_width!r}")
        self.x_pd = float(x_pd)
        self.ranges = {nm: (float(ranges[nm][0]), float(ranges[nm][1])) for nm in _NAMES}
        self.base, self.controller, self.opts, self.steps = base, controller, opts, list(steps)
        self.payload = {"x_pd": self.x_pd, "ranges": self.ranges, "base": base.to_dict(), "options": opts.to_dict(),
                        "min_width": float(min_width), "controller": controller.to_dict()}
        self.others = list(others)
        self.existing = list(existing)
        self.nodes = []

    def key(self) -> str:
        return hashlib.sha256(json.dumps(self.payload, sort_keys=True).encode()).hexdigest()

    def read_nodes(self, out) -> list:
        return [dict(r) for r in self.existing]

    def write(self, nodes: list, meta: dict, out) -> None:
        import certify.steps.file as _file
        from hsim.model import closed_loop as cl

        self.nodes = sorted(nodes, key=lambda r: (r["level"], r["index"]))
        recs = self.others + [dict(r, x_pd=self.x_pd) for r in self.nodes]
        _file.save(_file.pack(recs, steps=self.steps, ranges=self.ranges, base=self.base, controller=self.controller,
                        opts=self.opts, state_names=cl.state_names(self.opts.model, self.controller.order),
                        meta={"min_width": self.payload["min_width"], **{k: v for k, v in meta.items()
                                                                          if k in ("max_boxes", "time_budget")}}),
             out)

    def load(self, out):
        """Nothing: :func:`certify.steps.run.run_steps` re-verifies the file once, after the last step's tree (a
        load after every tree would re-run every earlier step's tubes again: the file grows step by step)."""
        return None

