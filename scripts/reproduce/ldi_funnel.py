"""Can a time-varying quadratic funnel of the T-S model prove a Fig. 2 step? (docs/steps.md Sec. 5, issue 11)

A candidate tube engine that needs no simulation: on the validity region the reduced loop's error obeys the
linear differential inclusion (LDI) ``e' in co{A_rho e}`` (docs/roa.md Sec. 1). A funnel
``E(t) = {e : e^T P(t) e <= 1}`` with ``P`` affine in t on windows ``[t_k, t_k+1]`` and

    (P_k+1 - P_k) / h_k + A_rho^T P(t) + P(t) A_rho <= 0    at t = t_k and t_k+1, every vertex rho,

contains every LDI trajectory that starts in ``E(0)`` (the condition is affine in t, so the window's ends
suffice). If ``e0 = -x_pd (1, 0, k/A, 0, ...)`` lies in ``E(0)`` and every ``E(t_k)`` lies inside the region
(``P_k >= a a^T / b^2`` per face; ``gamma <= 1`` below), the step stays in the region; a constant ``P`` after the
last window with ``A_rho^T P + P A_rho + 2 alpha P <= 0`` (``--terminal``) would end it in a certified set.
Unlike one Lyapunov ellipsoid, ``E(t)`` only has to hold the reachable set *at* t.

The probe (float, nothing here is a proof) minimizes ``gamma``, the largest ``(a^T P_k^-1 a) / b^2`` over the
faces ``|x_p - x_pd| <= X``, ``|P_L - k x_pd / A| <= f P_s,min - max(k/A) x_pd`` and the nodes (``gamma <= 1``:
the funnel fits). The region is ``x_pd -+ X`` with ``X = x_pd + 6 mm`` (centred: a centred ellipsoid through
the rest state spans ``x_pd`` on both sides of the target). Cases (``--cases``):

* ``mean``: one linear system, the mean of the nominal point's vertices: an exact linear flow, so the funnel
  measures only the window discretization;
* ``sectors``: the nominal point's distinct vertices (z1 in [g2, g1], z2 in [h2, h1]: 4 matrices);
* ``box``: the 64 vertices of the +-0.5 % box around nominal.

Usage: ``.venv/bin/python -m scripts.reproduce.ldi_funnel [--x-pd 0.02] [--windows 20] [--t-end 0.3]
[--first 5e-4] [--pl-frac 0.3] [--cases mean,sectors,box] [--terminal] [--out runs/steps]`` ->
``ldi_funnel.md`` / ``.json`` (a few seconds to ~1.5 min per case).
"""
from __future__ import annotations

import argparse
import time

import cvxpy as cp
import numpy as np

from certify.model.sector import Region
from certify.roa.design import relative_box
from certify.model.tsmodel import qft_vertices
from hsim import simulate
from hsim.model.params import nominal
from scripts.reproduce.common import write_outputs

MARGIN = 1e-6   # strictness of the matrix inequalities (scaled units)


