"""Plot of a certified region of attraction with simulated reduced-model trajectories (``certify roa --plot``).

The certified sublevel sets of a common-P analysis (:func:`certify.roa.analyze`) projected
on ``(x_p, P_L)``, the validity region, and step responses from rest simulated with
:func:`hsim.simulation.simulate` and checked with :func:`certify.roa.check_trajectory`.
The trajectories are an observation, not part of the proof (``docs/roa.md`` Sec. 5).
"""
from __future__ import annotations

import itertools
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


def _real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def plot_roa(analysis: RoaAnalysis, path, *, x_pd=None, n_traj: int = 6, seed: int = 0, t_end: float = 1.0,
             title=None, extra_steps=()) -> dict:
    """Plot the certified sublevel sets projected on (x_p, P_L) with the validity region and trajectories.

    For a common P (``cqlf``): one ellipse ``{V <= c*}`` and one ``{V <= V(e0)}`` per end of
    the k range (the equilibrium ``(x_pd, k x_pd / A)`` moves with k), the four faces of the
    validity region at ``P_s,min`` (the face that sets c* drawn thick), the target step (a
    vertical line at ``x_pd`` and the equilibria) and reduced-model trajectories from rest
    for the box corners in (k, P_s) and ``n_traj`` random parameter points (``seed``).
    Steps in ``extra_steps`` (e.g. the Fig. 2 steps) are simulated too, one colour per step,
    dashed if not certified. The legend names every level (c*, V(e0)), the faces, the steps
    and their verdicts; all of them are read from ``analysis`` (exact values rounded to
    float) and from the simulations. Axes: x_p [mm], P_L [MPa]. Without a proof
    (``analysis.proof`` False) the title says "NOT A PROOF" and the legend says "inside the
    sublevel set" instead of "certified".

    Parameters
    ----------
    analysis : certify.roa.RoaAnalysis
        A common-P analysis with a usable P.
    path : str or path
        PNG file (parent directories are created).
    x_pd : float, optional
        Step [m] of the drawn sets; default the largest certified step.
    n_traj : int
        Random parameter points (>= 0) besides the (k, P_s) corners.
    t_end : float
        Simulated time [s] (> 0).

    Returns
    -------
    dict
        ``x_pd`` [m], ``c_star``, ``binding_face`` (the face of the region that sets c*) and
        the trajectories' check results (V non-increasing, inside region).

    Raises
    ------
    ValueError
        The analysis is not a common-P analysis with a usable P; ``x_pd``, ``n_traj`` or
        ``t_end`` out of range.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from hsim.simulation import simulate

    if analysis.kind != "cqlf":
        raise ValueError(f"plot_roa: `analysis.kind` must be 'cqlf' (a common P), got {analysis.kind!r}")
    if analysis.P is None or not analysis.boxes:
        raise ValueError("plot_roa: `analysis` has no usable P (`analysis.P` is None or `analysis.boxes` empty)")
    if x_pd is not None and not (_real(x_pd) and math.isfinite(x_pd) and x_pd != 0):
        raise ValueError(f"plot_roa: `x_pd` must be a finite non-zero step [m], got {x_pd!r}")
    if isinstance(n_traj, bool) or not isinstance(n_traj, (int, np.integer)) or n_traj < 0:
        raise ValueError(f"plot_roa: `n_traj` must be an integer >= 0, got {n_traj!r}")
    if not (_real(t_end) and math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"plot_roa: `t_end` must be a finite time > 0 [s], got {t_end!r}")
    xs = analysis.max_step(1) if x_pd is None else float(x_pd)
    P = analysis.P
    reg = analysis.region
    Ps_lo = analysis.ranges["Ps"][0]
    base = analysis.base
    proven = "certified" if analysis.proof else "inside the sublevel set (not a proof)"
    fig, ax = plt.subplots(figsize=(11, 5.8))
    mm, MPa = 1e3, 1e-6
    lo, hi = reg.xp
    fp = reg.pl_frac * Ps_lo
    cs = analysis.c_star(xs)
    lb = min(analysis.boxes, key=lambda b: float(b.c_star(xs)))
    binding = lb.binding(xs).face
    face_xy = {"x_p <= hi": ([hi, hi], [-fp, fp]), "x_p >= lo": ([lo, lo], [-fp, fp]),
               "P_L <= f P_s": ([lo, hi], [fp, fp]), "P_L >= -f P_s": ([lo, hi], [-fp, -fp])}
    for face, (fx, fy) in face_xy.items():
        ax.plot(np.array(fx) * mm, np.array(fy) * MPa, color="k", lw=3.0 if face == binding else 1.2,
                solid_capstyle="butt")
    handles = [Line2D([], [], color="k", lw=1.2,
                      label=f"validity region at P_s,min = {Ps_lo * MPa:.4g} MPa:\n{lo * mm:g} \u2264 x_p \u2264 "
                            f"{hi * mm:g} mm, |P_L| \u2264 f P_s,min = {fp * MPa:.4g} MPa\n(f = {reg.pl_frac:.4g})"),
               Line2D([], [], color="k", lw=3.0, label=f"face that sets c*: {binding}")]
    ks = sorted({analysis.ranges["k"][0], analysis.ranges["k"][1]})
    for kk, col in zip(ks, ("tab:blue", "tab:purple")):
        ctr = np.array([xs, kk * xs / analysis.A])
        u = np.zeros(P.shape[0])
        u[STATE_XP], u[STATE_PL] = 1.0, kk / analysis.A
        v0 = xs * xs * float(u @ P @ u)
        for c, sty, lab in ((cs, "-", "c*"), (v0, ":", "V(e0)")):
            if c <= 0:
                continue
            pts = projection_ellipse(P, c) + ctr
            ax.plot(pts[:, 0] * mm, pts[:, 1] * MPa, sty, color=col, lw=1.4)
            handles.append(Line2D([], [], ls=sty, color=col, lw=1.4,
                                  label=f"{{V \u2264 {lab}}}: {lab} = {c:.5g} (k = {kk / 1e3:g} kN/m)"))
        ax.plot(ctr[0] * mm, ctr[1] * MPa, "x", color=col, ms=8, mew=1.5)
    handles.append(Line2D([], [], ls="", marker="x", color="k", ms=8, mew=1.5,
                          label="equilibrium (x_pd, k x_pd / A), each end of k"))
    ax.axvline(xs * mm, color="0.4", ls="-.", lw=0.8)
    how = "the largest certified step" if x_pd is None else "given"
    handles.append(Line2D([], [], color="0.4", ls="-.", lw=0.8, label=f"target step x_pd = {xs * mm:.4g} mm\n({how})"))
    rng = np.random.default_rng(seed)
    pts_theta = []
    for kk in ks:
        for ps in sorted({analysis.ranges["Ps"][0], analysis.ranges["Ps"][1]}):
            th = {nm: 0.5 * (a + b) for nm, (a, b) in analysis.ranges.items()}
            th.update(k=kk, Ps=ps)
            pts_theta.append(th)
    n_corner = len(pts_theta)
    for _ in range(n_traj):
        pts_theta.append({nm: float(rng.uniform(a, b)) if b > a else a for nm, (a, b) in analysis.ranges.items()})
    handles.append(Line2D([], [], ls="", label=f"reduced-model trajectories from rest, {t_end:g} s:\n"
                                               f"{n_corner} (k, P_s) corner{'s' if n_corner != 1 else ''} + {n_traj} random point"
                                               f"{'s' if n_traj != 1 else ''} per step"))
    checks = []
    steps = [(xs, True)] + [(float(s), analysis.ok(s) and analysis.proof) for s in extra_steps]
    others = itertools.cycle(("tab:orange", "tab:red", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray"))
    for n, (s, certified) in enumerate(steps):
        col = "tab:green" if n == 0 else next(others)
        n_ok = 0
        for th in pts_theta:
            p = base.replace(**th)
            tr = simulate(p, x_pd=s, t_end=t_end, model="reduced", rtol=1e-8, controller=analysis.controller)
            chk = check_trajectory(P, tr, x_pd=s, k=th["k"], A=analysis.A, region=reg, Ps=th["Ps"],
                                   c_star=analysis.c_star(s) if certified else None)
            chk.pop("V")
            chk.update(x_pd=s, theta=th, certified=bool(analysis.theta_ok(th, s)))
            checks.append(chk)
            n_ok += chk["certified"]
            ax.plot(tr.x[:, 0] * mm, tr.x[:, 2] * MPa, "-" if chk["certified"] else "--", lw=0.8, color=col,
                    alpha=0.85)
        verdict = (proven if n_ok == len(pts_theta) else "not certified" if n_ok == 0
                   else f"{proven} for {n_ok} of {len(pts_theta)} points")
        handles.append(Line2D([], [], ls="-" if n_ok else "--", color=col, lw=0.8,
                              label=f"x_pd = {s * mm:.4g} mm: {verdict}"))
    ax.plot([0], [0], "o", color="k", ms=4)
    handles.append(Line2D([], [], ls="", marker="o", color="k", ms=4, label="start: rest (x_p = 0, P_L = 0)"))
    ax.set_xlabel("piston position x_p [mm]")
    ax.set_ylabel("load pressure P_L = P_1 \u2212 P_2 [MPa]")
    tag = "  (NOT A PROOF)" if not analysis.proof else ""
    ax.set_title(title or f"Certified region of attraction, {analysis.kind} (common P), preset {analysis.preset}: "
                          f"step {xs * mm:.4g} mm{tag}", fontsize=10)
    ax.legend(handles=handles, fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), alignment="left",
              title="c*: largest level of V inside the region\nV(e0): level of the start (rest)", title_fontsize=7.5)
    ax.grid(alpha=0.3)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return {"x_pd": xs, "c_star": cs, "binding_face": binding, "trajectories": checks}
