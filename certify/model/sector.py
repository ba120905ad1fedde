"""Validity region and sector bounds of the T-S model (Eqs. 13-22, 27-28, 61).

The nonlinearity of the reduced actuator model (Eq. 11) is confined to the
P_L equation, ``P_L' = z1 z2 x_v - A1 z2 v_p`` (Eq. 12), with the valve gain
``z1`` (Eq. 13a) and the hydraulic stiffness ``z2`` (Eq. 13b). Both are taken
from :mod:`hsim.model.valve` - the only definitions of these functions in the project.
The sector nonlinearity approach writes each of them, inside a validity
:class:`Region`, as a convex combination of its extremes::

    z1 = G1 g1 + G2 g2,   g1 = max z1, g2 = min z1          (Eqs. 14-16)
    z2 = H1 h1 + H2 h2,   h1 = max z2, h2 = min z2          (Eqs. 18-20)

and an uncertain constant parameter ``k`` in ``[k2, k1]`` the same way
(``k = S1 k1 + S2 k2``, Eqs. 27-28): the generic mechanism is :class:`Premise`.

The extremes are found by an extremum analysis (:func:`sector_bounds`), not by
assuming where they lie:

* ``z1`` is ``sqrt`` (monotone) of an argument that is affine in
  ``(P_s, P_L)`` for each sign of ``x_v``; over the polygon
  ``P_s in [P_s,min, P_s,max]``, ``|P_L| <= f P_s`` its extremes are at the
  polygon's vertices (4 vertices x 2 signs = 8 candidates).
* ``z2`` is linear in ``beta`` (positive coefficient) and convex in ``x_p``
  (each term ``1/V`` is convex for ``V > 0``): its minimum over an interval is
  at the stationary point ``x*`` (Eq. 21b) clipped to the interval, its maximum
  at an interval end.

Eq. 21a as printed, ``dz2/dx_p = A1/V1^2 + alpha^2 A2/V2^2``, is a sum of
positive terms that never vanishes; the correct derivative is
``-beta A1/V1^2 + alpha^2 beta A2/V2^2`` (the ``der`` output of
:func:`hsim.model.valve.z2`), whose root is the printed ``x*`` of Eq. 21b. See
:func:`eq21_check`. The printed values of Eq. 61 are audited by
:func:`eq61_check` and :func:`compare_presets`.

All quantities are SI: pressures [Pa], positions [m], volumes [m^3], bulk
modulus [Pa], z1 [m^2/s], z2 [Pa/m^3].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from hsim.model import params as _hp
from hsim.model.valve import z1 as _z1
from hsim.model.valve import z2 as _z2

__all__ = [
    "Region", "Premise", "SectorBounds", "sector_bounds", "compare_presets",
    "z2_stationary_point", "eq21_check", "eq61_check", "PAPER_EQ61", "PRESETS",
]

#: Sector bounds printed in Eq. 61 (g [m^2/s], h [Pa/m^3]).
PAPER_EQ61 = {"g1": 2.287, "g2": 0.881, "h1": 5.233e12, "h2": 5.163e12}

#: Known presets of :func:`sector_bounds`.
PRESETS = ("physical", "paper")


def _finite_float(name: str, value, unit: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"`{name}` must be a real number [{unit}], got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a real number [{unit}], got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"`{name}` must be finite [{unit}], got {value!r}")
    return v


# ---------------------------------------------------------------------------
# Validity region

@dataclass(frozen=True)
class Region:
    """Validity region of the T-S representation.

    Parameters
    ----------
    xp : (float, float)
        Piston position interval ``(lo, hi)`` [m] (``x_p = 0`` is mid-stroke);
        Sec. 3.3 uses ``(-0.05, 0.05)``.
    pl_frac : float
        Load-pressure fraction f [-]: ``|P_L| <= f P_s``; the paper uses 2/3.
        Must satisfy ``0 < f < 1`` (``f >= 1`` makes the orifice pressure drop
        ``P_s - |P_L|`` under the square root of z1 non-positive).

    Raises
    ------
    ValueError
        Non-finite values, ``lo >= hi``, or ``pl_frac`` outside ``(0, 1)``. The
        parameter-dependent rules (inside the stroke, positive chamber volumes)
        are checked by :meth:`check`.
    """

    xp: tuple[float, float] = (-0.05, 0.05)
    pl_frac: float = 2.0 / 3.0

    def __post_init__(self):
        try:
            lo, hi = self.xp
        except (TypeError, ValueError):
            raise ValueError(f"`xp` must be a pair (lo, hi) [m], got {self.xp!r}") from None
        lo = _finite_float("xp", lo, "m")
        hi = _finite_float("xp", hi, "m")
        if not lo < hi:
            raise ValueError(f"`xp` must satisfy lo < hi [m], got ({lo!r}, {hi!r})")
        f = _finite_float("pl_frac", self.pl_frac, "-")
        if not 0.0 < f < 1.0:
            raise ValueError(
                f"`pl_frac` must satisfy 0 < pl_frac < 1 [-] (pl_frac >= 1 makes the orifice "
                f"pressure drop P_s - |P_L| under the square root of z1 negative), got {self.pl_frac!r}")
        object.__setattr__(self, "xp", (lo, hi))
        object.__setattr__(self, "pl_frac", f)

    def check(self, params) -> None:
        """Check the region against actuator parameters.

        Parameters
        ----------
        params : hsim.model.params.Params
            Uses ``L`` [m], ``A1``, ``A2`` [m^2], ``V01``, ``V02`` [m^3].

        Raises
        ------
        ValueError
            ``xp`` not inside the stroke ``[-L/2, L/2]``, or a chamber volume
            ``V1 = V01 + A1 x_p``, ``V2 = V02 - A2 x_p`` not positive on ``xp``.
        """
        lo, hi = self.xp
        half = 0.5 * params.L
        if lo < -half or hi > half:
            raise ValueError(
                f"`xp` must lie inside the stroke [-L/2, L/2] = [{-half!r}, {half!r}] [m], got ({lo!r}, {hi!r})")
        v1 = params.V01 + params.A1 * lo
        v2 = params.V02 - params.A2 * hi
        if not v1 > 0.0:
            raise ValueError(
                f"`xp` must keep the chamber volume V1 = V01 + A1 x_p positive [m^3]; "
                f"at x_p = {lo!r} m it is {v1!r}")
        if not v2 > 0.0:
            raise ValueError(
                f"`xp` must keep the chamber volume V2 = V02 - A2 x_p positive [m^3]; "
                f"at x_p = {hi!r} m it is {v2!r}")

    def contains(self, xp: float, PL: float, Ps: float) -> bool:
        """Whether ``x_p`` [m] and ``P_L`` [Pa] lie in the region for supply pressure ``Ps`` [Pa]."""
        return bool(self.xp[0] <= xp <= self.xp[1] and abs(PL) <= self.pl_frac * Ps)

    def to_dict(self) -> dict:
        """``{"xp": [lo, hi], "pl_frac": f}`` for recording in certificates."""
        return {"xp": [self.xp[0], self.xp[1]], "pl_frac": self.pl_frac}


# ---------------------------------------------------------------------------
# Generic two-vertex premise (Eqs. 14-15, 18-19, 27-28)

@dataclass(frozen=True)
class Premise:
    """A scalar premise variable written as a convex combination of two vertices.

    ``phi(v) = w1 phi(hi) + w2 phi(lo)`` with ``w1 + w2 = 1`` and (Eq. 28)::

        w1 = (phi(v) - phi(lo)) / (phi(hi) - phi(lo)),   w2 = (phi(hi) - phi(v)) / (phi(hi) - phi(lo))

    where ``phi`` is the identity, or ``1/v`` if ``reciprocal`` (used for the
    mass, which enters the model as ``1/m``: then ``w1`` is affine in ``1/m``).
    Index 1 is always the vertex of the maximum ``hi`` of the *parameter*
    (Eqs. 15, 19, 28: ``S1 = (k - k2)/(k1 - k2)`` is the weight of
    ``k1 = k_max``); for a reciprocal premise that vertex carries the smallest
    ``phi = 1/hi``.

    Parameters
    ----------
    name : str
        Name of the variable (for messages).
    lo, hi : float
        Interval ``[lo, hi]`` in the variable's unit; ``lo <= hi``; ``lo > 0``
        if ``reciprocal``.
    reciprocal : bool
        Interpolate in ``1/v`` instead of ``v``.
    """

    name: str
    lo: float
    hi: float
    reciprocal: bool = False

    def __post_init__(self):
        lo = _finite_float(f"{self.name}.lo", self.lo, "-")
        hi = _finite_float(f"{self.name}.hi", self.hi, "-")
        if not lo <= hi:
            raise ValueError(f"range of `{self.name}` must have lo <= hi, got [{lo!r}, {hi!r}]")
        if self.reciprocal and not lo > 0.0:
            raise ValueError(f"range of `{self.name}` must be positive for a 1/{self.name} premise, got [{lo!r}, {hi!r}]")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def degenerate(self) -> bool:
        return self.lo == self.hi

    @property
    def values(self) -> tuple[float, float]:
        """Parameter values at vertex 1 and vertex 2: ``(hi, lo)``."""
        return self.hi, self.lo

    @property
    def coordinates(self) -> tuple[float, float]:
        """Premise coordinates ``(phi(hi), phi(lo))`` at vertex 1 and 2 (``1/v`` if reciprocal)."""
        return self.phi(self.hi), self.phi(self.lo)

    def phi(self, value: float) -> float:
        """The premise coordinate of ``value``: ``value`` or ``1/value``."""
        return 1.0 / value if self.reciprocal else value

    def weights(self, value) -> tuple[float, float]:
        """Membership grades ``(w1, w2)`` of ``value`` (w1: vertex of the maximum).

        Inside ``[lo, hi]`` both are in ``[0, 1]``; outside, one of them leaves
        ``[0, 1]`` (the identity ``phi(v) = w1 phi(hi) + w2 phi(lo)`` still holds
        but is no longer a convex combination). A degenerate interval gives
        ``(1, 0)`` for ``value == lo``.

        Raises
        ------
        ValueError
            Non-finite value; a value other than ``lo`` for a degenerate interval
            (no weights can represent it).
        """
        v = _finite_float(self.name, value, "-")
        if self.degenerate:
            if v != self.lo:
                raise ValueError(
                    f"`{self.name}` = {v!r} cannot be represented by the degenerate range "
                    f"[{self.lo!r}, {self.hi!r}]")
            return 1.0, 0.0
        if self.reciprocal and not v > 0.0:
            raise ValueError(f"`{self.name}` must be positive for a 1/{self.name} premise, got {v!r}")
        p1, p2 = self.coordinates
        pv = self.phi(v)
        den = p1 - p2
        return (pv - p2) / den, (p1 - pv) / den

    def to_dict(self) -> dict:
        return {"name": self.name, "lo": self.lo, "hi": self.hi, "reciprocal": self.reciprocal}


# ---------------------------------------------------------------------------
# Sector bounds

@dataclass(frozen=True)
class SectorBounds:
    """Sector bounds of z1 and z2 over an uncertainty box and a validity region.

    Attributes
    ----------
    g1, g2 : float
        Max and min of z1 [m^2/s].
    h1, h2 : float
        Max and min of z2 [Pa/m^3].
    g1_at, g2_at : tuple of dict
        Points attaining g1 / g2 among the candidates, each
        ``{"Ps" [Pa], "PL" [Pa], "sgn_xv" (+1/-1)}`` (ties listed); empty for the
        ``paper`` preset.
    h1_at, h2_at : tuple of dict
        Points attaining h1 / h2, each ``{"beta" [Pa], "xp" [m]}``.
    preset : str
        ``"physical"`` or ``"paper"``.
    region : Region
    ranges : dict
        The uncertainty box name -> (lo, hi) (SI).
    notes : tuple of str
        Findings recorded while computing the bounds (e.g. Eq. 21a).
    """

    g1: float
    g2: float
    h1: float
    h2: float
    g1_at: tuple = ()
    g2_at: tuple = ()
    h1_at: tuple = ()
    h2_at: tuple = ()
    preset: str = "physical"
    region: Region = field(default_factory=Region)
    ranges: dict = field(default_factory=dict)
    notes: tuple = ()

    def premises(self) -> tuple[Premise, Premise]:
        """``(Premise("z1", g2, g1), Premise("z2", h2, h1))``: memberships G_i, H_j."""
        return Premise("z1", self.g2, self.g1), Premise("z2", self.h2, self.h1)

    def to_dict(self) -> dict:
        """Plain-data form (region, g/h values, extremizers, preset, notes)."""
        return {
            "preset": self.preset,
            "region": self.region.to_dict(),
            "g1": self.g1, "g2": self.g2, "h1": self.h1, "h2": self.h2,
            "g1_at": [dict(p) for p in self.g1_at], "g2_at": [dict(p) for p in self.g2_at],
            "h1_at": [dict(p) for p in self.h1_at], "h2_at": [dict(p) for p in self.h2_at],
            "ranges": {k: [v[0], v[1]] for k, v in self.ranges.items()},
            "notes": list(self.notes),
        }


def _z1_value(base, PL: float, sgn_xv: float, Ps: float) -> float:
    return _z1(float(PL), float(sgn_xv), float(Ps), base.Pr, base.Kv, base.w, base.alpha, base.p_lam)[0]


def _z2_value(base, xp: float, beta: float) -> float:
    return _z2(float(xp), float(beta), base.V01, base.V02, base.A1, base.A2)[0]


def z2_stationary_point(base=None) -> float:
    """Stationary point x* [m] of z2 (Eq. 21b): root of the corrected Eq. 21a.

    ``dz2/dx_p = -beta A1/V1^2 + alpha^2 beta A2/V2^2 = 0`` with ``V1, V2 > 0``
    gives ``V2 = alpha^(3/2) V1`` and::

        x* = (V02 - alpha^(3/2) V01) / (A2 + alpha^(3/2) A1)

    (0 for a symmetric double-rod actuator). z2 is convex on the physical
    interval, so x* is its minimizer there.
    """
    base = _hp.nominal() if base is None else base
    a32 = base.alpha ** 1.5
    return (base.V02 - a32 * base.V01) / (base.A2 + a32 * base.A1)


def _unique(values):
    out = []
    for v in values:
        if v not in out:
            out.append(v)
    return out


def _extremes(cands):
    """(max, argmax tuple, min, argmin tuple) of a list of (value, point)."""
    vals = [c[0] for c in cands]
    vmax, vmin = max(vals), min(vals)
    return (vmax, tuple(p for v, p in cands if v == vmax),
            vmin, tuple(p for v, p in cands if v == vmin))


def _z1_points(ps_range):
    """Candidate points of the z1 extremes: ``(P_s, s, sgn x_v)`` with ``P_L = s f P_s`` (polygon vertices)."""
    return [(Ps, s, sg) for Ps in _unique(ps_range) for s in (-1.0, 1.0) for sg in (1.0, -1.0)]


def _z1_candidates(base, ps_range, f):
    cands = []
    for Ps, s, sg in _z1_points(ps_range):
        PL = s * f * Ps
        cands.append((_z1_value(base, PL, sg, Ps), {"Ps": Ps, "PL": PL, "sgn_xv": sg}))
    return cands


def _z2_points(base, xp_range):
    """Candidate x_p of the z2 extremes: the interval ends and, if inside, the stationary point (None)."""
    lo, hi = xp_range
    xstar = z2_stationary_point(base)
    return [lo, hi] + ([None] if lo < xstar < hi else [])


def _z2_candidates(base, beta_range, xp_range):
    xstar = z2_stationary_point(base)
    cands = []
    for beta in _unique(beta_range):
        for x in _z2_points(base, xp_range):
            x = xstar if x is None else x
            cands.append((_z2_value(base, x, beta), {"beta": beta, "xp": x}))
    return cands


_EQ21_NOTE = ("Eq. 21a as printed (dz2/dx_p = A1/V1^2 + alpha^2 A2/V2^2) is a sum of positive terms and "
              "never vanishes; the correct derivative is -beta A1/V1^2 + alpha^2 beta A2/V2^2, whose root "
              "is the x* printed in Eq. 21b (used here, clipped to the region)")


def sector_bounds(ranges, region: Region = Region(), *, base=None, preset: str = "physical") -> SectorBounds:
    """Sector bounds g1, g2 (of z1) and h1, h2 (of z2).

    Parameters
    ----------
    ranges : str, path or mapping
        Uncertainty box, anything :func:`hsim.model.params.ranges` accepts
        (``"table3"``, ``"table4"``, TOML file, mapping name -> (lo, hi) [SI]).
        Only ``Ps`` [Pa] and ``beta`` [Pa] affect the bounds.
    region : Region
        ``x_p`` interval [m] and ``|P_L| <= pl_frac * P_s``.
    base : hsim.model.params.Params, optional
        Fixed parameters (``Kv, w, alpha, Pr, p_lam, A, V01, V02, L``); default
        :func:`hsim.model.params.nominal`.
    preset : {"physical", "paper"}
        ``"physical"``: extremes of z1 over ``P_s`` in its range, ``|P_L| <= f P_s``
        and both signs of ``x_v`` (8 polygon-vertex candidates), and of z2 over
        ``beta`` in its range and ``x_p`` in ``region.xp`` (interval ends and the
        stationary point x* if inside). ``"paper"``: the values printed in
        Eq. 61, regardless of ``ranges`` (which are still recorded).

    Returns
    -------
    SectorBounds

    Raises
    ------
    ValueError
        Unknown preset; bad ranges; region outside the stroke or with a
        non-positive chamber volume; a region whose z1 square-root argument is
        not positive at some polygon vertex (e.g. ``pl_frac >= alpha`` for a
        single-rod actuator, or ``P_r`` too large).
    """
    if preset not in PRESETS:
        raise ValueError(f"`preset` must be one of {PRESETS}, got {preset!r}")
    if not isinstance(region, Region):
        raise ValueError(f"`region` must be a certify.model.sector.Region, got {region!r}")
    base = _hp.nominal() if base is None else base
    box = _hp.ranges(ranges, base=base)
    region.check(base)
    f = region.pl_frac
    # z1 must be positive (orifice pressure drop > 0) on the whole polygon: z1 is a
    # monotone function of an affine argument, so checking the vertices suffices.
    zc = _z1_candidates(base, box["Ps"], f)
    for val, pt in zc:
        if not val > 0.0:
            raise ValueError(
                f"`pl_frac` = {f!r} [-] makes the orifice pressure drop under the square root of z1 "
                f"non-positive at P_s = {pt['Ps']!r} Pa, P_L = {pt['PL']!r} Pa, sgn(x_v) = {pt['sgn_xv']:+.0f} "
                f"(alpha = {base.alpha!r}, P_r = {base.Pr!r} Pa); it must satisfy pl_frac < min(1, alpha) "
                f"(and P_r small enough)")
    if preset == "paper":
        return SectorBounds(preset="paper", region=region, ranges=box, notes=(_EQ21_NOTE,), **PAPER_EQ61)
    g1, g1_at, g2, g2_at = _extremes(zc)
    h1, h1_at, h2, h2_at = _extremes(_z2_candidates(base, box["beta"], region.xp))
    return SectorBounds(g1=g1, g2=g2, h1=h1, h2=h2, g1_at=g1_at, g2_at=g2_at, h1_at=h1_at, h2_at=h2_at,
                        preset="physical", region=region, ranges=box, notes=(_EQ21_NOTE,))


# ---------------------------------------------------------------------------
# Audit helpers: Eq. 21 and Eq. 61

def eq21_check(base=None, region: Region = Region()) -> dict:
    """Check Eqs. 21-22 against the correct derivative of z2.

    Returns
    -------
    dict
        ``x_star`` [m] (Eq. 21b), ``dz2_at_x_star`` (correct derivative from
        :func:`hsim.model.valve.z2` at x*, ~0) [Pa/m^4], ``dz2_scale`` (size of its two
        terms, for a relative test), ``printed_21a_min`` (the printed expression
        ``beta (A1/V1^2 + alpha^2 A2/V2^2)`` minimized over ``region.xp``:
        positive, so it has no root), ``z2_at_x_star`` and ``z2_21b_printed``
        (the printed closed form of z2(x*), consistent), ``eq21c_volume_V2``
        (V2 at the Eq. 21c root: the root of ``V2 = -alpha^(3/2) V1``, a
        negative volume, or ``None`` if the root is at infinity), ``eq22_V2_at_L``
        (V2 at the Eq. 22b boundary ``x_p = L``, not positive for Table 3: the
        paper's Section 2 uses a stroke ``[0, L]`` inconsistent with the
        mid-stroke origin of Sec. 3.3) and ``findings`` (list of str).
    """
    base = _hp.nominal() if base is None else base
    beta = base.beta
    A1, A2, V01, V02, alpha = base.A1, base.A2, base.V01, base.V02, base.alpha
    xs = z2_stationary_point(base)
    val, der = _z2(xs, beta, V01, V02, A1, A2)
    V1, V2 = V01 + A1 * xs, V02 - A2 * xs
    scale = beta * A1 / V1 ** 2 + alpha ** 2 * beta * A2 / V2 ** 2

    def printed_21a(x):
        return beta * (A1 / (V01 + A1 * x) ** 2 + alpha ** 2 * A2 / (V02 - A2 * x) ** 2)

    xg = np.linspace(region.xp[0], region.xp[1], 201)
    printed_min = float(min(printed_21a(x) for x in xg))
    a32 = alpha ** 1.5
    z21b = (beta * A1 * (a32 + alpha ** 2) + beta * A2 * (1.0 + alpha ** 2 / a32)) / (V01 * A2 + V02 * A1)
    den21c = A2 - a32 * A1
    if den21c != 0.0:
        x21c = (V02 + a32 * V01) / den21c
        v2_21c = V02 - A2 * x21c
    else:
        x21c = v2_21c = None
    v2_L = V02 - A2 * base.L
    findings = [
        "Eq. 21a: sign error; printed dz2/dx_p is positive everywhere (min over the region "
        f"{printed_min:.4g} Pa/m^4) so it has no root; correct derivative vanishes at the Eq. 21b x* = {xs:.6g} m",
        f"Eq. 21b: consistent (printed z2(x*) = {z21b:.6g}, hsim.model.valve.z2(x*) = {val:.6g} Pa/m^3)",
        "Eq. 21c: spurious root of V2 = -alpha^(3/2) V1 (negative chamber volume)"
        + ("; at infinity for alpha = 1" if x21c is None else f" at x_p = {x21c:.6g} m, V2 = {v2_21c:.6g} m^3"),
    ]
    if v2_L <= 0.0:
        findings.append(
            f"Eq. 22b: boundary x_p = L gives V2 = V02 - A2 L = {v2_L:.4g} m^3 <= 0 for these parameters; "
            "Sec. 2 uses the stroke [0, L], inconsistent with the mid-stroke origin (V01 = V02 = V_t/2) of Sec. 3.3")
    return {"x_star": xs, "dz2_at_x_star": der, "dz2_scale": scale, "printed_21a_min": printed_min,
            "z2_at_x_star": val, "z2_21b_printed": z21b, "eq21c_x": x21c, "eq21c_volume_V2": v2_21c,
            "eq22_V2_at_L": v2_L, "findings": findings}


def eq61_check(ranges="table4", *, base=None) -> dict:
    """Recompute Eq. 61 exactly as printed and diagnose the printed values.

    Eq. 61a: ``g1 = Kv w/sqrt(2) sqrt(18.6 MPa + (2/3) 18.6 MPa)``; Eq. 61b uses
    13.6 MPa although Table 3 gives P_s,min = 13.8 MPa; Eqs. 61c, d evaluate z2 at
    ``x_p = 0.05`` m and 0 without saying which beta.

    Returns
    -------
    dict
        ``as_printed`` (g1, g2 with 13.6 MPa, g2 with 13.8 MPa [m^2/s]; h1 at
        beta_max, h2 at beta_min [Pa/m^3]), ``printed`` (Eq. 61 values),
        ``g_coefficient`` (``Kv w/sqrt(2)`` [m^2/(s Pa^(1/2))]
        and the coefficient implied by each printed g), ``g_ratio`` (printed /
        as-printed for g1, g2@13.6, g2@13.8), ``g1_over_g2`` (printed vs the
        square-root ratios for 13.6 and 13.8 MPa), ``h_implied`` (beta implied by
        each printed h with Table 3 volumes, and the (V0, beta) pair implied by
        both), and ``findings`` (list of str).
    """
    base = _hp.nominal() if base is None else base
    box = _hp.ranges(ranges, base=base)
    f = 2.0 / 3.0
    ps_hi_printed, ps_lo_printed, ps_lo_table = 18.6e6, 13.6e6, 13.8e6
    # z1 with P_L = -(2/3) P_s, x_v >= 0 is K_v w/sqrt(2) sqrt(P_s + (2/3) P_s) (Eq. 61a);
    # P_L = +(2/3) P_s, x_v >= 0 is K_v w/sqrt(2) sqrt(P_s - (2/3) P_s) (Eq. 61b).
    g1 = _z1_value(base, -f * ps_hi_printed, 1.0, ps_hi_printed)
    g2_136 = _z1_value(base, f * ps_lo_printed, 1.0, ps_lo_printed)
    g2_138 = _z1_value(base, f * ps_lo_table, 1.0, ps_lo_table)
    coef = _z1_value(base, 0.0, 1.0, base.Pr + 1.0)     # K_v w / sqrt(1 + alpha^3) * sqrt(1 Pa)
    root = {"g1": g1 / coef, "g2@13.6": g2_136 / coef, "g2@13.8": g2_138 / coef}   # sqrt(arg) [Pa^0.5]
    P = PAPER_EQ61
    implied = {"g1": P["g1"] / root["g1"], "g2@13.6": P["g2"] / root["g2@13.6"],
               "g2@13.8": P["g2"] / root["g2@13.8"]}
    ratio = {k: v / coef for k, v in implied.items()}
    b_lo, b_hi = box["beta"]
    h1 = _z2_value(base, 0.05, b_hi)
    h2 = _z2_value(base, 0.0, b_lo)
    unit1 = _z2_value(base, 0.05, 1.0)      # z2 per unit beta [1/m^3]
    unit0 = _z2_value(base, 0.0, 1.0)
    beta_h1, beta_h2 = P["h1"] / unit1, P["h2"] / unit0
    # the (V0, beta) pair reproducing both printed h values (symmetric chambers V01 = V02 = V0)
    target = P["h1"] / P["h2"]

    def ratio_of(V0):
        return (_z2(0.05, 1.0, V0, V0, base.A1, base.A2)[0] / _z2(0.0, 1.0, V0, V0, base.A1, base.A2)[0]) - target

    v_min = base.A2 * 0.05 * (1.0 + 1e-9)
    V0 = scipy.optimize.brentq(ratio_of, v_min, 1.0, xtol=1e-16, rtol=1e-14)
    beta_pair = P["h2"] / _z2(0.0, 1.0, V0, V0, base.A1, base.A2)[0]
    findings = [
        f"Eq. 61b: uses P_s = 13.6 MPa but Table 3 gives P_s,min = 13.8 MPa; the printed g2 = {P['g2']} follows "
        f"from 13.8 MPa (printed g1/g2 = {P['g1'] / P['g2']:.5f}; sqrt ratio with 13.8 MPa "
        f"{root['g1'] / root['g2@13.8']:.5f}, with 13.6 MPa {root['g1'] / root['g2@13.6']:.5f})",
        f"Eq. 61a,b: printed g are not K_v w/sqrt(2) sqrt(.): as printed g1 = {g1:.5g}, g2 = {g2_138:.5g} m^2/s "
        f"(13.8 MPa; {g2_136:.5g} with 13.6 MPa); printed/recomputed = {ratio['g1']:.5f} (g1), "
        f"{ratio['g2@13.8']:.5f} (g2 at 13.8 MPa): a common factor ~{ratio['g1']:.4f} on K_v w/sqrt(2)",
        "Eq. 61a,b: unit printed as m^5 Pa/kg^3; z1 is in m^2/s",
        f"Eq. 61c,d: printed h imply beta = {beta_h1 / 1e6:.2f} MPa (h1) and {beta_h2 / 1e6:.2f} MPa (h2) with "
        f"V0 = {base.V01 * 1e6:.0f} cm^3, outside the beta range [{b_lo / 1e6:.0f}, {b_hi / 1e6:.0f}] MPa; "
        f"h1/h2 as printed requires V0 = {V0 * 1e6:.2f} cm^3 with a single beta = {beta_pair / 1e6:.1f} MPa; "
        f"with Table 3 volumes and the beta range: h1 = {h1:.5g}, h2 = {h2:.5g} Pa/m^3",
    ]
    return {
        "as_printed": {"g1": g1, "g2@13.6": g2_136, "g2@13.8": g2_138, "h1": h1, "h2": h2},
        "printed": dict(P),
        "g_coefficient": {"Kv_w_over_sqrt2": coef, "implied": implied},
        "g_ratio": ratio,
        "g1_over_g2": {"printed": P["g1"] / P["g2"], "sqrt@13.8": root["g1"] / root["g2@13.8"],
                       "sqrt@13.6": root["g1"] / root["g2@13.6"]},
        "h_implied": {"beta_from_h1": beta_h1, "beta_from_h2": beta_h2, "V0_from_ratio": V0,
                      "beta_from_pair": beta_pair},
        "findings": findings,
    }


def compare_presets(ranges="table4", region: Region = Region(), *, base=None) -> dict:
    """Physical vs paper (Eq. 61) sector bounds.

    Returns
    -------
    dict
        ``physical`` and ``paper`` (:meth:`SectorBounds.to_dict`), ``ratio``
        (paper / physical) and ``rel_diff`` ((paper - physical) / physical) per
        g1, g2, h1, h2, ``paper_is_sector`` (whether the paper's interval
        contains the physical one, per function), ``eq61`` (:func:`eq61_check`),
        ``eq21`` (:func:`eq21_check`) and ``findings`` (all findings, str).
    """
    base = _hp.nominal() if base is None else base
    phys = sector_bounds(ranges, region, base=base, preset="physical")
    paper = sector_bounds(ranges, region, base=base, preset="paper")
    keys = ("g1", "g2", "h1", "h2")
    ratio = {k: getattr(paper, k) / getattr(phys, k) for k in keys}
    rel = {k: (getattr(paper, k) - getattr(phys, k)) / getattr(phys, k) for k in keys}
    contains = {"z1": paper.g2 <= phys.g2 and paper.g1 >= phys.g1,
                "z2": paper.h2 <= phys.h2 and paper.h1 >= phys.h1}
    e61 = eq61_check(ranges, base=base)
    e21 = eq21_check(base, region)
    findings = list(e21["findings"]) + list(e61["findings"])
    for fn, ok in contains.items():
        if not ok:
            findings.append(f"Eq. 61: the paper's sector for {fn} does not contain the physical range of {fn} "
                            "over the region: the T-S model with the printed bounds is not exact there")
    return {"ranges": {k: [v[0], v[1]] for k, v in phys.ranges.items()},
            "physical": phys.to_dict(), "paper": paper.to_dict(), "ratio": ratio, "rel_diff": rel,
            "paper_is_sector": contains, "eq61": e61, "eq21": e21, "findings": findings}
