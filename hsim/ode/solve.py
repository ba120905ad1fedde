"""Generic stiff solver API: ``solve`` for one problem, ``solve_batch`` for many in parallel.

Problems are numba kernels that write in place (``p`` is a float64 parameter vector):

* ``rhs(t, y, p, dy)``  - the vector field,
* ``jac(t, y, p, J)``   - its Jacobian d(rhs)/dy (analytic),
* ``guard(t, y, p, counters) -> int`` (optional) - called after every accepted
  step; a non-zero return stops the integration with status ``GUARD_STOP``.

They are compiled once with the integrator's signatures (:func:`compile_problem`)
and passed to the cached kernel as first-class functions, so compiled code is
reused across processes (numba ``cache=True``). With ``specialize=True`` the
integrator is instead compiled for this model and state size (:mod:`hsim.ode.specialize`):
about 2x faster per step, bit-identical results, 5-10 s to compile the first time (then
cached on disk when the model's functions live in a file).

Array shapes: **time-major**, as everywhere in hsim (:mod:`hsim.simulation`)::

    Solution.y            (n_t, n)      sol.y[k] is the state at sol.t[k]; sol.y[:, i] is state i over time
    solve_batch()["y"]    (N, n_t, n)

This is the transpose of scipy's ``solve_ivp``, whose ``y`` is (n, n_t): a scipy user's
``sol.y[0]`` (first state over time) is ``sol.y[:, 0]`` here, and ``sol.y.T`` is scipy's layout.

Status: ``Solution.status`` and ``solve_batch()["status"]`` are integer codes, as
scipy's ``status`` (0 success, 1 step-size underflow, 2 max steps, 3 guard stop,
4 non-finite start, -1 not run); :meth:`hsim.ode.common.Status.from_code` names them
(code 3 is named after the actuator's guard, ``left-stroke``).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange, types

from hsim.ode.common import MESSAGES, NOT_RUN, STATS_FIELDS, SUCCESS, validate_tolerances
from hsim.ode.rosenbrock import GUARD_SIG, GUARD_T, JAC_SIG, JAC_T, RHS_SIG, RHS_T, generic_kernel
from hsim.ode.specialize import bind, specialize as _specialize

__all__ = ["solve", "solve_batch", "Solution", "compile_problem", "no_guard", "run_validated", "validate_inputs",
           "validate_max_steps"]


@njit(cache=True, error_model="numpy")
def no_guard(t, y, p, counters):
    """The default guard: never stops."""
    return 0


def _compiled(fn, sig, role):
    if numba.config.DISABLE_JIT:  # NUMBA_DISABLE_JIT=1: everything runs as plain Python (debugging, coverage)
        if not callable(fn):
            raise ValueError(f"`{role}` must be callable, got {fn!r}")
        return fn
    if not isinstance(fn, numba.core.registry.CPUDispatcher):
        raise ValueError(f"`{role}` must be a numba.njit function with signature {sig}, got {fn!r}")
    try:
        fn.compile(sig.args)
    except Exception as exc:  # numba typing errors carry the user's mistake
        raise ValueError(f"`{role}` does not compile with signature {sig}: {exc}") from None
    return fn


@functools.lru_cache(maxsize=256)
def compile_problem(rhs, jac, guard=None):
    """Compile ``rhs``, ``jac`` and ``guard`` for the integrator's signatures."""
    return (_compiled(rhs, RHS_SIG, "rhs"), _compiled(jac, JAC_SIG, "jac"),
            _compiled(no_guard if guard is None else guard, GUARD_SIG, "guard"))


