"""Step-response metrics, defined as python-control's ``step_info`` defines them.

For a response y(t) on the output grid t with final value ``y_final`` (here the
commanded step x_pd, the steady state of the loop, Eq. 64) and y(0) = 0:

* rise time: from the first sample with y >= lo y_final to the first sample with
  y >= hi y_final, ``(lo, hi) = RiseTimeLimits`` (default (0.1, 0.9)) [s];
* settling time: the time of the sample after the last one outside the band
  |y/y_final - 1| < ``SettlingTimeThreshold`` (default 0.02) [s], measured from
  t = 0 (the step); NaN if the response never settles on the grid;
* overshoot: 100 (max y - y_final) / y_final if positive, else 0 [%];
* steady-state error: y_final - y(t_end) [m].

Times are sample times of the grid (no interpolation), exactly as step_info.
Negative steps are handled through the sign of y_final. MATLAB's ``stepinfo``
defines the settling time differently (first entry into the band, with
interpolation); we follow python-control.

:func:`step_info` returns the four metrics the Monte Carlo kernel records, keyed by
:data:`METRIC_NAMES`; :func:`control_step_info` returns python-control's dictionary
(``RiseTime``, ``SettlingTime``, ..., ``SteadyStateValue``), the same numbers as
``control.step_info(y, t, None, y_final)``, except that a level the response never
reaches gives NaN where python-control raises ``IndexError``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["step_metrics", "step_info", "control_step_info", "METRIC_NAMES", "CONTROL_NAMES",
           "SETTLING_TIME_THRESHOLD", "RISE_TIME_LIMITS"]

METRIC_NAMES = ("rise_time", "settling_time", "overshoot", "steady_state_error")
#: The keys of python-control's ``step_info`` (and of :func:`control_step_info`), in its order.
CONTROL_NAMES = ("RiseTime", "SettlingTime", "SettlingMin", "SettlingMax", "Overshoot", "Undershoot", "Peak",
                 "PeakTime", "SteadyStateValue")
#: python-control ``step_info`` defaults: settling band [-] and rise-time limits [-] (fractions of y_final).
SETTLING_TIME_THRESHOLD = 0.02
RISE_TIME_LIMITS = (0.1, 0.9)


@njit(cache=True, error_model="numpy")
def step_metrics(t, y, n, y_final, settling_threshold, rise_lo, rise_hi, out):
    """Write (rise time [s], settling time [s], overshoot [%], steady-state error) into ``out``.

    Only the first ``n`` samples are used (a trajectory that stopped early);
    metrics that the samples cannot define are NaN. ``settling_threshold``,
    ``rise_lo``, ``rise_hi`` [-] as :func:`step_info` (not validated here).
    """
    out[:] = math.nan
    if n == 0 or y_final == 0.0:
        return
    sg = 1.0 if y_final > 0 else -1.0
    i_lo = -1
    i_hi = -1
    peak = -math.inf
    last_out = -1
    for i in range(n):
        v = sg * y[i]
        if i_lo < 0 and v >= rise_lo * sg * y_final:
            i_lo = i
        if i_hi < 0 and v >= rise_hi * sg * y_final:
            i_hi = i
        if v > peak:
            peak = v
        if abs(y[i] / y_final - 1.0) >= settling_threshold:
            last_out = i
    if i_lo >= 0 and i_hi >= 0:
        out[0] = t[i_hi] - t[i_lo]
    if last_out + 1 < n:
        out[1] = t[last_out + 1]
    ov = (peak - sg * y_final) / (sg * y_final)
    out[2] = 100.0 * ov if ov > 0 else 0.0
    out[3] = y_final - y[n - 1]


def _checked(t, y, SettlingTimeThreshold, RiseTimeLimits):
    t = np.ascontiguousarray(t, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"`t` and `y` must be 1-D of equal length, got {t.shape} and {y.shape}")
    try:
        thr = float(SettlingTimeThreshold)
    except (TypeError, ValueError):
        thr = math.nan
    if not 0.0 < thr < 1.0:
        raise ValueError(f"`SettlingTimeThreshold` must lie in (0, 1) [-], got {SettlingTimeThreshold!r}")
    try:
        lo, hi = (float(v) for v in RiseTimeLimits)
    except (TypeError, ValueError):
        raise ValueError(f"`RiseTimeLimits` must be a pair (lo, hi) [-], got {RiseTimeLimits!r}") from None
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"`RiseTimeLimits` must satisfy 0 <= lo < hi <= 1 [-], got {RiseTimeLimits!r}")
    return t, y, thr, lo, hi


def step_info(t, y, y_final, SettlingTimeThreshold=SETTLING_TIME_THRESHOLD,
              RiseTimeLimits=RISE_TIME_LIMITS) -> dict:
    """Step metrics of y(t) [s, -] keyed by :data:`METRIC_NAMES` (python-control names and defaults).

    ``SettlingTimeThreshold`` [-] in (0, 1): half width of the settling band relative
    to ``y_final``; ``RiseTimeLimits`` [-]: ``(lo, hi)`` with 0 <= lo < hi <= 1.
    """
    t, y, thr, lo, hi = _checked(t, y, SettlingTimeThreshold, RiseTimeLimits)
    out = np.empty(4)
    step_metrics(t, y, y.size, float(y_final), thr, lo, hi, out)
    return dict(zip(METRIC_NAMES, (float(v) for v in out)))


def control_step_info(t, y, y_final, SettlingTimeThreshold=SETTLING_TIME_THRESHOLD,
                      RiseTimeLimits=RISE_TIME_LIMITS) -> dict:
    """python-control's ``step_info`` of the samples y(t) with final value ``y_final``, keyed by :data:`CONTROL_NAMES`.

    ``RiseTime`` [s] and ``SettlingTime`` [s] (from t = 0) and ``Overshoot`` [%] as
    :func:`step_metrics` (the Monte Carlo's definitions); ``SettlingMin`` /
    ``SettlingMax`` the extremes of y from the first sample at the upper rise limit on
    (including ``y_final``); ``Undershoot`` [%] the largest excursion of y opposite to
    ``y_final``; ``Peak`` max |y| and ``PeakTime`` [s] its first time;
    ``SteadyStateValue`` = ``y_final``. Units of y carry over (m for x_p). A level the
    samples never reach gives NaN (python-control raises ``IndexError``); ``y_final``
    0 or not finite gives NaN everywhere but ``Peak`` / ``PeakTime`` (inf, as python-control).
    Arguments as :func:`step_info`.
    """
    t, y, thr, lo, hi = _checked(t, y, SettlingTimeThreshold, RiseTimeLimits)
    yf = float(y_final)
    nan = math.nan
    out = dict.fromkeys(CONTROL_NAMES, nan)
    out.update(Peak=math.inf, PeakTime=math.inf)
    if y.size == 0 or yf == 0.0 or not math.isfinite(yf):
        return out
    m = np.empty(4)
    step_metrics(t, y, y.size, yf, thr, lo, hi, m)
    sg = math.copysign(1.0, yf)
    upper = np.flatnonzero(sg * (y - hi * yf) >= 0)
    if upper.size:
        tail = y[upper[0]:]
        out["SettlingMin"] = float(min(tail.min(), yf))
        out["SettlingMax"] = float(max(tail.max(), yf))
    y_us = y[np.argmin(sg * y)]
    i_peak = int(np.argmax(np.abs(y)))
    out.update(RiseTime=float(m[0]), SettlingTime=float(m[1]), Overshoot=float(m[2]),
               Undershoot=float(-100.0 * y_us / yf) if sg * y_us < 0 else 0.0,
               Peak=float(abs(y[i_peak])), PeakTime=float(t[i_peak]), SteadyStateValue=yf)
    return out
