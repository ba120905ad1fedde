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
at 0.05 / 0.1 / 0.2 / 0.3 s; ``--cases growth``, where the zonotope's width comes from on the 1/2 box (the radius
carried by the parameter columns and by the boxed remainders, against the corners' true spread); ``--cases
terminal``, the entry time T on the 1/4 box for terminal fractions f = 0.4 / 0.6 / 0.8 / 0.9; ``--cases
table3-terminal``, which boxes around Table 3's centre have a common terminal P at all; ``--cases table3-pdlf``,
those boxes into a parameter-dependent terminal P(theta) (docs/steps.md Sec. 10); ``--cases full``, the
full model (Eq. 52) with the zonotope engine on the nominal and Table 4 boxes, the three steps (``full.md``);
``--cases remainder``, what makes the tube pump (``remainder.md``; a measurement with the remainder patched, not a
proof: :func:`remainder`).

Usage: ``python -m scripts.reproduce.tube_engines [--cases all|quick|widen|spread|growth|terminal] [--pl-frac F [F ...]]
[--out runs/steps/engines]`` -> ``engines.md`` / ``.json`` (``widen_<F>.md`` / ``spread.md`` / ``growth.md`` /
``terminal.md`` for those cases, ``--pl-frac F`` the terminal region; ~5 min for ``all`` on this machine, ~1 min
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
from scripts.reproduce.common import corner_spread, width_cells, width_header

def _fs(pl_frac) -> str:
    """The terminal fraction(s) as on the command line."""
    return " ".join(f"{f:g}" for f in StepOptions(pl_frac=pl_frac).pl_fracs)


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
             f"--cases widen --pl-frac {_fs(pl_frac)}`)", "", f"{time.strftime('%Y-%m-%d %H:%M')}; zonotope engine, 40 mm, "
             f"StepOptions defaults but the terminal region |P_L| <= f P_s, f = {_fs(pl_frac)}.",
             "", "| full-width sides | result | T [s] | box solve [s] |", "|---|---|---|---|"]
    for sides in (("Ps",), ("beta",), ("m",), ("d",), ("ksp",), ("k",), ("beta", "d")):
        box = dict(quarter, **{k: full[k] for k in sides})
        r = run_one(box, base, 0.04, "zonotope", pl_frac)
        res = r["status"] if r["status"] == "certified" else f"failed: {r['reason']}"
        lines.append(f"| {', '.join(sides)} | {res} | {r['T']:.3g} | {r['seconds']:.1f} |")
        print(lines[-1], flush=True)
    (out / f"widen_{_fs(pl_frac).replace(' ', '_')}.md").write_text("\n".join(lines) + "\n")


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


