"""Matplotlib figures of step responses and of a Monte Carlo ensemble (PNG/PDF by file suffix).

Every number drawn or written on a figure comes from the data passed in (the trajectory,
the result file and the envelope recorded with it); nothing is hard-coded.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

__all__ = ["plot_fig2", "plot_histograms", "plot_lyapunov", "plot_samples", "plot_step"]


def _finite_prefix(y) -> int:
    """Number of leading finite samples (a trajectory that stopped early is NaN afterwards)."""
    bad = np.flatnonzero(~np.isfinite(y))
    return int(bad[0]) if bad.size else int(np.size(y))


def _g(v, unit):
    """``v`` with 3 significant digits and its unit, or "n/a" if it is not finite."""
    return f"{v:.3g} {unit}" if np.isfinite(v) else "n/a"


def plot_step(traj, path, title=None):
    """x_p, P_1/P_2 or P_L, x_v and u_v against time for one :class:`~hsim.simulation.Trajectory`.

    The position panel marks the step metrics of :func:`hsim.metrics.step_info`
    (python-control's definitions, final value x_pd [m]): the peak with the overshoot
    [%], the settling band ``x_pd (1 +- SETTLING_TIME_THRESHOLD)`` and the settling
    time [s] (a metric that the samples cannot define, e.g. a response that never
    settles on the grid, is reported as "n/a"). Units: position [mm], pressures [MPa],
    spool [µm], voltage [V], time [s]. The peak is marked only if the overshoot is > 0.
    """
    from hsim.metrics import SETTLING_TIME_THRESHOLD, step_info
    names = list(traj.state_names)
    fig, ax = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    n = _finite_prefix(traj.x[:, 0])
    t, xp = traj.t[:n], traj.x[:n, 0]
    ax[0].plot(t, xp * 1e3, label="x_p")
    ax[0].axhline(traj.x_pd * 1e3, color="k", ls=":", lw=0.8, label="x_pd")
    info = step_info(t, xp, traj.x_pd) if n > 1 else None
    if info is not None:
        thr = SETTLING_TIME_THRESHOLD
        band = sorted(traj.x_pd * 1e3 * np.array([1 - thr, 1 + thr]))
        ax[0].axhspan(*band, color="tab:green", alpha=0.15, lw=0, label=f"settling band \u00b1{100 * thr:g} %")
        ts, ov, tr_ = info["settling_time"], info["overshoot"], info["rise_time"]
        if np.isfinite(ts):
            ax[0].axvline(t[0] + ts, color="tab:green", ls="--", lw=0.8, label=f"settling time {ts:.3g} s")
        if ov > 0:                                    # NaN compares False: no marker
            ipk = int(np.argmax(np.sign(traj.x_pd) * xp))
            ax[0].plot(t[ipk], xp[ipk] * 1e3, "v", color="tab:red", ms=6, label=f"overshoot {ov:.3g} %")
        ax[0].set_title(f"step_info: overshoot {_g(ov, '%')}, settling time ({100 * thr:g} %) {_g(ts, 's')}, "
                        f"rise time {_g(tr_, 's')}", fontsize=9)
    ax[0].set_ylabel("position [mm]")
    ax[0].legend(loc="best", fontsize=8)
    for s in ("P_1", "P_2", "P_L"):
        if s in names:
            ax[1].plot(traj.t, traj.x[:, names.index(s)] / 1e6, label=s)
    ax[1].set_ylabel("pressure [MPa]")
    ax[1].legend(loc="best")
    ax[2].plot(traj.t, traj.x[:, names.index("x_v")] * 1e6)
    ax[2].set_ylabel("spool x_v [\u00b5m]")
    ax[3].plot(traj.t, traj.u)
    ax[3].set_ylabel("u_v [V]")
    ax[3].set_xlabel("t [s]")
    p = traj.params
    fig.suptitle(title or f"{traj.model} model, x_pd = {traj.x_pd * 1e3:g} mm, k = {p.k / 1e3:g} kN/m, "
                          f"m = {p.m:g} kg [{traj.status}]", fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- Monte Carlo figures -----------------------------------------------------------

_VERDICT_COLORS = {"decreasing": "tab:green", "left-region": "tab:orange", "uncertified": "tab:gray",
                   "violation": "tab:red", "failed": "black"}


def _save(fig, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path.with_suffix(".png"), dpi=120)
    fig.savefig(path.with_suffix(".pdf"))
    plt.close(fig)
    return [str(path.with_suffix(".png")), str(path.with_suffix(".pdf"))]


def _band(y):
    """(min, max) over the rows of y, ignoring NaN (the samples after a trajectory stopped)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)       # a column that is NaN in every row stays NaN
        return np.nanmin(y, axis=0), np.nanmax(y, axis=0)


