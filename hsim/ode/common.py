"""Pieces shared by the integrator kernels: status codes and :class:`Status`, norms, small dense LU."""
from __future__ import annotations

import enum
import math

import numpy as np
from numba import njit

__all__ = ["SUCCESS", "STEP_UNDERFLOW", "MAX_STEPS", "GUARD_STOP", "NONFINITE", "NOT_RUN", "Status", "MESSAGES",
           "STATS_FIELDS", "MAX_RTOL", "MIN_RTOL", "validate_count", "validate_rtol", "validate_tolerances"]

# status codes returned by the kernels (never exceptions inside numba)
SUCCESS = 0
STEP_UNDERFLOW = 1
MAX_STEPS = 2
GUARD_STOP = 3
NONFINITE = 4
NOT_RUN = -1


class Status(enum.StrEnum):
    """How an integration ended: a string enumeration with an integer :attr:`code`.

    A member *is* its name string (``enum.StrEnum``): ``Status.SUCCESS == "success"``,
    ``str()``, ``format()``, JSON and dictionary keys give the name, so code written for
    the strings keeps working. Arrays (``BatchResult.status``, Monte Carlo files, the
    kernels) hold the integer codes; :meth:`from_code` and :attr:`code` convert.
    A member never equals its code (``Status.SUCCESS != 0``): compare codes with codes
    (``b.status == Status.SUCCESS.code``) and members with names.

    ============== ==== =========================================================
    name           code meaning
    ============== ==== =========================================================
    success        0    reached the end of the interval
    step-underflow 1    the step size fell below the resolution of t
    max-steps      2    the step limit (``max_steps``) was reached
    left-stroke    3    the model's guard stopped the run (``GUARD_STOP``); the guards of
                        :mod:`hsim.model.closed_loop` stop when the piston leaves the
                        stroke or a chamber volume reaches 0
    nonfinite      4    the initial right-hand side or Jacobian is not finite
    not-run        -1   not integrated
    ============== ==== =========================================================
    """

    SUCCESS = "success"
    STEP_UNDERFLOW = "step-underflow"
    MAX_STEPS = "max-steps"
    LEFT_STROKE = "left-stroke"
    NONFINITE = "nonfinite"
    NOT_RUN = "not-run"

    @property
    def code(self) -> int:
        """The integer code the kernels return."""
        return _CODE[self]

    @classmethod
    def from_code(cls, code) -> "Status":
        """The member of an integer code; ``ValueError`` for an unknown code."""
        try:
            return _BY_CODE[int(code)]
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"unknown status code {code!r}; expected one of {sorted(_BY_CODE)}") from None

    @classmethod
    def array(cls, codes) -> np.ndarray:
        """(N,) object array of members for an array of integer codes."""
        out = np.empty(np.asarray(codes).size, dtype=object)
        out[:] = [cls.from_code(c) for c in np.asarray(codes).ravel()]
        return out


_CODE = {Status.SUCCESS: SUCCESS, Status.STEP_UNDERFLOW: STEP_UNDERFLOW, Status.MAX_STEPS: MAX_STEPS,
         Status.LEFT_STROKE: GUARD_STOP, Status.NONFINITE: NONFINITE, Status.NOT_RUN: NOT_RUN}
_BY_CODE = {c: s for s, c in _CODE.items()}

MESSAGES = {
    SUCCESS: "The solver successfully reached the end of the integration interval.",
    STEP_UNDERFLOW: "The step size fell below the floating-point resolution of t; the problem may be "
                    "singular or the tolerances too tight.",
    MAX_STEPS: "The maximum number of solver steps was reached. Try increasing `max_steps`.",
    GUARD_STOP: "The model's guard stopped the integration.",
    NONFINITE: "The initial right-hand side or Jacobian is not finite.",
    NOT_RUN: "Not integrated.",
}

#: Order of the per-trajectory integer statistics.
STATS_FIELDS = ("nsteps", "nreject", "nfev", "njev", "nlu")
S_STEP, S_REJECT, S_FEV, S_JEV, S_LU = range(5)

@njit(cache=True, error_model="numpy", inline="always")
def rms_norm(x, y0, y1, rtol, atol, n):
    """sqrt(mean((x_i / (atol_i + rtol max(|y0_i|, |y1_i|)))^2)) over the first ``n`` entries.

    ``n`` is an argument (not ``x.size``) so a specialized kernel can make it a compile-time constant.
    """
    s = 0.0
    for i in range(n):
        sc = atol[i] + rtol * max(abs(y0[i]), abs(y1[i]))
        r = x[i] / sc
        s += r * r
    return math.sqrt(s / n)