def growth(out: Path, pl_frac) -> None:
    """Where the zonotope's width comes from (1/2 box of Table 4, 40 mm): the radius of v and P_L carried by the
    parameter columns (the first-order dependence on theta) and by every other generator (the remainders of all
    steps so far), against the true spread of the 64 box corners (hsim, rtol 1e-9)."""
    import itertools

    from certify.steps.zono import _tube
    from hsim import simulate

    box, base = table4_centre(0.5)
    snaps = {}

    def keep(k, t, Z):
        if k % 100 == 0:
            snaps[round(t, 6)] = (np.abs(Z.G[:8, :6]).sum(axis=1), np.abs(Z.G[:8, 6:]).sum(axis=1))
        return False

    tube, _ = _tube(box, 0.04, base, qft(), StepOptions(engine="zonotope", t_max=0.6, pl_frac=pl_frac), keep, 1)
    ts = sorted(snaps)[1:]
    X = np.array([simulate(base.replace(**{k: box[k][b] for k, b in zip(box, bits)}), 0.04, t_end=max(ts), t_eval=ts,
                           model="reduced", rtol=1e-9).x for bits in itertools.product((0, 1), repeat=6)])
    lines = ["# Where the zonotope's width comes from (`python -m scripts.reproduce.tube_engines --cases growth`)", "",
             f"{time.strftime('%Y-%m-%d %H:%M')}; Table 4 centre, sides 1/2, 40 mm; the tube {tube.status} at "
             f"{tube.failed_at:.4g} s. Radius of the zonotope in v and P_L from its 6 parameter columns and from all "
             "other generators (the boxed remainders), against the true half-spread of the 64 corners.", "",
             "| t [s] | v: true [mm/s] | v: parameter columns | v: other generators | P_L: true [kPa] | "
             "P_L: parameter columns | P_L: other generators |", "|---|---|---|---|---|---|---|"]
    for j, t in enumerate(ts):
        ht = 0.5 * (X[:, j].max(axis=0) - X[:, j].min(axis=0))
        rp, ro = snaps[t]
        lines.append(f"| {t:.2f} | {ht[1] * 1e3:.3g} | {rp[1] * 1e3:.3g} | {ro[1] * 1e3:.3g} | {ht[2] / 1e3:.3g} | "
                     f"{rp[2] / 1e3:.3g} | {ro[2] / 1e3:.3g} |")
        print(lines[-1], flush=True)
    (out / "growth.md").write_text("\n".join(lines) + "\n")


def terminal(out: Path, pl_frac) -> None:
    """Entry time T into the terminal set for each terminal fraction f on the 1/4 box of Table 4 (zonotope)."""
    box, base = table4_centre(0.25)
    lines = ["# Entry time by terminal fraction (`python -m scripts.reproduce.tube_engines --cases terminal`)", "",
             f"{time.strftime('%Y-%m-%d %H:%M')}; Table 4 centre, sides 1/4, zonotope engine, terminal region "
             "x_pd +- 5 mm, |P_L| <= f P_s; T = the first check (every 0.02 s) at which the error zonotope is inside "
             "the terminal set (parallelotope or box test).", "", "| f | 20 mm: T [s] | 30 mm | 40 mm | box solves [s] |",
             "|---|---|---|---|---|"]
    for f in (0.4, 0.6, 0.8, 0.9):
        rs = [run_one(box, base, x, "zonotope", f) for x in (0.02, 0.03, 0.04)]
        Ts = " | ".join(f"{r['T']:.2f}" if r["status"] == "certified" else f"failed ({r['reason'][:40]})" for r in rs)
        lines.append(f"| {f:g} | {Ts} | {sum(r['seconds'] for r in rs):.1f} |")
        print(lines[-1], flush=True)
    (out / "terminal.md").write_text("\n".join(lines) + "\n")


def table3_terminal(out: Path, pl_frac) -> None:
    """Does a box around Table 3's centre have a common terminal P (40 mm, f = 0.9 / 0.8 / 0.6 / 0.4 / 0.2)? The
    whole box, sides 1/2, 1/4, 1/16, and the 1/4 box with one side narrowed to 1/16 (LMIs only, ~1 min)."""
    from certify.steps.terminal import terminal_set

    full = ranges("table3")
    opts = StepOptions(pl_frac=(0.9, 0.8, 0.6, 0.4, 0.2))
    rows = [(f"sides {lab}", centre_box(full, fr)) for lab, fr in (("1", 1.0), ("1/2", 0.5), ("1/4", 0.25),
                                                                      ("1/16", 1.0 / 16.0))]
    q = centre_box(full, 0.25)
    for nm in full:
        rows.append((f"sides 1/4, {nm} 1/16", dict(q, **{nm: centre_box(full, 1.0 / 16.0)[nm]})))
    lines = ["# Common terminal P around Table 3's centre (`python -m scripts.reproduce.tube_engines --cases table3-terminal`)",
             "", f"{time.strftime('%Y-%m-%d %H:%M')}; 40 mm, terminal region x_pd +- 5 mm, |P_L| <= f P_s; the first f of "
             "0.9 / 0.8 / 0.6 / 0.4 / 0.2 with an exactly verified common P over the box.", "", "| box | f |", "|---|---|"]
    for label, box in rows:
        base = nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})
        f, _, _, _ = terminal_set(box, 0.04, opts, base=base, controller=qft())
        lines.append(f"| {label} | {'none' if f is None else f'{f:g}'} |")
        print(lines[-1], flush=True)
    (out / "table3_terminal.md").write_text("\n".join(lines) + "\n")


