"""Figures of a steps certificate: each step's tube in (t, x_p) and (t, P_L) against simulated trajectories.

The trajectories are hsim's model of the file (reduced or full) at random constant parameters of the certified
box (seeded);
every sample is also checked against the tube (a sample outside it would contradict the certificate: it
is counted and printed in the figure title, loudly).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_steps", "tube_contains"]


def tube_contains(t_tube, lo, hi, t, x) -> int:
    """Number of samples (t_i, x_i) outside the tube's segment boxes (t in [t_k, t_k+1] -> box k)."""
    k = np.clip(np.searchsorted(t_tube, t, side="right") - 1, 0, len(lo) - 1)
    inside = (t >= t_tube[0]) & (t <= t_tube[-1])
    bad = inside & np.any((x < lo[k]) | (x > hi[k]), axis=1)
    return int(np.count_nonzero(bad))


def _tube_figure(path, t, bands, trajectories, title):
    """One PNG: the tube's x_p and P_L bands (``bands`` = (lo_xp, hi_xp, lo_pl, hi_pl) per segment [m, Pa]) and the
    trajectories (``(t, x_p, P_L)`` each) in (t, x_p [mm]) and (t, P_L [MPa])."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    tt = np.repeat(t, 2)[1:-1]
    for ax, (blo, bhi), scale, label in ((axes[0], bands[:2], 1e3, "x_p [mm]"), (axes[1], bands[2:], 1e-6, "P_L [MPa]")):
        ax.fill_between(tt, np.repeat(blo, 2) * scale, np.repeat(bhi, 2) * scale, color="tab:blue", alpha=0.3, lw=0,
                        label="certified tube")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
    for tr_t, xp, pl in trajectories:
        axes[0].plot(tr_t, xp * 1e3, color="k", lw=0.6)
        axes[1].plot(tr_t, pl * 1e-6, color="k", lw=0.6)
    fig.suptitle(title, fontsize=9)
    axes[0].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return str(path)


def _title(s, T, n_traj, seed, outside, what=""):
    title = f"x_pd = {s * 1e3:g} mm{what}: tube to T = {T:.3g} s, {n_traj} simulated trajectories (seed {seed})"
    return title + (f" -- {outside} SAMPLES OUTSIDE THE TUBE (contradiction)" if outside else "")


def plot_steps(cert, out_dir, *, n_traj: int = 8, seed: int = 1) -> tuple[list, int]:
    """One PNG per certified step (first certified box of the step) in ``out_dir``: the tube against hsim
    trajectories of the file's model (reduced or full) at random parameters of the box (seeded), every sample
    checked against the stored boxes. The full model's P_L band is ``[P_1 lo - P_2 hi, P_1 hi - P_2 lo]`` of the
    stored boxes (the model's state order), wider than the tube's own P_L coordinate. Returns (the paths, the
    samples outside the tube: a contradiction if not 0)."""
    from hsim.simulation import simulate

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    model = cert.model_name
    full = model == "full"
    paths, outside_all = [], 0
    for s in cert.steps:
        ids = cert.record_ids(s, verified=True)
        if not ids:
            continue
        rec = cert.record(ids[0])
        t, lo, hi = rec["t"], rec["lo"], rec["hi"]
        te = np.linspace(0.0, float(t[-1]), 400)
        outside = 0
        trajs = []
        for _ in range(n_traj):
            th = {n: float(rng.uniform(a, b)) for n, (a, b) in rec["theta"].items()}
            tr = simulate(cert.base.replace(**th), x_pd=s, t_end=float(t[-1]), t_eval=te, model=model,
                          controller=cert.controller, rtol=1e-8)
            outside += tube_contains(t, lo, hi, tr.t, tr.x)
            trajs.append((tr.t, tr.x[:, 0], tr.x[:, 2] - tr.x[:, 3] if full else tr.x[:, 2]))
        pl = (lo[:, 2] - hi[:, 3], hi[:, 2] - lo[:, 3]) if full else (lo[:, 2], hi[:, 2])
        name = f"full_step_{s * 1e3:g}mm.png" if full else f"step_{s * 1e3:g}mm.png"
        paths.append(_tube_figure(out_dir / name, t, (lo[:, 0], hi[:, 0]) + pl, trajs,
                                  _title(s, float(t[-1]), n_traj, seed, outside, " (full model)" if full else "")))
        outside_all += outside
    return paths, outside_all
