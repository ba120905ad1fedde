r"""Exact region-of-attraction analysis of a certificate: which steps from rest it proves to converge.

An exactly verified Lyapunov certificate proves that every sublevel set
``Omega_c = {e : e^T P e <= c}`` *inside* the validity region is forward invariant and
lies in the region of attraction of the equilibrium (Boyd, El Ghaoui, Feron &
Balakrishnan 1994, *Linear Matrix Inequalities in System and Control Theory*, SIAM,
Sec. 5.2). :func:`analyze` applies the exact box bounds of :mod:`certify.bounds` to a
common-P (``cqlf``) certificate or to every certified box of a coverage certificate
(``pdlf-cover``) and says whether the numbers are a proof (``docs/roa.md``).

Validity of the claim
---------------------
:func:`analyze` marks a result ``proof = True`` only if the certificate is exactly
verified (``status == "certified"`` after :func:`certify.load`), its
preset is ``physical`` and, for a common P, its stored vertices are bit-identical
to :func:`certify.model.tsmodel.qft_vertices` rebuilt from the recorded box, region,
preset, base parameters and controller. With the ``paper`` preset the numbers
are computed but are **not** a proof (the printed sector values of Eq. 61 do not
bound z1, z2 on the region).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from hsim.model import params as _hp
from hsim.model.controller import Controller as _Controller

from certify.bounds import BoxBound, cqlf_box_bound, pdlf_box_bound, quadratic_step_bound
from certify.exact.checks import verify_cqlf
from certify.exact.dyadic import ceil_float, floor_float
from certify.model.sector import Region

__all__ = ["RoaAnalysis", "analyze", "check_trajectory", "SCOPE", "NOT_A_PROOF"]

#: What a certified result proves (printed by the command and stored in reports).
SCOPE = ("proven for the REDUCED model (Eq. 11: P_L form, hsim model 'reduced', orifice law of hsim.model.valve with "
         "the recorded base parameters) closed by the recorded controller, for every CONSTANT parameter vector in the box, "
         "started from rest (x_p = v_p = P_L = x_v = v_v = 0, controller states 0) with the step x_pd: "
         "the error stays in {e^T P e <= V(e0)} (P = P(theta) for a coverage certificate), a subset of "
         "{e^T P e <= c*} inside the validity region "
         "(lo <= x_p <= hi, |P_L| <= f P_s), and converges to the equilibrium. NOT proven: the full model "
         "(Eq. 52), time-varying parameters, parameters outside the box, other initial states, "
         "global stability")
#: Why a paper-preset result is not a proof.
_PAPER_REASON = ("the printed sector values of Eq. 61 do not bound z1, z2 over the validity region, so the T-S "
                 "model is not an exact representation of the physics")
NOT_A_PROOF = "NOT A PROOF: the paper preset uses sector values that are not valid: " + _PAPER_REASON


def _region_of(obj) -> Region:
    """Region from a Region, a dict ``{"xp", "pl_frac"}``, a sector dict with ``region``, or ``.region``."""
    if isinstance(obj, Region):
        return obj
    if isinstance(obj, dict):
        if "region" in obj:
            return _region_of(obj["region"])
        if "xp" in obj and "pl_frac" in obj:
            return Region(xp=tuple(obj["xp"]), pl_frac=float(obj["pl_frac"]))
    reg = getattr(obj, "region", None)
    if reg is not None:
        return _region_of(reg)
    raise ValueError(f"cannot read a validity region (x_p range and pl_frac) from {obj!r}")


def _ordered(ranges) -> dict:
    """name -> (lo, hi) floats, in :data:`hsim.model.params.UNCERTAIN` order (other names after)."""
    r = dict(ranges)
    names = [n for n in _hp.UNCERTAIN if n in r] + [n for n in r if n not in _hp.UNCERTAIN]
    return {n: (float(r[n][0]), float(r[n][1])) for n in names}


def _base_of(cert, base):
    """The fixed parameters: given, else recorded in the certificate; a certificate without them fails closed."""
    if base is not None:
        return base, "given"
    rec = getattr(cert, "base", None)
    if isinstance(rec, _hp.Params):
        return rec, "recorded in the certificate"
    raise ValueError("roa: the certificate records no fixed parameters (`base`); pass base=")


def _controller_of(cert, controller):
    if controller is not None:
        return controller, "given"
    rec = getattr(cert, "controller", None)
    if isinstance(rec, _Controller):
        return rec, "recorded in the certificate"
    raise ValueError("roa: the certificate records no controller; pass controller=")


@dataclass
class RoaAnalysis:
    """Exact region-of-attraction data of one certificate (:func:`analyze`).

    Attributes
    ----------
    kind : str
        ``"cqlf"`` or ``"pdlf-cover"``.
    boxes : list of certify.bounds.BoxBound
        One per (certified) parameter box; the worst case is over all of them.
    region : Region
    ranges : dict
        The full parameter box name -> (lo, hi) (SI).
    A : float
        Piston area [m^2].
    preset : str
    proof : bool
        True iff a ``certified`` step is a proof (see :data:`SCOPE`): the certificate is
        exactly verified, preset ``physical``, model check passed, full coverage.
    reasons : list of str
        Why ``proof`` is False (empty otherwise).
    notes : list of str
        Provenance (model check, base parameters, controller).
    coverage : float
        Fraction of the parameter box covered by certified boxes (1 for a common P).
    P : ndarray or None
        The common P (``cqlf``).
    base : hsim.model.params.Params
    """

    kind: str
    boxes: list
    region: Region
    ranges: dict
    A: float
    preset: str
    proof: bool
    reasons: list
    notes: list
    coverage: float = 1.0
    P: np.ndarray | None = None
    base: object = None
    controller: object = None
    decay_rate: float = float("nan")
    source: str = ""

    def ok(self, x_pd) -> bool:
        """Exact: is the step ``x_pd`` [m] inside the certified sublevel set on every box?"""
        return bool(self.boxes) and all(b.ok(x_pd) for b in self.boxes)

    def c_star_exact(self, x_pd) -> Fraction:
        """Worst case over the boxes of ``c*(x_pd)`` (exact for a common P, a lower bound for a cover)."""
        return min(b.c_star(x_pd) for b in self.boxes)

    def c_star(self, x_pd) -> float:
        """:meth:`c_star_exact` rounded down to a float."""
        return floor_float(self.c_star_exact(x_pd))

    def v0(self, x_pd) -> float:
        """Worst-case ``V(e0)`` over the boxes, rounded up (an upper bound for a cover)."""
        return ceil_float(max(b.v0(x_pd) for b in self.boxes))

    def max_step(self, direction: int = 1) -> float:
        """Largest certified ``|x_pd|`` [m] in ``direction`` over all boxes (rounded down)."""
        if not self.boxes:
            return 0.0
        return min(b.max_step(direction) for b in self.boxes)

    def limiting_box(self, direction: int = 1) -> BoxBound:
        return min(self.boxes, key=lambda b: b.max_step(direction))

    def quadratic_bound(self, direction: int = 1) -> float:
        return quadratic_step_bound(self.region, self.ranges, self.A, direction)

    def theta_ok(self, theta, x_pd) -> bool:
        """Exact decision for one parameter point (``theta`` name -> value, SI)."""
        pt = {n: (float(theta[n]), float(theta[n])) for n in theta}
        if self.kind == "cqlf":
            return cqlf_box_bound(self.P, region=self.region, ranges=pt, A=self.A).ok(x_pd)
        return self.box_for(theta).ok(x_pd)

    def box_for(self, theta) -> BoxBound:
        for b in self.boxes:
            if all(lo <= float(theta[n]) <= hi for n, (lo, hi) in b.bounds.items() if n in theta):
                return b
        raise ValueError(f"theta {dict(theta)} lies in no certified box")

    def report(self, x_pd=None, direction: int = 1) -> dict:
        """JSON-ready summary: ``c_star``, ``max_step``, ``certified`` and the supporting numbers.

        With ``x_pd`` [m]: whether that step is certified, ``c_star`` = worst-case c*(x_pd),
        ``V0`` = worst-case V(e0). Without: ``certified`` is whether some step > 0 is
        certified, and ``c_star`` / ``V0`` are taken at ``x_pd = max_step``.
        ``certified`` is True only if ``proof`` is True.
        """
        ms = self.max_step(direction if x_pd is None else (1 if float(x_pd) >= 0 else -1))
        if x_pd is None:
            at = direction * ms
            inside = ms > 0.0
        else:
            at = float(x_pd)
            inside = self.ok(at)
        binding = None
        if self.boxes:
            lb = min(self.boxes, key=lambda b: float(b.c_star(at)) if at else 0.0)
            c = lb.binding(at)
            binding = {"face": c.face, "theta": c.theta, "box": lb.label}
        out = {
            "c_star": self.c_star(at) if self.boxes else 0.0,
            "max_step": ms,
            "certified": bool(inside and self.proof),
            "x_pd": at,
            "step_inside_sublevel_set": bool(inside),
            "V0": self.v0(at) if self.boxes else None,
            "binding": binding,
            "max_step_negative": self.max_step(-1),
            "quadratic_bound": self.quadratic_bound(1 if at >= 0 else -1),
            "proof": self.proof,
            "reasons": list(self.reasons),
            "scope": SCOPE if self.proof else (NOT_A_PROOF if self.preset == "paper" else
                                               "not a proof: " + "; ".join(self.reasons)),
            "kind": self.kind,
            "preset": self.preset,
            "region": self.region.to_dict(),
            "ranges": {k: [float(v[0]), float(v[1])] for k, v in self.ranges.items()},
            "coverage": self.coverage,
            "over_certified_boxes_only": bool(self.coverage < 1.0),
            "n_boxes": len(self.boxes),
            "decay_rate": self.decay_rate,
            "notes": list(self.notes),
        }
        return out


def _rebuild_check(cert, base, controller):
    """The model check of :func:`certify.model.rebuild.check` (the vertices are what the recipe builds), for a
    given base / controller that they are the recorded ones, and the exact check of P (Eq. 32 with the
    rounding margin) on those vertices - an in-memory certificate is never taken on its word."""
    from certify.certificate import loop_mismatch
    from certify.model.rebuild import check

    _, radius, why = check(cert)
    if why:
        return False, why
    diff = loop_mismatch(cert, base, controller)
    if diff:
        return False, "the given loop differs from the certificate's: " + "; ".join(diff)
    try:
        ver = verify_cqlf(cert.P, cert.vertices, symmetrize=False, radius=radius)
    except ValueError as exc:
        return False, f"P cannot be checked: {exc}"
    if not ver.ok:
        return False, f"P fails the exact check with the rounding margin: {ver.reason}"
    return True, ("vertices rebuilt from the recorded recipe (box, region, preset, base, controller) match bit for "
                  "bit; P re-verified exactly (Eq. 32, rounding margin)")


def analyze(cert, *, base=None, controller=None) -> RoaAnalysis:
    """Exact ROA analysis of a certificate (a path, a ``cqlf`` Certificate or a coverage object).

    Parameters
    ----------
    cert : str, path, certify.certificate.Certificate or coverage object
        A path is loaded with :func:`certify.load` (which re-verifies it).
        A coverage object (kind ``"pdlf-cover"``) offers ``.boxes`` (each with
        ``.bounds``, ``.status``, ``.P0``, ``.Pk``), ``.P(theta)``, ``.sector`` (region),
        ``.ranges`` and ``.coverage``.
    base : hsim.model.params.Params, optional
        Fixed parameters (piston area A [m^2], P_r [Pa]); default: recorded in the
        certificate, else nominal.
    controller : hsim.model.controller.Controller, optional
        For the model check of a common P; default recorded, else Eq. 53.

    Returns
    -------
    RoaAnalysis

    Raises
    ------
    ValueError
        Unsupported model or kind, or malformed data.
    """
    source = ""
    if isinstance(cert, (str, bytes)) or hasattr(cert, "__fspath__"):
        source = str(cert)
        from certify.kinds import load
        cert = load(cert)
    kind = getattr(cert, "kind", None)
    if kind == "pdlf-cover" or hasattr(cert, "boxes"):
        return _analyze_cover(cert, base=base, source=source)
    if kind != "cqlf":
        raise ValueError(f"roa: certificate kind must be 'cqlf' or 'pdlf-cover', got {kind!r}")
    if cert.model != "qft":
        raise ValueError(f"roa: only the QFT loop (model 'qft') has the Eq. 64 geometry, got model {cert.model!r}")
    reasons, notes = [], []
    region = _region_of(cert.sector)
    base, how = _base_of(cert, base)
    notes.append(f"base parameters: {how} (A = {base.A!r} m^2)")
    ctrl, how_c = _controller_of(cert, controller)
    notes.append(f"controller: {how_c}")
    ranges = _ordered(cert.ranges)
    if cert.status != "certified":
        reasons.append(f"certificate status is {cert.status!r}, not 'certified'"
                       + (f" ({cert.reason})" if cert.reason else ""))
    if cert.preset != "physical":
        reasons.append(f"preset {cert.preset!r}: " + _PAPER_REASON)
    ok_model, msg = _rebuild_check(cert, base, ctrl)
    notes.append("model check: " + msg)
    if not ok_model:
        reasons.append("model check failed: " + msg)
    P = np.asarray(cert.P, dtype=np.float64)
    boxes = []
    if np.all(np.isfinite(P)):
        try:
            boxes = [cqlf_box_bound(P, region=region, ranges=ranges, A=base.A, label="common P")]
        except ValueError as exc:
            reasons.append(f"P unusable: {exc}")
    else:
        reasons.append("P is not finite (no Lyapunov matrix)")
    return RoaAnalysis(kind="cqlf", boxes=boxes, region=region, ranges=ranges, A=base.A, preset=cert.preset,
                       proof=not reasons, reasons=reasons, notes=notes, coverage=1.0, P=P, base=base,
                       controller=ctrl, decay_rate=float(cert.decay_rate), source=source)


def _analyze_cover(cover, *, base=None, source=""):
    reasons, notes = [], []
    reg = getattr(cover, "region", None)
    region = _region_of(reg if isinstance(reg, Region) else cover.sector)
    base, how = _base_of(cover, base)
    notes.append(f"base parameters: {how} (A = {base.A!r} m^2, P_r = {base.Pr!r} Pa)")
    ranges = _ordered(cover.ranges)
    preset = str(cover.preset)
    if not getattr(cover, "verified", False):
        reasons.append("coverage certificate was not re-verified (load it with certify.load)")
    if cover.status != "certified":
        reasons.append(f"coverage certificate status is {cover.status!r}" + (f" ({cover.reason})" if cover.reason
                                                                               else ""))
    if preset != "physical":
        reasons.append(f"preset {preset!r}: " + _PAPER_REASON)
    coverage = float(cover.coverage)
    boxes, skipped = [], 0
    P_of = getattr(cover, "P", None)
    for i, box in enumerate(cover.boxes):
        if box.status != "certified":
            skipped += 1
            continue
        bounds = {n: tuple(map(float, box.bounds.get(n, ranges[n]))) for n in _hp.UNCERTAIN}
        boxes.append(pdlf_box_bound(box.P0, box.Pk, bounds, region=region, A=base.A, Pr=base.Pr,
                                    label=f"box {i}", check=P_of if callable(P_of) else None))
    if skipped or coverage < 1.0:
        reasons.append(f"coverage {coverage:.6g} < 1 ({skipped} box(es) not certified): the worst case is over the "
                       "certified boxes only")
    if not boxes:
        reasons.append("no certified box")
    notes.append("per box: V(e0) bounded over (phi corners) x (kappa ends); x_p faces with c^T P^-1 c maximized "
                 "over phi corners (convex); P_L faces per phi corner with that corner's c^T P^-1 c, P_s and kappa "
                 "(concave along every coordinate): sufficient conditions")
    return RoaAnalysis(kind="pdlf-cover", boxes=boxes, region=region, ranges=ranges, A=base.A, preset=preset,
                       proof=not reasons, reasons=reasons, notes=notes, coverage=coverage, P=None, base=base,
                       decay_rate=float(getattr(cover, "decay_rate", float("nan"))), source=source)


def check_trajectory(P, traj, *, x_pd, k, A, region: Region, Ps: float, c_star: float | None = None) -> dict:
    """V(t) = e^T P e along a simulated trajectory (reduced model) and region containment (float, no proof).

    Parameters
    ----------
    P : (n, n) array
    traj : hsim.simulation.Trajectory
        Reduced-model step response (state order of :mod:`hsim.model.closed_loop`).
    x_pd, k, A, Ps : float
        Step [m], stiffness [N/m], area [m^2], supply pressure [Pa] of the run.
    region : Region
    c_star : float, optional
        Level of the certified sublevel set.

    Returns
    -------
    dict
        ``V`` (array), ``max_rel_increase`` (max over steps of ``(V_{i+1} - V_i) / V_0``),
        ``inside_region`` (bool: every output point in the region), ``max_V_over_c`` (if c_star).
    """
    from certify.model.tsmodel import equilibrium

    x = np.asarray(traj.x, dtype=np.float64)
    xeq = equilibrium(x_pd, k, A, x.shape[1] - 5)
    E = x - xeq
    V = np.einsum("ti,ij,tj->t", E, np.asarray(P, dtype=np.float64), E)
    inc = np.diff(V) / V[0] if V.size > 1 and V[0] > 0 else np.zeros(0)
    inside = bool(np.all((x[:, 0] >= region.xp[0]) & (x[:, 0] <= region.xp[1])
                         & (np.abs(x[:, 2]) <= region.pl_frac * Ps)))
    out = {"V": V, "max_rel_increase": float(inc.max()) if inc.size else 0.0, "inside_region": inside,
           "status": traj.status}
    if c_star is not None:
        out["max_V_over_c"] = float(V.max() / c_star) if c_star > 0 else math.inf
    return out
