"""How a certificate file describes itself: SI units of the states and of P, the error coordinates
(Eq. 64), the conventions of the attributes, and the check that a stored description matches the
verified data (docs/file-format.md).
"""
from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np

from hsim.io import CONTROLLER_STATE_UNIT, CONVENTIONS
from hsim.model import params as _hp

__all__ = ["describe_loop", "CONVENTIONS", "CONTROLLER_STATE_UNIT", "ERROR_COORDINATES", "LYAPUNOV_FUNCTION"]


def _unit(name: str) -> str:
    return _hp.UNITS.get(name, "-")


def _box_text(box: Mapping) -> str:
    return ", ".join(f"{n} in [{lo!r}, {hi!r}] {_unit(n)}" for n, (lo, hi) in box.items())


def _outside(th: Mapping, box: Mapping) -> str:
    """'' if the point lies in the closed box, else a message naming the first parameter outside."""
    for n, (lo, hi) in box.items():
        if not lo <= th[n] <= hi:
            return (f"theta[`{n}`] = {th[n]!r} [{_unit(n)}] is outside the covered range [{lo!r}, {hi!r}] "
                    f"(the certificate's box: {_box_text(box)})")
    return ""



#: Base units of the state units of :data:`hsim.model.closed_loop.STATE_UNITS` as exponents.
_EXPONENTS = {"m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "Pa": {"Pa": 1}}


def _loop_units(state_names, controller) -> list:
    """(unit text, exponents or None) per state. Plant states from :data:`hsim.model.closed_loop.STATE_UNITS`;
    controller states ``x_c1..`` of the controllable canonical form of ``scipy.signal.tf2ss`` (``B = e_1``,
    ``x_c(i+1)' = x_ci``: the QFT controller of Eq. 53) have ``x_ci`` [m s^i], since ``x_c1' = ... + e``
    with the tracking error e [m]; another realization fixes no unit (:data:`CONTROLLER_STATE_UNIT`)."""
    from hsim.model.closed_loop import STATE_UNITS

    out, ci = [], 0
    canonical = False
    if controller is not None:
        A, B = np.asarray(controller.A), np.asarray(controller.B)
        nc = A.shape[0]
        canonical = nc > 0 and np.array_equal(B[:, 0], np.eye(nc)[0]) and \
            all(np.array_equal(A[i + 1], np.eye(nc)[i]) for i in range(nc - 1))
    for s in state_names:
        if s in STATE_UNITS:
            out.append((STATE_UNITS[s], _EXPONENTS.get(STATE_UNITS[s])))
            continue
        ci += 1
        if canonical:
            out.append((f"m*s^{ci}" if ci > 1 else "m*s", {"m": 1, "s": ci}))
        else:
            out.append((CONTROLLER_STATE_UNIT, None))
    return out


def _p_unit(a, b) -> str:
    """Unit ``1/(a b)`` of a P entry from two (unit text, exponents) pairs, e.g. ``m^-2*s``; ``-`` dimensionless."""
    if a[1] is None or b[1] is None:
        return f"1/(({a[0]})*({b[0]}))"
    ex = {k: -(a[1].get(k, 0) + b[1].get(k, 0)) for k in ("m", "s", "Pa")}
    parts = [k if e == 1 else f"{k}^{e}" for k, e in ex.items() if e]
    return "*".join(parts) or "-"


ERROR_COORDINATES = ("e = x - x_eq (Eq. 64): x is the state in state_names order (reduced model, Eq. 11; for the "
                     "full model P_L = P_1 - P_2), x_eq the attribute x_eq evaluated with x_pd the position set "
                     "point [m], k = theta['k'] the load stiffness [N/m] and A the piston area (attribute A) [m^2]")
LYAPUNOV_FUNCTION = ("V(e) = e^T P e, dimensionless: P[i][j] has the unit P_units[i][j] = "
                     "1/(state_units[i] * state_units[j])")
#: Attributes of the self-description that are prose (not compared on load).
_PROSE = ("conventions", "error_coordinates", "lyapunov_function", "P_formula", "axes")


def describe_loop(cert) -> dict:
    """Root attributes every kind writes: units of the box and decay rate, and for the QFT loop the
    coordinates (``state_units``, ``P_units``, ``x_eq``, ``A``, ``theta_base``)."""
    out = {"conventions": CONVENTIONS, "ranges_units": {n: _unit(n) for n in cert.box},
           "decay_rate_unit": "1/s"}
    units = cert.state_units
    if units is not None:
        n = len(cert.state_names)
        out.update(state_units=units, P_units=cert.P_units, error_coordinates=ERROR_COORDINATES,
                   x_eq=["x_pd", "0", "k*x_pd/A"] + ["0"] * (n - 3), lyapunov_function=LYAPUNOV_FUNCTION)
        if cert.base is not None:
            out.update(A=float(cert.base.A), A_unit="m^2")
    base = cert._theta_base()
    if base:
        out.update(theta_base=base, theta_base_units={k: _unit(k) for k in base})
    return out


def _encode(val):
    """A self-description value as an HDF5 attribute: str, float, int, bool as such, lists / dicts as JSON."""
    if isinstance(val, (str, bool)):
        return val
    if isinstance(val, int):
        return np.int64(val)
    if isinstance(val, float):
        return float(val)
    return json.dumps(val, sort_keys=True)


def _same(stored, expected) -> bool:
    """A stored attribute equals the value this code derives (JSON compared as data)."""
    if isinstance(stored, bytes):
        stored = stored.decode("utf-8")
    if isinstance(expected, (list, tuple, dict)):
        try:
            return json.loads(stored) == json.loads(json.dumps(expected))
        except (TypeError, ValueError):
            return False
    if isinstance(expected, str):
        return isinstance(stored, str) and stored == expected
    try:
        return type(expected)(stored) == expected
    except (TypeError, ValueError):
        return False


def _description_mismatch(stored: dict, desc: dict) -> str:
    """Why the file's self-description differs from the derived one ('' if every stored value agrees)."""
    for where, attrs in desc.items():
        for key, val in attrs.items():
            if key in _PROSE or (where, key) not in stored:
                continue
            if not _same(stored[(where, key)], val):
                obj = f"dataset `{where}`" if where else "the file"
                return (f"attribute `{key}` of {obj} is {stored[(where, key)]!r:.200}, but the verified data give "
                        f"{_encode(val)!r:.200}: the file describes itself wrongly")
    return ""
