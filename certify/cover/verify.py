"""Exact re-verification of a coverage file (the verifier registered for kind ``"pdlf-cover"``).

The model is rebuilt from the stored configuration and compared with the stored coefficients
and sector; every box claimed certified is re-decided by :func:`certify.pdlf.verify_pdlf` (and,
in ROA mode, by the exact ROA box bound), every refutation witness by
:func:`certify.exact.linalg.hurwitz_exact`; certified boxes must not overlap; the coverage is their
exact volume fraction (docs/trust.md).
"""
from __future__ import annotations

import math
import time
from fractions import Fraction

import numpy as np

from hsim.io import plain
from hsim.model.params import UNCERTAIN as _NAMES

from certify import pdlf as _pdlf
from certify.exact.linalg import hurwitz_exact
from certify.certificate import Kind
from certify.cover.certificate import KIND, CoverCertificate, _box_volume_exact, describe_cover, first_overlap
from certify.cover.target import _roa_bound
from certify.model import coords as _coords


def _verify_cover(cert: CoverCertificate):
    """Re-verify every box claimed certified or refuted; set per-box statuses and the coverage."""
    t0 = time.perf_counter()
    fails = []

    counts = {"boxes_checked": 0, "witnesses_checked": 0}
    cert_boxes_checked = False

    def result(ok, reason, complete=False):
        if not ok and not cert_boxes_checked:
            # the file failed before its boxes were decided: none of its claims stands (the nodes say so too)
            for b in cert.nodes:
                if b.claimed_status in ("certified", "refuted"):
                    b.status, b.reason = "unverified", reason
        return _pdlf.PDLFVerification(ok=ok, reason=reason, decay_rate=0.0, decay_rate_verified=ok,
                                      min_eig_P=min_eig if math.isfinite(min_eig) else float("nan"),
                                      max_vertex_eig=max_eig if math.isfinite(max_eig) else float("nan"),
                                      counts=counts, seconds=time.perf_counter() - t0, complete=complete)

    min_eig, max_eig = math.inf, -math.inf
    try:
        model = cert.config.model()
    except ValueError as exc:
        return result(False, f"cannot rebuild the model from the stored configuration: {exc}")
    cert._model = model
    # the stored model and sector must be what the code builds from the stored parameters
    terms = np.asarray(cert.model_terms)
    monos = [tuple(m) for m in cert.extra["monomials"]]
    if list(model.terms) != monos or terms.shape != (len(monos), model.n, model.n) or \
            not all(np.array_equal(terms[k], model.terms[m]) for k, m in enumerate(monos)):
        return result(False, "stored model coefficients differ from the model rebuilt from the stored parameters")
    if tuple(cert.coords) != tuple(model.coords):
        return result(False, f"stored coordinates {cert.coords} differ from the model's {model.coords}")
    sb = model.sector
    for k, s in enumerate(model.svars):
        stored = cert.sector.get(s)
        if stored is None or not (float(stored[0]) <= sb.lo[k] and float(stored[1]) >= sb.hi[k]):
            return result(False, f"stored sector interval of `{s}` {stored} does not contain the recomputed "
                                 f"[{sb.lo[k]!r}, {sb.hi[k]!r}]")
    # the attributes a loaded object carries but the boxes do not decide: what the writer derives from the config
    derived = {"model": "qft-pdlf", "preset": cert.config.preset, "eps": float(cert.config.eps)}
    for name, want in derived.items():
        if getattr(cert, name) != want:
            return result(False, f"attribute `{name}` is {getattr(cert, name)!r}, the configuration's {want!r}")
    sd = sb.to_dict()
    for key in sorted(set(sd) - set(model.svars)):
        if plain(cert.sector.get(key)) != plain(sd[key]):
            return result(False, f"stored sector field `{key}` {cert.sector.get(key)!r} differs from the recomputed "
                                 f"{sd[key]!r}")
    root = cert.ranges
    if {k: tuple(v) for k, v in cert.config.ranges.items()} != root:
        return result(False, "stored `ranges` differ from the configuration's ranges")
    # rounding: the float sector intervals must contain the exact ranges, and the float coefficients
    # carry proven error bounds that every exact check covers (certify.exact.rigorous)
    why_sector = _pdlf.rigor_reason(model)
    if why_sector:
        return result(False, why_sector)
    try:
        radius = _pdlf.term_radius(model)
    except ValueError as exc:
        return result(False, f"cannot enclose the model coefficients: {exc}")
    cert_boxes = []
    cert_boxes_checked = True      # from here on every box gets its own status and reason
    for b in cert.boxes:
        if b.claimed_status == "certified":
            why = ""
            if not all(root[n][0] <= b.bounds[n][0] <= b.bounds[n][1] <= root[n][1] for n in _NAMES):
                why = "box outside the covered ranges"
            else:
                for c in model.coords:
                    tname = _coords.COORDS[c][0]
                    if not _coords.contains_exact(c, *b.phi_bounds[c], *b.bounds[tname], model.base.Pr):
                        why = f"phi interval of `{c}` does not contain the image of the theta box"
                        break
            if not why:
                dr = b.decay_rate if math.isfinite(b.decay_rate) and b.decay_rate >= 0 else 0.0
                try:
                    ver = _pdlf.verify_pdlf(model, b.phi_bounds, b.P0, b.Pk, b.Mk, decay_rate=dr, merged=b.merged,
                                            term_radius=radius)
                except ValueError as exc:
                    why = str(exc)
                else:
                    counts["boxes_checked"] += 1
                    for key, val in ver.counts.items():
                        counts[key] = counts.get(key, 0) + val
                    if ver.ok and ver.decay_rate_verified:
                        min_eig = min(min_eig, ver.min_eig_P)
                        max_eig = max(max_eig, ver.max_vertex_eig)
                    else:
                        why = ver.reason
            if not why and cert.config.roa_step is not None:
                # ROA mode: the box claims the step roa_step; re-decide it exactly (certify.roa)
                counts["roa_checked"] = counts.get("roa_checked", 0) + 1
                try:
                    ok_roa = _roa_bound(b.P0, b.Pk, b.bounds, cert.config, model).ok(cert.config.roa_step)
                except ValueError as exc:
                    why = f"ROA bound: {exc}"
                else:
                    if not ok_roa:
                        why = (f"the step roa_step = {cert.config.roa_step!r} m is not certified by the exact ROA "
                               f"box bound (certify.bounds.pdlf_box_bound)")
            if why:
                b.status = "unverified"
                b.reason = why
                fails.append(f"box {b.id}: {why}")
            else:
                b.decay_rate = dr   # the rate the exact check decided (a stored NaN or negative one: 0, Vdot < 0)
                cert_boxes.append(b)
        elif b.claimed_status == "refuted":
            w = b.witness
            ok = False
            counts["witnesses_checked"] += 1
            if w is not None and b.contains(w["theta"]) and 0 <= w["vertex"] < 4:
                A = _pdlf.frozen_vertices(w["theta"], model)[w["vertex"]]
                ok = not hurwitz_exact(A)
            if not ok:
                b.status = "unverified"
                b.reason = "refutation witness does not re-verify"
                fails.append(f"box {b.id}: refutation witness does not re-verify")
    # certified boxes must not overlap (coverage is their total volume)
    pair = first_overlap([b.bounds for b in cert_boxes], root)
    overlap = pair is not None
    if overlap:
        fails.append(f"boxes {cert_boxes[pair[0]].id} and {cert_boxes[pair[1]].id} overlap")
    exact_cov = Fraction(0) if overlap else sum((_box_volume_exact(b.bounds, root) for b in cert_boxes), Fraction(0))
    cert._volume = float(exact_cov)
    cert.verified = True
    if fails:
        return result(False, "; ".join(fails[:3]) + (f" (+{len(fails) - 3} more)" if len(fails) > 3 else ""))
    if not cert_boxes:
        return result(False, "no box is certified")
    # the file's decay rate: the smallest rate the exact checks decided (a stored NaN box rate was decided as 0)
    rate = min(b.decay_rate for b in cert_boxes)
    stored = cert.decay_rate
    if not (stored == rate or (isinstance(stored, float) and math.isnan(stored) and rate == 0.0)):
        return result(False, f"attribute `decay_rate` {stored!r} 1/s is not the smallest verified box rate {rate!r} 1/s")
    cert.decay_rate = float(rate)
    complete = exact_cov == 1
    if not complete:
        c = {st: sum(1 for b in cert.boxes if b.status == st)
             for st in ("certified", "refuted", "undecided", "pending")}
        cert.reason = (f"partial: exactly verified boxes cover a volume fraction {float(exact_cov):.6g} of the "
                       f"ranges ({c['certified']} certified, {c['refuted']} refuted, {c['undecided']} undecided, "
                       f"{c['pending']} pending); the claim holds for theta in the certified boxes only")
    return result(True, "", complete)


#: The coverage certificate kind (``certify.kinds.KINDS``).
COVER = Kind(KIND, CoverCertificate._DATASETS, _verify_cover, CoverCertificate, describe_cover)
