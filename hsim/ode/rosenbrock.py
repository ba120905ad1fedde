"""Rodas5P as a numba kernel: adaptive, L-stable, with analytic Jacobian and dense output.

One step (Hairer & Wanner II, Eq. IV.7.25, coefficients :data:`hsim.ode.tableau.RODAS5P`):
factor ``W = I/(h gamma) - J`` once, then for each stage i

    U_i = W^{-1} [ f(t + c_i h, y + sum_j a_ij U_j) + sum_j (C_ij/h) U_j + d_i h f_t ],

``y1 = y + sum_j m_j U_j``, error estimate ``U_8``. The RMS error norm with
``atol_i + rtol max(|y_i|, |y1_i|)`` decides acceptance; :mod:`hsim.ode.stepsize`
picks the next step. Outputs at ``t_eval`` come from the method's 4th-order
dense output. ``f_t`` is a forward difference unless the problem is autonomous.

The kernel never raises: it returns a status code (:mod:`hsim.ode.common`).
"""
from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit, types

from hsim.ode.common import (GUARD_STOP, MAX_STEPS, NONFINITE, S_FEV, S_JEV, S_LU, S_REJECT, S_STEP,
                     STEP_UNDERFLOW, SUCCESS, lu_factor, lu_solve, rms_norm)
from hsim.ode.stepsize import FAC_REJECT, accept_factor, reject_factor
from hsim.ode.tableau import RODAS5P

__all__ = ["generic_kernel", "RHS_SIG", "JAC_SIG", "GUARD_SIG", "INTEGRATE_SIG"]  # and `integrate` (PEP 562)

f8 = types.float64
i8 = types.int64
vec = types.float64[::1]
mat = types.float64[:, ::1]
ivec = types.int64[::1]

#: Signatures of the user kernels: rhs(t, y, p, dy), jac(t, y, p, J), guard(t, y, p, counters) -> status.
RHS_SIG = types.void(f8, vec, vec, vec)
JAC_SIG = types.void(f8, vec, vec, mat)
GUARD_SIG = i8(f8, vec, vec, ivec)
RHS_T = types.FunctionType(RHS_SIG)
JAC_T = types.FunctionType(JAC_SIG)
GUARD_T = types.FunctionType(GUARD_SIG)

# Tableau as compile-time constants (tuples keep the kernel cacheable).
_T = RODAS5P
_S = _T.stages
_GAMMA = float(_T.gamma)
_A = tuple(float(v) for v in _T.a.ravel())
_C = tuple(float(v) for v in _T.C.ravel())
_CT = tuple(float(v) for v in _T.c)
_D = tuple(float(v) for v in _T.d)
_H = tuple(float(v) for v in _T.H.ravel())
_Q = float(_T.embedded_order + 1)
_EPS = float(np.finfo(np.float64).eps)

INTEGRATE_SIG = types.Tuple((i8, f8, i8))(
    RHS_T, JAC_T, GUARD_T, vec, f8, f8, vec, vec, f8, vec, f8, f8, i8, types.boolean, mat, ivec, ivec, vec)


@njit(cache=True, error_model="numpy")
def _flush(stats, nstep, nrej, nfev, njev, nlu):
    stats[S_STEP] += nstep
    stats[S_REJECT] += nrej
    stats[S_FEV] += nfev
    stats[S_JEV] += njev
    stats[S_LU] += nlu


@njit(cache=True, error_model="numpy", inline="always")
def _initial_step(rhs, n, t0, y0, f0, p, rtol, atol, interval, ywork, fwork):
    """Hairer, Norsett & Wanner I, Sec. II.4 starting step (as scipy's select_initial_step)."""
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol[i] + abs(y0[i]) * rtol
        d0 += (y0[i] / sc) ** 2
        d1 += (f0[i] / sc) ** 2
    d0 = math.sqrt(d0 / n)
    d1 = math.sqrt(d1 / n)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, interval)
    for i in range(n):
        ywork[i] = y0[i] + h0 * f0[i]
    rhs(t0 + h0, ywork, p, fwork)
    d2 = 0.0
    for i in range(n):
        sc = atol[i] + abs(y0[i]) * rtol
        d2 += ((fwork[i] - f0[i]) / sc) ** 2
    d2 = math.sqrt(d2 / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / _Q)
    return min(100.0 * h0, h1, interval)