@dataclass
class Solution:
    """Result of :func:`solve`.

    Attributes
    ----------
    t : (n_out,) ndarray          output times actually reached [s]
    y : (n_out, n) ndarray        solution at ``t`` (time-major: the transpose of solve_ivp's ``y``)
    status : int                  0 success, 1 step-size underflow, 2 max steps, 3 guard stop, 4 non-finite
    message : str
    t_last : float                time reached [s]
    y_last : (n,) ndarray         state at ``t_last`` (for a guard stop: the refused state)
    stats : dict                  nsteps, nreject, nfev, njev, nlu
    counters : (k,) ndarray       the guard's counters
    """

    t: np.ndarray
    y: np.ndarray
    status: int
    message: str
    t_last: float
    y_last: np.ndarray
    stats: dict = field(default_factory=dict)
    counters: np.ndarray = None

    @property
    def success(self) -> bool:
        return self.status == SUCCESS


def _as_flag(value, name) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"`{name}` must be True or False, got {value!r}")
    return bool(value)


def validate_max_steps(max_steps) -> int:
    """``max_steps`` as an int >= 1 (a bool is refused), else ``ValueError``."""
    if isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps < 1:
        raise ValueError(f"`max_steps` must be a positive integer, got {max_steps!r}")
    return int(max_steps)


def validate_inputs(y0, t_span, t_eval, rtol, atol, max_steps, h0, hmax):
    """The checks of :func:`solve` on its arguments; returns ``(y0, t0, t1, t_eval, rtol, atol, max_steps, h0,
    hmax)`` as the kernels take them (contiguous float64 arrays, Python scalars) or raises ``ValueError``."""
    y0 = np.ascontiguousarray(y0, dtype=np.float64)
    if y0.ndim != 1 or y0.size == 0:
        raise ValueError(f"`y0` must be a non-empty 1-D array, got shape {y0.shape}")
    if not np.all(np.isfinite(y0)):
        raise ValueError(f"`y0` must be finite, got {y0.tolist()}")
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise ValueError(f"`t_span` must be a pair (t0, t1), got {t_span!r}") from None
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError(f"`t_span` must be finite with t1 > t0 [s], got ({t0!r}, {t1!r})")
    if t_eval is None:
        t_eval = np.array([t1])
    t_eval = np.ascontiguousarray(t_eval, dtype=np.float64)
    if t_eval.ndim != 1 or t_eval.size == 0:
        raise ValueError(f"`t_eval` must be a non-empty 1-D array, got shape {t_eval.shape}")
    if not np.all(np.isfinite(t_eval)) or np.any(np.diff(t_eval) < 0):
        raise ValueError("`t_eval` must be finite and non-decreasing")
    if t_eval[0] < t0 or t_eval[-1] > t1:
        raise ValueError(f"`t_eval` must lie within t_span [{t0}, {t1}] s, got [{t_eval[0]}, {t_eval[-1]}]")
    rtol, atol = validate_tolerances(rtol, atol, y0.size)
    max_steps = validate_max_steps(max_steps)
    h0 = 0.0 if h0 is None else float(h0)
    if not (h0 >= 0.0 and math.isfinite(h0)):
        raise ValueError(f"`first_step` must be positive [s], got {h0!r}")
    hmax = np.inf if hmax is None else float(hmax)
    if not hmax > 0:
        raise ValueError(f"`max_step` must be positive [s], got {hmax!r}")
    return y0, t0, t1, t_eval, rtol, atol, max_steps, h0, hmax


def _as_p(p, name="p"):
    p = np.ascontiguousarray(np.zeros(0) if p is None else p, dtype=np.float64)
    if not np.all(np.isfinite(p)):
        raise ValueError(f"`{name}` must be finite, got non-finite entries at {np.flatnonzero(~np.isfinite(p)).tolist()}")
    return p


