"""Falsification independent of the integrator: Vdot at random states of the validity region."""
from __future__ import annotations

import dataclasses

import numpy as np

from hsim.ensemble.certificates import as_certificates, kernel_arrays
from hsim.ensemble.design import sample
from hsim.lyapunov import MODEL_FULL, MODEL_REDUCED, lyapunov_point, region_exit, row_magnitudes, vdot_tolerance
from hsim.model import closed_loop as _m
from hsim.model.controller import Controller, as_controller, qft
from hsim.model.params import UNCERTAIN, Params, nominal

__all__ = ["falsify"]


def falsify(certificates, box, n: int, *, seed: int, model: str = "reduced", base: Params | None = None,
            controller: Controller | None = None, x_pd=0.02) -> dict:
    """Sample parameters in ``box`` and states in the validity region; check Vdot below its rounding bound.

    Uses the nonlinear vector field (reduced or full model) directly, no integration.
    ``certificates`` is a certificate set (:mod:`hsim.ensemble.certificates`): it must
    describe the loop ``base`` (default nominal) / ``controller`` (default Eq. 53)
    (``check_loop``, else ``ValueError``) and gives P, region and sector per sample;
    a parameter point no certificate covers is not checked. ``box`` maps every name
    of UNCERTAIN to (lo, hi) [SI]; parameters are uniform in it (``seed``), ``x_pd``
    [m] the step. Returns ``n_checked``, ``n_violations`` (points with Vdot above its
    rounding bound: contradictions of the certificate) and the worst Vdot / V [1/s].

    States: x_p uniform in the region's x_p interval [m], v_p in +-0.5 m/s, P_L in
    +-f (P_s - P_r) [Pa], x_v in +-0.3 mm, v_v in +-0.05 m/s, each controller state
    uniform in +-50 times its peak response to a 1 mm error step (the response to a
    50 mm error, the region's half width).
    """
    from hsim.simulation import _check_xpd_scalar, _controller_scales
    if model not in ("full", "reduced"):
        raise ValueError(f"`model` must be 'full' or 'reduced', got {model!r}")
    base = nominal() if base is None else base
    x_pd = _check_xpd_scalar(x_pd, base)
    controller = qft() if controller is None else as_controller(controller)
    certificates = as_certificates(certificates)
    certificates.check_loop(base, controller)
    rng = np.random.default_rng(int(seed))
    th = sample({k: tuple(v) for k, v in box.items()}, n, method="uniform", seed=int(seed))
    Pm, sect, cid = kernel_arrays(certificates, th, n, base)
    n_viol, worst, n_checked = 0, -np.inf, 0
    mid = MODEL_REDUCED if model == "reduced" else MODEL_FULL
    nc = controller.order
    cscale = 50.0 * _controller_scales(controller.A.tobytes(), controller.B.tobytes(), nc)
    e, xa, ed, mg = (np.empty(5 + nc) for _ in range(4))
    for i in range(n):
        xlo, xhi, f, g1, g2, h1, h2, _ = sect[i]
        params = dataclasses.replace(base, **{k: float(th[k][i]) for k in UNCERTAIN})
        p = _m.pack(params, controller, x_pd)
        ps = params.Ps - params.Pr
        x = np.empty(5 + nc if mid == MODEL_REDUCED else 6 + nc)
        x[0] = rng.uniform(xlo, xhi)
        x[1] = rng.uniform(-0.5, 0.5)
        if mid == MODEL_REDUCED:
            x[2] = rng.uniform(-f, f) * ps
            off = 3
        else:
            pl = rng.uniform(-f, f) * ps
            x[2], x[3] = 0.5 * (params.Ps + params.Pr + pl), 0.5 * (params.Ps + params.Pr - pl)
            off = 4
        x[off] = rng.uniform(-3e-4, 3e-4)
        x[off + 1] = rng.uniform(-0.05, 0.05)
        x[off + 2:] = rng.uniform(-1, 1, nc) * cscale
        if cid[i] < 0 or region_exit(x, p, mid, xlo, xhi, f, g1, g2, h1, h2) != 0:
            continue
        P = Pm[i]
        V, Vd = lyapunov_point(x, p, mid, P, e, xa, ed, mg, np.empty(x.size))
        if not (np.isfinite(V) and np.isfinite(Vd)):   # a check that cannot be evaluated is not a pass
            raise RuntimeError(f"falsify: V = {V!r}, Vdot = {Vd!r} at sample {i} (state {x.tolist()!r}, certificate "
                               f"{int(cid[i])}): not finite")
        row_magnitudes(x, p, mid, mg)
        n_checked += 1
        if Vd > vdot_tolerance(P, e, ed, mg, xa):
            n_viol += 1
        worst = max(worst, Vd / V if V > 0 else -np.inf)
    return {"n_checked": n_checked, "n_violations": n_viol, "max_vdot_over_v": float(worst)}
