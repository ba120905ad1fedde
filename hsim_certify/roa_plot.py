"""Plot of a certified region of attraction with simulated reduced-model trajectories (``certify roa --plot``).

The certified sublevel sets of a common-P analysis (:func:`certify.roa.analyze`) projected
on ``(x_p, P_L)``, the validity region, and step responses from rest simulated with
:func:`hsim.simulation.simulate` and checked with :func:`certify.roa.check_trajectory`.
The trajectories are an observation, not part of the proof (``docs/roa.md`` Sec. 5).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from certify.bounds import STATE_PL, STATE_XP
from certify.roa import RoaAnalysis, check_trajectory

__all__ = ["plot_roa", "projection_ellipse"]


def projection_ellipse(P, c: float, idx=(STATE_XP, STATE_PL), n_points: int = 361) -> np.ndarray:
    """Boundary of the projection of ``{e : e^T P e <= c}`` on two coordinates.

    The projection is the ellipse ``{y : y^T (E P^{-1} E^T)^{-1} y <= c}`` (``E`` selects
    ``idx``); returned as points ``(n_points, 2)`` relative to the centre (float, in the
    units of the selected states, e.g. [m] and [Pa]).
    """
    P = np.asarray(P, dtype=np.float64)
    d = np.sqrt(np.diag(P))
    Ps = P / d[:, None] / d[None, :]                 # equilibrate: P = D Ps D
    Q = np.linalg.inv(Ps) / d[:, None] / d[None, :]
    S = Q[np.ix_(idx, idx)] * float(c)
    L = np.linalg.cholesky(0.5 * (S + S.T))
    t = np.linspace(0.0, 2.0 * math.pi, n_points)
    return (L @ np.vstack([np.cos(t), np.sin(t)])).T


def plot_roa(analysis: RoaAnalysis, path, *, x_pd=None, n_traj: int = 6, seed: int = 0, t_end: float = 1.0,
             title=None, extra_steps=()) -> dict:
    """Plot the certified sublevel sets projected on (x_p, P_L) with the validity region and trajectories.

    For a common P (``cqlf``): one ellipse ``{V <= c*}`` and one ``{V <= V(e0)}`` per end of
    the k range (the equilibrium ``(x_pd, k x_pd / A)`` moves with k), the validity region at
    ``P_s,min`` and reduced-model trajectories from rest for the box corners in (k, P_s) and
    ``n_traj`` random parameter points (``seed``). Steps in ``extra_steps`` (e.g. the Fig. 2
    steps) are simulated too and drawn dashed if they are not certified.

    Parameters
    ----------
    analysis : certify.roa.RoaAnalysis
        A common-P analysis with a usable P.
    path : str or path
        PNG file (parent directories are created).
    x_pd : float, optional
        Step [m] of the drawn sets; default the largest certified step.
    t_end : float
        Simulated time [s].

    Returns
    -------
    dict
        ``x_pd`` [m], ``c_star`` and the trajectories' check results (V non-increasing, inside region).

    Raises
    ------
    ValueError
        The analysis is not a common-P analysis with a usable P.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hsim.simulation import simulate

    if analysis.kind != "cqlf" or analysis.P is None or not analysis.boxes:
        raise ValueError("plot_roa: needs a common-P (cqlf) analysis with a usable P")
    xs = analysis.max_step(1) if x_pd is None else float(x_pd)
    P = analysis.P
    reg = analysis.region
    Ps_lo = analysis.ranges["Ps"][0]
    base = analysis.base
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    lo, hi = reg.xp
    fp = reg.pl_frac * Ps_lo / 1e6
    ax.add_patch(matplotlib.patches.Rectangle((lo, -fp), hi - lo, 2 * fp, fill=False, ec="k", lw=1.2,
                                              label=f"validity region (P_s = {Ps_lo / 1e6:g} MPa)"))
    ks = sorted({analysis.ranges["k"][0], analysis.ranges["k"][1]})
    cs = analysis.c_star(xs)
    for kk in ks:
        ctr = np.array([xs, kk * xs / analysis.A])
        u = np.zeros(P.shape[0])
        u[STATE_XP], u[STATE_PL] = 1.0, kk / analysis.A
        v0 = xs * xs * float(u @ P @ u)
        for c, sty, lab in ((cs, "-", "{V <= c*}"), (v0, ":", "{V <= V(e0)}")):
            if c <= 0:
                continue
            pts = projection_ellipse(P, c) + ctr
            ax.plot(pts[:, 0], pts[:, 1] / 1e6, sty, color="tab:blue" if kk == ks[0] else "tab:purple",
                    label=f"{lab}, k = {kk / 1e3:g} kN/m")
        ax.plot(*ctr * [1, 1e-6], "x", color="k")
    rng = np.random.default_rng(seed)
    pts_theta = []
    for kk in ks:
        for ps in sorted({analysis.ranges["Ps"][0], analysis.ranges["Ps"][1]}):
            th = {nm: 0.5 * (a + b) for nm, (a, b) in analysis.ranges.items()}
            th.update(k=kk, Ps=ps)
            pts_theta.append(th)
    for _ in range(n_traj):
        pts_theta.append({nm: float(rng.uniform(a, b)) if b > a else a for nm, (a, b) in analysis.ranges.items()})
    checks = []
    steps = [(xs, True)] + [(float(s), analysis.ok(s) and analysis.proof) for s in extra_steps]
    for s, certified in steps:
        for th in pts_theta:
            p = base.replace(**th)
            tr = simulate(p, x_pd=s, t_end=t_end, model="reduced", rtol=1e-8, controller=analysis.controller)
            chk = check_trajectory(P, tr, x_pd=s, k=th["k"], A=analysis.A, region=reg, Ps=th["Ps"],
                                   c_star=analysis.c_star(s) if certified else None)
            chk.pop("V")
            chk.update(x_pd=s, theta=th, certified=bool(analysis.theta_ok(th, s)))
            checks.append(chk)
            ax.plot(tr.x[:, 0], tr.x[:, 2] / 1e6, "-" if chk["certified"] else "--", lw=0.7,
                    color="tab:green" if chk["certified"] else "tab:red", alpha=0.8)
    ax.plot([], [], "-", color="tab:green", lw=0.7, label="reduced-model trajectories (certified step)")
    if extra_steps:
        ax.plot([], [], "--", color="tab:red", lw=0.7, label="trajectories of steps not certified")
    ax.plot([0], [0], "o", color="k", ms=4, label="start (rest)")
    ax.set_xlabel("x_p [m]")
    ax.set_ylabel("P_L [MPa]")
    tag = "" if analysis.proof else "  (NOT A PROOF)"
    ax.set_title(title or f"certified sublevel sets, step {xs:.5g} m, preset {analysis.preset}{tag}", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return {"x_pd": xs, "c_star": cs, "trajectories": checks}
