"""The coverage file (HDF5): :func:`write_cover` (atomic), :func:`load_cover`, and the node records
of a run (:func:`_pack` to a :class:`~certify.cover.certificate.CoverCertificate`, :func:`_read_nodes`
back for resuming).

Datasets ``box_*`` and ``model_terms`` (docs/pdlf.md Sec. 6); attributes ``coverage``, ``complete``,
``config_key`` plus the common certificate attributes of :mod:`certify.certificate` and the
self-description of :func:`certify.cover.certificate.describe_cover` (``phi_coordinates``, ``Pr``,
``state_units``, ``P_units``, and the ``axes`` / ``columns`` / ``units`` / ``names`` of every dataset;
docs/file-format.md).
"""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import h5py
import numpy as np

from hsim.io import atomic_path, plain as _plain
from hsim.model.params import UNCERTAIN as _NAMES

from certify import certificate as _certificate
from certify.cover.certificate import (_INFO_FIELDS, _WITNESS_LEN, KIND, STATUS_CODES, CoverCertificate,
                                       _box_volume_exact)
from certify.cover.config import CoverConfig
from certify.cover.verify import COVER

__all__ = ["write_cover", "load_cover", "ConfigMismatch"]


def load_cover(path) -> CoverCertificate:
    """:func:`certify.load` restricted to coverage files (another kind is refused, naming it)."""
    cert = _certificate.read_file(path, {KIND: COVER})
    if not isinstance(cert, CoverCertificate):
        raise ValueError(f"{path}: not a {KIND!r} certificate (kind {cert.kind!r})")
    return cert


def _pack(cfg: CoverConfig, model, nodes: list, meta: dict) -> CoverCertificate:
    """Datasets and attributes of the coverage file from the node records."""
    nodes = sorted(nodes, key=lambda nd: (nd["level"], nd["index"]))
    nb, nc, n = len(nodes), len(model.coords), model.n
    ds = {"box_id": np.zeros((nb, 2)), "box_status": np.zeros(nb), "box_theta": np.zeros((nb, 6, 2)),
          "box_phi": np.full((nb, nc, 2), np.nan), "box_P0": np.zeros((nb, n, n)), "box_Pk": np.zeros((nb, nc, n, n)),
          "box_Mk": np.zeros((nb, nc, n, n)), "box_decay": np.full(nb, np.nan), "box_merged": np.full((nb, nc), -1.0),
          "box_witness": np.full((nb, _WITNESS_LEN), np.nan), "box_info": np.full((nb, len(_INFO_FIELDS)), np.nan)}
    vol_cert = Fraction(0)
    decays = []
    for b, nd in enumerate(nodes):
        ds["box_id"][b] = (nd["level"], nd["index"])
        st = nd.get("status", "pending")
        ds["box_status"][b] = STATUS_CODES[st]
        for k, nm in enumerate(_NAMES):
            ds["box_theta"][b, k] = nd["theta"][nm]
        if nd.get("phi"):
            for k, c in enumerate(model.coords):
                ds["box_phi"][b, k] = nd["phi"][c]
        if st == "certified":
            ds["box_P0"][b] = nd["P0"]
            for k, c in enumerate(model.coords):
                ds["box_Pk"][b, k] = nd["Pk"][c]
                ds["box_Mk"][b, k] = nd["Mk"][c]
            ds["box_decay"][b] = nd["decay_rate"]
            for c, s in nd.get("merged", []):
                ds["box_merged"][b, model.coords.index(c)] = model.svars.index(s)
            vol_cert += _box_volume_exact(nd["theta"], cfg.ranges)
            decays.append(nd["decay_rate"])
        w = nd.get("witness")
        if w:
            ds["box_witness"][b, :6] = [w["theta"][nm] for nm in _NAMES]
            ds["box_witness"][b, 6] = w["vertex"]
            ds["box_witness"][b, 7:9] = w["s"]
            ds["box_witness"][b, 9:11] = w["eig"]
            ds["box_witness"][b, 11] = 1.0 if w.get("exact") else 0.0
        info = nd.get("info") or {}
        for k, f in enumerate(_INFO_FIELDS):
            v = nd.get("split_dim", -1) if f == "split_dim" else info.get(f, np.nan)
            ds["box_info"][b, k] = float(v) if v is not None else np.nan
    ds["model_terms"] = np.array([model.terms[m] for m in model.terms])
    n_cert = sum(1 for nd in nodes if nd.get("status") == "certified")
    counts = {s: sum(1 for nd in nodes if nd.get("status", "pending") == s) for s in STATUS_CODES}
    extra = {"config_key": cfg.key(), "coords": list(model.coords),
             "svars": list(model.svars), "monomials": [list(m) for m in model.terms],
             "coverage": float(vol_cert), "counts": counts,
             "lmi_solves": int(sum((nd.get("info") or {}).get("n_solves", 0) for nd in nodes)), **meta}
    sector = model.sector.to_dict()
    attrs = dict(kind=KIND, status=("certified" if vol_cert == 1 else "partial") if n_cert else "unverified",
                 state_names=list(model.state_names), model="qft-pdlf",
                 ranges={k: list(v) for k, v in cfg.ranges.items()},
                 sector=sector, preset=cfg.preset, decay_rate=float(min(decays)) if decays else float("nan"),
                 eps=float(cfg.eps), min_eig_P=float("nan"), max_vertex_eig=float("nan"),
                 version=_certificate.package_version(), reason="" if n_cert else "no box certified yet",
                 extra=_plain(extra), recipe={"builder": "qft-pdlf", "config": _plain(cfg.to_dict())})
    return CoverCertificate(**ds, **attrs)


