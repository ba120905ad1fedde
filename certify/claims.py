"""The interface every certificate kind offers: ``P(theta)``, ``point``, ``contains``, ``box``,
``coverage``, ``state_units``, ``P_units`` (:class:`ClaimInterface`), and :class:`CommonP`, the
matrix of a common-P certificate that is also the function ``theta -> P``.
"""
from __future__ import annotations

import copy
import math
from collections.abc import Mapping

import numpy as np

from certify.describe import _loop_units, _outside, _p_unit, _unit

__all__ = ["ClaimInterface", "CommonP", "QFT_LOOP_MODELS"]

#: ``model`` attribute of the certificates about the QFT position loop (Eqs. 58-66).
QFT_LOOP_MODELS = ("qft", "qft-pdlf")


class ClaimInterface:
    """What every certificate kind answers, with the same names and meanings.

    ``theta`` is a mapping ``name -> value`` [SI] or keywords (``cert.P(beta=700e6, m=12.0)``), not
    both; the valid names are those of :attr:`box` (for the QFT loop the six names of
    :data:`hsim.model.params.UNCERTAIN`); a missing name takes the certificate's base value
    (``theta_base``: the recorded fixed parameters, or the single value of a degenerate range).
    Unknown names or non-finite values raise ``ValueError`` listing the valid names with units.

    P(theta)
        The proven Lyapunov matrix at theta, (n, n) [SI error coordinates, ``P_units``]; ValueError
        if theta is outside :attr:`box` (naming the parameter, its value, its unit and the box) or
        nothing is proven there (:meth:`contains` is False).
    point(theta)
        The full validated parameter point (missing names at their base value); ValueError outside
        :attr:`box`.
    contains(theta)
        True iff ``P(theta)`` is proven: theta in :attr:`box` and, for a coverage file, in one of its
        certified boxes; always False when :attr:`coverage` is 0.
    box
        ``name -> (lo, hi)`` [SI]: the parameter box the claim is about.
    status
        ``certified``, ``partial``, ``infeasible`` or ``unverified`` (:data:`STATUSES`).
    coverage
        Proven volume fraction of :attr:`box`: 1.0 for a certified common P, the exactly verified
        fraction for a coverage file, 0.0 when nothing is proven.
    state_units, P_units
        SI unit of each error state, and of each entry of P (``1/(unit_i unit_j)``: ``V = e^T P e``
        is dimensionless); None for models whose coordinates this code does not know (only the QFT
        loop, models ``qft`` and ``qft-pdlf``, is described).
    """

    def _theta_base(self) -> dict:
        """Value of each name of :attr:`box` that a query may omit: the recorded base, or a degenerate range."""
        base = self.base
        out = {}
        for n, (lo, hi) in self.box.items():
            if base is not None and hasattr(base, n):
                out[n] = float(getattr(base, n))
            elif lo == hi:
                out[n] = lo
        return out

    def _theta_of(self, theta, kw) -> dict:
        """theta or the keywords as a full point (validated, missing names at the base value; not range-checked)."""
        if theta is not None and kw:
            raise ValueError("give theta as one mapping or as keywords, not both")
        if theta is not None and not isinstance(theta, Mapping):
            raise ValueError(f"`theta` must be a mapping name -> value [SI], got {type(theta).__name__}")
        given = dict(kw if theta is None else theta)
        box = self.box
        valid = ", ".join(f"{n} [{_unit(n)}]" for n in box)
        unknown = sorted(str(n) for n in set(given) - set(box))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; valid names: {valid}")
        base = self._theta_base()
        out = {}
        for n in box:
            if n in given:
                v = given[n]
                if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or \
                        not math.isfinite(v):
                    raise ValueError(f"theta[`{n}`] must be a finite real number [{_unit(n)}], got {v!r}")
                out[n] = float(v)
            elif n in base:
                out[n] = base[n]
            else:
                raise ValueError(f"theta[`{n}`] [{_unit(n)}] must be given: the certificate records no base value "
                                 f"for it (valid names: {valid})")
        return out

    def point(self, theta=None, /, **kw) -> dict:
        """The full parameter point ``name -> value`` [SI] of a query (see the class docstring)."""
        th = self._theta_of(theta, kw)
        why = _outside(th, self.box)
        if why:
            raise ValueError(why)
        return th

    def contains(self, theta=None, /, **kw) -> bool:
        """True iff ``P(theta)`` is proven (theta in :attr:`box`, in a certified box of a coverage file)."""
        th = self._theta_of(theta, kw)
        return not _outside(th, self.box) and self._proven_at(th)

    @property
    def state_units(self):
        """SI unit of each error state (``state_names`` order), or None if the model is not the QFT loop."""
        if self.model not in QFT_LOOP_MODELS:
            return None
        return [u for u, _ in _loop_units(self.state_names, self.controller)]

    @property
    def P_units(self):
        """Unit of ``P[i][j]``, ``1/(state_units[i] state_units[j])`` (n x n), or None (see :attr:`state_units`)."""
        if self.model not in QFT_LOOP_MODELS:
            return None
        u = _loop_units(self.state_names, self.controller)
        return [[_p_unit(a, b) for b in u] for a in u]



class CommonP(np.ndarray):
    """The Lyapunov matrix of a common-P certificate: a read-only float64 (n, n) array that is also the
    function ``theta -> P`` every certificate kind offers.

    ``cert.P`` is the matrix [SI error coordinates; ``P[i, j]`` in ``cert.P_units[i][j]``]: numpy,
    ``np.asarray``, h5py and ``cert.P.shape`` see an ordinary array, and arithmetic, ufuncs and
    indexing give plain ndarrays. It cannot be written in place (the stored matrix is the claim;
    build a new certificate, e.g. with ``dataclasses.replace``). ``cert.P(theta)`` or
    ``cert.P(beta=..., m=...)`` checks that theta lies in the certified box and returns a copy of the
    same matrix (theta is otherwise ignored: one P for every theta), exactly what a coverage
    certificate's ``P(theta)`` answers; see :class:`ClaimInterface`. Arrays derived as views
    (``cert.P.T``, ``.copy()``) keep the class but are not callable.
    """

    _cert = None

    def __new__(cls, data, cert=None):
        arr = np.array(data, dtype=np.float64)
        arr.flags.writeable = False
        obj = arr.view(cls)
        obj._cert = cert
        return obj

    def __array_finalize__(self, obj):
        self._cert = None

    def __call__(self, theta=None, /, **kw) -> np.ndarray:
        if self._cert is None:
            raise TypeError("this array is derived from a certificate's P and is not callable; call cert.P(theta)")
        return self._cert._P_at(theta, kw)

    def __getitem__(self, key):
        return np.asarray(self)[key]

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        plain = lambda xs: tuple(np.asarray(x) if isinstance(x, CommonP) else x for x in xs)  # noqa: E731
        if "out" in kwargs:
            kwargs["out"] = plain(kwargs["out"])
        return getattr(ufunc, method)(*plain(inputs), **kwargs)

    def __array_wrap__(self, arr, context=None, return_scalar=False):
        arr = np.asarray(arr)
        return arr[()] if return_scalar else arr

    def __reduce__(self):
        return (CommonP, (np.asarray(self), self._cert))

    def __copy__(self):
        return CommonP(np.asarray(self), self._cert)

    def __deepcopy__(self, memo):
        return CommonP(np.asarray(self), copy.deepcopy(self._cert, memo))
