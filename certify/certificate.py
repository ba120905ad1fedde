"""Stability certificate files (HDF5) that are re-verified exactly on load.

A certificate is a claim plus the data needed to check it. For ``kind = "cqlf"``
the claim is Eq. 32 (with a decay rate): ``P = P^T > 0`` and
``A_rho^T P + P A_rho + 2 alpha P < 0`` for every stored vertex. The file stores
the float64 matrices bit for bit, so :func:`read_file` can repeat the exact rational
check of :func:`certify.exact.checks.verify_cqlf` and never has to trust the file.

Layout (HDF5, one file per certificate)
---------------------------------------
datasets
    ``P`` (n, n) float64, ``vertices`` (r, n, n) float64.
attributes
    ``kind``, ``status``, ``model``, ``preset``, ``version``, ``reason`` (str);
    ``decay_rate`` [1/s], ``eps``, ``min_eig_P``, ``max_vertex_eig`` (float);
    ``state_names``, ``ranges``, ``sector``, ``extra`` (JSON text).

Tampering policy
----------------
:func:`read_file` does not raise for a file whose claim fails re-verification; it
returns the certificate with ``status = "unverified"`` and a ``reason`` that
says the stored claim failed and why ("file claims 'certified' but exact
re-verification failed: vertex 3 (rho = 4): ..."). The stored ``P`` must be
exactly symmetric (no mirroring on load: the stored matrix *is* the claim).
A status other than "certified" is kept as stored and never upgraded.
Structural problems (missing datasets or attributes, unknown ``kind`` or
``status``, malformed JSON) raise ``ValueError``; a "certified" file whose data
cannot even be checked (shapes that do not match, NaN entries) loads as
"unverified" like any other failed claim.

Writes are atomic: :func:`write_file` writes a temporary file in the target directory
and moves it into place with ``os.replace``, so an interrupted save never leaves
a partial file at the target path.

Self-description (docs/file-format.md)
--------------------------------------
A file also says its coordinates, so that a reader without this code (MATLAB, Julia) can use it:
for the QFT loop the root attributes ``state_units``, ``P_units`` (``P[i][j]`` in
``1/(state_units[i] state_units[j])``, so ``V = e^T P e`` is dimensionless), ``x_eq`` and ``A``
(``e = x - x_eq``, Eq. 64), ``theta_base``, and for every kind ``ranges_units``, ``axes`` of every
dataset and the ``columns`` / ``units`` / ``names`` of tables and codes (:attr:`Kind.describe`).
They are derived from the verified data when written; on load, those that are machine-readable
(everything but the prose ``conventions``, ``error_coordinates``, ``lyapunov_function``,
``P_formula`` and ``axes``) must equal what this code derives, else a claim loads as
``unverified``. Files without them (older format) load as before.

The interface of every kind (:class:`ClaimInterface`)
-----------------------------------------------------
``cert.P(theta)`` (or ``cert.P(beta=..., m=...)``), ``cert.point(theta)``,
``cert.contains(theta)``, ``cert.box``, ``cert.status``, ``cert.coverage``, ``cert.state_units``,
``cert.P_units``. For a common-P certificate ``cert.P`` is also the matrix itself
(:class:`CommonP`: a read-only ndarray that can be called).

Kinds: this module reads and writes any kind described by a :class:`Kind` value (datasets,
exact verifier, class, self-description) and defines the common-P kind :data:`CQLF`; the table
of every kind the project knows is :data:`certify.kinds.KINDS` (``certify.load`` / ``certify.save``).
There is no registration by import: :func:`read_file` and :func:`write_file` are told the
kinds they may accept.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import h5py

from hsim.io import atomic_h5
from hsim.model import params as _hp
import numpy as np

from certify.claims import QFT_LOOP_MODELS, ClaimInterface, CommonP
from certify.describe import _description_mismatch, _encode, describe_loop
from certify.exact.checks import Verification, verify_cqlf

__all__ = ["Certificate", "Kind", "CQLF", "read_file", "write_file", "package_version",
           "STATUSES", "loop_mismatch"]

#: Allowed values of ``Certificate.status``: ``certified`` (the whole claimed set is proven),
#: ``partial`` (a coverage file: the certified boxes are proven, the rest of the box is not),
#: ``infeasible`` (the LMI has no solution), ``unverified`` (no proof, with the reason).
STATUSES = ("certified", "partial", "infeasible", "unverified")

#: Statuses whose claim :func:`read_file` re-verifies.
CLAIMS = ("certified", "partial")

#: Attributes every certificate file carries (all kinds).
_COMMON_ATTRS = ("kind", "status", "state_names", "model", "ranges", "sector", "preset", "decay_rate", "eps",
                 "min_eig_P", "max_vertex_eig", "version", "reason", "extra")
_JSON_ATTRS = ("state_names", "ranges", "sector", "extra", "recipe")
#: Attributes that may be absent (files of an older format): read as empty.
_OPTIONAL_ATTRS = ("recipe",)
_FLOAT_ATTRS = ("decay_rate", "eps", "min_eig_P", "max_vertex_eig")


def package_version() -> str:
    """Version of the ``hsim-certify`` distribution, or ``"0+unknown"`` if not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("hsim-certify")
    except PackageNotFoundError:
        return "0+unknown"


