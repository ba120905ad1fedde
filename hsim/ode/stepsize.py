"""Step-size control, separate from the step: a PI controller on the error norm.

After an accepted step with error norm ``err`` (previous accepted ``err_prev``)
the step is multiplied by

    fac = SAFETY * err^(-BETA1/q) * err_prev^(BETA2/q),  clipped to [FAC_MIN, FAC_MAX],

(Gustafsson 1991; Soederlind 2002, "Automatic control and adaptive time-stepping")
with ``q`` = embedded order + 1; after a rejection only the elementary
``SAFETY * err^(-1/q)`` decrease is used, and the step following a rejection may not
grow.
"""
from __future__ import annotations

from numba import njit

__all__ = ["accept_factor", "reject_factor", "BETA1", "BETA2", "SAFETY", "FAC_MIN", "FAC_MAX", "FAC_REJECT"]

# every step-size constant of the integrator lives here
SAFETY = 0.9        # safety factor on the optimal step
FAC_MIN = 0.2       # largest step decrease per attempt
FAC_MAX = 6.0       # largest step increase per accepted step
FAC_REJECT = 0.2    # decrease after a non-finite or singular attempt
BETA1 = 0.7   # integral gain (times 1/q)
BETA2 = 0.4   # proportional gain (times 1/q)
ERR_FLOOR = 1e-4  # floor on err_prev so a near-exact step does not freeze the controller


@njit(cache=True, error_model="numpy")
def accept_factor(err, err_prev, q, after_reject):
    """Step multiplier after an accepted step (err <= 1)."""
    if err <= 0.0:
        fac = FAC_MAX
    else:
        fac = SAFETY * err ** (-BETA1 / q) * max(err_prev, ERR_FLOOR) ** (BETA2 / q)
    fac = min(FAC_MAX, max(FAC_MIN, fac))
    if after_reject:
        fac = min(fac, 1.0)
    return fac


@njit(cache=True, error_model="numpy")
def reject_factor(err, q):
    """Step multiplier after a rejected step (err > 1)."""
    return max(FAC_MIN, SAFETY * err ** (-1.0 / q))