def solve(rhs, jac, y0, t_span, *, t_eval=None, p=None, rtol=1e-6, atol=1e-9, guard=None,
          n_counters=4, max_steps=100_000, first_step=None, max_step=None, autonomous=False,
          specialize=False) -> Solution:
    """Integrate ``y' = rhs(t, y, p)`` with Rodas5P (see :mod:`hsim.ode.rosenbrock`).

    Parameters
    ----------
    rhs, jac, guard : numba.njit functions
        See the module docstring for their signatures.
    y0 : (n,) array_like
    t_span : (t0, t1) [s]
    t_eval : (m,) array_like, optional
        Sorted output times in ``t_span``; default ``[t1]``.
    p : (k,) array_like, optional
        Float64 parameter vector passed to the kernels.
    rtol : float
        Relative tolerance.
    atol : float or (n,) array_like
        Absolute tolerance, per component if a vector.
    n_counters : int
        Length of the guard's integer counter vector.
    max_steps : int
        Maximum number of step attempts (accepted + rejected).
    first_step, max_step : float, optional [s]
    autonomous : bool
        If True the time derivative f_t is taken as zero (saves one rhs per step);
        if False (default) it is a forward difference.
    specialize : bool
        Run a kernel compiled for this model and size (:mod:`hsim.ode.specialize`): same results
        bit for bit, about 2x faster per step, compiled on first use (5-10 s, then cached).

    Returns
    -------
    Solution
    """
    rhs, jac, guard = compile_problem(rhs, jac, guard)
    y0, t0, t1, t_eval, rtol, atol, max_steps, h0, hmax = validate_inputs(
        y0, t_span, t_eval, rtol, atol, max_steps, first_step, max_step)
    return run_validated(rhs, jac, guard, y0, t0, t1, t_eval, _as_p(p), rtol, atol, h0, hmax, max_steps,
                         bool(autonomous), int(n_counters), _as_flag(specialize, "specialize"))


def run_validated(rhs, jac, guard, y0, t0, t1, t_eval, p, rtol, atol, h0, hmax, max_steps, autonomous, n_counters,
                  specialize) -> Solution:
    """:func:`solve` after validation (compiled kernels, contiguous float64 arrays, Python scalars): the
    lean path of callers that validated their own inputs (:func:`hsim.simulate`)."""
    Y = np.full((t_eval.size, y0.size), np.nan)
    stats = np.zeros(len(STATS_FIELDS), dtype=np.int64)
    counters = np.zeros(n_counters, dtype=np.int64)
    y_last = np.empty_like(y0)
    if specialize:
        status, t_last, n_out = _specialize(rhs, jac, guard, y0.size)(
            y0, t0, t1, t_eval, p, rtol, atol, h0, hmax, max_steps, autonomous, Y, stats, counters, y_last)
    else:
        status, t_last, n_out = generic_kernel()(rhs, jac, guard, y0, t0, t1, t_eval, p, rtol, atol, h0, hmax,
                                                 max_steps, autonomous, Y, stats, counters, y_last)
    return Solution(t=t_eval[:n_out].copy(), y=Y[:n_out], status=int(status), message=MESSAGES[int(status)],
                    t_last=float(t_last), y_last=y_last,
                    stats=dict(zip(STATS_FIELDS, (int(s) for s in stats))), counters=counters)


_BATCH_SIG = types.void(RHS_T, JAC_T, GUARD_T, types.float64[:, ::1], types.float64, types.float64,
                        types.float64[::1], types.float64[:, ::1], types.float64, types.float64[::1],
                        types.float64, types.float64, types.int64, types.boolean, types.float64[:, :, ::1],
                        types.int64[::1], types.float64[::1], types.int64[::1], types.int64[:, ::1],
                        types.int64[:, ::1], types.float64[:, ::1])


def _batch_generic(rhs, jac, guard, Y0, t0, t1, t_eval, P, rtol, atol, h0, hmax, max_steps, autonomous,
                   Y, status, t_last, n_out, stats, counters, y_last):
    integrate = INTEGRATE  # noqa: F821 (bound by _batch_kernel: the generic kernel)
    for k in prange(Y0.shape[0]):
        st, tl, no = integrate(rhs, jac, guard, Y0[k], t0, t1, t_eval, P[k], rtol, atol, h0, hmax,
                               max_steps, autonomous, Y[k], stats[k], counters[k], y_last[k])
        status[k] = st
        t_last[k] = tl
        n_out[k] = no


@functools.cache
def _batch_kernel():
    """The generic batch kernel, compiled with ``_BATCH_SIG`` on first use."""
    return bind(_batch_generic, signature=_BATCH_SIG, parallel=True, INTEGRATE=generic_kernel())