@dataclass
class Certificate(ClaimInterface):
    """A stability certificate and its provenance (kind ``"cqlf"``: one P for every vertex).

    The interface every kind shares (:class:`ClaimInterface`): ``P(theta)``, ``point``,
    ``contains``, ``box`` (= ``ranges``), ``status``, ``coverage`` (1.0 if certified, else 0.0),
    ``state_units``, ``P_units``.

    Attributes
    ----------
    P : CommonP, shape (n, n)
        Lyapunov matrix in SI error coordinates (NaN-filled if the LMI had no solution), read-only;
        ``P(theta)`` checks theta against the box and returns a copy (:class:`CommonP`).
    vertices : ndarray, shape (r, n, n)
        Vertex matrices ``A_rho`` [SI] the claim refers to.
    kind : str
        Certificate type, ``"cqlf"`` (common quadratic Lyapunov function, Eq. 32).
    status : {"certified", "infeasible", "unverified"}
    state_names : list of str
        Names of the n error states, e.g. ``["x_p", "v_p", "P_L", ...]``.
    model : str
        Model identifier.
    ranges : dict
        ``name -> [lo, hi]`` parameter ranges the vertices span [SI].
    sector : dict
        Sector bounds and validity region used to build the vertices (JSON-serializable).
    preset : str
        Name of the sector preset (e.g. ``"physical"``, ``"paper"``).
    decay_rate : float
        Certified decay rate alpha [1/s] (``dV/dt <= -2 alpha V``); NaN if none.
    eps : float
        Strictness margin used by the solver (scaled coordinates).
    min_eig_P : float
        Smallest eigenvalue of P (float estimate, reporting only).
    max_vertex_eig : float
        Max over vertices of the largest eigenvalue of ``A^T P + P A`` (float estimate).
    version : str
        ``hsim-certify`` version that wrote the certificate.
    reason : str
        Why the certificate is not certified (empty if it is).
    extra : dict
        Further JSON-serializable attributes (solver settings, timings, scaling...).
    recipe : dict
        What the vertices were built from (:attr:`certify.model.tsmodel.VertexModel.recipe`:
        builder, ranges, preset, region, fixed parameters ``base``, ``controller``);
        :func:`read_file` rebuilds the model from it and compares (:mod:`certify.model.rebuild`).
    verification : Verification or None
        Result of the exact check (recomputed by :func:`read_file`; not stored).
    """

    P: np.ndarray
    vertices: np.ndarray
    kind: str = "cqlf"
    status: str = "unverified"
    state_names: list = field(default_factory=list)
    model: str = ""
    ranges: dict = field(default_factory=dict)
    sector: dict = field(default_factory=dict)
    preset: str = ""
    decay_rate: float = float("nan")
    eps: float = float("nan")
    min_eig_P: float = float("nan")
    max_vertex_eig: float = float("nan")
    version: str = field(default_factory=package_version)
    reason: str = ""
    extra: dict = field(default_factory=dict)
    recipe: dict = field(default_factory=dict)
    verification: Verification | None = None

    def __setattr__(self, name, value):
        if name == "P":             # the matrix is also the function theta -> P of every kind
            value = CommonP(value, self)
        super().__setattr__(name, value)

    @property
    def certified(self) -> bool:
        """True iff ``status == "certified"``."""
        return self.status == "certified"

    # -- the common interface (ClaimInterface) --
    @property
    def box(self) -> dict:
        """``name -> (lo, hi)`` [SI]: the parameter box the claim is about (``ranges``; the names of
        :data:`hsim.model.params.UNCERTAIN` first, in that order)."""
        names = [n for n in _hp.UNCERTAIN if n in self.ranges] + [n for n in self.ranges if n not in _hp.UNCERTAIN]
        return {str(n): (float(self.ranges[n][0]), float(self.ranges[n][1])) for n in names}

    def _proven(self) -> bool:
        v = self.verification
        return self.status == "certified" and v is not None and bool(v.ok)

    def _proven_at(self, th) -> bool:
        return self._proven()

    @property
    def coverage(self) -> float:
        """1.0 if the common P is proven (status "certified", exactly verified), else 0.0."""
        return 1.0 if self._proven() else 0.0

    def _P_at(self, theta, kw) -> np.ndarray:
        self.point(theta, **kw)
        if not self._proven():
            why = self.reason or ("its status was not set by the exact check (load it with certify.load)"
                                  if self.status == "certified" else "")
            raise ValueError(f"the certificate is {self.status!r}{' (' + why + ')' if why else ''}: no P is proven")
        return np.array(self.P)

    def scope(self) -> dict:
        """What the certificate proves, stated with its set: ``claim`` (one sentence), ``parameters``
        ("constant or time-varying" for a common P), ``model``, ``region``, ``set`` (the box)."""
        b = self.recipe.get("builder")
        rate = self.decay_rate if math.isfinite(self.decay_rate) else 0.0
        reg = self.sector.get("region") if isinstance(self.sector, dict) else None
        model = {"qft": "reduced model (Eq. 11) of the QFT position loop, exact T-S form (Eqs. 58-66)",
                 "single-rod": "open-loop single-rod actuator, T-S form (Eqs. 25-30)",
                 "alleyne": "case study 1 (Alleyne & Liu, Eq. 36)",
                 "haptic": "case study 2 (haptic loop, Eqs. 40-49)"}.get(b, f"unknown model {self.model!r}")
        rec = "recorded fixed parameters and controller" if b == "qft" else "recorded parameters"
        claim = (f"V(e) = e^T P e with dV/dt <= -2 alpha V, alpha = {rate:.6g} 1/s, along the {model} with the "
                 f"{rec}, for every parameter vector in the box (constant or "
                 f"time-varying: one P for every vertex), while the state stays in the validity region {reg}")
        if self.preset == "paper":
            claim += ("; NOTE: the paper preset's printed sector values do not bound the physical z1, z2, so this "
                      "is a claim about that T-S model, not about the actuator")
        if self.status != "certified":
            claim = f"nothing is proven (status {self.status!r})"
        return {"claim": claim, "parameters": "constant or time-varying", "model": model, "region": reg,
                "set": {k: list(v) for k, v in self.ranges.items()}, "status": self.status}

    # -- the loop the certificate is about (recorded data; checked against the rebuilt model on load) --
    @property
    def base(self):
        """Fixed parameters (:class:`hsim.model.params.Params`) the vertices were built from (``recipe["base"]``),
        or None if the recipe has none (case studies, files without a recipe)."""
        rec = self.recipe.get("base") if self.recipe.get("builder") in ("qft", "single-rod") else None
        if not isinstance(rec, dict):
            return None
        from hsim.model.params import Params
        return Params(**rec)

    @property
    def controller(self):
        """The controller (:class:`hsim.model.controller.Controller`) of the loop (``recipe["controller"]``), or None."""
        rec = self.recipe.get("controller")
        if not isinstance(rec, dict):
            return None
        from hsim.model.controller import Controller
        return Controller.from_dict(rec)

    @property
    def region(self):
        """The validity region (:class:`certify.model.sector.Region`), or None if not recorded."""
        reg = self.sector.get("region") if isinstance(self.sector, dict) else None
        if not isinstance(reg, dict):
            return None
        from certify.model.sector import Region
        return Region(tuple(reg["xp"]), reg["pl_frac"])


