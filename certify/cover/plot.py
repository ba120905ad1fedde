"""Coverage map: 2-D projections of the box tree (:func:`plot_coverage`, PNG)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hsim.model.params import UNCERTAIN as _NAMES

from certify.cover.certificate import CoverCertificate

__all__ = ["plot_coverage"]

_LABELS = {"Ps": ("P_s", 1e-6, "MPa"), "beta": ("beta", 1e-6, "MPa"), "m": ("m", 1.0, "kg"),
           "d": ("d", 1.0, "N s/m"), "ksp": ("k_sp", 1e6, "um/V"), "k": ("k", 1e-3, "kN/m")}


def plot_coverage(cert: CoverCertificate, path, *, grid: int = 120) -> Path:
    """2-D projections of the box tree (corner plot of the 15 parameter pairs).

    Each panel rasterizes the projection onto a pair of parameters: the colour of a
    cell is the fraction of the volume above it (over the other four parameters) that
    is certified (green) or refuted (red); undecided/pending is white. Box outlines of
    the leaves are drawn. Degenerate parameters are skipped.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = cert.ranges
    dims = [n for n in _NAMES if root[n][1] > root[n][0]]
    k = len(dims)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if k < 2:
        fig, ax = plt.subplots(figsize=(4, 2))
        ax.text(0.5, 0.5, f"coverage {100 * cert.coverage:.3g} %", ha="center")
        ax.axis("off")
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path
    fig, axes = plt.subplots(k - 1, k - 1, figsize=(2.6 * (k - 1), 2.6 * (k - 1)), squeeze=False)
    for a in axes.ravel():
        a.set_visible(False)
    for i in range(1, k):
        for j in range(i):
            ax = axes[i - 1, j]
            ax.set_visible(True)
            xn, yn = dims[j], dims[i]
            xs = np.linspace(*root[xn], grid + 1)
            ys = np.linspace(*root[yn], grid + 1)
            cx, cy = 0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1])
            good = np.zeros((grid, grid))
            bad = np.zeros((grid, grid))
            for b in cert.boxes:
                other = 1.0
                for n in dims:
                    if n not in (xn, yn):
                        other *= (b.bounds[n][1] - b.bounds[n][0]) / (root[n][1] - root[n][0])
                mx = (cx >= b.bounds[xn][0]) & (cx <= b.bounds[xn][1])
                my = (cy >= b.bounds[yn][0]) & (cy <= b.bounds[yn][1])
                cell = np.outer(my, mx)
                if b.status == "certified":
                    good += cell * other
                elif b.status == "refuted":
                    bad += cell * other
            rgb = np.ones((grid, grid, 3))
            rgb[..., 0] -= good * 0.8
            rgb[..., 2] -= good * 0.8
            rgb[..., 1] -= bad * 0.8
            rgb[..., 2] -= bad * 0.8
            lx, sx, ux = _LABELS[xn]
            ly, sy, uy = _LABELS[yn]
            ax.imshow(np.clip(rgb, 0, 1), origin="lower", aspect="auto",
                      extent=(root[xn][0] * sx, root[xn][1] * sx, root[yn][0] * sy, root[yn][1] * sy))
            for b in cert.boxes:
                x0, x1 = b.bounds[xn][0] * sx, b.bounds[xn][1] * sx
                y0, y1 = b.bounds[yn][0] * sy, b.bounds[yn][1] * sy
                ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], lw=0.4, color="k", alpha=0.5)
            if i == k - 1:
                ax.set_xlabel(f"{lx} [{ux}]", fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{ly} [{uy}]", fontsize=8)
            ax.tick_params(labelsize=6)
    c = cert.counts
    fig.suptitle(f"pdlf-cover ({cert.preset}): {100 * cert.coverage:.4g} % certified; "
                 f"{c['certified']} certified / {c['refuted']} refuted / {c['undecided'] + c['pending']} undecided",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
