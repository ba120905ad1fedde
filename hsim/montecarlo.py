"""Monte Carlo stability evidence: ensembles of full-model step responses with Lyapunov checks.

The ensemble is the uncertainty box (``table3`` by default) sampled by Sobol,
Latin hypercube or uniform sampling (``scipy.stats.qmc``, explicit seed), plus
all corners of the box, each crossed with the steps of Fig. 2 (0.02, 0.03,
0.04 m). Trajectory order: corners first (corner-major, then step), then the
random samples (sample-major, then step); trajectory ``i`` is always the same
whatever the chunking, the number of threads or of Dask workers.

Every trajectory is simulated with the full model (Eq. 52) inside one numba
kernel that also computes, at every output point:

* step metrics of x_p (:mod:`hsim.metrics`, python-control ``step_info``
  definitions), max |P_L|/P_s, max |x_v|, peak |u_v|, the drift
  max |P_1 + P_2 - P_s - P_r| / (P_s - P_r) by which the full model departs from
  the reduced one, whether x_p/x_pd stays inside the configured envelope;
* the Lyapunov check (:mod:`hsim.lyapunov`) against the certificate that covers
  the trajectory's parameters, and the verdict:

  ``decreasing``   Vdot < 0 at every output point (all inside the validity region)
                   and V non-increasing between points;
  ``left-region``  the state left the validity region (time and bound recorded);
                   no contradiction is possible outside it;
  ``uncertified``  no certificate covers the parameters;
  ``violation``    Vdot >= its rounding bound at a point inside the region, or V
                   increased between two points inside the region by more than the
                   integration allowance: a contradiction of the certificate;
  ``failed``       the integration failed (step-size underflow, max steps).

Results stream to one HDF5 file per chunk (written atomically) under
``<out>/chunks``; the consolidated ``<out>/mc.h5`` is assembled chunk by chunk at
the end (flat memory). An interrupted run keeps every finished chunk and the same
command resumes it. The work directory is locked while a run uses it
(:func:`hsim.io.work_lock`), and ``run.json``, every chunk and the consolidated
file carry the run's *fingerprint* (SHA-256 of the canonical configuration, the
certificates and the code version), so a resume never mixes two runs.

Certificates are only used for the loop they describe: :meth:`CertificateSet.check_loop`
refuses a certificate whose recorded controller or fixed parameters differ from
the simulated loop (:func:`certify.certificate.loop_mismatch`). Without
certificates any proper controller can be simulated (any number of states,
a static gain included).
"""
from __future__ import annotations

import dataclasses
import errno
import functools
import hashlib
import json
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
from numba import njit, prange, types

from hsim.model import closed_loop as _m
from hsim.ode.common import GUARD_STOP, MAX_RTOL, NOT_RUN, STATS_FIELDS, SUCCESS, validate_rtol
from hsim.model.controller import Controller, qft
from hsim.io import atomic_h5, code_version, same_path, work_lock, write_text_atomic
from hsim.lyapunov import (EXIT_NAMES, MODEL_FULL, MODEL_REDUCED, lyapunov_point, region_exit, row_magnitudes,
                       v_tolerance, vdot_tolerance)
from hsim.metrics import step_metrics
from hsim.model.params import UNCERTAIN, UNITS, Params, nominal
from hsim.ode.rosenbrock import GUARD_T, JAC_T, RHS_T, integrate
from hsim.simulate import default_atol, pack_batch, validate_samples

__all__ = ["MCConfig", "Envelope", "design", "sample", "box_corners", "run", "simulate_checked",
           "VERDICTS", "METRICS", "CertificateSet", "falsify", "fingerprint"]

VERDICTS = ("decreasing", "left-region", "uncertified", "violation", "failed")
V_DECREASING, V_LEFT, V_UNCERT, V_VIOLATION, V_FAILED = range(5)
METRICS = ("rise_time", "settling_time", "overshoot", "steady_state_error", "max_PL_over_Ps", "max_xv",
           "peak_u", "sum_pressure_drift", "V0", "V_end", "min_decay_observed", "n_region_points",
           "n_vdot_violations", "n_v_increases", "in_envelope")
METRIC_UNITS = ("s", "s", "%", "m", "-", "m", "V", "-", "V-units", "V-units", "1/s", "-", "-", "-", "-")
NM = len(METRICS)
#: Allowance for V between output points: states are known to ~ INTEGRATION_ALLOWANCE * (atol + rtol |x|).
INTEGRATION_ALLOWANCE = 100.0
SECT_FIELDS = ("x_lo", "x_hi", "pl_frac", "g1", "g2", "h1", "h2", "decay_rate")
STEPS = (0.02, 0.03, 0.04)


# ---- envelope of operation (Fig. 2) ----------------------------------------------

@dataclass(frozen=True)
class Envelope:
    """Desirable envelope of the normalized position x_p/x_pd (Fig. 2 grey region).

    The paper gives no formula. The bounds are step responses of two transfer
    functions (QFT tracking-bound style): ``lower`` an overdamped third-order
    model, ``upper`` an underdamped second-order model with a zero, plus an
    absolute band ``tol`` around them. Defaults are an *assumption* documented in
    the README: lower 1/(0.05 s + 1)^3 (slowest acceptable: 90 % at about 0.27 s),
    upper (0.05 s + 1) * 25^2 / (s^2 + 2*0.6*25 s + 25^2) (fastest acceptable; its
    running maximum is used, peak about 1.28), tol 0.02.
    """

    lower_num: tuple = (1.0,)
    lower_den: tuple = tuple(np.polymul(np.polymul([0.05, 1.0], [0.05, 1.0]), [0.05, 1.0]))
    upper_num: tuple = tuple(np.polymul([0.05, 1.0], [625.0]))
    upper_den: tuple = (1.0, 30.0, 625.0)
    tol: float = 0.02

    def bounds(self, t):
        """(lo, hi) arrays on the grid t [s]."""
        t = np.asarray(t, dtype=float)
        lo, hi = _envelope_bounds(self, t.tobytes())
        return lo.copy(), hi.copy()

    def _bounds(self, t):
        import scipy.signal
        _, lo = scipy.signal.step((self.lower_num, self.lower_den), T=t)
        _, hi = scipy.signal.step((self.upper_num, self.upper_den), T=t)
        # the upper bound is the running maximum of T_U's response: an envelope, not a trajectory
        return np.ascontiguousarray(lo - self.tol), np.ascontiguousarray(np.maximum.accumulate(hi) + self.tol)

    def to_dict(self):
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