def write_cover(cert: CoverCertificate, path) -> Path:
    """Write the coverage file atomically: the complete file goes to a temporary file in the same
    directory (via :func:`certify.certificate.write_file`), gets the ``coverage`` attribute, and is
    moved onto the target (:func:`hsim.io.atomic_path`)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        _certificate.write_file(cert, tmp, {KIND: COVER})
        with h5py.File(tmp, "r+") as f:
            f.attrs["coverage"] = float(cert.extra.get("coverage", float("nan")) or 0.0)
            f.attrs["complete"] = bool(cert.extra.get("complete", False))
            f.attrs["config_key"] = str(cert.extra.get("config_key", ""))
    return path


class ConfigMismatch(ValueError):
    """An existing coverage file was written for another configuration."""


def _read_nodes(path, cfg: CoverConfig) -> list:
    """Finished node records of an existing file for the same configuration (for resuming)."""
    with h5py.File(path, "r") as f:
        key = f.attrs.get("config_key", "")
        key = key.decode() if isinstance(key, bytes) else str(key)
    if key != cfg.key():
        raise ConfigMismatch(f"{path} was written for a different configuration (config_key {key[:12]}... != "
                         f"{cfg.key()[:12]}...); use --restart to overwrite it or choose another --out")
    cert = load_cover(path)
    if cert.config.key() != cfg.key():        # the attribute above is a label: the stored recipe decides
        raise ConfigMismatch(f"{path}: its stored configuration (recipe) is not this run's (key "
                             f"{cert.config.key()[:12]}... != {cfg.key()[:12]}...), although its config_key "
                             "attribute names this run's; use --restart to overwrite it or choose another --out")
    out = []
    for nd in cert.nodes:
        rec = {"level": nd.id[0], "index": nd.id[1], "theta": nd.bounds, "status": nd.status}
        if nd.status == "pending":
            out.append(rec)
            continue
        if nd.status == "unverified":      # a claim that failed re-verification: redo the box
            out.append({"level": nd.id[0], "index": nd.id[1], "theta": nd.bounds, "status": "pending"})
            continue
        info = {k: v for k, v in nd.info.items() if k != "split_dim"}
        rec.update(phi=nd.phi_bounds if np.all(np.isfinite(list(sum(nd.phi_bounds.values(), ())))) else None,
                   P0=nd.P0, Pk=nd.Pk, Mk=nd.Mk, decay_rate=nd.decay_rate, merged=[list(p) for p in nd.merged],
                   witness=nd.witness, split_dim=int(nd.info.get("split_dim", -1)), info=info)
        out.append(rec)
    return out