# ---------------------------------------------------------------------------
# kinds
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Kind:
    """How one certificate kind is stored and re-verified.

    Attributes
    ----------
    name : str
        Value of the file's ``kind`` attribute.
    datasets : tuple of str
        Names of the required datasets; each is an attribute of the certificate
        object (``P``, ``vertices`` for ``"cqlf"``).
    verify : callable
        ``verify(cert) -> Verification``: exact re-verification of the stored claim.
        :func:`read_file` keeps ``status = "certified"`` only if the returned object has
        ``ok`` and ``decay_rate_verified`` true and ``complete is True`` (the proof covers
        the whole claimed set); with ``complete`` false the status becomes ``partial``.
    cls : type
        Class instantiated with the datasets and the common attributes as keyword
        arguments (a subclass of :class:`Certificate` can add fields for its datasets).
    describe : callable or None
        ``describe(cert) -> {"": root attributes, dataset name: its attributes}``: the
        self-description written with the file (values: str, float, int or JSON data) and,
        but for the prose ones, compared on load (module docstring).
    """
    name: str
    datasets: tuple
    verify: Callable[[Certificate], Verification]
    cls: type = Certificate
    describe: Callable | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"`name` must be a non-empty string, got {self.name!r}")


def _failed(reason: str, n: int = 0, r: int = 0) -> Verification:
    return Verification(ok=False, reason=reason, min_eig_P=float("nan"), max_vertex_eig=float("nan"),
                        worst_vertex=-1, vertex_ok=[False] * r, n=n, n_vertices=r)