@functools.lru_cache(maxsize=16)
def _envelope_bounds(env: Envelope, t_bytes: bytes):
    lo, hi = env._bounds(np.frombuffer(t_bytes))
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


# ---- sampling ---------------------------------------------------------------------

def sample(box, n: int, *, method: str = "sobol", seed: int) -> dict[str, np.ndarray]:
    """n points of the box by ``method`` in {"sobol", "lhs", "uniform"} with an explicit seed."""
    from scipy.stats import qmc
    if seed is None or int(seed) != seed or seed < 0:
        raise ValueError(f"`seed` must be a non-negative integer, got {seed!r}")
    if int(n) != n or n < 0:
        raise ValueError(f"`n` must be a non-negative integer, got {n!r}")
    n = int(n)
    names = [k for k in UNCERTAIN if box[k][1] > box[k][0]]
    if method == "uniform":
        u = np.random.default_rng(int(seed)).random((n, len(names)))
    elif method == "lhs":
        u = qmc.LatinHypercube(d=len(names), seed=int(seed)).random(n) if names else np.zeros((n, 0))
    elif method == "sobol":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # balance warning for n not a power of 2
            u = qmc.Sobol(d=len(names), scramble=True, seed=int(seed)).random(n) if names else np.zeros((n, 0))
    else:
        raise ValueError(f"`method` must be one of 'sobol', 'lhs', 'uniform', got {method!r}")
    out = {}
    for name in UNCERTAIN:
        lo, hi = box[name]
        out[name] = np.full(n, float(lo)) if hi == lo else lo + (hi - lo) * u[:, names.index(name)]
    return out


def box_corners(box) -> dict[str, np.ndarray]:
    """All 2^d corners of the box (d = number of non-degenerate sides), in UNCERTAIN bit order."""
    names = [k for k in UNCERTAIN if box[k][1] > box[k][0]]
    d = len(names)
    idx = np.arange(2**d)
    out = {}
    for name in UNCERTAIN:
        lo, hi = box[name]
        if name in names:
            bit = (idx >> (d - 1 - names.index(name))) & 1
            out[name] = np.where(bit == 1, hi, lo).astype(float)
        else:
            out[name] = np.full(2**d, float(lo))
    return out


