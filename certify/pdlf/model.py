r"""The multi-affine T-S model of the QFT loop: sector box, coefficients, frozen vertices.

With ``Ps' = P_s - P_r`` factoring out of the square root of Eq. 13a, the nonlinear
functions of :mod:`hsim.model.valve` factor as::

    z1 = sqrt(P_s - P_r) * s1,   s1 = z1(u, sgn x_v; Ps'=1),   u = P_L / (P_s - P_r)
    z2 = beta * s2,              s2 = z2(x_p, beta=1)

(``s1`` and ``s2`` are evaluated with :func:`hsim.model.valve.z1` / :func:`hsim.model.valve.z2`
at unit pressure / unit bulk modulus: the single definitions of the functions).
On the validity region of :class:`certify.model.sector.Region` (``x_p`` in
``region.xp``, ``|P_L| <= f P_s``) the normalized load pressure obeys
``|u| <= u_max = f P_s,min / (P_s,min - P_r)`` (``= f`` for ``P_r = 0``), so ``s1`` and
``s2`` lie in intervals that do not depend on theta (:func:`sector_box`). In the
coordinates of :mod:`certify.model.coords` (physical preset)::

    phi = (sqrtPs, beta, k, d, minv, ksp) = (sqrt(P_s - P_r), beta, k, d, 1/m, k_sp)

the closed-loop matrix ``A(s, phi)`` of Eq. 66 is multi-affine in ``(phi, s)``::

    A[v_p, x_p] = -k minv,  A[v_p, v_p] = -d minv,  A[v_p, P_L] = A1 minv,
    A[P_L, v_p] = -A1 beta s2,  A[P_L, x_v] = sqrtPs beta s1 s2,
    A[v_v, x_c] = ksp omega_v^2 C_c,  and theta-independent entries.

:class:`PolyModel` stores it exactly as coefficient matrices per monomial. With the
``paper`` preset the sector bounds are the printed Eq. 61 values ``g in [g2, g1]``,
``h in [h2, h1]`` for every theta: z1 and z2 themselves are the sector variables
(``svars = ("g", "h")``), ``P_s`` and ``beta`` do not enter the model at all and
``phi = (k, d, minv, ksp)``.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from hsim.model import params as _hp
from hsim.model.closed_loop import state_names as _state_names
from hsim.model.controller import qft as _qft
from hsim.model.valve import z1 as _z1
from hsim.model.valve import z2 as _z2

from certify.exact.dyadic import dyadic, dyadic_matrix, dyadic_sum
from certify.model import coords as _coords
from certify.model.coords import PAPER_COORDS, PHYSICAL_COORDS
from certify.model.enclosure import qft_terms_enclosure, z1_ball, z2_ball
from certify.model.sector import PAPER_EQ61, PRESETS, Region, z2_stationary_point
from certify.model.tsmodel import qft_terms

__all__ = ["SECTOR_PAD", "SectorBox", "sector_box", "check_sector_box", "rigor_reason", "term_radius",
           "PolyModel", "qft_poly_model", "frozen_vertices"]

#: Relative outward pad of the float sector intervals (see :func:`sector_box`).
SECTOR_PAD = 2.0 ** -40


@dataclass(frozen=True)
class SectorBox:
    """Theta-independent intervals of the time-varying sector variables.

    Attributes
    ----------
    names : tuple of str
        ``("s1", "s2")`` (physical: ``z1 = sqrt(Ps - Pr) s1``, ``z2 = beta s2``) or
        ``("g", "h")`` (paper: z1, z2 themselves, Eq. 61).
    lo, hi : tuple of float
        Interval of each variable [s1: m^2/(s Pa^(1/2)), s2: 1/m^3; g: m^2/s, h: Pa/m^3].
    preset : str
    region : Region
    u_max : float
        Bound of the normalized load pressure ``|P_L| / (P_s - P_r)`` (physical).
    """

    names: tuple
    lo: tuple
    hi: tuple
    preset: str
    region: Region
    u_max: float = float("nan")

    def vertices(self) -> list:
        """The 4 sector vertices in Eq. 60 order: (max, max), (max, min), (min, max), (min, min)."""
        return [(self.hi[0] if i == 0 else self.lo[0], self.hi[1] if j == 0 else self.lo[1])
                for i in (0, 1) for j in (0, 1)]

    def to_dict(self) -> dict:
        d = {"preset": self.preset, "names": list(self.names), "region": self.region.to_dict(),
             "xp": list(self.region.xp), "pl_frac": self.region.pl_frac}
        for k, name in enumerate(self.names):
            d[name] = [self.lo[k], self.hi[k]]
        if self.preset == "physical":
            d["u_max"] = self.u_max
        return d


def _pad_down(x):
    return x * (1.0 - SECTOR_PAD) if x > 0 else x * (1.0 + SECTOR_PAD)


def _pad_up(x):
    return x * (1.0 + SECTOR_PAD) if x > 0 else x * (1.0 - SECTOR_PAD)


def sector_box(preset: str = "physical", region: Region = Region(), *, base=None, ps_min=None) -> SectorBox:
    """Intervals of the sector variables over the validity region (theta-independent).

    Physical preset: ``s1 = z1(u, sgn; Ps'=1)`` over ``|u| <= u_max`` and both signs
    of ``x_v`` (z1 is monotone in ``u`` for each sign: the 4 end points are the
    candidates), ``s2 = z2(x_p, beta=1)`` over ``region.xp`` (convex: ends and the
    stationary point). Both are evaluated with :mod:`hsim.model.valve` in float64 and
    padded outward by the relative :data:`SECTOR_PAD` = 2^-40, which exceeds the
    forward rounding error of these few-operation, cancellation-free expressions
    (< 1e-14 relative) by two orders of magnitude. ``u_max = f P_s,min / (P_s,min - P_r)``
    (the largest ``|P_L|/(P_s - P_r)`` allowed by ``|P_L| <= f P_s`` for ``P_s >= ps_min``).

    Paper preset: the printed Eq. 61 values for ``g = z1`` and ``h = z2``, padded outward
    by the same :data:`SECTOR_PAD`, so that the interval holds both the printed decimal
    and its binary64 value.

    :func:`check_sector_box` proves, in ball arithmetic, that the padded intervals contain
    the exact ranges (the pad is an engineering margin; the proof does not rely on it).

    Raises
    ------
    ValueError
        Unknown preset, a region that does not fit the actuator, ``p_lam > 0`` (the
        laminar regularization breaks the factorization of z1), or a non-positive
        orifice pressure drop at ``u = u_max``.
    """
    if preset not in PRESETS:
        raise ValueError(f"`preset` must be one of {PRESETS}, got {preset!r}")
    base = _hp.nominal() if base is None else base
    region.check(base)
    if preset == "paper":
        P = PAPER_EQ61
        return SectorBox(("g", "h"), (_pad_down(P["g2"]), _pad_down(P["h2"])), (_pad_up(P["g1"]), _pad_up(P["h1"])),
                         "paper", region)
    if base.p_lam != 0.0:
        raise ValueError(f"`p_lam` must be 0 [Pa] for the factorization z1 = sqrt(Ps - Pr) s1, got {base.p_lam!r}")
    ps_min = base.Ps if ps_min is None else float(ps_min)
    if not ps_min > base.Pr:
        raise ValueError(f"`Ps` must exceed Pr = {base.Pr!r} [Pa], got {ps_min!r}")
    f = region.pl_frac
    u_max = f * ps_min / (ps_min - base.Pr)
    cands = []
    for u in (-u_max, u_max):
        for sg in (1.0, -1.0):
            val = _z1(u, sg, 1.0, 0.0, base.Kv, base.w, base.alpha, 0.0)[0]
            if not val > 0.0:
                raise ValueError(
                    f"`pl_frac` = {f!r} [-] makes the orifice pressure drop under the square root of z1 "
                    f"non-positive at P_L/(P_s - P_r) = {u!r}, sgn(x_v) = {sg:+.0f}")
            cands.append(val)
    lo, hi = region.xp
    xs = [lo, hi]
    xstar = z2_stationary_point(base)
    if lo < xstar < hi:
        xs.append(xstar)
    s2v = [_z2(x, 1.0, base.V01, base.V02, base.A1, base.A2)[0] for x in xs]
    return SectorBox(("s1", "s2"), (_pad_down(min(cands)), _pad_down(min(s2v))),
                     (_pad_up(max(cands)), _pad_up(max(s2v))), "physical", region, u_max)


def check_sector_box(sbox: SectorBox, *, base=None, ps_min=None) -> str:
    """Prove that the float sector intervals contain the exact ranges; the reason if not ("" if proven).

    The exact ranges are enclosed in ball arithmetic (:mod:`certify.exact.rigorous`) over the
    same candidates as :func:`sector_box` (physical: z1 at ``u = +-u_max`` with
    ``u_max = f P_s,min / (P_s,min - P_r)`` and both signs, z2 at the ends of
    ``region.xp`` and the stationary point; paper: the printed Eq. 61 numbers read as
    both decimals and binary64 values); each float end must bound its ball exactly.
    """
    from certify.exact.rigorous import ball, ball_params, bmax, bmin, lower_fraction, precision, upper_fraction

    base = _hp.nominal() if base is None else base
    with precision():
        if sbox.preset == "paper":
            P = PAPER_EQ61
            rng = [(ball(P["g2"]), ball(P["g1"])), (ball(P["h2"]), ball(P["h1"]))]
        else:
            ps_min = base.Ps if ps_min is None else float(ps_min)
            bb = ball_params(base)
            unit = ball_params(base)
            unit.Pr, unit.p_lam = ball(0), ball(0)
            pm = ball(ps_min)
            u_max = ball(sbox.region.pl_frac) * pm / (pm - bb.Pr)
            s1 = [z1_ball(unit, a * u_max, sg, ball(1)) for a in (-1, 1) for sg in (1.0, -1.0)]
            lo, hi = sbox.region.xp
            xs = [ball(lo), ball(hi)]
            if lo < z2_stationary_point(base) < hi:
                xs.append(z2_stationary_point(bb))
            s2 = [z2_ball(bb, x, ball(1)) for x in xs]
            rng = [(bmin(vals), bmax(vals)) for vals in (s1, s2)]
    for k, name in enumerate(sbox.names):
        if not (Fraction(sbox.lo[k]) <= lower_fraction(rng[k][0]) and Fraction(sbox.hi[k]) >= upper_fraction(rng[k][1])):
            return (f"sector interval of `{name}` [{sbox.lo[k]!r}, {sbox.hi[k]!r}] does not contain the exact range "
                    f"[{rng[k][0]}, {rng[k][1]}] (ball arithmetic)")
    return ""


def rigor_reason(model: "PolyModel") -> str:
    """:func:`check_sector_box` for the model's sector (cached on the model): "" if proven."""
    if "_rigor_reason" not in model.__dict__:
        model._rigor_reason = check_sector_box(model.sector, base=model.base, ps_min=model.ps_min)
    return model._rigor_reason


def term_radius(model: "PolyModel") -> dict:
    """Per monomial, a float bound ``R >= |C_exact - C|`` of the rounding in the stored coefficients.

    The exact coefficients are enclosed by :func:`certify.model.enclosure.qft_terms_enclosure`
    from the recorded parameters and controller (:mod:`certify.exact.rigorous`). Cached on the model.
    """
    if "_term_radius" not in model.__dict__:
        model._term_radius = _term_radius(model)
    return model._term_radius


def _term_radius(model: "PolyModel") -> dict:
    from certify.exact.rigorous import radius_matrix

    raw = qft_terms(model.base, model.controller)
    inv = {_rename(S, model.preset): S for S in raw}
    if set(inv) != set(model.terms) or any(not np.array_equal(raw[inv[m]], model.terms[m]) for m in model.terms):
        raise ValueError("model coefficients differ from those of certify.model.tsmodel.qft_terms")
    enc = qft_terms_enclosure(model.base, model.controller, raw)
    return {mono: radius_matrix(enc[inv[mono]], model.terms[mono]) for mono in model.terms}


@dataclass(eq=False)
class PolyModel:
    """``A(phi, s) = sum_mono C_mono prod_{v in mono} v``: exact multi-affine matrix polynomial.

    Attributes
    ----------
    coords : tuple of str
        phi coordinates (keys of :data:`COORDS`) the model may depend on.
    svars : tuple of str
        Time-varying sector variables.
    terms : dict
        ``monomial -> (n, n) float64 coefficient``; a monomial is a tuple of variable
        names (coords first, in order, then svars), each at most once; ``()`` is the
        constant term. The coefficients are the model: corner matrices are formed from
        them exactly.
    state_names : tuple of str
    sector : SectorBox
    base : hsim.model.params.Params
    controller : hsim.model.controller.Controller
    preset : str
    ps_min : float
        Smallest supply pressure of the box the sector was built for [Pa].
    """

    coords: tuple
    svars: tuple
    terms: dict
    state_names: tuple
    sector: SectorBox
    base: object
    controller: object
    preset: str
    ps_min: float = float("nan")

    @property
    def n(self) -> int:
        return len(self.state_names)

    @property
    def variables(self) -> tuple:
        return tuple(self.coords) + tuple(self.svars)

    def depends_on(self, var: str, terms=None) -> bool:
        terms = self.terms if terms is None else terms
        return any(var in mono and np.any(C != 0.0) for mono, C in terms.items())

    def derivative(self, var: str) -> dict:
        """Terms of ``dA/d var`` (a multi-affine polynomial in the other variables)."""
        out = {}
        for mono, C in self.terms.items():
            if var in mono:
                rest = tuple(v for v in mono if v != var)
                out[rest] = out.get(rest, 0.0) + C
        return out

    def support(self, terms=None) -> set:
        terms = self.terms if terms is None else terms
        return {v for mono, C in terms.items() if np.any(C != 0.0) for v in mono}

    def evaluate(self, values: Mapping, terms=None) -> np.ndarray:
        """Float value at ``values`` (mapping variable -> float; all variables used must be given)."""
        terms = self.terms if terms is None else terms
        A = np.zeros((self.n, self.n))
        for mono, C in terms.items():
            c = 1.0
            for v in mono:
                c *= values[v]
            A = A + c * C
        return A

    def evaluate_exact(self, values: Mapping, terms=None) -> tuple[np.ndarray, int]:
        """Exact dyadic value ``(N, e)`` (``A == N 2**e``) from the float coefficients and values."""
        terms = self.terms if terms is None else terms
        parts = []
        for mono, C in terms.items():
            if not np.any(C != 0.0):
                continue
            m, e = 1, 0
            for v in mono:
                mv, ev = dyadic(values[v])
                m, e = m * mv, e + ev
            N, eC = self._exact_coeff(mono, C)
            parts.append((N * m, eC + e))
        if not parts:
            return np.zeros((self.n, self.n), dtype=object) * 0, 0
        return dyadic_sum(parts)

    def _exact_coeff(self, mono, C):
        cache = self.__dict__.setdefault("_coeff_cache", {})
        key = (mono, C.tobytes())
        if key not in cache:
            cache[key] = dyadic_matrix(C)
        return cache[key]

    def to_dict(self) -> dict:
        return {"coords": list(self.coords), "svars": list(self.svars), "preset": self.preset,
                "state_names": list(self.state_names),
                "monomials": [list(m) for m in self.terms], "sector": self.sector.to_dict()}


#: Premise symbol of Eq. 60 -> its variables in the multi-affine model (g = sqrt(Ps - Pr) s1, h = beta s2).
_RENAME = {"physical": {"g": ("sqrtPs", "s1"), "h": ("beta", "s2"), "k": ("k",), "d": ("d",), "m": ("minv",),
                        "ksp": ("ksp",)},
           "paper": {"g": ("g",), "h": ("h",), "k": ("k",), "d": ("d",), "m": ("minv",), "ksp": ("ksp",)}}


def _rename(S, preset) -> tuple:
    """A monomial of :func:`certify.model.tsmodel.qft_terms` in the variables of the preset, in variable order."""
    order = (PHYSICAL_COORDS + ("s1", "s2")) if preset == "physical" else (PAPER_COORDS + ("g", "h"))
    vs = {v for sym in S for v in _RENAME[preset][sym]}
    return tuple(v for v in order if v in vs)


def qft_poly_model(preset: str = "physical", region: Region = Region(), *, base=None, controller=None,
                   ranges="table3") -> PolyModel:
    """The QFT closed loop (Eq. 66, error coordinates of Eq. 64) as a multi-affine :class:`PolyModel`.

    The coefficients are those of :func:`certify.model.tsmodel.qft_terms` (the one source of
    Eq. 66) with ``g = sqrt(P_s - P_r) s1`` and ``h = beta s2`` (physical preset).

    Parameters
    ----------
    preset : {"physical", "paper"}
    region : Region
    base : hsim.model.params.Params, optional
        Fixed parameters (default nominal). The model of Eq. 66 uses ``A1`` in both
        ``A/m`` and ``A h`` (double-rod actuator for ``alpha = 1``).
    controller : hsim.model.controller.Controller, optional
        Default :func:`hsim.model.controller.qft` (Eq. 53); must have no integrator.
    ranges : str, path or mapping
        The covered box; only its ``P_s`` minimum is used (``u_max`` when ``P_r > 0``).
    """
    base = _hp.nominal() if base is None else base
    ctrl = _qft() if controller is None else controller
    Ac = np.asarray(ctrl.A, float)
    Dc = float(np.asarray(ctrl.D, float).ravel()[0])
    nc = Ac.shape[0]
    if np.linalg.matrix_rank(Ac) < nc:
        raise ValueError("controller `A` must be nonsingular (no integrator): Eq. 64 assumes x_c = 0 at rest")
    if Dc != 0.0:
        raise ValueError(f"controller `D` must be 0 (strictly proper, as Eq. 53), got {Dc!r}")
    box = _hp.ranges(ranges, base=base)
    sbox = sector_box(preset, region, base=base, ps_min=box["Ps"][0])
    coords, svars = (PHYSICAL_COORDS, ("s1", "s2")) if preset == "physical" else (PAPER_COORDS, ("g", "h"))
    raw = {_rename(S, preset): C for S, C in qft_terms(base, ctrl).items()}
    first = [(), ("k", "minv"), ("d", "minv"), ("minv",), ("ksp",)]      # the order of the file format
    terms = {m: raw[m] for m in first if m in raw}
    terms.update({m: C for m, C in raw.items() if m not in terms})
    return PolyModel(coords=coords, svars=svars, terms=terms, state_names=_state_names("reduced", nc),
                     sector=sbox, base=base, controller=ctrl, preset=preset, ps_min=float(box["Ps"][0]))


def frozen_vertices(theta: Mapping, model: PolyModel) -> np.ndarray:
    """The 4 frozen T-S vertex matrices at theta (sector variables at their vertices), (4, n, n)."""
    phi = _coords.phi(theta, model.base.Pr, model.coords)
    out = []
    for w in model.sector.vertices():
        vals = dict(phi)
        vals.update(dict(zip(model.svars, w)))
        out.append(model.evaluate(vals))
    return np.array(out)
