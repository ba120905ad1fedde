"""Simulate and check N trajectories in one numba kernel: step metrics, region exits, Lyapunov verdicts.

Every trajectory is integrated with the Rodas5P kernel (:mod:`hsim.ode.rosenbrock`) and
then analysed at every output point:

* step metrics of x_p (:mod:`hsim.metrics`, python-control ``step_info`` defaults),
  max |P_L|/(P_s - P_r), max |x_v|, peak |u_v|, the drift
  max |P_1 + P_2 - P_s - P_r| / (P_s - P_r) by which the full model departs from the
  reduced one, whether x_p/x_pd stays inside the envelope (:class:`Envelope`);
* the Lyapunov check (:mod:`hsim.lyapunov`) against the certificate that covers the
  trajectory's parameters, and the verdict (:data:`VERDICTS`):

  ``decreasing``   Vdot < 0 at every output point (all inside the validity region)
                   and V non-increasing between points;
  ``left-region``  the state left the validity region (time and bound recorded);
                   no contradiction is possible outside it;
  ``uncertified``  no certificate covers the parameters;
  ``violation``    Vdot >= its rounding bound at a point inside the region, or V
                   increased between two points inside the region by more than the
                   integration allowance: a contradiction of the certificate (also
                   where V or Vdot is not finite at such a point: it fails closed);
  ``failed``       the integration failed (step-size underflow, max steps).

:func:`simulate_checked` is the validating Python layer over the kernel.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from hsim.ensemble.certificates import as_certificates, kernel_arrays
from hsim.ensemble.envelope import Envelope
from hsim.lyapunov import (MODEL_FULL, MODEL_REDUCED, lyapunov_point, region_exit, row_magnitudes, v_tolerance,
                           vdot_tolerance)
from hsim.metrics import RISE_TIME_LIMITS, SETTLING_TIME_THRESHOLD, step_metrics
from hsim.model import closed_loop as _m
from hsim.model.controller import Controller, as_controller, qft
from hsim.model.params import Params, nominal
from hsim.ode.common import GUARD_STOP, MAX_RTOL, NOT_RUN, STATS_FIELDS, SUCCESS, validate_count, validate_rtol
from hsim.ode.solve import validate_max_steps
from hsim.ode.specialize import bind, specialize
from hsim.simulation import _check_model, _check_xpd, _t_end, default_atol, pack_batch, validate_samples

__all__ = ["simulate_checked", "simulate_resolved", "VERDICTS", "METRICS", "METRIC_INDEX", "Metric", "DECIMATED",
           "COUNTERS",
           "integration_failed", "V_DECREASING", "V_LEFT", "V_UNCERT", "V_VIOLATION", "V_FAILED"]

VERDICTS = ("decreasing", "left-region", "uncertified", "violation", "failed")
V_DECREASING, V_LEFT, V_UNCERT, V_VIOLATION, V_FAILED = range(5)


class Metric(NamedTuple):
    """One column of a kernel output table (``metrics``, decimated rows): name, SI unit, description."""

    name: str
    unit: str
    description: str


#: The columns of ``metrics``, in order (the first four: :data:`hsim.metrics.METRIC_NAMES`).
METRICS = (
    Metric("rise_time", "s", "10 % -> 90 % rise time of x_p"),
    Metric("settling_time", "s", "2 % settling time of x_p"),
    Metric("overshoot", "%", "overshoot of x_p over x_pd"),
    Metric("steady_state_error", "m", "x_pd - x_p(t_end)"),
    Metric("max_PL_over_Ps", "-", "max |P_L| / (P_s - P_r)"),
    Metric("max_xv", "m", "max |x_v|"),
    Metric("peak_u", "V", "max |u_v|"),
    Metric("sum_pressure_drift", "-", "max |P_1 + P_2 - P_s - P_r| / (P_s - P_r) (full model; NaN: reduced)"),
    Metric("V0", "-", "V = e^T P e at t = 0 (dimensionless: P[i, j] in 1/(unit_i unit_j), Eq. 64)"),
    Metric("V_end", "-", "V at the last output point"),
    Metric("min_decay_observed", "1/s", "min -Vdot / (2 V) over the points inside the region"),
    Metric("n_region_points", "-", "output points inside the validity region"),
    Metric("n_vdot_violations", "-", "points inside the region where Vdot exceeds its rounding bound (or V, Vdot are not finite)"),
    Metric("n_v_increases", "-", "rises of V between points inside the region beyond the integration allowance"),
    Metric("in_envelope", "-", "1 if x_p / x_pd stayed inside the envelope, else 0"),
)
#: The columns of a decimated trajectory row (``dec``; ``traj`` of a result file), in order.
DECIMATED = (
    Metric("x_p", "m", "piston position"),
    Metric("u_v", "V", "valve voltage"),
    Metric("V", "-", "V = e^T P e of the certificate that applies (NaN: none)"),
)
#: Columns of the guard's ``counters`` (:data:`hsim.model.closed_loop.COUNT_CLAMPED`; the other slots unused).
COUNTERS = tuple("clamped_steps" if i == _m.COUNT_CLAMPED else f"unused_{i}" for i in range(4))
#: Metric name -> column of ``metrics``.
METRIC_INDEX = {m.name: i for i, m in enumerate(METRICS)}
# columns written by the kernel (module globals are compile-time constants for numba)
(_MAX_PL, _MAX_XV, _PEAK_U, _DRIFT, _V0, _V_END, _MIN_DECAY, _N_REGION, _N_VIOL, _N_INCR,
 _IN_ENV) = (METRIC_INDEX[m.name] for m in METRICS[4:])
#: Allowance for V between output points: states are known to ~ INTEGRATION_ALLOWANCE * (atol + rtol |x|).
INTEGRATION_ALLOWANCE = 100.0
_RISE_LO, _RISE_HI = RISE_TIME_LIMITS
_SETTLING = SETTLING_TIME_THRESHOLD

@njit(cache=True, error_model="numpy")
def _u_of(x, p, off):
    """Controller output u_v [V] at state x (controller states from index ``off``)."""
    nc = int(p[_m.INC])
    c = _m.ICTRL + nc * nc + nc
    u = p[c + nc] * (p[_m.IXPD] - x[0])
    for i in range(nc):
        u += p[c + i] * x[off + i]
    return u


@njit(cache=True, error_model="numpy")
def _analyze(traj, loop, cert, check, out):
    """Metrics, region exits and the Lyapunov verdict of one trajectory; returns (verdict, exit code, exit time [s]).

    traj  = (Y, n_out, status, t_last, x_last): output rows (n_eval, n_states) of which n_out are filled,
            the integration status, the last time [s] and state reached;
    loop  = (t_eval, p, model): output grid [s], packed parameters (hsim.model.closed_loop.pack),
            MODEL_FULL or MODEL_REDUCED;
    cert  = (P, cid, sect): Lyapunov matrix (8, 8), certificate index (-1: none), region and sector
            (hsim.ensemble.certificates.SECT_FIELDS);
    check = (env_lo, env_hi, atol, rtol): envelope bounds of x_p/x_pd [-] on t_eval, integration tolerances;
    out   = (met, dec_out, dec): metrics row (METRICS), decimated rows [x_p, u_v, V], decimation.
    """
    Y, n_out, status, t_last, x_last = traj
    t_eval, p, model = loop
    P, cid, sect = cert
    env_lo, env_hi, atol, rtol = check
    met, dec_out, dec = out
    n = Y.shape[1]
    ne = t_eval.size
    xpd = p[_m.IXPD]
    ps = p[_m.IPS] - p[_m.IPR]
    off = 6 if model == MODEL_FULL else 5
    y0 = np.empty(n_out)
    for i in range(n_out):
        y0[i] = Y[i, 0]
    tmp = np.empty(4)
    step_metrics(t_eval, y0, n_out, xpd, _SETTLING, _RISE_LO, _RISE_HI, tmp)
    for j in range(4):
        met[j] = tmp[j]
    e = np.empty(8)
    xabs = np.empty(8)
    edot = np.empty(8)
    mag = np.empty(8)
    dx = np.empty(n)
    xlo, xhi, plf, g1, g2, h1, h2, rate = sect[0], sect[1], sect[2], sect[3], sect[4], sect[5], sect[6], sect[7]
    # max |P_L| and max |P_1 + P_2 - P_s - P_r| are divided by ps once at the end: a correctly rounded division by
    # ps > 0 is monotone, so max(a_i) / ps is max(a_i / ps) bit for bit, without a division per point
    maxpl = 0.0
    maxxv = 0.0
    peaku = 0.0
    drift = 0.0
    exit_code = 0
    exit_time = math.nan
    n_region = 0
    n_viol = 0
    n_incr = 0
    min_decay = math.inf
    V0 = math.nan
    Vend = math.nan
    Vprev = math.nan
    prev_inside = False
    in_env = n_out == ne
    j_dec = 0           # the next decimated row and its point (no integer division per point)
    i_dec = 0
    for i in range(n_out):
        x = Y[i]
        pl = x[2] - x[3] if model == MODEL_FULL else x[2]
        maxpl = max(maxpl, abs(pl))
        maxxv = max(maxxv, abs(x[off - 2]))
        u = _u_of(x, p, off)
        peaku = max(peaku, abs(u))
        if model == MODEL_FULL:
            drift = max(drift, abs(x[2] + x[3] - p[_m.IPS] - p[_m.IPR]))
        r = x[0] / xpd
        if r < env_lo[i] or r > env_hi[i]:
            in_env = False
        V = math.nan
        if cid >= 0:
            code = region_exit(x, p, model, xlo, xhi, plf, g1, g2, h1, h2)
            V, Vd = lyapunov_point(x, p, model, P, e, xabs, edot, mag, dx)
            if i == 0:
                V0 = V
            Vend = V
            if code != 0:
                if exit_code == 0:
                    exit_code = code
                    exit_time = t_eval[i]
                prev_inside = False
            else:
                n_region += 1
                # the certificate claims Vdot <= -2 rate V in the region (rate = 0: Vdot < 0); the rounding
                # bounds (>= 0) are only needed when the computed value is not already negative
                if not (math.isfinite(V) and math.isfinite(Vd)):
                    n_viol += 1     # not evaluable is never "decreasing" (NaN > tau would be False)
                elif Vd + 2.0 * rate * V > 0.0:
                    row_magnitudes(x, p, model, mag)
                    tau = vdot_tolerance(P, e, edot, mag, xabs)
                    if Vd + 2.0 * rate * V > tau + 2.0 * rate * v_tolerance(P, e, xabs):
                        n_viol += 1
                if V > 0.0:
                    min_decay = min(min_decay, -Vd / (2.0 * V))
                if prev_inside and V > Vprev:
                    # integration allowance: 2 |e|^T |P| dx, dx ~ INTEGRATION_ALLOWANCE (atol + rtol |x|)
                    allow = 0.0
                    for a in range(8):
                        ia = a + 1 if (model == MODEL_FULL and a >= 3) else a
                        da = INTEGRATION_ALLOWANCE * (atol[ia] + rtol * abs(x[ia]))
                        if model == MODEL_FULL and a == 2:
                            da += INTEGRATION_ALLOWANCE * (atol[3] + rtol * abs(x[3]))
                        s = 0.0
                        for b in range(8):
                            s += abs(P[a, b] * e[b])
                        allow += 2.0 * s * da
                    if V > Vprev + allow:
                        n_incr += 1
                prev_inside = True
            Vprev = V
        if i == i_dec:
            if j_dec < dec_out.shape[0]:
                dec_out[j_dec, 0] = x[0]
                dec_out[j_dec, 1] = u
                dec_out[j_dec, 2] = V
            j_dec += 1
            i_dec += dec
    if status == GUARD_STOP and cid >= 0 and exit_code == 0:
        exit_code = 1 if x_last[0] < xlo else 2
        exit_time = t_last
    met[_MAX_PL] = maxpl / ps
    met[_MAX_XV] = maxxv
    met[_PEAK_U] = peaku
    met[_DRIFT] = drift / ps if model == MODEL_FULL else math.nan
    met[_V0] = V0
    met[_V_END] = Vend
    met[_MIN_DECAY] = min_decay if n_region > 0 and min_decay < math.inf else math.nan
    met[_N_REGION] = n_region
    met[_N_VIOL] = n_viol
    met[_N_INCR] = n_incr
    met[_IN_ENV] = 1.0 if in_env else 0.0
    if cid < 0:
        verdict = V_UNCERT
    elif n_viol > 0 or n_incr > 0:
        verdict = V_VIOLATION
    elif exit_code != 0:
        verdict = V_LEFT
    elif status != SUCCESS:
        verdict = V_FAILED
    else:
        verdict = V_DECREASING
    return verdict, exit_code, exit_time


def _mc_template(model, Y0, Pp, t_eval, rtol, atol, max_steps, Pm, cid, sect, env_lo, env_hi, dec, status, n_out,
                 t_last, stats, counters, met, verdict, exit_time, exit_code, dec_out):
    """The Monte Carlo kernel; ``INTEGRATE`` is the integrator specialized to the model (bound by :func:`_mc_kernel`)."""
    N = Y0.shape[0]
    n = Y0.shape[1]
    ne = t_eval.size
    for k in prange(N):
        Y = np.empty((ne, n))   # rows >= n_out are never read
        ylast = np.empty(n)
        st, tl, no = INTEGRATE(Y0[k], t_eval[0], t_eval[ne - 1], t_eval, Pp[k], rtol, atol, 0.0,  # noqa: F821
                               np.inf, max_steps, True, Y, stats[k], counters[k], ylast)
        status[k] = st
        n_out[k] = no
        t_last[k] = tl
        v, ec, et = _analyze((Y, no, st, tl, ylast), (t_eval, Pp[k], model), (Pm[k], cid[k], sect[k]),
                             (env_lo, env_hi, atol, rtol), (met[k], dec_out[k], dec))
        verdict[k] = v
        exit_code[k] = ec
        exit_time[k] = et


@functools.lru_cache(maxsize=None)
def _mc_kernel(model: str, n: int):
    """The Monte Carlo kernel of ``model`` with ``n`` states (compiled once, cached on disk)."""
    rhs, jac, guard = _m.MODELS[model]
    return bind(_mc_template, parallel=True, INTEGRATE=specialize(rhs, jac, guard, n))


def _validate_steps(x_pd, n: int, base: Params) -> np.ndarray:
    """``x_pd`` [m] broadcast to the n samples, each finite and inside the stroke (:func:`hsim.simulation._check_xpd`),
    else ``ValueError``."""
    try:
        x = np.broadcast_to(np.asarray(x_pd, dtype=float), (n,))
    except ValueError:
        raise ValueError(f"`x_pd` must be a scalar or one step per sample ({n},) [m], got shape "
                         f"{np.shape(x_pd)}") from None
    return _check_xpd(x, base).copy()


def simulate_checked(samples, x_pd, *, certificates=None, t_end=1.0, n_eval=1001, rtol=1e-6, model="full",
                     base: Params | None = None, controller: Controller | None = None,
                     envelope: Envelope | None = None, decimate=5, max_steps=200_000) -> dict:
    """Simulate N trajectories and check them (one kernel call); returns a dict of per-trajectory arrays.

    ``samples`` maps names of :data:`hsim.model.params.UNCERTAIN` to (N,) values [SI]
    (the others take their value in ``base``), ``x_pd`` the steps [m], ``t_end`` [s],
    ``n_eval`` output points. ``controller`` (default Eq. 53) may be any proper
    controller, a static gain included, when no certificate is given.
    ``certificates`` (a certificate set, :mod:`hsim.ensemble.certificates`; default none)
    must describe the simulated loop (``check_loop``: same controller, same fixed
    parameters, 3 controller states), else ``ValueError``. ``rtol`` [-] follows the rules
    of :func:`hsim.simulate` (in [100 eps, 0.1)). A trajectory whose integration failed
    has the verdict ``failed`` unless a violation was found before the failure or it
    left the validity region first. ``n_eval`` must be an integer >= 2, ``decimate`` (every how many output
    points a row of ``dec`` is kept) an integer >= 1, ``max_steps`` an integer >= 1, and every ``x_pd`` finite
    and inside the stroke, else ``ValueError`` naming the argument.
    """
    base = nominal() if base is None else base
    controller = qft() if controller is None else as_controller(controller)
    certificates = as_certificates(certificates)
    certificates.check_loop(base, controller)
    rtol = validate_rtol(rtol, upper=MAX_RTOL)
    _check_model(model)
    t_end = _t_end(t_end)
    n_eval, decimate = validate_count("n_eval", n_eval, 2), validate_count("decimate", decimate, 1)
    max_steps = validate_max_steps(max_steps)
    samples, n = validate_samples(samples, base)
    x_pd = _validate_steps(x_pd, n, base)
    return simulate_resolved(samples, n, x_pd, kernel_arrays(certificates, samples, n, base), t_end=t_end,
                             n_eval=n_eval, rtol=rtol, model=model, base=base, controller=controller,
                             envelope=envelope, decimate=decimate, max_steps=max_steps)


def simulate_resolved(samples, n, x_pd, cert_arrays, *, t_end, n_eval, rtol, model, base, controller, envelope,
                      decimate, max_steps) -> dict:
    """:func:`simulate_checked` with validated ``samples`` (n of them) and the certificates already resolved to
    the kernel's arrays ``(P, sect, index)`` (:func:`hsim.ensemble.certificates.kernel_arrays`), as a Dask worker
    receives them."""
    Pm, sect, cid = cert_arrays
    if np.any(cid >= 0) and controller.order != 3:
        raise ValueError(f"the Lyapunov check is written for the 8-state T-S loop: with certificates the "
                         f"controller must have 3 states, got {controller.order}")
    x_pd = np.broadcast_to(np.asarray(x_pd, float), (n,)).copy()
    t_eval = np.linspace(0.0, float(t_end), int(n_eval))
    atol = default_atol(model, controller, rtol)
    P = pack_batch(samples, n, x_pd, base, controller)
    Y0 = np.tile(_m.initial_state(model, base, controller.order), (n, 1))
    if model == "full" and "Ps" in samples:
        Y0[:, 2] = Y0[:, 3] = 0.5 * (samples["Ps"] + base.Pr)
    env_lo, env_hi = (envelope or Envelope()).bounds(t_eval)
    n_dec = (int(n_eval) - 1) // int(decimate) + 1
    out = {
        "status": np.full(n, NOT_RUN, dtype=np.int64), "n_out": np.zeros(n, dtype=np.int64), "t_last": np.zeros(n),
        "stats": np.zeros((n, len(STATS_FIELDS)), dtype=np.int64), "counters": np.zeros((n, len(COUNTERS)), dtype=np.int64),
        "metrics": np.zeros((n, len(METRICS))), "verdict": np.zeros(n, dtype=np.int64), "exit_time": np.zeros(n),
        "exit_code": np.zeros(n, dtype=np.int64), "dec": np.full((n, n_dec, len(DECIMATED)), np.nan),  # NaN after an early stop
    }
    _mc_kernel(model, Y0.shape[1])(MODEL_FULL if model == "full" else MODEL_REDUCED, Y0, P, t_eval, float(rtol), atol,
               int(max_steps), Pm, cid, sect, env_lo, env_hi, int(decimate), out["status"], out["n_out"],
               out["t_last"], out["stats"], out["counters"], out["metrics"], out["verdict"], out["exit_time"],
               out["exit_code"], out["dec"])
    # an integration failure is reported as such also where no certificate applies (not as 'uncertified')
    out["verdict"][(cid < 0) & integration_failed(out["status"])] = V_FAILED
    out["cert_id"] = cid
    out["x_pd"] = x_pd
    out["t_dec"] = t_eval[::int(decimate)][:n_dec]
    return out


def integration_failed(status) -> np.ndarray:
    """True where the integration did not reach t_end for a numerical reason (step-size underflow, max steps,
    non-finite start, not run); leaving the stroke (GUARD_STOP) is a physical outcome, not a failure."""
    status = np.asarray(status)
    return (status != SUCCESS) & (status != GUARD_STOP)