def _batch_template(Y0, t0, t1, t_eval, P, rtol, atol, h0, hmax, max_steps, autonomous, Y, status, t_last, n_out,
                    stats, counters, y_last):
    for k in prange(Y0.shape[0]):  # as _batch_kernel, with the specialized INTEGRATE (bound)
        st, tl, no = INTEGRATE(Y0[k], t0, t1, t_eval, P[k], rtol, atol, h0, hmax,  # noqa: F821
                               max_steps, autonomous, Y[k], stats[k], counters[k], y_last[k])
        status[k] = st
        t_last[k] = tl
        n_out[k] = no


@functools.lru_cache(maxsize=None)
def _batch_specialized(rhs, jac, guard, n):
    return bind(_batch_template, parallel=True, INTEGRATE=_specialize(rhs, jac, guard, n))


def solve_batch(rhs, jac, Y0, t_span, P, *, t_eval=None, rtol=1e-6, atol=1e-9, guard=None, n_counters=4,
                max_steps=100_000, first_step=None, max_step=None, autonomous=False, specialize=False) -> dict:
    """Integrate N independent problems in parallel (numba ``prange``).

    ``Y0`` is (N, n) and ``P`` is (N, k); every other argument (``specialize`` included) is as
    in :func:`solve` and shared. Each trajectory is computed exactly as by :func:`solve`, so results
    do not depend on the number of threads.

    Returns a dict of arrays: ``y`` (N, m, n) with NaN after a trajectory stopped
    early (its ``n_out`` says how many rows are valid), ``status`` (N,),
    ``t_last`` (N,), ``n_out`` (N,), ``y_last`` (N, n), ``stats`` (N, 5) in
    :data:`STATS_FIELDS` order, ``counters`` (N, n_counters).
    """
    rhs, jac, guard = compile_problem(rhs, jac, guard)
    specialize = _as_flag(specialize, "specialize")
    Y0 = np.ascontiguousarray(Y0, dtype=np.float64)
    if Y0.ndim != 2 or Y0.shape[0] == 0:
        raise ValueError(f"`Y0` must have shape (N, n) with N >= 1, got {Y0.shape}")
    _, t0, t1, t_eval, rtol, atol, max_steps, h0, hmax = validate_inputs(
        Y0[0], t_span, t_eval, rtol, atol, max_steps, first_step, max_step)
    if not np.all(np.isfinite(Y0)):
        bad = np.flatnonzero(~np.all(np.isfinite(Y0), axis=1))
        raise ValueError(f"`Y0` must be finite; non-finite rows {bad[:10].tolist()}")
    P = np.ascontiguousarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] != Y0.shape[0]:
        raise ValueError(f"`P` must have shape ({Y0.shape[0]}, k), got {P.shape}")
    if not np.all(np.isfinite(P)):
        bad = np.flatnonzero(~np.all(np.isfinite(P), axis=1))
        raise ValueError(f"`P` must be finite; non-finite rows {bad[:10].tolist()}")
    N, n = Y0.shape
    out = {
        "y": np.full((N, t_eval.size, n), np.nan),
        "status": np.full(N, NOT_RUN, dtype=np.int64),
        "t_last": np.zeros(N),
        "n_out": np.zeros(N, dtype=np.int64),
        "stats": np.zeros((N, len(STATS_FIELDS)), dtype=np.int64),
        "counters": np.zeros((N, int(n_counters)), dtype=np.int64),
        "y_last": np.zeros((N, n)),
    }
    args = (Y0, t0, t1, t_eval, P, rtol, atol, h0, hmax, max_steps, bool(autonomous), out["y"], out["status"],
            out["t_last"], out["n_out"], out["stats"], out["counters"], out["y_last"])
    if specialize:
        _batch_specialized(rhs, jac, guard, n)(*args)
    else:
        _batch_kernel()(rhs, jac, guard, *args)
    out["t_eval"] = t_eval
    return out