def full_model(out: Path, pl_frac) -> None:
    """The full model (Eq. 52) with the zonotope engine (``StepOptions(engine="zonotope", model="full")``, terminal
    candidates ``pl_frac``): the boxes around the nominal point and Table 4's centre, the three steps."""
    opts = StepOptions(engine="zonotope", model="full", pl_frac=pl_frac)
    rows = [(f"nominal +-{r * 100:g} %", relative_box(r), nominal()) for r in (0.005, 0.01, 0.02)]
    for frac, label in ((0.125, "1/8"), (0.25, "1/4"), (0.5, "1/2")):
        box, base = table4_centre(frac)
        rows.append((f"Table 4 centre, sides {label}", box, base))
    lines = [f"# The full model with the zonotope engine (`python -m scripts.reproduce.tube_engines --cases full "
             f"--pl-frac {_fs(pl_frac)}`)", "", f"{time.strftime('%Y-%m-%d %H:%M')}; Eq. 52 in the tube's coordinates "
             "(psi), steps of 1/5000 s, 800 generators, into the full terminal set S_f (docs/steps.md Sec. 6: the "
             f"first f of {_fs(pl_frac)} with a set, entry share 0.05); one process. A cell: T [s] / f, or why not.",
             "", "| box | 20 mm | 30 mm | 40 mm | box solves [s] |", "|---|---|---|---|---|"]
    for label, box, base in rows:
        cells, secs = [], 0.0
        for x in (0.02, 0.03, 0.04):
            t0 = time.perf_counter()
            rec = certify_box(box, x, base=base, controller=qft(), opts=opts)
            secs += time.perf_counter() - t0
            if rec["status"] == "certified":
                cells.append(f"{rec['T']:.2f} / {rec['pl_frac']:g}")
            else:
                why = rec["reason"]
                cells.append("domain at %.2f s" % rec["fail_time"] if rec.get("fail_time") else why[:60])
        lines.append(f"| {label} | {' | '.join(cells)} | {secs:.1f} |")
        print(lines[-1], flush=True)
    (out / "full.md").write_text("\n".join(lines) + "\n")


