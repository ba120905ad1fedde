"""Certificates as the Monte Carlo cross-check uses them: which certificate covers a parameter point,
and its P, validity region and sector bounds there, for arrays of points.

:class:`CertificateSet` is what :mod:`hsim.ensemble` takes as ``certificates=``
(``check_loop``, ``describe``, ``lookup``; the protocol is documented in
:mod:`hsim.ensemble.certificates`). A common-P (CQLF) certificate applies to theta
inside its ``ranges``; a coverage certificate (kind ``pdlf-cover``) to theta inside one
of its certified boxes, with ``P(theta) = P0 + sum_c phi_c(theta) P_c``
(:func:`certify.model.coords.phi`), exactly as ``CoverCertificate.P`` and
``sector_bounds`` compute it for one point. Other points are covered by no certificate
(index -1).
"""
from __future__ import annotations

import errno
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from certify.model.coords import phi
from hsim.model.controller import Controller
from hsim.model.params import UNCERTAIN, Params

__all__ = ["CertificateSet", "Lookup"]


@dataclass(frozen=True)
class Lookup:
    """What applies at each of n parameter points (rows with ``index == -1`` are zero)."""

    P: np.ndarray            # (n, 8, 8) Lyapunov matrix [SI error coordinates, Eq. 64]
    x_lo: np.ndarray         # (n,) validity region: x_p lower bound [m]
    x_hi: np.ndarray         # (n,) x_p upper bound [m]
    pl_frac: np.ndarray      # (n,) |P_L| <= pl_frac (P_s - P_r) [-]
    g1: np.ndarray           # (n,) max z1 [m^2/s]
    g2: np.ndarray           # (n,) min z1 [m^2/s]
    h1: np.ndarray           # (n,) max z2 [Pa/m^3]
    h2: np.ndarray           # (n,) min z2 [Pa/m^3]
    decay_rate: np.ndarray   # (n,) exactly verified decay rate [1/s] (0: Vdot < 0 only)
    index: np.ndarray        # (n,) int64: the certificate of the set that applies, -1: none


_FIELDS = ("x_lo", "x_hi", "pl_frac", "g1", "g2", "h1", "h2", "decay_rate")


def _digest(cert, path) -> str:
    """SHA-256 of the certificate file (or, for one only in memory, of its arrays and claim)."""
    h = hashlib.sha256()
    if path is not None and Path(path).is_file():
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    for name in sorted(vars(cert)):
        v = getattr(cert, name)
        if isinstance(v, np.ndarray):
            h.update(name.encode() + np.ascontiguousarray(v).tobytes())
    h.update(json.dumps({"ranges": {k: list(v) for k, v in cert.ranges.items()}, "kind": cert.kind,
                         "status": cert.status}, sort_keys=True, default=str).encode())
    return h.hexdigest()


def _inside(theta, bounds, sel) -> np.ndarray:
    """``sel`` and theta inside the closed box ``bounds`` (name -> (lo, hi))."""
    sel = sel.copy()
    for k in UNCERTAIN:
        lo, hi = bounds[k]
        sel &= (theta[k] >= lo) & (theta[k] <= hi)
    return sel