def _verify_cqlf(cert: Certificate) -> Verification:
    """Rebuild the vertex model from the recipe, compare, and verify exactly with the rounding radius."""
    from certify.model.rebuild import check

    _, radius, why = check(cert)
    if why:
        return _failed(why)
    # what every writer of a claim stores (certify.lmi.solve_cqlf, certify.roa.design_roa): a NaN or negative rate
    # would weaken what the Monte Carlo's V check holds trajectories to, and a margin is a positive number
    if not (math.isfinite(cert.decay_rate) and cert.decay_rate >= 0.0):
        return _failed(f"attribute `decay_rate` must be finite and >= 0 [1/s] for a claim, got {cert.decay_rate!r}")
    if not (math.isfinite(cert.eps) and cert.eps > 0.0):
        return _failed(f"attribute `eps` must be finite and > 0 for a claim, got {cert.eps!r}")
    return verify_cqlf(cert.P, cert.vertices, decay_rate=cert.decay_rate, symmetrize=False, radius=radius)


def _describe_cqlf(cert: Certificate) -> dict:
    state = "error state (state_names)"
    return {"": dict(describe_loop(cert), P_formula="P(theta) = P for every theta in ranges (one matrix)"),
            "P": {"axes": [f"row i: {state}", f"column j: {state}; unit of [i, j]: P_units[i][j]"]},
            "vertices": {"axes": ["vertex rho (Eq. 60 order)", f"row: {state}", f"column: {state}"]}}


#: The common quadratic Lyapunov function certificate (Eq. 32).
CQLF = Kind("cqlf", ("P", "vertices"), _verify_cqlf, Certificate, _describe_cqlf)


def _kind(kind, kinds) -> Kind:
    try:
        return kinds[kind]
    except KeyError:
        raise ValueError(f"unknown certificate kind {kind!r}; known kinds: {sorted(kinds)}") from None


# ---------------------------------------------------------------------------
# save
# ---------------------------------------------------------------------------
def _attrs_of(cert: Certificate) -> dict:
    if cert.status not in STATUSES:
        raise ValueError(f"`status` must be one of {STATUSES}, got {cert.status!r}")
    out = {}
    for name in _COMMON_ATTRS + _OPTIONAL_ATTRS:
        val = getattr(cert, name)
        if name in _JSON_ATTRS:
            try:
                out[name] = json.dumps(list(val) if name == "state_names" else val, sort_keys=True)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"`{name}` must be JSON-serializable: {exc}") from None
        elif name in _FLOAT_ATTRS:
            out[name] = float(val)
        else:
            out[name] = str(val)
    return out


def _write(f: h5py.File, cert: Certificate, spec: Kind, attrs: dict) -> None:
    for name in spec.datasets:
        f.create_dataset(name, data=np.asarray(getattr(cert, name), dtype=np.float64))
    for key, val in attrs.items():
        f.attrs[key] = val
    for where, desc in (spec.describe(cert) if spec.describe else {}).items():
        target = f[where] if where else f
        for key, val in desc.items():
            target.attrs[key] = _encode(val)