@njit(cache=True, error_model="numpy", inline="always")
def lu_factor(W, piv, n):
    """In-place LU with partial pivoting; returns False if a pivot is 0 or not finite.

    On return the strict lower triangle holds L (unit diagonal), the strict upper
    triangle U and the diagonal the reciprocals 1/U_kk, as :func:`lu_solve` expects.
    ``W`` is (n, n); ``n`` is an argument so a specialized kernel can fix it at compile time.
    """
    for k in range(n):
        p = k
        big = abs(W[k, k])
        for i in range(k + 1, n):
            v = abs(W[i, k])
            if v > big:
                big = v
                p = i
        if not (big > 0.0) or not math.isfinite(big):
            return False
        piv[k] = p
        if p != k:
            for j in range(n):
                tmp = W[k, j]
                W[k, j] = W[p, j]
                W[p, j] = tmp
        inv = 1.0 / W[k, k]
        for i in range(k + 1, n):
            W[i, k] *= inv
            f = W[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    W[i, j] -= f * W[k, j]
        W[k, k] = inv  # keep the reciprocal: the solves multiply instead of divide
    return True


@njit(cache=True, error_model="numpy", inline="always")
def lu_solve(W, piv, b, n):
    """Solve in place with the factors of :func:`lu_factor`.

    Column-oriented (axpy) substitution: independent updates instead of one
    dependent dot-product chain per row, which is what limits speed at n ~ 10.
    """
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for j in range(n):
        bj = b[j]
        if bj != 0.0:
            for i in range(j + 1, n):
                b[i] -= W[i, j] * bj
    for j in range(n - 1, -1, -1):
        bj = b[j] * W[j, j]
        b[j] = bj
        if bj != 0.0:
            for i in range(j):
                b[i] -= W[i, j] * bj


#: Upper bound (exclusive) on ``rtol`` for the actuator simulations (``simulate``, ``simulate_batch``,
#: Monte Carlo): a relative error of 10 % or more is not a tolerance. The generic :func:`hsim.ode.solve.solve`
#: has no upper bound (its fixed-step mode uses rtol = atol = 1e6).
MAX_RTOL = 0.1
#: Lower bound on ``rtol``: 100 machine epsilons (the error estimate is meaningless below).
MIN_RTOL = 100 * float(np.finfo(float).eps)


def validate_count(name: str, value, least: int) -> int:
    """``value`` as a plain int >= ``least`` (an integer-valued number; a bool is refused), else ``ValueError``
    naming ``name``."""
    try:
        ok = not isinstance(value, bool) and int(value) == value and value >= least
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ValueError(f"`{name}` must be an integer >= {least}, got {value!r}")
    return int(value)


def validate_rtol(rtol, *, upper: float | None = None) -> float:
    """``rtol`` as a float: finite, >= :data:`MIN_RTOL` and, if ``upper`` is given, < ``upper`` [-]."""
    try:
        rtol = float(rtol)
    except (TypeError, ValueError):
        raise ValueError(f"`rtol` must be a positive number, got {rtol!r}") from None
    if not (math.isfinite(rtol) and rtol > 0.0):
        raise ValueError(f"`rtol` must be a positive finite number, got {rtol!r}")
    if rtol < MIN_RTOL:
        raise ValueError(f"`rtol` must be >= {MIN_RTOL:.3g} (100 machine epsilons), got {rtol!r}")
    if upper is not None and not rtol < upper:
        raise ValueError(f"`rtol` must be < {upper:g} [-] (a relative error of {100 * upper:g} % or more is not "
                         f"a tolerance), got {rtol!r}")
    return rtol


def validate_tolerances(rtol, atol, n):
    """rtol scalar > 0, atol scalar or (n,) >= 0, as float / contiguous float64 array."""
    rtol = validate_rtol(rtol)
    atol = np.asarray(atol, dtype=float)
    if atol.ndim == 0:
        atol = np.full(n, float(atol))
    if atol.shape != (n,):
        raise ValueError(f"`atol` must be a scalar or have shape ({n},), got shape {atol.shape}")
    if not np.all(np.isfinite(atol)) or np.any(atol < 0):
        raise ValueError(f"`atol` must be finite and non-negative, got {atol.tolist()}")
    return rtol, np.ascontiguousarray(atol)