@dataclass(frozen=True)
class MCConfig:
    """Configuration of an ensemble (all recorded in the output).

    ``n`` random parameter samples (plus the box corners if ``corners``), each
    crossed with every step of ``steps`` [m]; ``t_end`` [s]; ``n_eval`` output
    points; ``rtol`` [-] in [100 eps, 0.1) as for :func:`hsim.simulate`; ``chunk``
    trajectories per chunk; ``store`` random samples (besides the corners) whose
    decimated trajectories (every ``decimate``-th point) are kept; ``controller``
    the loop's controller (default Eq. 53); ``max_steps`` the integrator's step
    limit per trajectory.

    ``ranges`` maps every name of :data:`hsim.model.params.UNCERTAIN` to ``(lo, hi)``; a
    degenerate side (``lo == hi``) is a fixed parameter and must equal its value
    in ``base`` (one value simulated and recorded). Every field is validated here,
    so a bad configuration fails before :func:`run` writes anything.
    """

    ranges: dict
    n: int = 2000
    seed: int = 1
    method: str = "sobol"
    steps: tuple = STEPS
    corners: bool = True
    t_end: float = 1.0
    n_eval: int = 1001
    rtol: float = 1e-6
    model: str = "full"
    chunk: int = 1024
    store: int = 40
    decimate: int = 5
    range_spec: str = "table3"
    envelope: Envelope = field(default_factory=Envelope)
    base: Params = field(default_factory=nominal)
    controller: Controller = field(default_factory=qft)
    max_steps: int = 200_000

    def __post_init__(self):
        if self.model not in ("full", "reduced"):
            raise ValueError(f"`model` must be 'full' or 'reduced', got {self.model!r}")
        if not isinstance(self.base, Params):
            raise ValueError(f"`base` must be a hsim.model.params.Params, got {type(self.base).__name__}")
        if not isinstance(self.controller, Controller):
            raise ValueError(f"`controller` must be a hsim.model.controller.Controller, got {type(self.controller).__name__}")
        if self.base.alpha != 1.0:
            raise ValueError(f"the Lyapunov check needs a double-rod actuator: `alpha` must be 1 [-], got {self.base.alpha!r}")
        for name, rule in (("n", 0), ("seed", 0), ("chunk", 1), ("n_eval", 2), ("decimate", 1), ("store", 0),
                           ("max_steps", 1)):
            v = getattr(self, name)
            try:
                ok = not isinstance(v, bool) and int(v) == v and v >= rule
            except (TypeError, ValueError, OverflowError):
                ok = False
            if not ok:
                raise ValueError(f"`{name}` must be an integer >= {rule}, got {v!r}")
            object.__setattr__(self, name, int(v))   # plain int: JSON and the fingerprint
        if self.method not in ("sobol", "lhs", "uniform"):
            raise ValueError(f"`method` must be one of 'sobol', 'lhs', 'uniform', got {self.method!r}")
        if not isinstance(self.corners, (bool, np.bool_)):
            raise ValueError(f"`corners` must be True or False, got {self.corners!r}")
        object.__setattr__(self, "corners", bool(self.corners))
        if self.n == 0 and not self.corners:
            raise ValueError("`n` must be >= 1 when `corners` is False: the ensemble would be empty")
        object.__setattr__(self, "rtol", validate_rtol(self.rtol, upper=MAX_RTOL))
        self._check_ranges()
        if not self.steps or any(not (abs(s) > 0 and abs(s) < 0.5 * self.base.L) for s in self.steps):
            raise ValueError(f"`steps` must be non-zero and inside the stroke [m], got {self.steps!r}")
        if not (self.t_end > 0 and math.isfinite(self.t_end)):
            raise ValueError(f"`t_end` must be a positive finite time [s], got {self.t_end!r}")

    def _check_ranges(self):
        if not hasattr(self.ranges, "keys") or set(self.ranges) != set(UNCERTAIN):
            got = sorted(self.ranges) if hasattr(self.ranges, "keys") else self.ranges
            raise ValueError(f"`ranges` must map each of {', '.join(UNCERTAIN)} to [lo, hi], got {got!r}")
        for name in UNCERTAIN:
            try:
                lo, hi = (float(v) for v in self.ranges[name])
            except (TypeError, ValueError):
                raise ValueError(f"range of `{name}` must be a pair [lo, hi] [{UNITS[name]}], "
                                 f"got {self.ranges[name]!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"range of `{name}` must be finite with lo <= hi [{UNITS[name]}], got [{lo!r}, {hi!r}]")
            v = getattr(self.base, name)
            if lo == hi and lo != v:
                raise ValueError(f"range of `{name}` is the single value {lo!r} [{UNITS[name]}] but the base value is "
                                 f"{v!r}: a fixed parameter must be simulated and recorded with one value (set it "
                                 "in the base, or give it a range)")

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["ranges"] = {k: list(v) for k, v in self.ranges.items()}
        d["steps"] = list(self.steps)
        d["envelope"] = self.envelope.to_dict()
        d["base"] = self.base.to_dict()
        d["controller"] = self.controller.to_dict()
        return d


@dataclass
class Design:
    samples: dict            # name -> (M,)
    x_pd: np.ndarray         # (M,)
    kind: np.ndarray         # (M,) 0 corner, 1 random
    sample_id: np.ndarray    # (M,) index of the corner / random sample
    store: np.ndarray        # (M,) bool: decimated trajectory kept

    def __len__(self):
        return self.x_pd.size

    def rows(self, a, b):
        return {k: v[a:b] for k, v in self.samples.items()}, self.x_pd[a:b]


def design(cfg: MCConfig) -> Design:
    """The trajectory list of a configuration (see module docstring for the order)."""
    steps = np.asarray(cfg.steps, float)
    parts = []
    if cfg.corners:
        parts.append((box_corners(cfg.ranges), 0))
    parts.append((sample(cfg.ranges, cfg.n, method=cfg.method, seed=cfg.seed), 1))
    samples = {k: [] for k in UNCERTAIN}
    x_pd, kind, sid, store = [], [], [], []
    for s, k in parts:
        m = len(s[UNCERTAIN[0]])
        for name in UNCERTAIN:
            samples[name].append(np.repeat(s[name], steps.size))
        x_pd.append(np.tile(steps, m))
        kind.append(np.full(m * steps.size, k, dtype=np.int8))
        ids = np.repeat(np.arange(m), steps.size)
        sid.append(ids)
        store.append(np.ones(m * steps.size, bool) if k == 0 else ids < cfg.store)
    return Design({k: np.concatenate(v) for k, v in samples.items()}, np.concatenate(x_pd), np.concatenate(kind),
                  np.concatenate(sid), np.concatenate(store))


# ---- certificates -------------------------------------------------------------------

def _cert_digest(cert, path) -> str:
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


class CertificateSet:
    """Certificates used for the check, in priority order (coverage certificates first).

    Each must be a loaded certificate (``certify.load``) with status "certified" for
    the QFT loop (a coverage file may be "partial"). A CQLF certificate applies to theta
    inside its ``ranges``; a coverage certificate (kind "pdlf-cover") to theta inside one
    of its certified boxes (other samples are "uncertified"). :meth:`arrays` returns, per trajectory, P (8, 8), the region and sector
    fields :data:`SECT_FIELDS`, and the index of the certificate (-1: none).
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
    def from_paths(cls, paths):
        """Load (and exactly re-verify) the certificate files; an unreadable file raises ``ValueError``
        naming it (a missing one ``FileNotFoundError``)."""
        import certify
        paths = [Path(p) for p in paths]
        certs = []
        for p in paths:
            if p.is_dir():
                raise ValueError(f"certificate {str(p)!r} is a directory, not a certificate file")
            try:
                certs.append(certify.load(p))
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
        out = []
        for i, c in enumerate(self.certs):
            out.append({"index": i, "path": self.paths[i], "kind": c.kind,
                        "preset": getattr(c, "preset", None), "ranges": {k: list(v) for k, v in c.ranges.items()},
                        "decay_rate": float(getattr(c, "decay_rate", float("nan")) or float("nan")),
                        "sha256": _cert_digest(c, self.paths[i])})
        return out

    def arrays(self, samples: dict, n: int, base: Params):
        Pm = np.zeros((n, 8, 8))
        sect = np.zeros((n, len(SECT_FIELDS)))
        cid = np.full(n, -1, dtype=np.int64)
        theta = {k: np.asarray(samples[k]) if k in samples else np.full(n, getattr(base, k)) for k in UNCERTAIN}
        for ci, c in enumerate(self.certs):
            free = cid < 0
            if not free.any():
                break
            if c.kind == "pdlf-cover":
                self._cover_arrays(c, ci, theta, free, Pm, sect, cid, base)
            else:
                inside = free.copy()
                for k in UNCERTAIN:
                    lo, hi = c.ranges[k]
                    inside &= (theta[k] >= lo) & (theta[k] <= hi)
                if inside.any():
                    reg = c.sector["region"]
                    rate = c.decay_rate if (c.verification is not None and c.verification.decay_rate_verified) else 0.0
                    Pm[inside] = c.P
                    sect[inside] = (reg["xp"][0], reg["xp"][1], reg["pl_frac"], c.sector["g1"], c.sector["g2"],
                                    c.sector["h1"], c.sector["h2"], float(rate) if np.isfinite(rate) else 0.0)
                    cid[inside] = ci
        return np.ascontiguousarray(Pm), np.ascontiguousarray(sect), cid

    @staticmethod
    def _cover_arrays(c, ci, theta, free, Pm, sect, cid, base):
        """Vectorized ``c.P(theta)`` / ``c.sector_bounds(theta)``: P = P0 + sum_c phi_c P_c per certified box.

        Boxes are visited in the certificate's box order and a sample takes the first
        certified box containing it, as ``box_of`` does on shared faces; one sample per
        chunk is compared against the scalar API (they must agree exactly).
        """
        if c.status not in ("certified", "partial"):
            return
        reg = c.sector["region"]
        phi = {"sqrtPs": np.sqrt(theta["Ps"] - c.base.Pr), "beta": theta["beta"], "k": theta["k"],
               "d": theta["d"], "minv": 1.0 / theta["m"], "ksp": theta["ksp"]}
        first = None
        for box in c.boxes:
            if box.status != "certified":
                continue
            sel = free.copy()
            for k in UNCERTAIN:
                lo, hi = box.bounds[k]
                sel &= (theta[k] >= lo) & (theta[k] <= hi)
            idx = np.flatnonzero(sel)
            if idx.size == 0:
                continue
            P = np.broadcast_to(np.asarray(box.P0, float), (idx.size, 8, 8)).copy()
            for name, Pk in box.Pk.items():
                P += phi[name][idx, None, None] * np.asarray(Pk, float)
            Pm[idx] = 0.5 * (P + np.transpose(P, (0, 2, 1)))
            sb = [c.sector_bounds({k: float(theta[k][i]) for k in UNCERTAIN}) for i in idx[:1]][0]
            r = np.sqrt(theta["Ps"][idx] - c.base.Pr)
            if c.preset == "paper":
                g1, g2, h1, h2 = (np.full(idx.size, sb[k]) for k in ("g1", "g2", "h1", "h2"))
            else:
                lo_s, hi_s = c.model_obj.sector.lo, c.model_obj.sector.hi
                g1, g2 = r * hi_s[0], r * lo_s[0]
                h1, h2 = theta["beta"][idx] * hi_s[1], theta["beta"][idx] * lo_s[1]
            sect[idx] = np.column_stack([np.full(idx.size, reg["xp"][0]), np.full(idx.size, reg["xp"][1]),
                                         np.full(idx.size, reg["pl_frac"]), g1, g2, h1, h2,
                                         np.full(idx.size, float(getattr(box, "decay_rate", 0.0) or 0.0))])
            cid[idx] = ci
            free[idx] = False
            if first is None:
                first = int(idx[0])
        if first is not None:  # the vectorized path must reproduce the scalar API
            th = {k: float(theta[k][first]) for k in UNCERTAIN}
            sb = c.sector_bounds(th)
            if not (np.array_equal(Pm[first], c.P(th)) and
                    np.array_equal(sect[first, 3:7], [sb["g1"], sb["g2"], sb["h1"], sb["h2"]])):
                raise RuntimeError("vectorized coverage lookup disagrees with CoverCertificate.P / sector_bounds")


# ---- the kernel ------------------------------------------------------------------------

f8, i8 = types.float64, types.int64
_MC_SIG = types.void(
    RHS_T, JAC_T, GUARD_T, i8, f8[:, ::1], f8[:, ::1], f8[::1], f8, f8[::1], i8,
    f8[:, :, ::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], i8,
    i8[::1], i8[::1], f8[::1], i8[:, ::1], i8[:, ::1], f8[:, ::1], i8[::1], f8[::1], i8[::1], f8[:, :, ::1])


@njit(cache=True, error_model="numpy")
def _u_of(x, p, off):
    nc = int(p[_m.INC])
    c = _m.ICTRL + nc * nc + nc
    u = p[c + nc] * (p[_m.IXPD] - x[0])
    for i in range(nc):
        u += p[c + i] * x[off + i]
    return u


@njit(cache=True, error_model="numpy")
def _analyze(Y, n_out, status, t_last, x_last, t_eval, p, model, P, cid, sect, env_lo, env_hi, atol, rtol, dec,
             met, dec_out):
    """Metrics, region exits and the Lyapunov verdict of one trajectory; returns (verdict, exit code, exit time)."""
    n = Y.shape[1]
    ne = t_eval.size
    xpd = p[_m.IXPD]
    ps = p[_m.IPS] - p[_m.IPR]
    off = 6 if model == MODEL_FULL else 5
    y0 = np.empty(n_out)
    for i in range(n_out):
        y0[i] = Y[i, 0]
    tmp = np.empty(4)
    step_metrics(t_eval, y0, n_out, xpd, tmp)
    for j in range(4):
        met[j] = tmp[j]
    e = np.empty(8)
    xabs = np.empty(8)
    edot = np.empty(8)
    mag = np.empty(8)
    dx = np.empty(n)
    xlo, xhi, plf, g1, g2, h1, h2, rate = sect[0], sect[1], sect[2], sect[3], sect[4], sect[5], sect[6], sect[7]
    maxpl = 0.0
    maxxv = 0.0
    peaku = 0.0
    drift = 0.0 if model == MODEL_FULL else math.nan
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
    for i in range(n_out):
        x = Y[i]
        pl = x[2] - x[3] if model == MODEL_FULL else x[2]
        maxpl = max(maxpl, abs(pl) / ps)
        maxxv = max(maxxv, abs(x[off - 2]))
        u = _u_of(x, p, off)
        peaku = max(peaku, abs(u))
        if model == MODEL_FULL:
            drift = max(drift, abs(x[2] + x[3] - p[_m.IPS] - p[_m.IPR]) / ps)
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
                if Vd + 2.0 * rate * V > 0.0:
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
        if i % dec == 0 and i // dec < dec_out.shape[0]:
            j = i // dec
            dec_out[j, 0] = x[0]
            dec_out[j, 1] = u
            dec_out[j, 2] = V
    if status == GUARD_STOP and cid >= 0 and exit_code == 0:
        exit_code = 1 if x_last[0] < xlo else 2
        exit_time = t_last
    met[4] = maxpl
    met[5] = maxxv
    met[6] = peaku
    met[7] = drift
    met[8] = V0
    met[9] = Vend
    met[10] = min_decay if n_region > 0 and min_decay < math.inf else math.nan
    met[11] = n_region
    met[12] = n_viol
    met[13] = n_incr
    met[14] = 1.0 if in_env else 0.0
    if cid < 0:
        verdict = 2
    elif n_viol > 0 or n_incr > 0:
        verdict = 3
    elif exit_code != 0:
        verdict = 1
    elif status != SUCCESS:
        verdict = 4
    else:
        verdict = 0
    return verdict, exit_code, exit_time


@njit(_MC_SIG, parallel=True, cache=True, error_model="numpy")
def _mc_kernel(rhs, jac, guard, model, Y0, Pp, t_eval, rtol, atol, max_steps, Pm, cid, sect, env_lo, env_hi, dec,
               status, n_out, t_last, stats, counters, met, verdict, exit_time, exit_code, dec_out):
    N = Y0.shape[0]
    n = Y0.shape[1]
    ne = t_eval.size
    for k in prange(N):
        Y = np.full((ne, n), np.nan)
        ylast = np.empty(n)
        st, tl, no = integrate(rhs, jac, guard, Y0[k], t_eval[0], t_eval[ne - 1], t_eval, Pp[k], rtol, atol, 0.0,
                               np.inf, max_steps, True, Y, stats[k], counters[k], ylast)
        status[k] = st
        n_out[k] = no
        t_last[k] = tl
        v, ec, et = _analyze(Y, no, st, tl, ylast, t_eval, Pp[k], model, Pm[k], cid[k], sect[k], env_lo, env_hi,
                             atol, rtol, dec, met[k], dec_out[k])
        verdict[k] = v
        exit_code[k] = ec
        exit_time[k] = et


def simulate_checked(samples, x_pd, *, certificates: CertificateSet | None = None, t_end=1.0, n_eval=1001,
                     rtol=1e-6, model="full", base: Params | None = None, controller: Controller | None = None,
                     envelope: Envelope | None = None, decimate=5, max_steps=200_000) -> dict:
    """Simulate N trajectories and check them (one kernel call); returns a dict of per-trajectory arrays.

    ``controller`` (default Eq. 53) may be any proper controller, a static gain included,
    when no certificate is given. Certificates must describe the simulated loop
    (:meth:`CertificateSet.check_loop`: same controller, same fixed parameters, 3
    controller states), else ``ValueError``. ``rtol`` [-] follows the rules of
    :func:`hsim.simulate` (in [100 eps, 0.1)). A trajectory whose integration failed
    has the verdict ``failed`` unless a violation was found before the failure or it
    left the validity region first.
    """
    base = nominal() if base is None else base
    controller = qft() if controller is None else controller
    if not isinstance(controller, Controller):
        raise ValueError(f"`controller` must be a hsim.model.controller.Controller, got {type(controller).__name__}")
    certificates = CertificateSet() if certificates is None else certificates
    certificates.check_loop(base, controller)
    rtol = validate_rtol(rtol, upper=MAX_RTOL)
    samples, n = validate_samples(samples, base)
    x_pd = np.broadcast_to(np.asarray(x_pd, float), (n,)).copy()
    t_eval = np.linspace(0.0, float(t_end), int(n_eval))
    atol = default_atol(model, controller, rtol)
    P = pack_batch(samples, n, x_pd, base, controller)
    Y0 = np.tile(_m.initial_state(model, base, controller.order), (n, 1))
    if model == "full" and "Ps" in samples:
        Y0[:, 2] = Y0[:, 3] = 0.5 * (samples["Ps"] + base.Pr)
    Pm, sect, cid = certificates.arrays(samples, n, base)
    env_lo, env_hi = (envelope or Envelope()).bounds(t_eval)
    rhs, jac, guard = _m.MODELS[model]
    n_dec = (int(n_eval) - 1) // int(decimate) + 1
    out = {
        "status": np.full(n, NOT_RUN, dtype=np.int64), "n_out": np.zeros(n, dtype=np.int64), "t_last": np.zeros(n),
        "stats": np.zeros((n, len(STATS_FIELDS)), dtype=np.int64), "counters": np.zeros((n, 4), dtype=np.int64),
        "metrics": np.zeros((n, NM)), "verdict": np.zeros(n, dtype=np.int64), "exit_time": np.zeros(n),
        "exit_code": np.zeros(n, dtype=np.int64), "dec": np.full((n, n_dec, 3), np.nan),  # NaN after an early stop
    }
    _mc_kernel(rhs, jac, guard, MODEL_FULL if model == "full" else MODEL_REDUCED, Y0, P, t_eval, float(rtol), atol,
               int(max_steps), Pm, cid, sect, env_lo, env_hi, int(decimate), out["status"], out["n_out"],
               out["t_last"], out["stats"], out["counters"], out["metrics"], out["verdict"], out["exit_time"],
               out["exit_code"], out["dec"])
    # an integration failure is reported as such also where no certificate applies (not as 'uncertified')
    out["verdict"][(cid < 0) & _integration_failed(out["status"])] = V_FAILED
    out["cert_id"] = cid
    out["x_pd"] = x_pd
    out["t_dec"] = t_eval[::int(decimate)][:n_dec]
    return out


def _integration_failed(status) -> np.ndarray:
    """True where the integration did not reach t_end for a numerical reason (step-size underflow, max steps,
    non-finite start, not run); leaving the stroke (GUARD_STOP) is a physical outcome, not a failure."""
    status = np.asarray(status)
    return (status != SUCCESS) & (status != GUARD_STOP)


# ---- chunked, resumable runs -------------------------------------------------------------

_PER_TRAJ = ("status", "n_out", "t_last", "stats", "counters", "metrics", "verdict", "exit_time", "exit_code",
             "cert_id")


def _chunk_path(out_dir: Path, i: int) -> Path:
    return out_dir / "chunks" / f"chunk_{i:06d}.h5"


def _run_chunk(cfg: MCConfig, des: Design, a: int, b: int, certs: CertificateSet) -> dict:
    samples, x_pd = des.rows(a, b)
    res = simulate_checked(samples, x_pd, certificates=certs, t_end=cfg.t_end, n_eval=cfg.n_eval, rtol=cfg.rtol,
                           model=cfg.model, base=cfg.base, controller=cfg.controller, envelope=cfg.envelope,
                           decimate=cfg.decimate, max_steps=cfg.max_steps)
    keep = des.store[a:b]
    res["stored_index"] = np.flatnonzero(keep) + a
    res["dec"] = res["dec"][keep]
    return res


def _write_chunk(path: Path, i: int, a: int, b: int, res: dict, fp: str) -> None:
    """One chunk file (atomic), with its rows and the run's fingerprint ``fp``."""
    with atomic_h5(path) as fh:
        for k in _PER_TRAJ + ("stored_index", "dec"):
            fh.create_dataset(k, data=res[k])
        fh.attrs.update({"chunk": i, "start": a, "stop": b, "fingerprint": fp})


def _chunk_task(cfg_dict, rows, certs_arrays):
    """Dask task: simulate one chunk from explicit rows (no file access on the worker)."""
    # rebuilt on the worker from plain data
    cfg = _config_from_dict(cfg_dict)
    samples, x_pd, store, a = rows
    des = Design(samples, x_pd, np.zeros(x_pd.size, np.int8), np.zeros(x_pd.size, int), store)
    Pm, sect, cid = certs_arrays
    certs = _FixedCertificates(Pm, sect, cid)
    res = _run_chunk(cfg, des, 0, x_pd.size, certs)
    res["stored_index"] += a
    return res


class _FixedCertificates:
    """Per-trajectory certificate arrays already resolved (what a Dask worker receives)."""

    def __init__(self, Pm, sect, cid):
        self._arrays = (Pm, sect, cid)

    def check_loop(self, base, controller):
        """The certificates were checked against the loop before the arrays were resolved (in :func:`run`)."""
        if np.any(self._arrays[2] >= 0) and controller.order != 3:
            raise ValueError(f"the Lyapunov check is written for the 8-state T-S loop: with certificates the "
                             f"controller must have 3 states, got {controller.order}")

    def arrays(self, samples, n, base):
        return self._arrays


def _config_from_dict(d) -> MCConfig:
    d = dict(d)
    d["ranges"] = {k: tuple(v) for k, v in d["ranges"].items()}
    d["steps"] = tuple(d["steps"])
    d["envelope"] = Envelope(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["envelope"].items()})
    d["base"] = Params(**d["base"])
    c = d["controller"]
    d["controller"] = Controller.from_ss(c["A"], c["B"], c["C"], c["D"], name=c.get("name", "controller"))
    return MCConfig(**d)