def table3_pdlf(out: Path, pl_frac) -> None:
    """Boxes around Table 3's centre (sides 1 .. 1/16, and narrower in beta than in the rest) with the zonotope engine
    into the parameter-dependent terminal set (``StepOptions(terminal="pdlf")``, docs/steps.md Sec. 10), the three steps:
    whether a common P exists on the region (the first candidate f), whether P(phi) does, and the step's verdict
    (``table3_pdlf.md``, ~8 min)."""
    from certify.steps.terminal import terminal_set
    from certify.steps.terminal_pdlf import pdlf_terminal_set

    full = ranges("table3")
    rows = [(f"sides {lab}", centre_box(full, fr)) for lab, fr in (("1", 1.0), ("1/2", 0.5), ("1/4", 0.25),
                                                                      ("1/8", 0.125), ("1/16", 0.0625))]
    side = lambda fr, nm: centre_box(full, fr)[nm]     # noqa: E731
    rows.append(("sides 1/8, beta 1/64", dict(centre_box(full, 0.125), beta=side(1.0 / 64.0, "beta"))))
    rows.append(("sides 1/4, beta 1/64", dict(centre_box(full, 0.25), beta=side(1.0 / 64.0, "beta"))))
    rows.append(("sides 1/8, beta 1/32", dict(centre_box(full, 0.125), beta=side(1.0 / 32.0, "beta"))))
    for nm in ("d", "Ps", "m", "ksp", "k"):   # which sides besides beta a partition must cut: one of them whole
        rows.append((f"sides 1/8, beta 1/32, {nm} whole", dict(centre_box(full, 0.125), beta=side(1.0 / 32.0, "beta"),
                                                               **{nm: full[nm]})))
    common = StepOptions(engine="zonotope", pl_frac=pl_frac)
    opts = StepOptions(engine="zonotope", terminal="pdlf", pl_frac=pl_frac, shaped=False)
    lines = [f"# Table 3's centre boxes into a P(theta) terminal set (`python -m scripts.reproduce.tube_engines --cases "
             f"table3-pdlf --pl-frac {_fs(pl_frac)}`)", "",
             f"{time.strftime('%Y-%m-%d %H:%M')}; zonotope engine (steps of 1/5000 s, 800 generators, 1 s horizon), "
             f"terminal region x_pd +- 5 mm, |P_L| <= f P_s, the first f of {_fs(pl_frac)} with a set (the feasibility "
             "P(phi), not shaped); one process. "
             "A step cell: T [s] / f, or where the tube fails.", "",
             "| box | common P at 40 mm | P(phi) at 40 mm [s] | 20 mm | 30 mm | 40 mm |", "|---|---|---|---|---|---|"]
    for label, box in rows:
        base = nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})
        f, _, _, _ = terminal_set(box, 0.04, common, base=base, controller=qft())
        t0 = time.perf_counter()
        fp, _, _ = pdlf_terminal_set(box, 0.04, opts, base=base, controller=qft())
        tp = time.perf_counter() - t0
        cells = []
        for x in (0.02, 0.03, 0.04):
            rec = certify_box(box, x, base=base, controller=qft(), opts=opts)
            if rec["status"] == "certified":
                cells.append(f"{rec['T']:.2f} / {rec['pl_frac']:g}")
            elif rec.get("fail_time"):
                cells.append(f"domain at {rec['fail_time']:.2f} s ({rec.get('fail_state', '?')})")
            else:
                cells.append(rec["reason"][:70])
        lines.append(f"| {label} | {'none' if f is None else f'f = {f:g}'} | "
                     f"{'none' if fp is None else f'f = {fp:g} ({tp:.1f})'} | {' | '.join(cells)} |")
        print(lines[-1], flush=True)
    (out / "table3_pdlf.md").write_text("\n".join(lines) + "\n")


