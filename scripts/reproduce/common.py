"""Shared pieces of the reproduction scripts: the widened box around nominal, the corners' true spread against a
tube's widths, and writing ``.md`` / ``.json``."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from hsim.model.params import UNCERTAIN, nominal

#: Relative half-width of every range of the main job's certified steps box (±0.5 % around nominal).
BASE_REL = 0.005


def widened_box(spec: str, base_rel: float = BASE_REL) -> tuple[dict, dict]:
    """``(box, rel)``: every uncertain parameter at ``v (1 -+ base_rel)`` around nominal, one of them widened by
    ``spec`` = ``"NAME=REL"`` (``"none"``: none). Raises SystemExit naming the spec, the value and the rule."""
    base = nominal()
    rel = {n: float(base_rel) for n in UNCERTAIN}
    if spec != "none":
        name, sep, val = spec.partition("=")
        if not sep or name not in rel:
            raise SystemExit(f"spec {spec!r}: must be 'none' or NAME=REL with NAME one of {list(UNCERTAIN)}")
        try:
            r = float(val)
        except ValueError:
            r = math.nan
        if not (math.isfinite(r) and 0.0 <= r < 1.0):
            raise SystemExit(f"spec {spec!r}: REL must be a relative half-width in [0, 1) [-], got {val!r}")
        rel[name] = r
    return {n: (getattr(base, n) * (1.0 - r), getattr(base, n) * (1.0 + r)) for n, r in rel.items()}, rel


def centred_subbox(box: dict, G: float) -> dict:
    """The box around ``box``'s centre with every side 1/G of ``box``'s (name -> (lo, hi), SI)."""
    return {k: (0.5 * (lo + hi) - 0.5 * (hi - lo) / G, 0.5 * (lo + hi) + 0.5 * (hi - lo) / G) for k, (lo, hi) in box.items()}


def corner_spread(box: dict, base, x_pd: float, ts, *, state: int = 0, model: str = "reduced") -> np.ndarray:
    """Half of max - min of state ``state`` over the 64 corners of ``box`` (name -> (lo, hi), SI) at the times
    ``ts`` [s]: the step ``x_pd`` [m] from rest simulated by hsim at rtol 1e-9 (SI units of the state)."""
    import itertools

    from hsim import simulate

    X = np.array([simulate(base.replace(**{k: box[k][b] for k, b in zip(box, bits)}), x_pd, t_end=max(ts), t_eval=ts,
                           model=model, rtol=1e-9).x[:, state]
                  for bits in itertools.product((0, 1), repeat=len(box))])
    return 0.5 * (X.max(axis=0) - X.min(axis=0))


def width_header(second: str, ts, extra=()) -> list:
    """The two header lines of a table ``| box | <second> | tube | x_p at t s: tube / true ... | <extra> |``."""
    cols = ["box", second, "tube"] + [f"x_p at {t:g} s: tube / true" for t in ts] + list(extra)
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]


def width_cells(t, lo, hi, ts, true, *, state: int = 0, scale: float = 1e6) -> list:
    """Markdown cells ``"tube / true"`` at the times ``ts``: the half-width of state ``state`` of the tube's step box
    holding each time (``t`` the K+1 step boundaries, ``lo``/``hi`` (K, n)) and the true half-spread, both times
    ``scale`` (default: m -> um); ``"- / true"`` past the tube's end."""
    cells = []
    for j, tj in enumerate(ts):
        if not len(lo) or tj > t[-1] + 1e-12:
            cells.append(f"- / {true[j] * scale:.3g}")
            continue
        k = min(int(np.searchsorted(t, tj, side="right")) - 1, len(lo) - 1)
        cells.append(f"{0.5 * (hi[k][state] - lo[k][state]) * scale:.3g} / {true[j] * scale:.3g}")
    return cells


def write_outputs(out, name: str, data, md: str) -> None:
    """Write ``<out>/<name>.json`` and ``<out>/<name>.md`` and print the markdown."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(data, indent=1))
    (out / f"{name}.md").write_text(md)
    print(md)