def _summary(verdict, status, metrics, n_traj, seconds) -> dict:
    """Verdict and status counts; ``n_failed`` / ``failed`` count the integration failures by status."""
    from hsim.simulate import STATUS_NAMES
    counts = {name: int(np.sum(verdict == i)) for i, name in enumerate(VERDICTS)}
    st = {STATUS_NAMES[int(s)]: int(c) for s, c in zip(*np.unique(status, return_counts=True))}
    bad = _integration_failed(status)
    failed = {STATUS_NAMES[int(s)]: int(c) for s, c in zip(*np.unique(np.asarray(status)[bad], return_counts=True))}
    return {"verdicts": counts, "status": st, "n_failed": int(bad.sum()), "failed": failed,
            "envelope_fraction": float(np.mean(metrics[:, 14])) if n_traj else None,
            "trajectories_per_s": n_traj / seconds if seconds > 0 else None, "seconds": seconds}


def run(cfg: MCConfig, out_dir, *, certificates: CertificateSet | None = None, scheduler=None, workers=None,
        progress=True, on_chunk=None, force=False) -> dict:
    """Run (or resume) an ensemble under ``out_dir``; returns the summary written into ``mc.h5``.

    Parameters
    ----------
    cfg : MCConfig
    out_dir : path
        A file ``X.h5`` (work files in ``X.parts/``) or a directory ``D`` (``D/mc.h5``,
        work files in ``D``): ``run.json`` (configuration and fingerprint), ``lock``
        (while running) and ``chunks/``. An existing ``run.json`` of the same
        configuration is resumed (its finished chunks are reused); one of another
        configuration raises ``ValueError`` unless ``force``.
    certificates : CertificateSet, optional
        Must describe the simulated loop (:meth:`CertificateSet.check_loop`).
    scheduler : str, optional
        Address of a Dask scheduler; chunks then run on its workers.
    workers : int, optional
        Run the chunks on a local Dask cluster of this many worker processes
        (:func:`hsim.parallel.local_client`); default (None or 0): here, on numba threads.
    on_chunk : callable(i), optional
        Called after each finished chunk (tests use it to interrupt a run).
    force : bool
        Discard the work files and the result of another configuration (and chunk files
        of another run) instead of refusing them.

    Raises
    ------
    ValueError
        Before anything is written: certificates that do not describe the loop, an output
        that is one of the inputs (a certificate or the range file), an existing result of
        another configuration without ``force``, a work directory locked by a live process
        (the message names its PID). While resuming: a chunk file of another run (named).
    """
    out_dir, final = _paths(out_dir)
    certs = CertificateSet() if certificates is None else certificates
    certs.check_loop(cfg.base, cfg.controller)
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 0):
        raise ValueError(f"`workers` must be an integer >= 0 (0: no Dask), got {workers!r}")
    meta = {"config": cfg.to_dict(), "certificates": certs.describe(), "version": code_version()}
    meta = json.loads(json.dumps(meta))          # canonical JSON types (what run.json holds)
    fp = fingerprint(meta)
    meta["fingerprint"] = fp
    # -- everything is checked before the first side effect --
    inputs = [p for p in certs.paths if p is not None]
    if Path(str(cfg.range_spec)).is_file():
        inputs.append(str(cfg.range_spec))
    for src in inputs:
        for mine in (final, out_dir / "run.json"):
            if same_path(mine, src):
                raise ValueError(f"output {str(mine)!r} is the input file {str(src)!r}; an output must not overwrite "
                                 "an input: choose another --out")
        if Path(src).resolve().parent == (out_dir / "chunks").resolve():
            raise ValueError(f"input file {str(src)!r} lies in the chunk directory of --out {str(out_dir)!r}; "
                             "choose another --out")
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"work directory {str(out_dir)!r} of --out exists and is not a directory; choose another "
                         "--out or remove it")
    if final.is_dir():
        raise ValueError(f"result file {str(final)!r} of --out is a directory; choose another --out")
    why = _work_mismatch(out_dir, meta)
    if why and not force:
        raise ValueError(f"{out_dir} holds a run with a different configuration or certificates ({why}); use "
                         f"--force to discard it, another --out, or delete {out_dir}")
    replace_final = False
    if final.exists():
        why = _result_mismatch(final, fp)
        if why and not force:
            raise ValueError(f"{final} already exists and {why}; use --force to overwrite it, or choose another --out")
        replace_final = bool(why)
    out_dir.mkdir(parents=True, exist_ok=True)
    with work_lock(out_dir):
        if replace_final and final.exists():
            final.unlink()
        _prepare_work_dir(out_dir, meta, force)
        return _run_locked(cfg, certs, out_dir, final, meta, scheduler, workers, progress, on_chunk, force)


