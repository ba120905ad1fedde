"""Which cheap predictor ranks the ``resolve`` rule's split dimensions the way its scoring SDPs do?

The ``resolve`` rule of ``certify cover --roa-step`` (certify.cover.split) re-solves the ROA SDP on both
halves of every splittable dimension (12 SDPs for Table 3 / 4) and halves the dimension with the smallest
solver gamma on its better half; that scoring is about 2/3 of a coverage run's time (docs/roa.md Sec. 8).
A cheaper predictor that puts the scoring's choice among its first k dimensions would let the rule score
k dimensions instead of six. This script runs one in-process coverage (rule ``resolve``, ``solver_tol``
1e-5) under a time budget and logs, at every split, the resolve scores of every candidate, the free float
estimate of the ``roa`` rule (:func:`certify.cover.split._roa_split_scores`, the box's own P on each half)
and the box. It then reports, for two predictors, how often the scoring's choice is among the predictor's
first k = 1, 2, 3 dimensions:

* ``roa``: the ``roa`` rule's float estimate of the certified step on the worse half (larger first);
* ``parent``: the parent box's own resolve ranking (its scores, better half first), the parent being the
  logged box this one is a half of.

Nothing here changes a status: the scoring only shapes the tree. Usage::

    python -m scripts.bench.split_predictors [--ranges table4] [--step 0.012] [--budget 400] [--out runs/bench]

-> ``runs/bench/split_predictors_<ranges>.{json,md}`` (the budget in seconds, one process).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def _parent(box, boxes):
    """Index of the logged box of which ``box`` is one half (one side halved, the others equal), or None."""
    for j, b in enumerate(boxes):
        diff = [n for n in box if tuple(box[n]) != tuple(b[n])]
        if len(diff) == 1:
            n = diff[0]
            lo, hi = b[n]
            mid = 0.5 * (lo + hi)
            if tuple(box[n]) in ((lo, mid), (mid, hi)):
                return j
    return None


def analyse(splits) -> dict:
    """Hit rates of the two predictors (see the module docstring) over the logged ``splits``."""
    boxes = [s["box"] for s in splits]
    out = {"splits": len(splits), "roa": {1: 0, 2: 0, 3: 0}, "parent": {1: 0, 2: 0, 3: 0}, "with_parent": 0}
    for s in splits:
        cand, best = s["cand"], s["best"]
        roa_order = sorted(cand, key=lambda n: (-s["roa"][n], cand.index(n)))
        for k in (1, 2, 3):
            out["roa"][k] += best in roa_order[:k]
        j = _parent(s["box"], boxes)
        if j is not None:
            p = splits[j]
            p_order = sorted(p["cand"], key=lambda n: (tuple(p["resolve"][n]), p["cand"].index(n)))
            out["with_parent"] += 1
            for k in (1, 2, 3):
                out["parent"][k] += best in p_order[:k]
    return out


def main(argv=None):
    import certify.cover.box as cover_box
    import certify.cover.split as split
    from certify.cover import run_cover
    from certify.cover.config import CoverConfig
    from hsim.model.params import UNCERTAIN

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranges", default="table4")
    ap.add_argument("--step", type=float, default=0.012, help="ROA target step [m]")
    ap.add_argument("--budget", type=float, default=400.0, help="time budget of the coverage run [s]")
    ap.add_argument("--out", default="runs/bench")
    a = ap.parse_args(argv)
    if not (a.budget > 0 and a.step > 0):
        raise SystemExit(f"--budget and --step must be > 0, got {a.budget}, {a.step}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    splits, roa_of = [], {}
    resolve_scores, choose = split._resolve_scores, split.choose_split

    def key(theta_box):
        return json.dumps({n: list(v) for n, v in theta_box.items()}, sort_keys=True)

    def logged_resolve(theta_box, cfg, model, cand):       # what choose_split calls under rule resolve
        t0 = time.perf_counter()
        res = resolve_scores(theta_box, cfg, model, cand)
        roa, t_roa = roa_of[key(theta_box)]
        splits.append({"box": {n: list(v) for n, v in theta_box.items()}, "cand": list(cand), "roa": roa,
                       "resolve": {n: list(v) for n, v in res.items()}, "t_roa": t_roa,
                       "t_resolve": time.perf_counter() - t0})
        return res

    def logged_choose(theta_box, cfg, model, result=None):
        if result is not None and result.get("P0") is not None:
            cand, _ = split._splittable(theta_box, cfg, model)
            t0 = time.perf_counter()
            roa = split._roa_split_scores(theta_box, cfg, model, cand, result)
            roa_of[key(theta_box)] = (roa, time.perf_counter() - t0)
        d = choose(theta_box, cfg, model, result)
        if splits and splits[-1]["box"] == {n: list(v) for n, v in theta_box.items()} and d >= 0:
            splits[-1]["best"] = UNCERTAIN[d]                # the rule's own choice, not a re-derivation
        return d

    split._resolve_scores, cover_box.choose_split = logged_resolve, logged_choose
    try:
        cfg = CoverConfig.make(a.ranges, roa_step=a.step, solver_tol=1e-5, rule="resolve")
        run = run_cover(cfg, out / f"split_predictors_{a.ranges}.h5", workers=0, time_budget=a.budget,
                        progress=False, restart=True)
    finally:
        split._resolve_scores, cover_box.choose_split = resolve_scores, choose
    splits = [s for s in splits if "best" in s]        # a split the resolve scores did not decide is not counted
    res = analyse(splits)
    res.update(ranges=a.ranges, step=a.step, budget=a.budget, coverage=run.coverage, lmi_solves=run.lmi_solves,
               t_resolve=sum(s["t_resolve"] for s in splits), t_roa=sum(s["t_roa"] for s in splits))
    (out / f"split_predictors_{a.ranges}.json").write_text(json.dumps({"summary": res, "splits": splits}, indent=1))
    n, m = res["splits"], res["with_parent"]
    lines = [f"# Split predictors, {a.ranges} at {a.step * 1e3:g} mm ({a.budget:g} s, one process, rule resolve)", "",
             f"coverage {run.coverage:.3f}, {run.lmi_solves} box solves, {n} splits ({m} with the parent logged); "
             f"resolve scoring {res['t_resolve']:.0f} s, the roa estimate {res['t_roa']:.2f} s", "",
             "| predictor | scoring's choice among its first 1 | 2 | 3 |", "|---|---|---|---|",
             "| roa (float estimate) | " + " | ".join(f"{res['roa'][k]}/{n}" for k in (1, 2, 3)) + " |",
             "| parent's ranking | " + " | ".join(f"{res['parent'][k]}/{m}" for k in (1, 2, 3)) + " |", "",
             "| split | choice | candidates: better-half gamma |", "|---|---|---|"]
    for i, s in enumerate(splits):
        lines.append(f"| {i} | {s['best']} | " + ", ".join(f"{c} {s['resolve'][c][0]:.2f}" for c in s["cand"]) + " |")
    (out / f"split_predictors_{a.ranges}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:8]))


if __name__ == "__main__":
    main()