@njit(cache=True, error_model="numpy", inline="always")
def _integrate_impl(rhs, jac, guard, n, y0, t0, t1, t_eval, p, rtol, atol, h0, hmax, max_steps, autonomous,
                    Y, stats, counters, y_last):
    """The one body of both kernels (:func:`integrate`, :func:`hsim.ode.specialize.specialize`).

    ``n`` is the state size: ``y0.size`` in the generic kernel, a compile-time constant in a
    specialized one (where ``rhs``, ``jac``, ``guard`` are also constants, so their calls are direct).
    """
    # tableau as local arrays: indexing a global tuple with a run-time index is slow
    a_ = np.array(_A)
    C_ = np.array(_C)
    c_ = np.array(_CT)
    d_ = np.array(_D)
    H_ = np.array(_H)
    y = y0.copy()
    ynew = np.empty(n)
    f0 = np.empty(n)
    ft = np.zeros(n)
    fs = np.empty(n)
    ys = np.empty(n)
    U = np.empty((_S, n))
    J = np.empty((n, n))
    W = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    K = np.empty((3, n))
    ne = t_eval.size
    ie = 0
    while ie < ne and t_eval[ie] <= t0:
        Y[ie, :] = y0
        ie += 1
    t = t0
    y_last[:] = y0
    # local counters (array writes in the hot loop would defeat alias analysis); flushed on return
    nfev = 0
    njev = 0
    nlu = 0
    nstep = 0
    nrej = 0
    rhs(t, y, p, f0)
    nfev += 1
    for i in range(n):
        if not math.isfinite(f0[i]):
            _flush(stats, nstep, nrej, nfev, njev, nlu)
            return NONFINITE, t, ie
    interval = t1 - t0
    if h0 > 0.0:
        h = min(h0, interval)
    else:
        h = _initial_step(rhs, n, t0, y0, f0, p, rtol, atol, interval, ys, fs)
        nfev += 1
    h = min(h, hmax)
    err_prev = 1.0
    after_reject = False
    need_jac = True
    status = SUCCESS
    while t < t1:
        if nstep + nrej >= max_steps:
            status = MAX_STEPS
            break
        if h <= 16.0 * _EPS * abs(t) or h < 1e-300:
            status = STEP_UNDERFLOW
            break
        last = False
        if t + h * (1.0 + 1e-8) >= t1:  # stretch rather than leave a sliver step
            h = t1 - t
            last = True
        if need_jac:
            jac(t, y, p, J)
            njev += 1
            if not autonomous:
                dt = math.sqrt(_EPS) * max(abs(t), h)
                rhs(t + dt, y, p, fs)
                nfev += 1
                for i in range(n):
                    ft[i] = (fs[i] - f0[i]) / dt
            need_jac = False
        inv = 1.0 / (h * _GAMMA)
        hinv = 1.0 / h
        for i in range(n):
            for j in range(n):
                W[i, j] = -J[i, j]
            W[i, i] += inv
        nlu += 1
        if not lu_factor(W, piv, n):
            nrej += 1
            h *= FAC_REJECT
            after_reject = True
            continue
        for s in range(_S):
            if s == 0:
                for i in range(n):
                    fs[i] = f0[i]
            else:
                for i in range(n):
                    ys[i] = y[i]
                for j in range(s):
                    aj = a_[s * _S + j]
                    if aj != 0.0:
                        for i in range(n):
                            ys[i] += aj * U[j, i]
                rhs(t + c_[s] * h, ys, p, fs)
                nfev += 1
            for i in range(n):
                U[s, i] = fs[i]
            for j in range(s):
                cj = C_[s * _S + j] * hinv
                for i in range(n):
                    U[s, i] += cj * U[j, i]
            if not autonomous:
                dh = d_[s] * h
                for i in range(n):
                    U[s, i] += dh * ft[i]
            lu_solve(W, piv, U[s], n)
        # stiffly accurate: y1 = (stage-8 point) + U_8
        for i in range(n):
            ynew[i] = ys[i] + U[_S - 1, i]
        err = rms_norm(U[_S - 1], y, ynew, rtol, atol, n)
        if not math.isfinite(err):
            nrej += 1
            h *= FAC_REJECT
            after_reject = True
            continue
        if err > 1.0:
            nrej += 1
            h *= reject_factor(err, _Q)
            after_reject = True
            continue
        tnew = t1 if last else t + h
        gstat = guard(tnew, ynew, p, counters)
        if gstat != 0:
            y_last[:] = ynew
            _flush(stats, nstep, nrej, nfev, njev, nlu)
            return GUARD_STOP, tnew, ie
        nstep += 1
        if ie < ne and t_eval[ie] <= tnew:
            # K[r] = sum_j H_rj U_j, each entry summed in j order; the loop over i innermost (independent entries)
            for r in range(3):
                for i in range(n):
                    K[r, i] = 0.0
                for j in range(_S):
                    hj = H_[r * _S + j]
                    for i in range(n):
                        K[r, i] += hj * U[j, i]
            while ie < ne and t_eval[ie] <= tnew:
                th = (t_eval[ie] - t) / h
                th1 = 1.0 - th
                for i in range(n):
                    Y[ie, i] = th1 * y[i] + th * (ynew[i] + th1 * (K[0, i] + th * (K[1, i] + th * K[2, i])))
                ie += 1
        t = tnew
        for i in range(n):
            y[i] = ynew[i]
        rhs(t, y, p, f0)
        nfev += 1
        need_jac = True
        fac = accept_factor(err, err_prev, _Q, after_reject)
        err_prev = err
        after_reject = False
        h = min(h * fac, hmax)
    y_last[:] = y
    _flush(stats, nstep, nrej, nfev, njev, nlu)
    return status, t, ie


def _generic(rhs, jac, guard, y0, t0, t1, t_eval, p, rtol, atol, h0, hmax, max_steps, autonomous,
             Y, stats, counters, y_last):
    """Integrate from t0 to t1; write the solution at ``t_eval`` into rows of ``Y``.

    Returns ``(status, t_last, n_out)``: rows ``Y[:n_out]`` are filled, ``t_last``
    is the time reached and ``y_last`` the state there (for a guard stop: the
    first state the guard refused). ``stats`` accumulates
    (nsteps, nreject, nfev, njev, nlu); ``counters`` belongs to the guard.
    ``rhs``, ``jac``, ``guard`` are first-class functions (any model, any size); the
    specialized kernels of :mod:`hsim.ode.specialize` run the same body.
    """
    return _integrate_impl(rhs, jac, guard, y0.size, y0, t0, t1, t_eval, p, rtol, atol, h0, hmax, max_steps,
                           autonomous, Y, stats, counters, y_last)


@functools.cache
def generic_kernel():
    """The generic kernel (``integrate``), compiled with :data:`INTEGRATE_SIG` on first use: a process that
    only runs specialized kernels never loads it (start-up time)."""
    return njit(INTEGRATE_SIG, cache=True, error_model="numpy")(_generic)


def __getattr__(name):  # PEP 562: ``integrate`` is built on first access
    if name == "integrate":
        return generic_kernel()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
