"""What an ensemble needs from a set of certificates, and how it packs their data for the kernel.

hsim reads no certificate file and imports no certificate code: the caller builds a
certificate set (the application uses :class:`certify.lookup.CertificateSet`) and
passes it as ``certificates=``. Any object with these three methods will do:

``check_loop(base, controller)``
    Raise ``ValueError`` (naming what differs) unless every certificate is evidence
    for the simulated closed loop: fixed parameters ``base``
    (:class:`hsim.model.params.Params`) and ``controller``
    (:class:`hsim.model.controller.Controller`). With certificates the loop must be
    the 8-state T-S loop (3 controller states).
``describe() -> list[dict]``
    One JSON-able record per certificate, recorded in ``run.json`` and hashed into the
    run's fingerprint; ``record["path"]`` (str or None) names the file, which the run
    refuses to overwrite.
``lookup(theta)``
    For ``theta`` mapping every name of :data:`hsim.model.params.UNCERTAIN` to an (n,)
    array [SI], an object with the attributes ``P`` (n, 8, 8) [SI error coordinates,
    Eq. 64], ``x_lo``, ``x_hi`` [m] and ``pl_frac`` [-] (validity region), ``g1``, ``g2``
    [m^2/s] and ``h1``, ``h2`` [Pa/m^3] (sector bounds of z1, z2), ``decay_rate`` [1/s]
    (0 unless verified) and ``index`` (n,) int (the certificate that applies, -1: none),
    all (n,) unless stated. Rows with ``index == -1`` are not read.
"""
from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np

from hsim.model.params import UNCERTAIN

__all__ = ["PROTOCOL", "SECT_FIELDS", "as_certificates", "kernel_arrays"]

#: The methods a certificate set must have.
PROTOCOL = ("check_loop", "describe", "lookup")
#: Columns of the kernel's per-trajectory region / sector array, in this order.
SECT_FIELDS = ("x_lo", "x_hi", "pl_frac", "g1", "g2", "h1", "h2", "decay_rate")


class _NoCertificates:
    """The empty set: nothing to check, nothing recorded, no sample covered."""

    def check_loop(self, base, controller) -> None:
        return None

    def describe(self) -> list:
        return []

    def lookup(self, theta):
        n = np.asarray(theta[UNCERTAIN[0]]).shape[0]
        return SimpleNamespace(P=np.zeros((n, 8, 8)), index=np.full(n, -1, dtype=np.int64),
                               **{f: np.zeros(n) for f in SECT_FIELDS})


_NONE = _NoCertificates()


def as_certificates(certificates):
    """``certificates`` checked against the protocol (None: the empty set); else ``ValueError``."""
    if certificates is None:
        return _NONE
    paths = isinstance(certificates, (str, os.PathLike)) or (
        isinstance(certificates, (list, tuple)) and certificates
        and all(isinstance(c, (str, os.PathLike)) for c in certificates))
    if paths:
        raise ValueError(f"`certificates` must be a certificate set, got the path(s) {certificates!r}: hsim does not "
                         "load certificate files; load them into a set (CertificateSet.from_paths of the certificate "
                         "library) and pass that")
    missing = [m for m in PROTOCOL if not callable(getattr(certificates, m, None))]
    if missing:
        raise ValueError(f"`certificates` must provide {', '.join(PROTOCOL)} (hsim.ensemble.certificates), got a "
                         f"{type(certificates).__name__} without {', '.join(missing)}")
    return certificates


def kernel_arrays(certificates, samples: dict, n: int, base) -> tuple:
    """(P (n, 8, 8), sect (n, 8) in :data:`SECT_FIELDS` order, index (n,)) for the kernel.

    ``samples`` maps some names of UNCERTAIN to (n,) arrays [SI]; the others take their
    value in ``base``. The shapes of the lookup's arrays are checked before the kernel,
    which does no bounds checking, reads them.
    """
    theta = {k: np.asarray(samples[k]) if k in samples else np.full(n, getattr(base, k)) for k in UNCERTAIN}
    found = certificates.lookup(theta)
    P = np.ascontiguousarray(found.P, dtype=np.float64)
    if P.shape != (n, 8, 8):
        raise ValueError(f"certificate lookup: `P` must have shape ({n}, 8, 8), got {P.shape}")
    if not np.array_equal(P, np.swapaxes(P, 1, 2)):
        # V = e^T P e is the form of the symmetric part, and Vdot = e^T (P + P^T) edot: the kernel, which takes
        # Vdot = 2 edot^T (P e), needs P symmetric (certificates store exactly symmetric P, so this is rare)
        P = np.ascontiguousarray(0.5 * (P + np.swapaxes(P, 1, 2)))
    cols = []
    for f in SECT_FIELDS + ("index",):
        a = np.asarray(getattr(found, f))
        if a.shape != (n,):
            raise ValueError(f"certificate lookup: `{f}` must have shape ({n},), got {a.shape}")
        cols.append(a)
    index = np.ascontiguousarray(cols.pop(), dtype=np.int64)
    sect = np.ascontiguousarray(np.column_stack(cols), dtype=np.float64)
    used = index >= 0
    # the kernel would read a NaN as "no violation" (NaN > tau is False): refuse it where a certificate applies
    for name, arr in (("P", P.reshape(n, -1)), *((f, sect[:, [j]]) for j, f in enumerate(SECT_FIELDS))):
        bad = np.flatnonzero(used & ~np.all(np.isfinite(arr), axis=1))
        if bad.size:
            raise ValueError(f"certificate lookup: `{name}` is not finite at sample {int(bad[0])} (certificate "
                             f"{int(index[bad[0]])}); every value of a certificate that applies must be finite")
    return P, sect, index
