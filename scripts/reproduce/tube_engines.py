"""The two tube engines side by side on the same boxes (issue 11: try at least two, compare width and time).

For each box and step, ``certify.steps.solve.certify_box`` with ``StepOptions(engine="contraction")`` (the
defaults: ``corners`` metric, one centre, no defect grid, no cells) and with ``engine="zonotope"`` (steps of
1/5000 s, 800 generators), the same terminal set (common P on the region around the target, exact level) and the
same horizon (1 s). Reported per engine: the verdict, the entry time T into the terminal set, the half-widths of
x_p and P_L of the tube's last box (at T for a certified box, at the failure otherwise), the wall time of the box
solve (one process) and the reason of a failure.

Boxes: around the nominal point ``v (1 -+ R)`` for R = 0.5, 1, 2 %, and around Table 4's centre with every side
1/8, 1/4 and 1/2 of Table 4's (``runs/steps/table4/centre_eighth.toml`` is the 1/8 box).

Two more measurements (zonotope engine only): ``--cases widen``, the 1/4 box with one side at a time (and beta with
d together) widened to Table 4's full side, 40 mm: which sides a Table 4 partition must cut; ``--cases spread``,
the zonotope's hull on the +-0.5 % box at 40 mm against the true spread of the 64 box corners (hsim, rtol 1e-9)
at 0.05 / 0.1 / 0.2 / 0.3 s.

Usage: ``python -m scripts.reproduce.tube_engines [--cases all|quick|widen|spread] [--pl-frac F] [--out runs/steps/engines]`` ->
``engines.md`` / ``.json`` (``widen_<F>.md`` / ``spread.md`` for those cases, ``--pl-frac F`` the terminal region; ~5 min for ``all`` on this machine, ~1 min
for ``widen``, ~20 s for ``spread``; ``quick``: the 0.5 % box at 40 mm only).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from certify.roa.design import relative_box
from certify.steps.solve import StepOptions, certify_box
from hsim.model.controller import qft
from hsim.model.params import centre_box, nominal, ranges

def table4_centre(frac: float) -> tuple[dict, object]:
    """The box around Table 4's centre with every side ``frac`` of Table 4's, and the base at that centre."""
    box = centre_box(ranges("table4"), frac)
    return box, nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})


def cases(which: str) -> list:
    out = [("nominal +-0.5 %", relative_box(0.005), nominal(), x) for x in (0.02, 0.03, 0.04)]
    if which == "quick":
        return out[-1:]
    out += [("nominal +-1 %", relative_box(0.01), nominal(), 0.04),
            ("nominal +-2 %", relative_box(0.02), nominal(), 0.04)]
    for frac, label in ((0.125, "1/8"), (0.25, "1/4"), (0.5, "1/2")):
        box, base = table4_centre(frac)
        out.append((f"Table 4 centre, sides {label}", box, base, 0.04))
    return out


def run_one(box, base, x_pd, engine, pl_frac) -> dict:
    t0 = time.perf_counter()
    rec = certify_box(box, x_pd, base=base, controller=qft(), opts=StepOptions(engine=engine, pl_frac=pl_frac))
    wall = time.perf_counter() - t0
    lo, hi = rec.get("lo"), rec.get("hi")
    half = (0.5 * (hi[-1] - lo[-1])).tolist() if lo is not None and len(lo) else [float("nan")] * 8
    return {"status": rec["status"], "T": rec["T"], "reason": rec.get("reason", ""), "seconds": wall,
            "half_xp": half[0], "half_PL": half[2], "fail_time": rec.get("fail_time")}


def widen(out: Path, pl_frac: float) -> None:
    """The 1/4 box of Table 4 with one side (or beta and d) at Table 4's full side, zonotope engine, 40 mm."""
    full = ranges("table4")
    quarter, base = table4_centre(0.25)
    lines = ["# One side at a time at Table 4's full width, the others at 1/4 (`python -m scripts.reproduce.tube_engines "
             f"--cases widen --pl-frac {pl_frac:g}`)", "", f"{time.strftime('%Y-%m-%d %H:%M')}; zonotope engine, 40 mm, "
             f"StepOptions defaults but the terminal region |P_L| <= {pl_frac:g} P_s.",
             "", "| full-width sides | result | T [s] | box solve [s] |", "|---|---|---|---|"]
    for sides in (("Ps",), ("beta",), ("m",), ("d",), ("ksp",), ("k",), ("beta", "d")):
        box = dict(quarter, **{k: full[k] for k in sides})
        r = run_one(box, base, 0.04, "zonotope", pl_frac)
        res = r["status"] if r["status"] == "certified" else f"failed: {r['reason']}"
        lines.append(f"| {', '.join(sides)} | {res} | {r['T']:.3g} | {r['seconds']:.1f} |")
        print(lines[-1], flush=True)
    (out / f"widen_{pl_frac:g}.md").write_text("\n".join(lines) + "\n")