def funnel(case: str, x_pd: float, windows: int, t_end: float, first: float, f: float, terminal: bool) -> dict:
    """Solve the funnel SDP of one case; returns status, gamma, half-widths and the solve time."""
    base = nominal()
    box = relative_box(0.005 if case == "box" else 0.0, base)
    X = x_pd + 0.006
    vm = qft_vertices(box, region=Region(xp=(x_pd - X, x_pd + X), pl_frac=f))
    n = vm.n
    # scale each error component by its largest magnitude along the nominal reduced step
    traj = simulate(base, x_pd, t_end=1.0, model="reduced")
    x_eq = np.zeros(n)
    x_eq[0], x_eq[2] = x_pd, base.k / base.A * x_pd
    err = traj.x - x_eq
    D = np.maximum(np.abs(err).max(axis=0), 1e-12)
    As = np.array([np.diag(1 / D) @ a @ np.diag(D) for a in vm.vertices])
    if case == "mean":
        As = As.mean(axis=0, keepdims=True)
    else:
        As = np.unique(As.round(12), axis=0)
    q = np.log(t_end / first) / (windows - 1)
    t = np.concatenate([[0.0], first * np.exp(q * np.arange(windows))])
    kap = [lo / base.A for lo in box["k"]]
    faces = [(0, X), (2, f * (box["Ps"][0] - base.Pr) - max(kap) * x_pd)]
    P = [cp.Variable((n, n), symmetric=True) for _ in range(windows + 1)]
    gam = cp.Variable()
    I = np.eye(n)
    cons = []
    for Pk in P:
        cons.append(Pk >> MARGIN * I)
        for i, b in faces:
            a = np.zeros((n, 1))
            a[i, 0] = D[i] / b
            cons.append(cp.bmat([[Pk, a], [a.T, cp.reshape(gam, (1, 1))]]) >> 0)
    for kv in kap:
        e0 = np.zeros(n)
        e0[0], e0[2] = -x_pd, -kv * x_pd
        cons.append(cp.quad_form(e0 / D, P[0]) <= 1.0)
    for k in range(windows):
        dP = (P[k + 1] - P[k]) / (t[k + 1] - t[k])
        for a in As:
            for Q in (P[k], P[k + 1]):
                cons.append(-(dP + a.T @ Q + Q @ a) >> MARGIN * I)
    if terminal:
        for a in As:
            cons.append(-(a.T @ P[-1] + P[-1] @ a + 2 * 0.5 * P[-1]) >> MARGIN * I)
    prob = cp.Problem(cp.Minimize(gam), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=cp.CLARABEL)
        status = prob.status
    except cp.error.SolverError as exc:   # Clarabel's NumericalError: reported, never read as a result
        status = f"solver error ({exc.__class__.__name__})"
    sec = time.perf_counter() - t0
    out = {"case": case, "vertices": int(len(As)), "pl_frac": f, "X": X, "windows": windows, "t_end": t_end,
           "status": status, "seconds": sec,
           "sim_max_abs_err": {"x_p": float(D[0]), "P_L": float(D[2])}}
    if status in ("optimal", "optimal_inaccurate"):   # inaccurate: shown as such, a probe only
        hw = []
        for Pk in P:
            Pi = np.linalg.inv(Pk.value)
            hw.append((float(np.sqrt(Pi[0, 0]) * D[0]), float(np.sqrt(Pi[2, 2]) * D[2])))
        out.update(gamma=float(gam.value), max_half_width={"x_p": max(h[0] for h in hw), "P_L": max(h[1] for h in hw)},
                   end_half_width={"x_p": hw[-1][0], "P_L": hw[-1][1]})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x-pd", type=float, default=0.02, help="step [m]")
    ap.add_argument("--windows", type=int, default=20)
    ap.add_argument("--t-end", type=float, default=0.3, help="end of the last window [s]")
    ap.add_argument("--first", type=float, default=5e-4, help="length of the first window [s] (geometric grid)")
    ap.add_argument("--pl-frac", type=float, default=0.3, help="f of the face |P_L| <= f P_s [-]")
    ap.add_argument("--cases", default="mean,sectors,box")
    ap.add_argument("--terminal", action="store_true", help="add the invariant end set (constant P, rate 0.5 1/s)")
    ap.add_argument("--out", default="runs/steps")
    a = ap.parse_args(argv)
    if not (0.0 < a.x_pd < 0.3 and a.windows >= 2 and 0.0 < a.first < a.t_end and 0.0 < a.pl_frac < 1.0):
        raise SystemExit("need 0 < --x-pd < 0.3 m, --windows >= 2, 0 < --first < --t-end [s], 0 < --pl-frac < 1")
    res = [funnel(c, a.x_pd, a.windows, a.t_end, a.first, a.pl_frac, a.terminal) for c in a.cases.split(",")]
    lines = [f"# T-S funnel probe: x_pd = {a.x_pd * 1e3:g} mm, {a.windows} windows over {a.t_end} s, f = {a.pl_frac}",
             "", "| case | vertices | status | gamma (<= 1 fits) | max half-width x_p / P_L | simulated max abs error "
             "x_p / P_L | solve [s] |", "|---|---|---|---|---|---|---|"]
    for r in res:
        g = f"{r['gamma']:.3f}" if "gamma" in r else "-"
        hw = (f"{r['max_half_width']['x_p'] * 1e3:.1f} mm / {r['max_half_width']['P_L'] / 1e6:.2f} MPa"
              if "gamma" in r else "-")
        s = r["sim_max_abs_err"]
        lines.append(f"| {r['case']} | {r['vertices']} | {r['status']} | {g} | {hw} | {s['x_p'] * 1e3:.1f} mm / "
                     f"{s['P_L'] / 1e6:.2f} MPa | {r['seconds']:.1f} |")
    write_outputs(a.out, "ldi_funnel", {"args": vars(a), "cases": res}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