def write_file(cert: Certificate, path, kinds) -> Path:
    """Write `cert` to an HDF5 file atomically (``kinds``: name -> :class:`Kind` it may be).

    Parameters
    ----------
    cert : Certificate
    path : str or path-like
        Target file; parent directories are created.

    Returns
    -------
    pathlib.Path
        The target path.

    Raises
    ------
    ValueError
        For an unknown kind or status, or non-JSON-serializable attributes. On any
        error the target path is left untouched (no partial file).
    """
    spec = _kind(cert.kind, kinds)
    attrs = _attrs_of(cert)
    path = Path(path)
    with atomic_h5(path) as f:
        _write(f, cert, spec, attrs)
    return path


# ---------------------------------------------------------------------------
# load
# ---------------------------------------------------------------------------
def _read_attr(f, name, path):
    val = f.attrs[name]
    if isinstance(val, bytes):
        val = val.decode("utf-8")
    if name in _JSON_ATTRS:
        try:
            return json.loads(val)
        except (TypeError, json.JSONDecodeError) as exc:
            raise ValueError(f"certificate {path}: attribute `{name}` is not valid JSON ({exc})") from None
    if name in _FLOAT_ATTRS:
        return float(val)
    return str(val)


def _refuse_unsafe_h5(group, path, prefix="") -> None:
    """Refuse what makes an untrusted HDF5 file read other files: soft / external links,
    datasets with external storage, virtual datasets (ValueError naming the object)."""
    for name in group:
        where = f"{prefix}/{name}"
        link = group.get(name, getlink=True)
        if not isinstance(link, h5py.HardLink):
            raise ValueError(f"certificate {path}: `{where}` is a {type(link).__name__}; certificate files must not "
                             "contain soft or external links")
        obj = group[name]
        if isinstance(obj, h5py.Group):
            _refuse_unsafe_h5(obj, path, where)
        elif isinstance(obj, h5py.Dataset):
            if obj.external:
                raise ValueError(f"certificate {path}: dataset `{where}` is stored in external file(s) "
                                 f"{[e[0] for e in obj.external]}; certificate files must hold their data")
            if obj.is_virtual:
                raise ValueError(f"certificate {path}: dataset `{where}` is a virtual dataset; certificate files "
                                 "must hold their data")


