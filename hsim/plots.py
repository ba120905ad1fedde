"""Matplotlib figures of step responses (PNG/PDF by file suffix)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_step"]


def plot_step(traj, path, title=None) -> None:
    """x_p, P_1/P_2 or P_L, x_v and u_v against time for one :class:`~hsim.simulation.Trajectory`."""
    names = list(traj.state_names)
    fig, ax = plt.subplots(4, 1, figsize=(7, 9), sharex=True)
    ax[0].plot(traj.t, traj.x[:, 0] * 1e3, label="x_p")
    ax[0].axhline(traj.x_pd * 1e3, color="k", ls=":", lw=0.8, label="x_pd")
    ax[0].set_ylabel("position [mm]")
    ax[0].legend(loc="lower right")
    for s in ("P_1", "P_2", "P_L"):
        if s in names:
            ax[1].plot(traj.t, traj.x[:, names.index(s)] / 1e6, label=s)
    ax[1].set_ylabel("pressure [MPa]")
    ax[1].legend(loc="best")
    ax[2].plot(traj.t, traj.x[:, names.index("x_v")] * 1e6)
    ax[2].set_ylabel("spool x_v [um]")
    ax[3].plot(traj.t, traj.u)
    ax[3].set_ylabel("u_v [V]")
    ax[3].set_xlabel("t [s]")
    p = traj.params
    fig.suptitle(title or f"{traj.model} model, x_pd = {traj.x_pd * 1e3:g} mm, k = {p.k:g} N/m, m = {p.m:g} kg "
                          f"[{traj.status}]", fontsize=10)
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


def plot_fig2(res, path, envelope=None):
    """Fig. 2 of the paper: (a) x_p/x_pd with the envelope shaded, (b) u_v, one column per step.

    ``res`` is :func:`hsim.ensemble.load_results` output; the stored (decimated)
    trajectories are the box corners and a random subset.
    """
    import numpy as np
    from hsim.ensemble import Envelope
    envelope = envelope or Envelope()
    t = res["traj_t"]
    idx = res["traj_index"]
    x_pd = res["x_pd"][idx]
    steps = sorted(set(np.round(res["x_pd"], 12)))
    lo, hi = envelope.bounds(t)
    fig, ax = plt.subplots(2, len(steps), figsize=(4.2 * len(steps), 6.5), sharex=True, squeeze=False)
    for c, s in enumerate(steps):
        sel = np.flatnonzero(np.isclose(x_pd, s))
        kinds = res["kind"][idx[sel]]
        ax[0, c].fill_between(t, lo, hi, color="0.85", label="envelope (assumed)")
        for j, k in zip(sel, kinds):
            col = "tab:blue" if k == 0 else "tab:purple"
            ax[0, c].plot(t, res["traj"][j, :, 0] / s, color=col, lw=0.6, alpha=0.6)
            ax[1, c].plot(t, res["traj"][j, :, 1], color=col, lw=0.6, alpha=0.6)
        ax[0, c].set_title(f"x_pd = {s * 1e3:g} mm ({len(sel)} trajectories)", fontsize=9)
        ax[1, c].set_xlabel("t [s]")
    ax[0, 0].set_ylabel("(a)  x_p / x_pd [-]")
    ax[1, 0].set_ylabel("(b)  u_v [V]")
    ax[0, 0].plot([], [], color="tab:blue", label="box corners")
    ax[0, 0].plot([], [], color="tab:purple", label="random samples")
    ax[0, 0].legend(loc="lower right", fontsize=8)
    frac = res["summary"].get("envelope_fraction")
    fig.suptitle(f"Normalized positions and control signals; fraction of all {res['x_pd'].size} trajectories "
                 f"inside the envelope: {frac:.3f}", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_lyapunov(res, path, max_curves=60):
    """V(t) on a log axis for stored trajectories with a certificate; x marks a region exit."""
    import numpy as np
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
    import numpy as np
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
    import numpy as np
    from hsim.ensemble import VERDICTS
    pairs = [("beta", "m"), ("k", "Ps"), ("d", "ksp"), ("beta", "k"), ("m", "k"), ("Ps", "beta")]
    units = {"Ps": 1e-6, "beta": 1e-6, "m": 1, "d": 1, "ksp": 1e6, "k": 1e-3}
    labels = {"Ps": "P_s [MPa]", "beta": "beta [MPa]", "m": "m [kg]", "d": "d [N s/m]", "ksp": "k_sp [um/V]",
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