def fingerprint(meta: dict) -> str:
    """SHA-256 (hex) of the canonical JSON of a run's configuration, certificates and code version."""
    core = {k: meta[k] for k in ("config", "certificates", "version")}
    return hashlib.sha256(json.dumps(core, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _result_mismatch(final: Path, fp: str) -> str:
    """Why an existing file is not the consolidated result of the run with fingerprint ``fp`` ('' if it is)."""
    try:
        with h5py.File(final, "r") as fh:
            got = fh.attrs.get("fingerprint")
    except OSError:
        return "is not an hsim mc result (not a readable HDF5 file)"
    if got is None:
        return "is not the result of an hsim mc run of this configuration (no run fingerprint)"
    got = got.decode() if isinstance(got, bytes) else str(got)
    if got != fp:
        return f"holds the result of another configuration (fingerprint {got[:12]}..., this run {fp[:12]}...)"
    return ""


def _work_mismatch(out_dir: Path, meta: dict) -> str:
    """Why ``<out_dir>/run.json`` is not this run's ('' if it is or if there is none)."""
    run_json = out_dir / "run.json"
    if not run_json.is_file():
        return ""
    try:
        old = json.loads(run_json.read_text())
    except (ValueError, UnicodeDecodeError):
        return f"{run_json} is not readable JSON"
    if not isinstance(old, dict):
        return f"{run_json} is not a run description"
    if old.get("fingerprint") == meta["fingerprint"]:
        return ""
    what = [k for k in ("config", "certificates", "version")      # compared as JSON text: NaN == NaN
            if json.dumps(old.get(k), sort_keys=True) != json.dumps(meta[k], sort_keys=True)]
    return f"{', '.join(what)} differ" if what else "no run fingerprint recorded"


def _prepare_work_dir(out_dir: Path, meta: dict, force: bool) -> None:
    """Check (or write) ``run.json``; with ``force`` discard the work files of another configuration."""
    run_json = out_dir / "run.json"
    why = _work_mismatch(out_dir, meta)
    if why:
        if not force:
            raise ValueError(f"{out_dir} holds a run with a different configuration or certificates ({why}); use "
                             f"--force to discard it, another --out, or delete {out_dir}")
        _discard_work(out_dir)
    if not run_json.exists():
        write_text_atomic(run_json, json.dumps(meta, indent=1))


def _chunk_files(out_dir: Path) -> dict:
    """index -> path of the chunk files present."""
    out = {}
    d = out_dir / "chunks"
    if d.is_dir():
        for f in d.glob("chunk_*.h5"):
            try:
                out[int(f.stem.split("_", 1)[1])] = f
            except ValueError:
                continue
    return out


def _discard_work(out_dir: Path) -> None:
    """Remove this module's work files (run.json, chunk files); nothing else in the directory."""
    for f in _chunk_files(out_dir).values():
        f.unlink(missing_ok=True)
    (out_dir / "run.json").unlink(missing_ok=True)


def _chunk_problem(path: Path, fp: str, a: int, b: int) -> str:
    """Why a chunk file cannot be reused by the run with fingerprint ``fp`` for rows [a, b) ('' if it can)."""
    try:
        with h5py.File(path, "r") as ch:
            got, start, stop = ch.attrs.get("fingerprint"), ch.attrs.get("start"), ch.attrs.get("stop")
    except OSError as exc:
        return f"cannot be read ({exc})"
    got = got.decode() if isinstance(got, bytes) else (None if got is None else str(got))
    if got != fp:
        return (f"belongs to another run (fingerprint {str(got)[:12]}..., this run {fp[:12]}...)" if got else
                "records no run fingerprint")
    if start is None or (int(start), int(stop)) != (a, b):
        return f"holds rows [{start}, {stop}), expected [{a}, {b})"
    return ""


def _run_locked(cfg, certs, out_dir, final, meta, scheduler, workers, progress, on_chunk, force) -> dict:
    fp = meta["fingerprint"]
    des = design(cfg)
    M = len(des)
    nchunks = (M + cfg.chunk - 1) // cfg.chunk
    done = set()
    for i, path in sorted(_chunk_files(out_dir).items()):
        a, b = i * cfg.chunk, min(M, (i + 1) * cfg.chunk)
        why = f"is not one of the {nchunks} chunks of this run" if i >= nchunks else _chunk_problem(path, fp, a, b)
        if not why:
            done.add(i)
        elif force:
            path.unlink()
        else:
            raise ValueError(f"chunk file {path} {why}; it is never mixed into this run: delete it or use --force "
                             "to recompute it")
    todo = [i for i in range(nchunks) if i not in done]
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=M, initial=M - sum(min(cfg.chunk, M - i * cfg.chunk) for i in todo), unit="traj",
                   desc="mc", dynamic_ncols=True)
    n_done_now = 0

    def finished(i, a, b, res):
        nonlocal n_done_now
        _write_chunk(_chunk_path(out_dir, i), i, a, b, res, fp)
        n_done_now += b - a
        if bar is not None:
            bar.update(b - a)
        if on_chunk is not None:
            on_chunk(i)

    try:
        if scheduler is None and not workers:
            for i in todo:
                a, b = i * cfg.chunk, min(M, (i + 1) * cfg.chunk)
                finished(i, a, b, _run_chunk(cfg, des, a, b, certs))
        elif todo:
            from dask.distributed import as_completed

            from hsim.parallel import local_client
            with local_client(workers, scheduler=scheduler) as client:
                futs = {}
                for i in todo:
                    a, b = i * cfg.chunk, min(M, (i + 1) * cfg.chunk)
                    samples, x_pd = des.rows(a, b)
                    arrays = certs.arrays(samples, b - a, cfg.base)
                    fut = client.submit(_chunk_task, cfg.to_dict(), (samples, x_pd, des.store[a:b], a), arrays,
                                        pure=False)
                    futs[fut] = (i, a, b)
                for fut in as_completed(futs):
                    finished(*futs[fut], fut.result())
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    return _consolidate(cfg, des, out_dir, final, nchunks, meta, n_done_now, seconds)


def _paths(out):
    """``X.h5`` -> (X.parts/, X.h5); a directory D -> (D/, D/mc.h5)."""
    out = Path(out)
    if out.suffix == ".h5":
        return out.parent / (out.stem + ".parts"), out
    return out, out / "mc.h5"


def _consolidate(cfg, des, out_dir, final, nchunks, meta, n_done_now, seconds) -> dict:
    M = len(des)
    verdict = np.empty(M, dtype=np.int64)
    status = np.empty(M, dtype=np.int64)
    env = np.empty(M)
    with atomic_h5(final) as fh:
        g = fh.create_group("samples")
        for k, v in des.samples.items():
            g.create_dataset(k, data=v)
        fh.create_dataset("x_pd", data=des.x_pd)
        fh.create_dataset("kind", data=des.kind)
        fh.create_dataset("sample_id", data=des.sample_id)
        dsets = {}
        stored_idx, n_dec = [], None
        fp = meta["fingerprint"]
        for i in range(nchunks):
            path = _chunk_path(out_dir, i)
            a, b = i * cfg.chunk, min(M, (i + 1) * cfg.chunk)
            why = _chunk_problem(path, fp, a, b) if path.exists() else "is missing"
            if why:
                raise ValueError(f"chunk file {path} {why}; it is never mixed into this run: delete it or use --force "
                                 "to recompute it")
            with h5py.File(path, "r") as ch:
                for k in _PER_TRAJ:
                    data = ch[k][()]
                    if k not in dsets:
                        dsets[k] = fh.create_dataset(k, shape=(M,) + data.shape[1:], dtype=data.dtype)
                    dsets[k][a:b] = data
                verdict[a:b] = ch["verdict"][()]
                status[a:b] = ch["status"][()]
                env[a:b] = ch["metrics"][:, 14]
                dec = ch["dec"][()]
                n_dec = dec.shape[1]
                if "dec" not in dsets:
                    dsets["dec"] = fh.create_dataset("traj", shape=(0, n_dec, 3), maxshape=(None, n_dec, 3),
                                                     dtype=float, chunks=True)
                if dec.shape[0]:
                    k0 = dsets["dec"].shape[0]
                    dsets["dec"].resize(k0 + dec.shape[0], axis=0)
                    dsets["dec"][k0:] = dec
                stored_idx.append(ch["stored_index"][()])
        fh.create_dataset("traj_index", data=np.concatenate(stored_idx) if stored_idx else np.zeros(0, int))
        fh.create_dataset("traj_t", data=np.linspace(0, cfg.t_end, cfg.n_eval)[::cfg.decimate])
        fh["metrics"].attrs["names"] = json.dumps(METRICS)
        fh["metrics"].attrs["units"] = json.dumps(METRIC_UNITS)
        fh["traj"].attrs["columns"] = json.dumps(["x_p [m]", "u_v [V]", "V"])
        summary = _summary(verdict, status, np.column_stack([np.zeros((M, 14)), env]), M, 0.0)
        summary.update({"n": cfg.n, "n_trajectories": M, "seed": cfg.seed, "method": cfg.method,
                        "ranges": cfg.range_spec, "seconds_this_run": seconds,
                        "trajectories_per_s": n_done_now / seconds if seconds > 0 and n_done_now else None,
                        "exit_names": list(EXIT_NAMES)})
        summary.pop("seconds")
        fh.attrs["summary"] = json.dumps(summary)
        fh.attrs["run"] = json.dumps(meta)
        fh.attrs["fingerprint"] = fp
        fh.attrs["seed"] = cfg.seed
        fh.attrs["version"] = code_version()
    summary["out"] = str(final)
    return summary


def load_results(path) -> dict:
    """Read ``mc.h5`` into a dict of arrays (and the decoded summary / run metadata)."""
    with h5py.File(path, "r") as fh:
        out = {k: fh[k][()] for k in fh if isinstance(fh[k], h5py.Dataset)}
        out["samples"] = {k: fh["samples"][k][()] for k in fh["samples"]}
        out["summary"] = json.loads(fh.attrs["summary"])
        out["run"] = json.loads(fh.attrs["run"])
        out["metric_names"] = json.loads(fh["metrics"].attrs["names"])
    return out


# ---- falsification independent of the integrator ----------------------------------------

def falsify(cert, n: int, *, seed: int, model: str = "reduced", base: Params | None = None,
            controller: Controller | None = None, x_pd=0.02) -> dict:
    """Sample states inside the validity region and parameters inside the certificate's box; check Vdot < 0.

    Uses the nonlinear vector field directly (no integration) of the loop the
    certificate records: its fixed parameters ``cert.base`` and controller
    ``cert.controller`` (``base`` / ``controller``, if given, must be that loop:
    :func:`certify.certificate.loop_mismatch`, else ``ValueError``). Returns counts
    and the worst point. A point with Vdot above its rounding bound is a violation.

    States: x_p uniform in the region's x_p interval [m], v_p in +-0.5 m/s, P_L in
    +-f (P_s - P_r) [Pa], x_v in +-0.3 mm, v_v in +-0.05 m/s, each controller state
    uniform in +-50 times its peak response to a 1 mm error step (the response to a
    50 mm error, the region's half width).
    """
    from certify.certificate import loop_mismatch

    from hsim.lyapunov import lyapunov_point as _lp, region_exit as _re
    from hsim.simulate import _controller_scales
    if model not in ("full", "reduced"):
        raise ValueError(f"`model` must be 'full' or 'reduced', got {model!r}")
    cb, cc = getattr(cert, "base", None), getattr(cert, "controller", None)
    base = cb if base is None else base
    controller = cc if controller is None else controller
    if base is None or controller is None:
        raise ValueError("the certificate does not record its fixed parameters (`base`) or its controller: "
                         "the loop to falsify is unknown")
    diffs = loop_mismatch(cert, base, controller)
    if diffs:
        raise ValueError("the certificate does not describe this loop: " + "; ".join(diffs))
    rng = np.random.default_rng(int(seed))
    box = {k: tuple(v) for k, v in cert.ranges.items()}
    th = sample(box, n, method="uniform", seed=int(seed))
    reg = cert.sector["region"]
    xlo, xhi, f = reg["xp"][0], reg["xp"][1], reg["pl_frac"]
    n_viol, worst, n_checked = 0, -np.inf, 0
    mid = MODEL_REDUCED if model == "reduced" else MODEL_FULL
    nc = controller.order
    cscale = 50.0 * _controller_scales(controller.A.tobytes(), controller.B.tobytes(), nc)
    e, xa, ed, mg = (np.empty(5 + nc) for _ in range(4))
    for i in range(n):
        theta = {k: float(th[k][i]) for k in UNCERTAIN}
        params = dataclasses.replace(base, **theta)
        p = _m.pack(params, controller, x_pd)
        ps = params.Ps - params.Pr
        x = np.empty(5 + nc if mid == MODEL_REDUCED else 6 + nc)
        x[0] = rng.uniform(xlo, xhi)
        x[1] = rng.uniform(-0.5, 0.5)
        if mid == MODEL_REDUCED:
            x[2] = rng.uniform(-f, f) * ps
            off = 3
        else:
            pl = rng.uniform(-f, f) * ps
            x[2], x[3] = 0.5 * (params.Ps + params.Pr + pl), 0.5 * (params.Ps + params.Pr - pl)
            off = 4
        x[off] = rng.uniform(-3e-4, 3e-4)
        x[off + 1] = rng.uniform(-0.05, 0.05)
        x[off + 2:] = rng.uniform(-1, 1, nc) * cscale
        P = cert.P(theta) if cert.kind == "pdlf-cover" else cert.P
        sb = cert.sector_bounds(theta) if cert.kind == "pdlf-cover" else cert.sector
        if _re(x, p, mid, xlo, xhi, f, sb["g1"], sb["g2"], sb["h1"], sb["h2"]) != 0:
            continue
        V, Vd = _lp(x, p, mid, np.ascontiguousarray(P), e, xa, ed, mg, np.empty(x.size))
        row_magnitudes(x, p, mid, mg)
        n_checked += 1
        if Vd > vdot_tolerance(np.ascontiguousarray(P), e, ed, mg, xa):
            n_viol += 1
        worst = max(worst, Vd / V if V > 0 else -np.inf)
    return {"n_checked": n_checked, "n_violations": n_viol, "max_vdot_over_v": float(worst)}