def spread(out: Path, pl_frac: float) -> None:
    """Zonotope hull vs the 64 corners' spread (+-0.5 % box, 40 mm)."""
    import itertools

    from certify.steps.zono import _tube
    from hsim import simulate

    box, base, x_pd, ts = relative_box(0.005), nominal(), 0.04, (0.05, 0.1, 0.2, 0.3)
    tube, _ = _tube(box, x_pd, base, qft(), StepOptions(engine="zonotope", t_max=max(ts)), None, 1)
    X = np.array([simulate(base.replace(**{k: box[k][b] for k, b in zip(box, bits)}), x_pd, t_end=max(ts), t_eval=ts,
                           model="reduced", rtol=1e-9).x for bits in itertools.product((0, 1), repeat=6)])
    lines = ["# The zonotope's hull against the true spread (`python -m scripts.reproduce.tube_engines --cases spread`)",
             "", "+-0.5 % box around nominal, 40 mm; true: the 64 corners simulated by hsim (rtol 1e-9), half of max - min; "
             "zonotope: the half-width of its step box at t.", "",
             "| t [s] | x_p true [um] | x_p zonotope [um] | P_L true [kPa] | P_L zonotope [kPa] |", "|---|---|---|---|---|"]
    for j, t in enumerate(ts):
        k = min(int(np.searchsorted(tube.t, t, side="right")) - 1, len(tube.lo) - 1)
        hz = 0.5 * (tube.hi[k] - tube.lo[k])
        ht = 0.5 * (X[:, j].max(axis=0) - X[:, j].min(axis=0))
        lines.append(f"| {t:g} | {ht[0] * 1e6:.1f} | {hz[0] * 1e6:.1f} | {ht[2] / 1e3:.1f} | {hz[2] / 1e3:.1f} |")
        print(lines[-1], flush=True)
    (out / "spread.md").write_text("\n".join(lines) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", choices=("all", "quick", "widen", "spread"), default="all")
    ap.add_argument("--out", default="runs/steps/engines")
    ap.add_argument("--pl-frac", type=float, default=StepOptions().pl_frac,
                    help="terminal region |P_L| <= F P_s [-] (default the StepOptions default)")
    a = ap.parse_args(argv)
    pl_frac = StepOptions(pl_frac=a.pl_frac).pl_frac          # refused by name if outside (0, 1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.cases in ("widen", "spread"):
        {"widen": widen, "spread": spread}[a.cases](out, pl_frac)
        return
    rows = []
    for label, box, base, x_pd in cases(a.cases):
        for engine in ("contraction", "zonotope"):
            r = run_one(box, base, x_pd, engine, pl_frac)
            r.update(box=label, x_pd=x_pd, engine=engine, theta={k: list(v) for k, v in box.items()})
            rows.append(r)
            print(f"{label:28s} {x_pd * 1e3:4.0f} mm {engine:12s} {r['status']:9s} T={r['T']:.3g} s "
                  f"{r['seconds']:6.1f} s {r['reason'][:80]}", flush=True)
    (out / "engines.json").write_text(json.dumps(rows, indent=1, default=float))
    lines = ["# Tube engines side by side (`python -m scripts.reproduce.tube_engines`)", "",
             f"{time.strftime('%Y-%m-%d %H:%M')}; one process; StepOptions defaults (1 s horizon, 5000 segments/steps per "
             "second, terminal region x_pd +- 5 mm, |P_L| <= 0.4 P_s); last box = at T when certified, at the failure "
             "otherwise.", "",
             "| box | step | engine | result | T [s] | last box: x_p +- [mm], P_L +- [kPa] | box solve [s] |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        res = r["status"] if r["status"] == "certified" else f"failed: {r['reason']}"
        last = (f"{r['half_xp'] * 1e3:.3g}, {r['half_PL'] / 1e3:.3g}" if np.isfinite(r["half_xp"]) else "-")
        lines.append(f"| {r['box']} | {r['x_pd'] * 1e3:.0f} mm | {r['engine']} | {res} | "
                     f"{r['T']:.3g} | {last} | {r['seconds']:.1f} |")
    (out / "engines.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'engines.md'}")


if __name__ == "__main__":
    main()
