"""The coverage certificate object (kind ``"pdlf-cover"``): :class:`CoverCertificate` and its boxes.

:func:`certify.load` builds a :class:`CoverCertificate` from the stored datasets (``box_*``,
``model_terms``) and the common attributes, then re-verifies it
(:func:`certify.cover.verify._verify_cover`); the layout constants of the datasets
(:data:`STATUS_CODES`, the witness and info columns) live here, next to the decoder.

Queries: the interface of every kind (:class:`certify.claims.ClaimInterface`: ``P(theta)``,
``point``, ``contains``, ``box``, ``status``, ``coverage``, ``state_units``, ``P_units``),
:meth:`CoverCertificate.box_of` and :meth:`~CoverCertificate.sector_bounds` at one point,
:meth:`~CoverCertificate.P_batch` and :meth:`~CoverCertificate.sector_batch` for arrays of points
(the same operations, bit for bit), :meth:`~CoverCertificate.vertices`, :meth:`~CoverCertificate.scope`.
The file describes itself (:func:`describe_cover`, docs/file-format.md).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from hsim.model import params as _hp
from hsim.model.params import UNCERTAIN as _NAMES

from certify import pdlf as _pdlf
from certify.claims import ClaimInterface
from certify.describe import describe_loop
from certify.cover.config import CoverConfig
from certify.model import coords as _coords
from certify.model.sector import Region

__all__ = ["CoverCertificate", "CoverBox", "KIND", "STATUS_CODES"]

KIND = "pdlf-cover"
#: Box status codes stored in ``box_status``.
STATUS_CODES = {"pending": 0, "certified": 1, "refuted": 2, "split": 3, "undecided": 4, "unverified": 5}
_CODE_STATUS = {v: k for k, v in STATUS_CODES.items()}
_WITNESS_LEN = 13   # theta (6), sector vertex index, s (2), eig re, eig im, exact flag, spectral abscissa
_INFO_FIELDS = ("n_solves", "solve_seconds", "verify_seconds", "split_dim", "tau", "iterations",
                "decay_bound", "wall_seconds", "min_eig_P", "max_lyapunov_eig", "eps", "roa_gamma",
                "roa_max_step")
#: Number of ``box_info`` columns of files written before the ROA fields existed (still readable).
_INFO_FIELDS_V1 = 11


#: Unit of each column of ``box_info``.
_INFO_UNITS = {"n_solves": "-", "solve_seconds": "s", "verify_seconds": "s", "split_dim": "-", "tau": "-",
               "iterations": "-", "decay_bound": "1/s", "wall_seconds": "s", "min_eig_P": "mixed",
               "max_lyapunov_eig": "mixed", "eps": "-", "roa_gamma": "-", "roa_max_step": "m"}
#: Units of the sector variables (witness columns): z1 = sqrt(Ps - Pr) s1 [m^2/s], z2 = beta s2 [Pa/m^3];
#: the paper preset's g = z1, h = z2.
_SVAR_UNITS = {"s1": "m^2/(s*Pa^(1/2))", "s2": "1/m^3", "g": "m^2/s", "h": "Pa/m^3"}


def describe_cover(cert) -> dict:
    """Self-description of a coverage file (:attr:`certify.certificate.Kind.describe`): the root
    attributes of :func:`certify.describe.describe_loop`, the phi coordinates of ``P(theta)``
    (``phi_coordinates``, ``Pr``), and the axes, columns, units and code names of every dataset."""
    coords = list(cert.coords)
    phi_units = [_coords.COORDS[c][1] for c in coords]
    svars = list(cert.extra["svars"])
    names, units = list(_NAMES), [_hp.UNITS[n] for n in _NAMES]
    state = "error state (state_names)"
    mat = [f"row i: {state}", f"column j: {state}"]
    root = dict(describe_loop(cert), coverage_unit="-", Pr=float(cert.base.Pr), Pr_unit="Pa",
                phi_coordinates=[{"name": c, "theta": _coords.COORDS[c][0], "formula": _coords.COORDS[c][2],
                                  "unit": _coords.COORDS[c][1]} for c in coords],
                P_formula="P(theta) = P0 + sum_c phi_c(theta) Pk[c] of the first certified box (box order) with "
                          "lo <= theta <= hi; the terms added one by one in phi_coordinates order, then "
                          "P = (P + P^T) / 2; phi_c from the formula of phi_coordinates with Pr")
    witness = names + ["vertex", *svars, "eig_re", "eig_im", "exact", "spectral_abscissa"]
    witness_units = units + ["-", *(_SVAR_UNITS.get(v, "-") for v in svars), "1/s", "1/s", "-", "1/s"]
    return {
        "": root,
        "box_id": {"axes": ["box", "field"], "columns": ["level", "index"], "units": ["-", "-"]},
        "box_status": {"axes": ["box"], "names": {str(v): k for k, v in STATUS_CODES.items()}},
        "box_theta": {"axes": ["box", "parameter (columns)", "bound: 0 lo, 1 hi"], "columns": names,
                      "units": units, "columns_axis": 1},
        "box_phi": {"axes": ["box", "phi coordinate (columns)", "bound: 0 lo, 1 hi"], "columns": coords,
                    "units": phi_units, "columns_axis": 1},
        "box_P0": {"axes": ["box"] + mat[:1] + [mat[1] + "; unit of [i, j]: P_units[i][j]"]},
        "box_Pk": {"axes": ["box", "phi coordinate (columns)"] + mat, "columns": coords,
                   "units": [f"P_units/({u})" for u in phi_units], "columns_axis": 1},
        "box_Mk": {"axes": ["box", "phi coordinate (columns)"] + mat, "columns": coords,
                   "units": [f"P_units/(s*({u})^2)" for u in phi_units], "columns_axis": 1},
        "box_decay": {"axes": ["box"], "unit": "1/s"},
        "box_merged": {"axes": ["box", "phi coordinate (columns)"], "columns": coords, "units": ["-"] * len(coords),
                       "names": {"-1": "none", **{str(k): v for k, v in enumerate(svars)}}},
        "box_witness": {"axes": ["box", "field (columns)"], "columns": witness, "units": witness_units},
        "box_info": {"axes": ["box", "field (columns)"], "columns": list(_INFO_FIELDS),
                     "units": [_INFO_UNITS[f] for f in _INFO_FIELDS]},
        "model_terms": {"axes": ["monomial (extra.monomials)", "row", "column"]},
    }


class CoverBox:
    """One leaf (or internal node) of the box tree.

    Attributes
    ----------
    id : (int, int)
        ``(level, index)``.
    bounds : dict
        ``name -> (lo, hi)`` in the six names of :data:`hsim.model.params.UNCERTAIN` (SI).
    status : str
        ``certified``, ``refuted``, ``undecided``, ``pending``, ``split`` or
        ``unverified`` (claimed certified/refuted but failed exact re-verification).
    phi_bounds : dict
        ``coord -> (lo, hi)`` (phi units).
    P0 : (n, n) ndarray or None
    Pk : dict coord -> (n, n) ndarray
        ``P(theta) = P0 + sum_k phi_k(theta) Pk[k]`` (:data:`certify.model.coords.COORDS`).
    Mk : dict coord -> (n, n) ndarray
        Convexity slack matrices.
    decay_rate : float
        Certified decay rate [1/s] (NaN unless certified).
    witness : dict or None
        Refutation witness (theta, sector vertex, eigenvalue).
    merged : list
        Product pairs used by the verification.
    info : dict
        Solver statistics and margins: ``n_solves``, ``solve_seconds``, ``verify_seconds``,
        ``split_dim``, ``tau`` (condition bound of the scaled P), ``iterations``,
        ``decay_bound`` (spectral-abscissa bound used by the bisection), ``wall_seconds``,
        ``min_eig_P`` (smallest eigenvalue of P over the corners) and ``max_lyapunov_eig``
        (largest eigenvalue of the corner conditions; float estimates of exactly verified
        matrices), ``eps`` (LMI margin, scaled coordinates).
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @property
    def volume_fraction(self) -> float:
        return self._vol

    def contains(self, theta: Mapping) -> bool:
        return all(self.bounds[n][0] <= theta[n] <= self.bounds[n][1] for n in _NAMES)

    def __repr__(self):
        return f"CoverBox(id={self.id}, status={self.status!r}, decay_rate={self.decay_rate:.4g})"