def read_file(path, kinds) -> Certificate:
    """Read a certificate file of one of ``kinds`` (name -> :class:`Kind`) and re-verify its claim exactly.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    Certificate
        With ``verification`` recomputed. A file that claims "certified" but fails
        the exact check (e.g. a changed entry of P or of a vertex) is returned with
        ``status = "unverified"`` and a reason starting with "file claims
        'certified' but exact re-verification failed"; its reporting fields
        (``min_eig_P``, ``max_vertex_eig``) are replaced by the recomputed ones.
        Files with another status are returned as stored (never upgraded).

    Raises
    ------
    ValueError
        If datasets or attributes are missing (the message names them), the kind
        or status is unknown, a JSON attribute is malformed, or the file contains soft
        or external links, externally stored or virtual datasets (an untrusted file must
        not make the reader open other files).
    FileNotFoundError
        If `path` does not exist.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"certificate file not found: {path}")
    with h5py.File(path, "r") as f:
        _refuse_unsafe_h5(f, path)
        missing_attrs = [a for a in _COMMON_ATTRS if a not in f.attrs]
        if "kind" in missing_attrs:
            raise ValueError(f"certificate {path} is missing attribute(s) {missing_attrs}")
        kind = _read_attr(f, "kind", path)
        spec = _kind(kind, kinds)
        missing_ds = [d for d in spec.datasets if d not in f]
        if missing_ds or missing_attrs:
            parts = []
            if missing_ds:
                parts.append(f"dataset(s) {missing_ds}")
            if missing_attrs:
                parts.append(f"attribute(s) {missing_attrs}")
            raise ValueError(f"certificate {path} is missing {' and '.join(parts)}")
        data = {d: np.array(f[d], dtype=np.float64) for d in spec.datasets}
        attrs = {a: _read_attr(f, a, path) for a in _COMMON_ATTRS}
        stored = {("", k): v for k, v in f.attrs.items()}
        stored.update({(d, k): v for d in spec.datasets for k, v in f[d].attrs.items()})
        for a in _OPTIONAL_ATTRS:
            attrs[a] = _read_attr(f, a, path) if a in f.attrs else {}
    if attrs["status"] not in STATUSES:
        raise ValueError(f"certificate {path}: `status` must be one of {STATUSES}, got {attrs['status']!r}")
    if not isinstance(attrs["state_names"], list):
        raise ValueError(f"certificate {path}: `state_names` must be a JSON list, got {attrs['state_names']!r}")
    for name in ("ranges", "sector", "extra", "recipe"):
        if not isinstance(attrs[name], dict):
            raise ValueError(f"certificate {path}: `{name}` must be a JSON object, got {type(attrs[name]).__name__}")
    cert = spec.cls(**data, **attrs)
    if cert.status in CLAIMS:
        claimed = cert.status
        try:
            ver = spec.verify(cert)
        except ValueError as exc:
            ver = None
            why = str(exc)
        except (KeyError, IndexError, TypeError, AttributeError, ArithmeticError) as exc:
            # malformed content the kind's checks did not anticipate: never certified, and said so
            ver = None
            why = f"the file's content cannot be checked ({type(exc).__name__}: {exc})"
        else:
            why = ver.reason
        ok = ver is not None and ver.ok and ver.decay_rate_verified
        if ok and spec.describe:
            try:
                why = _description_mismatch(stored, spec.describe(cert))
            except ValueError as exc:
                why = f"cannot derive the file's self-description: {exc}"
            ok = not why
        if ok:
            cert.verification = ver
            # a partial claim is never upgraded; a "certified" claim whose scope is incomplete is partial
            cert.status = "certified" if claimed == "certified" and ver.complete is True else "partial"
            if cert.status == "certified":
                cert.reason = ""        # the file's prose is not verified: a certified result has no reason
        else:
            cert.status = "unverified"
            cert.reason = f"file claims {claimed!r} but exact re-verification failed: {why}"
            cert.verification = ver
        if ver is not None:
            cert.min_eig_P = float(ver.min_eig_P)
            cert.max_vertex_eig = float(ver.max_vertex_eig)
    return cert




def loop_mismatch(cert, base, controller) -> list[str]:
    """Why `cert` does not describe the closed loop (`base`, `controller`); empty if it does.

    A certificate of the QFT loop records the fixed parameters and the controller its
    model was built from (and :func:`read_file` checks them against the rebuilt model). It
    applies to a simulated loop only if the loop has the same controller (A, B, C, D
    bit for bit) and the same fixed parameters (every :class:`hsim.model.params.Params`
    field that is not one of the uncertain parameters of
    :data:`hsim.model.params.UNCERTAIN`; the uncertain ones are looked up per sample
    against the certificate's ranges).

    Parameters
    ----------
    cert : Certificate or coverage certificate
    base : hsim.model.params.Params
    controller : hsim.model.controller.Controller

    Returns
    -------
    list of str
        One message per difference (field, certificate value, loop value).
    """
    from hsim.model.params import UNCERTAIN

    out = []
    model = getattr(cert, "model", "")
    if model not in QFT_LOOP_MODELS:
        return [f"certificate model {model!r} is not the QFT position loop (one of {QFT_LOOP_MODELS})"]
    cb = getattr(cert, "base", None)
    cc = getattr(cert, "controller", None)
    if cb is None:
        out.append("certificate does not record its fixed parameters (`base`)")
    else:
        for name, val in cb.to_dict().items():
            if name in UNCERTAIN:
                continue
            mine = getattr(base, name)
            if not (val == mine):
                out.append(f"fixed parameter `{name}`: certificate {val!r}, loop {mine!r}")
    if cc is None:
        out.append("certificate does not record its controller")
    else:
        for name in ("A", "B", "C", "D"):
            a, b = np.asarray(getattr(cc, name)), np.asarray(getattr(controller, name))
            if a.shape != b.shape or not np.array_equal(a, b):
                out.append(f"controller `{name}`: certificate {a.tolist()}, loop {b.tolist()}")
                break
    return out