def remainder(out: Path, pl_frac) -> None:
    """What pumps the tube (a measurement, **not a proof**): the zonotope engine on boxes around Table 3's and
    Table 4's centres at 40 mm with its linearization remainder computed three ways, the engine's functions
    patched for this run only and restored after it.

    ``sound``: as shipped; ``theta-thin``: the remainder over the a-priori box with theta thin at the centre
    (the state curvature alone: every term that couples theta with the state left out, so the tube may miss
    true states; an upper limit of any method that keeps the theta dependence exactly); ``pz-theta``:
    ``theta-thin`` plus the remainder of the whole theta box against the spread of the other generators only
    (the spread of the parameter columns left out), which is what a polynomial zonotope in theta alone (theta
    monomials kept, the boxed remainders still independent of theta) would still box. Against the true spread of
    the 64 corners (hsim, rtol 1e-9)."""
    import certify.tube.zonotope as zm
    from certify.steps.zono import _tube

    sound_rem, sound_red = zm._remainder, zm._reduce
    last = {"G": None}

    def reduce_and_keep(G, q, max_gens):
        last["G"] = sound_red(G, q, max_gens)
        return last["G"]

    def thin(tm, p, n, q, Bl, Bh, zs, *rest):
        Bl2, Bh2 = Bl.copy(), Bh.copy()
        Bl2[n:] = Bh2[n:] = zs[n:]
        return sound_rem(tm, p, n, q, Bl2, Bh2, zs, *rest)

    def pz_theta(tm, p, n, q, Bl, Bh, zs, *rest):
        l1, h1 = thin(tm, p, n, q, Bl, Bh, zs, *rest)
        G = last["G"]
        others = np.zeros(n) if G is None else np.abs(G[:n, q:]).sum(axis=1)
        motion = np.maximum(0.5 * (Bh[:n] - Bl[:n]) - (0.0 if G is None else np.abs(G[:n]).sum(axis=1)), 0.0)
        Bl2, Bh2 = Bl.copy(), Bh.copy()
        Bl2[:n], Bh2[:n] = zs[:n] - others - motion, zs[:n] + others + motion
        l2, h2 = sound_rem(tm, p, n, q, Bl2, Bh2, zs, *rest)
        mid = 0.5 * (l2 + h2)
        return l1 + l2 - mid, h1 + h2 - mid

    variants = {"sound": sound_rem, "theta-thin": thin, "pz-theta": pz_theta}
    ts, t_max = (0.05, 0.1, 0.2, 0.3, 0.6), 0.6
    lines = ["# What pumps the zonotope tube (`python -m scripts.reproduce.tube_engines --cases remainder`)", "",
             f"{time.strftime('%Y-%m-%d %H:%M')}; 40 mm, zonotope engine (800 generators, steps of 1/5000 s), "
             f"{t_max} s; **not a proof**: `theta-thin` and `pz-theta` leave terms out of the remainder (the "
             "script's `remainder` docstring). x_p half-width [um] of the tube's step box at t against the true "
             "half-spread of the 64 corners (hsim, rtol 1e-9).", "",
             *width_header("remainder", ts)]
    try:
        for name, frac, label in (("table3", 0.25, "Table 3 centre, sides 1/4"),
                                  ("table3", 0.5, "Table 3 centre, sides 1/2"),
                                  ("table4", 0.5, "Table 4 centre, sides 1/2"), ("table4", 1.0, "Table 4")):
            box = centre_box(ranges(name), frac)
            base = nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})
            true = corner_spread(box, base, 0.04, ts)
            for var, rem in variants.items():
                zm._remainder, zm._reduce, last["G"] = rem, reduce_and_keep, None
                tube, _ = _tube(box, 0.04, base, qft(), StepOptions(engine="zonotope", t_max=t_max), None, 1)
                zm._remainder, zm._reduce = sound_rem, sound_red
                res = "reaches 0.6 s" if tube.status == "ok" else f"{tube.status} at {tube.failed_at:.3g} s"
                cells = width_cells(tube.t, tube.lo, tube.hi, ts, true)
                lines.append(f"| {label} | {var} | {res} | " + " | ".join(cells) + " |")
                print(lines[-1], flush=True)
    finally:
        zm._remainder, zm._reduce = sound_rem, sound_red
    (out / "remainder.md").write_text("\n".join(lines) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", choices=("all", "quick", "widen", "spread", "growth", "terminal", "table3-terminal",
                                        "table3-pdlf", "full", "remainder"),
                    default="all")
    ap.add_argument("--out", default="runs/steps/engines")
    ap.add_argument("--pl-frac", type=float, nargs="+", default=[StepOptions().pl_frac],
                    help="terminal region |P_L| <= F P_s [-] (default the StepOptions default; several: candidates, "
                         "StepOptions.pl_frac)")
    a = ap.parse_args(argv)
    pl_frac = StepOptions(pl_frac=a.pl_frac).pl_frac          # refused by name if outside (0, 1) or not decreasing
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    single = {"widen": widen, "spread": spread, "growth": growth, "terminal": terminal,
              "table3-terminal": table3_terminal, "table3-pdlf": table3_pdlf, "full": full_model,
              "remainder": remainder}
    if a.cases in single:
        single[a.cases](out, pl_frac)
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