def first_overlap(boxes, root):
    """The first pair (i, j), i < j, of boxes (name -> (lo, hi)) sharing interior over the root's non-degenerate
    sides, or None."""
    if len(boxes) < 2:
        return None
    lo = np.array([[b[n][0] for n in _NAMES] for b in boxes])
    hi = np.array([[b[n][1] for n in _NAMES] for b in boxes])
    wide = np.array([root[n][1] > root[n][0] for n in _NAMES])
    for i in range(len(boxes)):
        ov = np.minimum(hi[i], hi[i + 1:]) - np.maximum(lo[i], lo[i + 1:])
        inter = np.all(ov[:, wide] > 0.0, axis=1)
        if np.any(inter):
            return i, i + 1 + int(np.argmax(inter))
    return None


def _box_volume_exact(theta, root) -> Fraction:
    """Volume of a box as an exact fraction of the root volume (non-degenerate sides of the root).

    Exact, so that boxes tiling the root (midpoint splits, whatever the rounding of the
    midpoints) sum to exactly 1.
    """
    v = Fraction(1)
    for n in _NAMES:
        lo, hi = Fraction(root[n][0]), Fraction(root[n][1])
        if hi > lo:
            v *= (Fraction(theta[n][1]) - Fraction(theta[n][0])) / (hi - lo)
    return v


