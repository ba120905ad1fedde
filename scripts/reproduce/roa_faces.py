"""Which face of the validity region limits a quadratic certificate's step (docs/roa.md Sec. 2, issue 11).

For one common-P certificate (default: the main job's ROA-designed P at the frozen nominal point,
``runs/paper/cert/roa_nominal_designed.h5``, written by ``make run``) and the steps
``s`` = its largest certified step and the Fig. 2 steps 20, 30, 40 mm:

* the exact analysis (:func:`certify.roa.analyze`): c*, the face that sets it, the
  Cauchy-Schwarz bound ``min(hi / 2, f P_s / (2 kappa))`` of every centred quadratic V;
* the sublevel set through the rest state, ``{e^T P e <= V(e0)}``, ``e0 = -s (1, 0, kappa, 0, ...)``:
  its half-widths in x_p and P_L, ``sqrt(V(e0) (P^-1)_ii)`` [m, Pa], against the distance from
  the target to the region's faces (``hi - s`` for x_p, ``f P_s - kappa s`` for P_L);
* the reduced-model step response (:func:`hsim.simulate`, rtol 1e-8): the largest |P_L| and
  the largest |x_p - x_pd| it actually reaches.

The P_L half-width grows linearly with s, so the step at which it reaches the face is the
certified step whenever that face binds; the simulated P_L stays far inside.

Usage: ``.venv/bin/python -m scripts.reproduce.roa_faces [CERT] [--out runs/roa]`` ->
``roa_faces.md`` / ``roa_faces.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import hsim
from certify import load
from certify.roa import analyze

DEFAULT_CERT = Path("runs/paper/cert/roa_nominal_designed.h5")
STEPS = (0.02, 0.03, 0.04)


def faces(path: Path) -> dict:
    cert = load(path)
    if cert.status != "certified":
        raise SystemExit(f"{path}: status {cert.status!r}, not an exactly verified certificate")
    ra = analyze(cert)
    if ra.kind != "cqlf":
        raise SystemExit(f"{path}: a common-P certificate is needed here, got kind {ra.kind!r}")
    P = np.asarray(ra.P, dtype=float)
    Pinv = np.linalg.inv(P)
    base = ra.base
    kappa = base.k / ra.A                        # P_L at the equilibrium per metre of step [Pa/m]
    lo, hi = ra.region.xp
    f = ra.region.pl_frac
    Ps = base.Ps
    rep = ra.report()
    s_star = rep["max_step"]
    rows = []
    for s in (s_star,) + STEPS:
        u = np.zeros(P.shape[0])
        u[0], u[2] = 1.0, kappa
        e0 = -s * u
        V0 = float(e0 @ P @ e0)
        w_xp = float(np.sqrt(V0 * Pinv[0, 0]))
        w_pl = float(np.sqrt(V0 * Pinv[2, 2]))
        tr = hsim.simulate(base, s, 1.0, model="reduced", rtol=1e-8)
        rows.append({
            "x_pd_m": s, "V0": V0, "c_star": ra.c_star(s), "certified": bool(ra.ok(s)),
            "binding_face": ra.report(s)["binding"]["face"],
            "halfwidth_xp_m": w_xp, "room_xp_m": hi - s,
            "halfwidth_PL_Pa": w_pl, "room_PL_Pa": f * Ps - kappa * s,
            "simulated_max_abs_PL_Pa": float(np.max(np.abs(tr.x[:, 2]))),
            "simulated_max_abs_error_xp_m": float(np.max(np.abs(tr.x[:, 0] - s))),
            "simulated_status": str(tr.status),
        })
    return {"certificate": str(path), "region": {"xp": [lo, hi], "pl_frac": f}, "Ps_Pa": Ps, "kappa_Pa_per_m": kappa,
            "max_step_m": s_star, "binding_at_max_step": rep["binding"]["face"],
            "quadratic_bound_m": rep["quadratic_bound"], "bound_xp_face_m": hi / 2,
            "bound_PL_face_m": f * Ps / (2 * kappa), "rows": rows}


def render(r: dict) -> str:
    L = ["# The face that limits the certified step", "",
         f"Certificate `{r['certificate']}`; region x_p in [{r['region']['xp'][0]:g}, {r['region']['xp'][1]:g}] m, "
         f"|P_L| <= {r['region']['pl_frac']:.4g} P_s, P_s = {r['Ps_Pa'] / 1e6:.4g} MPa, "
         f"kappa = k / A = {r['kappa_Pa_per_m'] / 1e6:.4g} MPa/m.", "",
         f"Largest certified step {1e3 * r['max_step_m']:.3f} mm; face that sets c* there: `{r['binding_at_max_step']}`. "
         f"Cauchy-Schwarz bound of every centred quadratic V: min(hi/2 = {1e3 * r['bound_xp_face_m']:.1f} mm, "
         f"f P_s / (2 kappa) = {1e3 * r['bound_PL_face_m']:.0f} mm) = {1e3 * r['quadratic_bound_m']:.1f} mm.", "",
         "| step [mm] | certified | face setting c* | sublevel set through rest: x_p half-width [mm] (room to the face) "
         "| P_L half-width [MPa] (room to the face) | simulated max \\|P_L\\| [MPa] | simulated max \\|x_p - x_pd\\| [mm] |",
         "|---|---|---|---|---|---|---|"]
    for w in r["rows"]:
        L.append(f"| {1e3 * w['x_pd_m']:.3f} | {'yes' if w['certified'] else 'no'} | `{w['binding_face']}` | "
                 f"{1e3 * w['halfwidth_xp_m']:.1f} ({1e3 * w['room_xp_m']:.1f}) | "
                 f"{w['halfwidth_PL_Pa'] / 1e6:.2f} ({w['room_PL_Pa'] / 1e6:.2f}) | "
                 f"{w['simulated_max_abs_PL_Pa'] / 1e6:.2f} | {1e3 * w['simulated_max_abs_error_xp_m']:.1f} |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scripts.reproduce.roa_faces", description=__doc__.split("\n")[0])
    ap.add_argument("cert", nargs="?", default=str(DEFAULT_CERT), help=f"common-P certificate (default {DEFAULT_CERT})")
    ap.add_argument("--out", default="runs/roa", help="output directory (default runs/roa)")
    args = ap.parse_args(argv)
    r = faces(Path(args.cert))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "roa_faces.json").write_text(json.dumps(r, indent=1) + "\n")
    md = render(r)
    (out / "roa_faces.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