def plot_fig2(res, path, envelope=None):
    """Fig. 2 of the paper: (a) x_p/x_pd [-], (b) u_v [V] against t [s], one column per step.

    ``res`` is :func:`hsim.ensemble.load_results` output; the stored (decimated)
    trajectories are the box corners and a random subset. Panel (a) shades the
    desirable envelope, an *assumption* (:class:`hsim.ensemble.Envelope`: the paper gives
    no formula), by default the one recorded with the run (``res["run"]["config"]
    ["envelope"]``, the one its ``in_envelope`` metric used); ``envelope`` overrides it.
    Both panels also shade the ensemble's own tight envelope: the band between the
    smallest and largest value over the stored trajectories of that step. The box
    corners are drawn above the random samples. The column titles count the trajectories
    of the step inside the envelope (``in_envelope`` metric, all trajectories, full output
    grid); the figure title gives the run's fraction (``summary["envelope_fraction"]``).
    Writes ``path`` with suffixes .png and .pdf; returns the two file names.
    """
    from hsim.ensemble import Envelope
    if envelope is None:
        rec = res.get("run", {}).get("config", {}).get("envelope")
        envelope = Envelope.from_dict(rec) if rec else Envelope()
    t = res["traj_t"]
    idx = res["traj_index"]
    x_pd = res["x_pd"][idx]
    steps = sorted(set(np.round(res["x_pd"], 12)))
    names = list(res["metric_names"])
    in_env = res["metrics"][:, names.index("in_envelope")] if "in_envelope" in names else None
    lo, hi = envelope.bounds(t)
    fig, ax = plt.subplots(2, len(steps), figsize=(4.2 * len(steps), 6.8), sharex=True, squeeze=False)
    styles = {0: {"color": "tab:blue", "lw": 0.9, "alpha": 0.9, "zorder": 4},        # corners: on top
              1: {"color": "tab:purple", "lw": 0.5, "alpha": 0.45, "zorder": 3}}     # random samples
    for c, s in enumerate(steps):
        sel = np.flatnonzero(np.isclose(x_pd, s))
        kinds = res["kind"][idx[sel]]
        ax[0, c].fill_between(t, lo, hi, color="0.88", lw=0, zorder=1)
        for r, (col, scale) in enumerate(((0, 1.0 / s), (1, 1.0))):
            y = res["traj"][sel, :, col] * scale
            if sel.size:
                blo, bhi = _band(y)
                ax[r, c].fill_between(t, blo, bhi, color="tab:orange", alpha=0.3, lw=0, zorder=2)
                ax[r, c].plot(t, blo, color="k", lw=0.7, zorder=5)
                ax[r, c].plot(t, bhi, color="k", lw=0.7, zorder=5)
            for yj, k in zip(y, kinds):
                ax[r, c].plot(t, yj, **styles[1 if k else 0])
        n_c, n_r = int(np.sum(kinds == 0)), int(np.sum(kinds != 0))
        head = f"x_pd = {s * 1e3:g} mm: {n_c} corners + {n_r} random shown"
        if in_env is not None:
            of = np.isclose(res["x_pd"], s)
            head += f"\ninside the envelope: {int(np.sum(in_env[of] == 1))} of {int(np.sum(of))}"
        ax[0, c].set_title(head, fontsize=9)
        ax[1, c].set_xlabel("t [s]")
    ax[0, 0].set_ylabel("(a)  x_p / x_pd [-]")
    ax[1, 0].set_ylabel("(b)  u_v [V]")
    handles = [Patch(color="0.88", label="desirable envelope (assumed, hsim.ensemble.Envelope)"),
               Patch(facecolor=(1.0, 0.5, 0.05, 0.3), edgecolor="k",
                     label="ensemble band: min / max of the stored trajectories"),
               Line2D([], [], **styles[0], label="box corners"),
               Line2D([], [], **{**styles[1], "alpha": 0.8}, label="random samples")]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8, frameon=False)
    frac = res["summary"].get("envelope_fraction")
    frac = "n/a" if frac is None else f"{frac:.3f}"
    fig.suptitle(f"Normalized positions and control signals; fraction of all {res['x_pd'].size} trajectories "
                 f"inside the envelope: {frac}", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return _save(fig, path)


def plot_lyapunov(res, path, max_curves=60):
    """V(t) on a log axis for stored trajectories with a certificate; x marks a region exit."""
    from hsim.ensemble import VERDICTS
    t = res["traj_t"]
    idx = res["traj_index"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    shown = 0
    for j, i in enumerate(idx):
        if res["cert_id"][i] < 0 or shown >= max_curves:
            continue
        V = res["traj"][j, :, 2]
        v = VERDICTS[int(res["verdict"][i])]
        ax.semilogy(t, np.where(V > 0, V, np.nan), color=_VERDICT_COLORS[v], lw=0.7, alpha=0.7)
        te = res["exit_time"][i]
        if np.isfinite(te):
            k = min(np.searchsorted(t, te), t.size - 1)
            ax.plot(t[k], V[k], "x", color="k", ms=5)
        shown += 1
    for v, col in _VERDICT_COLORS.items():
        ax.plot([], [], color=col, label=v)
    ax.plot([], [], "x", color="k", label="left the validity region")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V = e^T P e")
    ax.set_title(f"Lyapunov function along {shown} stored trajectories" if shown else
                 "no stored trajectory is covered by a certificate", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


def plot_histograms(res, path):
    """Histograms of the step metrics over all trajectories."""
    names = res["metric_names"]
    show = [("rise_time", 1e3, "rise time [ms]"), ("settling_time", 1e3, "settling time (2 %) [ms]"),
            ("overshoot", 1, "overshoot [%]"), ("max_PL_over_Ps", 1, "max |P_L| / P_s [-]"),
            ("peak_u", 1, "peak |u_v| [V]"), ("sum_pressure_drift", 100, "max |P1+P2-Ps| / Ps [%]")]
    fig, ax = plt.subplots(2, 3, figsize=(11, 6))
    for a, (name, scale, label) in zip(ax.ravel(), show):
        v = res["metrics"][:, names.index(name)] * scale
        v = v[np.isfinite(v)]
        a.hist(v, bins=40, color="tab:blue", alpha=0.8)
        a.set_xlabel(label)
    fig.suptitle(f"Step metrics of {res['x_pd'].size} trajectories (python-control step_info definitions)",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_samples(res, path):
    """The parameter samples, coloured by verdict, in 2-D projections."""
    from hsim.ensemble import VERDICTS
    pairs = [("beta", "m"), ("k", "Ps"), ("d", "ksp"), ("beta", "k"), ("m", "k"), ("Ps", "beta")]
    units = {"Ps": 1e-6, "beta": 1e-6, "m": 1, "d": 1, "ksp": 1e6, "k": 1e-3}
    labels = {"Ps": "P_s [MPa]", "beta": "beta [MPa]", "m": "m [kg]", "d": "d [N s/m]", "ksp": "k_sp [\u00b5m/V]",
              "k": "k [kN/m]"}
    verdict = np.asarray(res["verdict"])
    fig, ax = plt.subplots(2, 3, figsize=(11, 6.5))
    for a, (xn, yn) in zip(ax.ravel(), pairs):
        for vi, v in enumerate(VERDICTS):
            sel = verdict == vi
            if sel.any():
                a.scatter(res["samples"][xn][sel] * units[xn], res["samples"][yn][sel] * units[yn], s=3,
                          color=_VERDICT_COLORS[v], label=f"{v} ({int(sel.sum())})", alpha=0.6)
        a.set_xlabel(labels[xn])
        a.set_ylabel(labels[yn])
    h, l = ax[0, 0].get_legend_handles_labels()
    fig.legend(h, l, loc="upper center", ncol=5, fontsize=8, markerscale=3)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return _save(fig, path)