def _box_volume(theta, root) -> float:
    return float(_box_volume_exact(theta, root))


@dataclass(eq=False)
class CoverCertificate(ClaimInterface):
    """A ``pdlf-cover`` certificate (what :func:`certify.load` returns for this kind).

    The dataclass fields are the stored datasets (``box_*``, ``model_terms``) and the
    common certificate attributes (``kind``, ``status``, ``ranges``, ``sector``,
    ``preset``, ``reason``, ``extra``, ``decay_rate`` = the smallest certified decay rate,
    ...). The interface every kind shares (:class:`certify.claims.ClaimInterface`):
    ``P(theta)``, ``point``, ``contains``, ``box``, ``status``, ``coverage``, ``state_units``,
    ``P_units``. Derived attributes:

    coverage : float
        Fraction of the volume of ``ranges`` (over its non-degenerate sides) covered by
        boxes that passed exact re-verification; 0.0 until verified and whenever the file proves
        nothing (status other than ``certified`` / ``partial``).
    boxes : list of CoverBox
        The leaves of the tree (certified, refuted, undecided, pending, unverified).
    nodes : list of CoverBox
        Every node including the internal (split) ones.
    config : CoverConfig
    coords : tuple of str
        phi coordinates of ``Pk``.
    counts : dict
        Number of leaves per status, nodes, LMI solves.
    """

    box_id: np.ndarray
    box_status: np.ndarray
    box_theta: np.ndarray
    box_phi: np.ndarray
    box_P0: np.ndarray
    box_Pk: np.ndarray
    box_Mk: np.ndarray
    box_decay: np.ndarray
    box_merged: np.ndarray
    box_witness: np.ndarray
    box_info: np.ndarray
    model_terms: np.ndarray
    kind: str
    status: str
    state_names: list
    model: str
    ranges: dict
    sector: dict
    preset: str
    decay_rate: float
    eps: float
    min_eig_P: float
    max_vertex_eig: float
    version: str
    reason: str
    extra: dict
    recipe: dict = field(default_factory=dict)

    _DATASETS = ("box_id", "box_status", "box_theta", "box_phi", "box_P0", "box_Pk", "box_Mk", "box_decay",
                 "box_merged", "box_witness", "box_info", "model_terms")

    def __post_init__(self):
        self.verification = None
        self.verified = False
        ex = self.extra
        for key in ("coords", "svars", "monomials"):
            if key not in ex:
                raise ValueError(f"pdlf-cover certificate: `extra` lacks `{key}`")
        if not isinstance(self.recipe, dict) or self.recipe.get("builder") != "qft-pdlf" or \
                not isinstance(self.recipe.get("config"), dict):
            raise ValueError("pdlf-cover certificate: `recipe` must be {'builder': 'qft-pdlf', 'config': {...}}, "
                             f"got {self.recipe!r:.200}")
        try:
            self.config = CoverConfig.from_dict(self.recipe["config"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"pdlf-cover certificate: malformed `recipe.config` ({exc})") from None
        self.coords = tuple(ex["coords"])
        self.ranges = {k: (float(v[0]), float(v[1])) for k, v in self.ranges.items()}
        self.coverage_claimed = float(ex.get("coverage", float("nan")) or 0.0)
        self._volume = 0.0          # exact volume fraction of the re-verified boxes (set by the verifier)
        self._base = None
        self._build_nodes()

    # -- construction from datasets ---------------------------------------
    def _build_nodes(self):
        nb = int(np.asarray(self.box_status).shape[0])
        nc = len(self.coords)
        shapes = {"box_id": (nb, 2), "box_status": (nb,), "box_theta": (nb, 6, 2), "box_phi": (nb, nc, 2),
                  "box_decay": (nb,), "box_merged": (nb, nc), "box_witness": (nb, _WITNESS_LEN),
                  "box_info": (nb, len(_INFO_FIELDS))}
        info_arr = np.asarray(self.box_info)
        if info_arr.ndim == 2 and info_arr.shape[0] == nb and _INFO_FIELDS_V1 <= info_arr.shape[1] < len(_INFO_FIELDS):
            # a file written before the ROA fields existed: the missing columns are NaN
            pad = np.full((nb, len(_INFO_FIELDS) - info_arr.shape[1]), np.nan)
            self.box_info = np.concatenate([info_arr, pad], axis=1)
        for name, shp in shapes.items():
            a = np.asarray(getattr(self, name))
            if a.shape != shp:
                raise ValueError(f"pdlf-cover certificate: `{name}` has shape {a.shape}, expected {shp}")
        n = len(self.state_names)
        for name, shp in (("box_P0", (nb, n, n)), ("box_Pk", (nb, nc, n, n)), ("box_Mk", (nb, nc, n, n))):
            a = np.asarray(getattr(self, name))
            if a.shape != shp:
                raise ValueError(f"pdlf-cover certificate: `{name}` has shape {a.shape}, expected {shp}")
        for name in ("box_id", "box_status", "box_merged"):     # integer codes stored as floats
            a = np.asarray(getattr(self, name), dtype=np.float64)
            bad = ~(np.isfinite(a) & (a == np.round(a)))
            if bad.any():
                raise ValueError(f"pdlf-cover certificate: `{name}` must hold integers, got {float(a[bad][0])!r} at "
                                 f"{tuple(int(i) for i in np.argwhere(bad)[0])}")
        a = np.asarray(self.box_theta, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"pdlf-cover certificate: `box_theta` must be finite, got NaN or inf at "
                             f"{tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])}")
        svars = list(self.extra["svars"])
        nodes = []
        for b in range(nb):
            code = int(self.box_status[b])
            if code not in _CODE_STATUS:
                raise ValueError(f"pdlf-cover certificate: box {b} has unknown status code {code}")
            theta = {nm: (float(self.box_theta[b, k, 0]), float(self.box_theta[b, k, 1]))
                     for k, nm in enumerate(_NAMES)}
            st = _CODE_STATUS[code]
            has_p = st in ("certified", "unverified")
            if has_p and not np.all(np.isfinite(self.box_phi[b])):
                # (a pending or split box has no phi yet; a claim's phi is finite, also where the model does
                # not read it)
                raise ValueError(f"pdlf-cover certificate: `box_phi` of box {b} (status {st}) must be finite")
            phi = {c: (float(self.box_phi[b, k, 0]), float(self.box_phi[b, k, 1])) for k, c in enumerate(self.coords)}
            merged = [(c, svars[int(self.box_merged[b, k])]) for k, c in enumerate(self.coords)
                      if self.box_merged[b, k] >= 0]
            w = self.box_witness[b]
            witness = None
            if np.isfinite(w[0]):
                witness = {"theta": {nm: float(w[k]) for k, nm in enumerate(_NAMES)}, "vertex": int(w[6]),
                           "s": [float(w[7]), float(w[8])], "eig": [float(w[9]), float(w[10])],
                           "exact": bool(w[11] == 1.0)}
            info = {f: float(self.box_info[b, k]) for k, f in enumerate(_INFO_FIELDS)}
            node = CoverBox(id=(int(self.box_id[b, 0]), int(self.box_id[b, 1])), bounds=theta, status=st,
                            claimed_status=st, phi_bounds=phi,
                            P0=np.array(self.box_P0[b]) if has_p else None,
                            Pk={c: np.array(self.box_Pk[b, k]) for k, c in enumerate(self.coords)} if has_p else {},
                            Mk={c: np.array(self.box_Mk[b, k]) for k, c in enumerate(self.coords)} if has_p else {},
                            decay_rate=float(self.box_decay[b]), witness=witness, merged=merged, info=info,
                            reason="")
            node._vol = _box_volume(theta, self.ranges)
            nodes.append(node)
        self.nodes = nodes
        self.boxes = [nd for nd in nodes if nd.status != "split"]
        self._model = None

    @property
    def base(self):
        """The fixed parameters (:class:`hsim.model.params.Params`) the certificate was computed for."""
        if getattr(self, "_base", None) is None:
            self._base = self.config.params()
        return self._base

    @property
    def controller(self):
        """The controller (:class:`hsim.model.controller.Controller`)."""
        return self.config.ctrl()

    @property
    def region(self) -> Region:
        """The validity region."""
        return self.config.region()

    @property
    def model_obj(self):
        if self._model is None:
            self._model = self.config.model()
        return self._model

    @property
    def certified(self) -> bool:
        return self.status == "certified"

    @property
    def counts(self) -> dict:
        c = {s: 0 for s in ("certified", "refuted", "undecided", "pending", "unverified")}
        for b in self.boxes:
            c[b.status] = c.get(b.status, 0) + 1
        c["nodes"] = len(self.nodes)
        c["lmi_solves"] = int(sum(v for nd in self.nodes for v in [nd.info.get("n_solves", 0.0)]
                                  if math.isfinite(v)))
        return c

    # -- the common interface (ClaimInterface) ------------------------------
    @property
    def box(self) -> dict:
        """``name -> (lo, hi)`` [SI] in :data:`hsim.model.params.UNCERTAIN` order: the box the file covers."""
        return {n: self.ranges[n] for n in _NAMES}

    @property
    def coverage(self) -> float:
        """Exactly verified volume fraction of :attr:`box`; 0.0 when nothing is proven."""
        return self._volume if self.verified and self.status in ("certified", "partial") else 0.0

    def _proven_at(self, th) -> bool:
        b = self.box_of(th)
        return self.coverage > 0.0 and b is not None and b.status == "certified"

    # -- queries ------------------------------------------------------------
    def _theta(self, theta: Mapping) -> dict:
        return self._theta_of(theta, {})

    def _theta_arrays(self, theta: Mapping) -> dict:
        """theta as float64 arrays of one 1-D shape; missing names at their base value (ValueError naming
        unknown names or mismatched shapes)."""
        extra = set(theta) - set(_NAMES)
        if extra:
            raise ValueError(f"unknown parameter(s) {sorted(extra)}; expected names of {_NAMES}")
        arrs = {n: np.asarray(theta[n], dtype=np.float64) for n in _NAMES if n in theta}
        shapes = {n: a.shape for n, a in arrs.items()}
        if not arrs or len(set(shapes.values())) != 1 or len(next(iter(shapes.values()))) != 1:
            raise ValueError(f"theta must map parameter names to 1-D arrays of one length, got shapes {shapes}")
        shape = next(iter(shapes.values()))
        base = self.base
        return {n: arrs[n] if n in arrs else np.full(shape, float(getattr(base, n))) for n in _NAMES}

    def box_of(self, theta: Mapping):
        """The leaf box containing theta (first in box-id order on shared faces), or None.

        Names missing from theta take their base (nominal) value.
        """
        th = self._theta(theta)
        if not all(self.ranges[n][0] <= th[n] <= self.ranges[n][1] for n in _NAMES):
            return None
        hits = [b for b in self.boxes if b.contains(th)]
        if not hits:
            return None
        cert = [b for b in hits if b.status == "certified"]
        return cert[0] if cert else hits[0]

    def P(self, theta: Mapping | None = None, /, **kw) -> np.ndarray:
        """Lyapunov matrix ``P(theta)`` (8 x 8, SI error coordinates, ``P_units``) of the certified box
        containing theta; ``theta`` a mapping or keywords (``cert.P(beta=700e6, m=12.0)``).

        ``P = P0 + sum_c phi_c(theta) Pk[c]`` (:func:`certify.model.coords.phi`, terms in
        :attr:`coords` order), then ``(P + P^T) / 2``; the same operations as :meth:`P_batch`. Names
        missing from theta take their base value.

        Raises
        ------
        ValueError
            theta outside the covered box (the message names the parameter, its value, its
            unit and the box), in a box that is not certified (refuted / undecided / pending /
            unverified), or the certificate was not verified.
        """
        th = self.point(theta, **kw)
        b = self.box_of(th)
        if b is None or b.status != "certified":
            st = "no box" if b is None else f"box {b.id} is {b.status}"
            rng = "" if b is None else ", ".join(f"{n} in [{b.bounds[n][0]:.6g}, {b.bounds[n][1]:.6g}]"
                                                  for n in _NAMES)
            raise ValueError(f"theta = {th} is not in a certified box ({st}: {rng})")
        self._require_proof()
        return self._P_box(b, _coords.phi(th, self.base.Pr, self.model_obj.coords))

    def P_batch(self, theta: Mapping) -> tuple[np.ndarray, np.ndarray]:
        """Vectorized :meth:`P` for n parameter points.

        Parameters
        ----------
        theta : mapping
            ``name -> 1-D array`` (one length n) for names of :data:`hsim.model.params.UNCERTAIN`
            [SI]; missing names take their base value. Entries are not validated one by one:
            a non-finite entry lies in no box.

        Returns
        -------
        P : ndarray, shape (n, 8, 8)
            ``P(theta_i)`` [SI error coordinates], bit for bit what :meth:`P` returns for the
            point (the same operations in the same order); NaN where ``box == -1``.
        box : ndarray of int64, shape (n,)
            Index in :attr:`boxes` of the box that gives ``P(theta_i)``: the first certified box
            containing the point (box order, as :meth:`box_of`); -1 outside every certified box
            (outside the covered ranges, or in a refuted / undecided / pending / unverified box).

        Raises
        ------
        ValueError
            Unknown names or arrays of different shapes (the message names them); a certificate
            that proves nothing (not re-verified by :func:`certify.load`, or a status other than
            ``certified`` / ``partial``).
        """
        th = self._theta_arrays(theta)
        self._require_proof()
        idx = np.full(th[_NAMES[0]].shape[0], -1, dtype=np.int64)
        for i, b in enumerate(self.boxes):
            if b.status != "certified":
                continue
            sel = idx < 0
            for n in _NAMES:
                sel &= (th[n] >= b.bounds[n][0]) & (th[n] <= b.bounds[n][1])
            idx[sel] = i
        n = len(self.state_names)
        out = np.full((idx.shape[0], n, n), np.nan)
        for i in np.unique(idx[idx >= 0]):
            sel = idx == i
            phi = _coords.phi({k: v[sel] for k, v in th.items()}, self.base.Pr, self.model_obj.coords)
            out[sel] = self._P_box(self.boxes[i], phi)
        return out, idx

    def _P_box(self, b: CoverBox, phi: Mapping) -> np.ndarray:
        """``P0 + sum_c phi_c Pk[c]`` (terms in :attr:`coords` order), then ``(P + P^T) / 2``: (8, 8) for
        float phi, (n, 8, 8) for phi arrays of length n (elementwise the same IEEE operations)."""
        out = np.array(b.P0, dtype=np.float64)
        for c in self.coords:
            if c in phi:
                out = out + np.asarray(phi[c])[..., None, None] * b.Pk[c]
        return 0.5 * (out + np.swapaxes(out, -1, -2))

    def _require_proof(self) -> None:
        """ValueError unless the boxes were re-verified and the file proves something (certified / partial)."""
        if not self.verified:
            raise ValueError("certificate boxes were not re-verified (load it with certify.load)")
        if self.status not in ("certified", "partial"):
            raise ValueError(f"the coverage file is {self.status!r} ({self.reason}): no P(theta) is proven")

    def sector_bounds(self, theta: Mapping) -> dict:
        """z1, z2 sector bounds at theta: ``g1 = max z1``, ``g2 = min z1`` [m^2/s], ``h1``, ``h2`` [Pa/m^3].

        Physical preset: ``g = sqrt(Ps - Pr) [s1_lo, s1_hi]``, ``h = beta [s2_lo, s2_hi]``;
        paper preset: the printed Eq. 61 values (theta-independent).
        """
        return self._sector_of(self._theta(theta))

    def sector_batch(self, theta: Mapping) -> dict:
        """Vectorized :meth:`sector_bounds`: ``g1``, ``g2`` [m^2/s], ``h1``, ``h2`` [Pa/m^3] as arrays of
        shape (n,), bit for bit :meth:`sector_bounds` at each point (NaN where ``P_s < P_r``).

        ``theta`` as for :meth:`P_batch`; the bounds hold for the T-S model at any theta, inside a
        certified box or not.
        """
        th = self._theta_arrays(theta)
        shape = th[_NAMES[0]].shape
        return {k: np.broadcast_to(np.asarray(v, dtype=np.float64), shape).copy()
                for k, v in self._sector_of(th).items()}

    def _sector_of(self, th: Mapping) -> dict:
        """The sector formulas of :meth:`sector_bounds` on float or array theta (phi of :mod:`certify.model.coords`)."""
        sb = self.model_obj.sector
        if self.preset == "paper":
            return {"g1": sb.hi[0], "g2": sb.lo[0], "h1": sb.hi[1], "h2": sb.lo[1]}
        phi = _coords.phi(th, self.base.Pr, ("sqrtPs", "beta"))
        r, beta = phi["sqrtPs"], phi["beta"]
        return {"g1": r * sb.hi[0], "g2": r * sb.lo[0], "h1": beta * sb.hi[1], "h2": beta * sb.lo[1]}

    def vertices(self, theta: Mapping) -> np.ndarray:
        """The 4 frozen T-S vertex matrices at theta, (4, 8, 8), in the order (g1,h1), (g1,h2), (g2,h1), (g2,h2)."""
        return _pdlf.frozen_vertices(self._theta(theta), self.model_obj)

    def scope(self) -> dict:
        """What the file proves (see :meth:`certify.certificate.Certificate.scope`): constant parameters
        only, over the exactly verified boxes."""
        reg = self.region.to_dict()
        S = self.config.roa_step
        claim = (f"V(e) = e^T P(theta) e decreases along the reduced model (Eq. 11) of the QFT position loop "
                 f"(exact T-S form, Eqs. 58-66) with the recorded fixed parameters and controller, for every "
                 f"CONSTANT parameter vector theta in the certified boxes (volume fraction {self.coverage:.6g} of "
                 f"the box), while the state stays in the validity region {reg}; time-varying parameters are NOT "
                 f"covered")
        if S is not None:
            claim += f"; every certified box also proves that the step x_pd = {S:g} m from rest converges"
        if self.preset == "paper":
            claim += "; NOTE: paper preset (printed sector values, not bounds of the physics)"
        if self.status not in ("certified", "partial"):
            claim = f"nothing is proven (status {self.status!r})"
        return {"claim": claim, "parameters": "constant", "model": "reduced (Eq. 11)", "region": reg,
                "set": "certified boxes" if self.status == "partial" else {k: list(v) for k, v in self.ranges.items()},
                "coverage": float(self.coverage), "status": self.status}

    def summary(self) -> dict:
        return {"kind": self.kind, "status": self.status, "coverage": self.coverage, "preset": self.preset,
                "counts": self.counts, "ranges": {k: list(v) for k, v in self.ranges.items()},
                "sector": self.sector, "decay_rate_min": self.decay_rate, "reason": self.reason,
                "complete": bool(self.extra.get("complete", False)), "roa_step": self.config.roa_step}