class CertificateSet:
    """Certificates used for the check, in priority order (coverage certificates first).

    Each must be a loaded certificate (:func:`certify.load`, which re-verifies it exactly)
    with status "certified" for the QFT loop (a coverage file may be "partial": only its
    certified boxes are used). ``paths`` (optional, one per certificate) name the files.
    """

    def __init__(self, certs=(), paths=()):
        certs, paths = list(certs), [str(p) for p in paths]
        paths += [None] * (len(certs) - len(paths))
        # stable sort of (certificate, path) pairs: a path always stays with its certificate
        order = sorted(range(len(certs)), key=lambda i: 0 if getattr(certs[i], "kind", "") == "pdlf-cover" else 1)
        self.certs = [certs[i] for i in order]
        self.paths = [paths[i] for i in order]
        self._checked = None
        for c, p in zip(self.certs, self.paths):
            # a partial coverage file is proven for its certified boxes (only those are looked up)
            usable = c.status == "certified" or (c.kind == "pdlf-cover" and c.status == "partial")
            if not usable:
                raise ValueError(f"certificate {p or '?'} has status {c.status!r}, not 'certified'"
                                 f" ({c.reason}); it cannot be used for the Lyapunov check")
            # the status must come from the exact check (certify.load / certify_cqlf), not be set by hand
            if c.kind == "pdlf-cover":
                verified = bool(getattr(c, "verified", False))
            else:
                v = getattr(c, "verification", None)
                verified = v is not None and bool(v.ok)
            if not verified:
                raise ValueError(f"certificate {p or '?'} says {c.status!r} but was not exactly verified (load it "
                                 "with certify.load); it cannot be used for the Lyapunov check")

    @classmethod
    def from_paths(cls, paths) -> "CertificateSet":
        """Load (and exactly re-verify) the certificate files; an unreadable file raises ``ValueError``
        naming it (a missing one ``FileNotFoundError``)."""
        from certify.kinds import load
        paths = [Path(p) for p in paths]
        certs = []
        for p in paths:
            if p.is_dir():
                raise ValueError(f"certificate {str(p)!r} is a directory, not a certificate file")
            try:
                certs.append(load(p))
            except FileNotFoundError:
                raise FileNotFoundError(errno.ENOENT, "certificate file not found", str(p)) from None
            except OSError as exc:        # h5py: not an HDF5 file, truncated, unreadable
                raise ValueError(f"certificate {str(p)!r} cannot be read as an HDF5 certificate file: {exc}") from None
        return cls(certs, paths)

    def check_loop(self, base: Params, controller: Controller) -> None:
        """Refuse certificates that do not describe the simulated loop (``ValueError`` naming what differs).

        A certificate claims something about one closed loop: its recorded controller
        (A, B, C, D bit for bit) and fixed parameters must be those simulated
        (:func:`certify.certificate.loop_mismatch`), it must be about the QFT
        position loop and record its validity region; the check is written for the
        8-state T-S loop (3 controller states). No certificates: nothing to check.
        """
        if not self.certs:
            return
        key = (json.dumps(base.to_dict(), sort_keys=True), controller.packed().tobytes())
        if self._checked == key:
            return
        if controller.order != 3:
            raise ValueError(f"the Lyapunov check is written for the 8-state T-S loop: with certificates the "
                             f"controller must have 3 states, got {controller.order}")
        from certify.certificate import loop_mismatch
        problems = []
        for c, p in zip(self.certs, self.paths):
            why = list(loop_mismatch(c, base, controller))
            sector = getattr(c, "sector", None)
            if not (isinstance(sector, dict) and isinstance(sector.get("region"), dict)):
                why.append("certificate does not record its validity region")
            if why:
                problems.append(f"certificate {p or '(in memory)'}: " + "; ".join(why))
        if problems:
            raise ValueError("certificate(s) do not describe the simulated loop (controller "
                             f"{controller.name!r}, {controller.order} states): " + " | ".join(problems)
                             + "; a certificate is only evidence for the loop it was computed for")
        self._checked = key

    def describe(self) -> list[dict]:
        """One record per certificate: index, path, kind, preset, ranges, decay rate [1/s], SHA-256."""
        out = []
        for i, c in enumerate(self.certs):
            out.append({"index": i, "path": self.paths[i], "kind": c.kind,
                        "preset": getattr(c, "preset", None), "ranges": {k: list(v) for k, v in c.ranges.items()},
                        "decay_rate": float(getattr(c, "decay_rate", float("nan")) or float("nan")),
                        "sha256": _digest(c, self.paths[i])})
        return out

    def lookup(self, theta: dict) -> Lookup:
        """The certificate that applies at each point of ``theta`` and its P, region and sector there.

        ``theta`` maps every name of :data:`hsim.model.params.UNCERTAIN` to an (n,) array
        [SI]. The first certificate of the set that covers a point applies; within a
        coverage certificate the first certified box containing it (as ``box_of`` on
        shared faces).
        """
        missing = [k for k in UNCERTAIN if k not in theta]
        if missing:
            raise ValueError(f"`theta` must give every uncertain parameter, missing {', '.join(missing)}")
        theta = {k: np.asarray(theta[k], dtype=np.float64) for k in UNCERTAIN}
        shape = theta[UNCERTAIN[0]].shape
        for k, v in theta.items():
            if v.ndim != 1 or v.shape != shape:
                raise ValueError(f"`theta[{k!r}]` must be a 1-D array as long as every other, got shape {v.shape} "
                                 f"(theta[{UNCERTAIN[0]!r}]: {shape})")
        n = shape[0]
        P = np.zeros((n, 8, 8))
        cols = {f: np.zeros(n) for f in _FIELDS}
        index = np.full(n, -1, dtype=np.int64)
        for ci, c in enumerate(self.certs):
            free = index < 0
            if not free.any():
                break
            if c.kind == "pdlf-cover":
                self._cover(c, ci, theta, free, P, cols, index)
                continue
            inside = _inside(theta, c.ranges, free)
            if inside.any():
                reg = c.sector["region"]
                rate = c.decay_rate if (c.verification is not None and c.verification.decay_rate_verified) else 0.0
                P[inside] = c.P
                for f, v in zip(_FIELDS, (reg["xp"][0], reg["xp"][1], reg["pl_frac"], c.sector["g1"], c.sector["g2"],
                                          c.sector["h1"], c.sector["h2"], float(rate) if np.isfinite(rate) else 0.0)):
                    cols[f][inside] = v
                index[inside] = ci
        return Lookup(P=P, index=index, **cols)

    @staticmethod
    def _cover(c, ci, theta, free, P, cols, index) -> None:
        """``c.P(theta)`` / ``c.sector_bounds(theta)`` of a coverage certificate for the free points, vectorized
        (the same IEEE operations; tests/test_montecarlo.py compares them with the scalar API)."""
        if c.status not in ("certified", "partial"):
            return
        reg = c.sector["region"]
        model = c.model_obj
        ph = phi(theta, c.base.Pr, model.coords)
        lo_s, hi_s = model.sector.lo, model.sector.hi
        for box in c.boxes:
            if box.status != "certified":
                continue
            idx = np.flatnonzero(_inside(theta, box.bounds, free))
            if idx.size == 0:
                continue
            Pb = np.broadcast_to(np.asarray(box.P0, np.float64), (idx.size, 8, 8))
            for name in c.coords:
                if name in ph:
                    Pb = Pb + ph[name][idx, None, None] * box.Pk[name]
            P[idx] = 0.5 * (Pb + np.transpose(Pb, (0, 2, 1)))
            if c.preset == "paper":       # the printed Eq. 61 values, theta-independent
                g1, g2, h1, h2 = hi_s[0], lo_s[0], hi_s[1], lo_s[1]
            else:
                r = np.sqrt(theta["Ps"][idx] - c.base.Pr)
                g1, g2 = r * hi_s[0], r * lo_s[0]
                h1, h2 = theta["beta"][idx] * hi_s[1], theta["beta"][idx] * lo_s[1]
            for f, v in zip(_FIELDS, (reg["xp"][0], reg["xp"][1], reg["pl_frac"], g1, g2, h1, h2,
                                      float(getattr(box, "decay_rate", 0.0) or 0.0))):
                cols[f][idx] = v
            index[idx] = ci
            free[idx] = False
