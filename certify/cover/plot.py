"""Coverage map: 2-D projections of the box tree (:func:`plot_coverage`, PNG).

Every number on the map (counts, volume fractions, ranges, the ROA step) is read from the
certificate passed in. A leaf's colour is its status *after* exact re-verification
(:attr:`certify.cover.CoverBox.status`): a box that claimed "certified" and failed the
check is drawn as ``unverified``, never as certified.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from certify.cover.certificate import CoverCertificate
from hsim.model.params import UNCERTAIN as _NAMES

__all__ = ["plot_coverage"]

#: name -> (label, scale to the shown unit, unit): the shown value is ``scale * SI value``.
_LABELS = {"Ps": ("P_s", 1e-6, "MPa"), "beta": ("beta", 1e-6, "MPa"), "m": ("m", 1.0, "kg"),
           "d": ("d", 1.0, "N s/m"), "ksp": ("k_sp", 1e6, "\u00b5m/V"), "k": ("k", 1e-3, "kN/m")}
#: Leaf status -> (RGB colour, legend text); the order is the legend's.
_STATUS = {"certified": ((0.30, 0.69, 0.29), "certified"),
           "refuted": ((0.89, 0.10, 0.11), "refuted (exact witness)"),
           "undecided": ((0.60, 0.60, 0.60), "undecided"),
           "pending": ((1.00, 1.00, 1.00), "pending (not solved yet)"),
           "unverified": ((1.00, 0.50, 0.00), "unverified (failed exact re-verification)")}
#: At most this many major ticks per axis (labels of adjacent panels must not collide).
MAX_TICKS = 4


def _overlap(edges, lo, hi):
    """Fraction [-] of each grid cell ``[edges[i], edges[i+1]]`` inside ``[lo, hi]``."""
    a = np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0.0, None)
    return a / np.diff(edges)


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _title(cert: CoverCertificate) -> str:
    roa = getattr(cert.config, "roa_step", None)
    head = f"pdlf-cover ({cert.preset})"
    if roa is not None:
        head += f", ROA-targeted: every certified box proves the step x_pd = {roa * 1e3:.4g} mm from rest"
    return f"{head}\n{100 * cert.coverage:.4g} % of the volume certified"


def plot_coverage(cert: CoverCertificate, path, *, grid: int = 120) -> Path:
    """Write the coverage map of ``cert`` to the PNG ``path`` (parent directories are created).

    Only the parameters along which some box was split are drawn (a projection onto the
    others is uniform: it would repeat the same panel); the others are listed with their
    ranges. Two or more split parameters: a corner plot of their pairs (at most 15 panels
    for the six parameters of Tables 3/4). Each panel rasterizes the projection onto a
    pair of parameters on ``grid`` x ``grid`` cells: the colour of a cell mixes the status
    colours (legend) weighted by the fraction of the volume above the cell (over the other
    parameters) that has each status; the leaves' outlines are drawn. One split
    parameter: one strip of boxes. One box: no panels, the message "1 box: the whole range
    is <status>" and the ranges. The title names the preset, the ROA step when the coverage was ROA-targeted
    (``cert.config.roa_step`` [m], shown in mm) and the certified volume fraction; the
    legend gives the number of boxes and the volume fraction per status. Axes are in
    MPa, kg, N s/m, µm/V and kN/m with at most :data:`MAX_TICKS` ticks each.

    Returns ``Path(path)``.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 1:
        raise ValueError(f"`grid` must be an integer >= 1 (cells per axis), got {grid!r}")
    root = cert.ranges
    boxes = cert.boxes
    # only the parameters some box was split along: a projection onto a never-split one is uniform
    dims = [n for n in _NAMES if root[n][1] > root[n][0] and any(b.bounds[n] != root[n] for b in boxes)]
    k = len(dims)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    count = {s: sum(b.status == s for b in boxes) for s in _STATUS}
    seen = [s for s in _STATUS if count[s]]
    vol = {s: sum(b.volume_fraction for b in boxes if b.status == s) for s in seen}
    handles = [Patch(facecolor=_STATUS[s][0], edgecolor="k", lw=0.5,
                     label=f"{_STATUS[s][1]}: {count[s]} box{'es' if count[s] != 1 else ''}, "
                           f"{100 * vol[s]:.4g} % of volume")
               for s in seen]

    def rng_text(n):
        lab, sc, unit = _LABELS[n]
        lo, hi = root[n]
        return f"{lab} = {_fmt(lo * sc)} {unit}" if hi == lo else f"{lab} in [{_fmt(lo * sc)}, {_fmt(hi * sc)}] {unit}"

    if len(boxes) == 1:                     # (k = 0 exactly then: distinct leaves differ in some split side)
        face, text = _STATUS[boxes[0].status]
        fig, ax = plt.subplots(figsize=(6.5, 3.6))
        ax.axis("off")
        ax.text(0.5, 0.80, f"1 box: the whole range is {text}", ha="center", va="center", fontsize=12,
                weight="bold", bbox={"facecolor": face, "alpha": 0.35, "edgecolor": "k"})
        ax.text(0.5, 0.40, "\n".join(rng_text(n) for n in _NAMES), ha="center", va="center", fontsize=9,
                family="monospace")
        ax.set_title(_title(cert), fontsize=9)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path

    unsplit = [rng_text(n) for n in _NAMES if n not in dims]

    def legend(fig, x0, note):
        title = (f"{len(boxes)} boxes (leaves){', ' + note if note else ''}\n"
                 "a cell mixes the status colours by the\nshare of the volume above it")
        if unsplit:
            title += "\nnot split:\n  " + "\n  ".join(unsplit)
        fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(x0, 0.9), fontsize=8, title=title,
                   title_fontsize=8, alignment="left")

    def axis(ax, n, which):
        lab, sc, unit = _LABELS[n]
        loc = MaxNLocator(nbins=MAX_TICKS - 1, min_n_ticks=2)
        getattr(ax, f"{which}axis").set_major_locator(loc)
        ax.ticklabel_format(axis=which, useOffset=False, style="plain")
        return lab, sc, unit

    def colour(weights):
        rgb = np.zeros(weights[seen[0]].shape + (3,))
        for s in seen:
            rgb += weights[s][..., None] * np.asarray(_STATUS[s][0])
        return np.clip(rgb, 0.0, 1.0)

    if k == 1:
        (xn,) = dims
        fig, ax = plt.subplots(figsize=(10, 3))
        xs = np.linspace(*root[xn], grid + 1)
        w = {s: sum(_overlap(xs, *b.bounds[xn]) for b in boxes if b.status == s) for s in seen}
        lab, sc, unit = axis(ax, xn, "x")
        ax.imshow(colour(w)[None, :, :], aspect="auto", extent=(root[xn][0] * sc, root[xn][1] * sc, 0, 1))
        for b in boxes:
            for e in b.bounds[xn]:
                ax.axvline(e * sc, color="k", lw=0.4, alpha=0.5)
        ax.set_yticks([])
        ax.set_xlabel(f"{lab} [{unit}]", fontsize=9)
        legend(fig, 0.6, f"split along {lab} only")
        fig.suptitle(_title(cert), fontsize=9)
        fig.tight_layout(rect=(0, 0, 0.58, 0.98))
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path

    side = 0.0 if k >= 4 else 4.0          # k >= 4: the legend fits in the empty upper triangle
    panel = 2.6 if k >= 4 else 3.4
    width = panel * (k - 1) + 0.6 + side
    fig, axes = plt.subplots(k - 1, k - 1, figsize=(width, panel * (k - 1) + 1.0), squeeze=False)
    for a in axes.ravel():
        a.set_visible(False)
    for i in range(1, k):
        for j in range(i):
            ax = axes[i - 1, j]
            ax.set_visible(True)
            xn, yn = dims[j], dims[i]
            xs = np.linspace(*root[xn], grid + 1)
            ys = np.linspace(*root[yn], grid + 1)
            w = {s: np.zeros((grid, grid)) for s in seen}
            for b in boxes:
                other = 1.0
                for n in dims:
                    if n not in (xn, yn):
                        other *= (b.bounds[n][1] - b.bounds[n][0]) / (root[n][1] - root[n][0])
                w[b.status] += np.outer(_overlap(ys, *b.bounds[yn]), _overlap(xs, *b.bounds[xn])) * other
            lx, sx, ux = axis(ax, xn, "x")
            ly, sy, uy = axis(ax, yn, "y")
            ax.imshow(colour(w), origin="lower", aspect="auto", interpolation="nearest",
                      extent=(root[xn][0] * sx, root[xn][1] * sx, root[yn][0] * sy, root[yn][1] * sy))
            for b in boxes:
                x0, x1 = b.bounds[xn][0] * sx, b.bounds[xn][1] * sx
                y0, y1 = b.bounds[yn][0] * sy, b.bounds[yn][1] * sy
                ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], lw=0.4, color="k", alpha=0.5)
            ax.set_xlim(root[xn][0] * sx, root[xn][1] * sx)
            ax.set_ylim(root[yn][0] * sy, root[yn][1] * sy)
            if i == k - 1:
                ax.set_xlabel(f"{lx} [{ux}]", fontsize=8)
            else:
                ax.tick_params(labelbottom=False)
            if j == 0:
                ax.set_ylabel(f"{ly} [{uy}]", fontsize=8)
            else:
                ax.tick_params(labelleft=False)
            ax.tick_params(labelsize=7)
    legend(fig, 1.0 - (side - 0.1) / width if side else 0.55, "")
    fig.suptitle(_title(cert), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1.0 - side / width, 0.94))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
