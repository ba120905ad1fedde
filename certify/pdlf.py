r"""Parameter-dependent quadratic Lyapunov functions (PDLF) for the QFT loop on a parameter box.

The T-S model of the QFT loop (Eqs. 58-66) lumps the six uncertain constants
``theta = (P_s, beta, m, d, k_sp, k)`` together with the two state-dependent
sector variables and asks for one ``P`` at all 64 vertices (Eq. 32). That treats
the constants as if they could jump arbitrarily fast in time. Here the constants
are frozen and only the sector variables vary with time::

    V(e) = e^T P(phi) e,   P(phi) = P_0 + sum_i phi_i P_i,   phi = phi(theta) constant.

Coordinates
-----------
With ``alpha = 1`` (and in general, since ``Ps' = P_s - P_r`` factors out of the
square root of Eq. 13a) the nonlinear functions of :mod:`hsim.model.valve` factor as::

    z1 = sqrt(P_s - P_r) * s1,   s1 = z1(u, sgn x_v; Ps'=1),   u = P_L / (P_s - P_r)
    z2 = beta * s2,              s2 = z2(x_p, beta=1)

(``s1`` and ``s2`` are evaluated with :func:`hsim.model.valve.z1` / :func:`hsim.model.valve.z2`
at unit pressure / unit bulk modulus: the single definitions of the functions).
On the validity region of :class:`certify.model.sector.Region` (``x_p`` in
``region.xp``, ``|P_L| <= f P_s``) the normalized load pressure obeys
``|u| <= u_max = f P_s,min / (P_s,min - P_r)`` (``= f`` for ``P_r = 0``), so
``s1`` and ``s2`` lie in intervals that do not depend on theta. In the
coordinates (physical preset)::

    phi = (sqrtPs, beta, k, d, minv, ksp) = (sqrt(P_s - P_r), beta, k, d, 1/m, k_sp)

the closed-loop matrix ``A(s, phi)`` of Eq. 66 is multi-affine in ``(phi, s)``::

    A[v_p, x_p] = -k minv,  A[v_p, v_p] = -d minv,  A[v_p, P_L] = A1 minv,
    A[P_L, v_p] = -A1 beta s2,  A[P_L, x_v] = sqrtPs beta s1 s2,
    A[v_v, x_c] = ksp omega_v^2 C_c,  and theta-independent entries.

:class:`PolyModel` stores it exactly as coefficient matrices per monomial.
With the ``paper`` preset the sector bounds are the printed Eq. 61 values
``g in [g2, g1]``, ``h in [h2, h1]`` for every theta: z1 and z2 themselves are
the sector variables (``svars = ("g", "h")``), ``P_s`` and ``beta`` do not enter
the model at all and ``phi = (k, d, minv, ksp)``.

Conditions on a box ``B`` of phi (Gahinet, Apkarian & Chilali, IEEE TAC 41(3),
1996, with the slack relaxation proven in docs/pdlf.md)
-------------------------------------------------------------------------
With ``L(phi, s) = A^T P(phi) + P(phi) A``, ``A_i = dA/dphi_i``,
``a_i = A_i^T P_i + P_i A_i`` (the coefficient of ``phi_i^2`` in ``L``),
``delta_i = (hi_i - lo_i)^2 / 4`` and slack matrices ``M_i``:

1. ``P(v) > 0`` at every corner ``v`` of ``B``;
2. ``L(v, w) + 2 alpha P(v) + sum_i delta_i M_i < 0`` at every corner ``v`` and
   every sector vertex ``w`` (4 of them);
3. ``M_i >= 0`` and ``a_i(u, w) + M_i >= 0`` at every corner ``u`` of the other
   coordinates and every sector vertex ``w``.

Then ``L(phi, s) + 2 alpha P(phi) < 0`` and ``P(phi) > 0`` on all of ``B x S``.
``M_i = 0`` is the plain multi-convexity condition of Gahinet et al.; a free
``M_i`` pays ``delta_i M_i`` at the corners for the concavity it allows along
``phi_i`` (the term vanishes quadratically as the box shrinks, so the relaxation
becomes exact on small boxes).

Numerics
--------
The LMIs are solved in scaled coordinates: a power-of-two state scaling
``D`` and time scaling ``2**k`` from :func:`certify.lmi.scale_vertices` applied to
the corner matrices (exact similarity), and box-normalized coordinates
``phi_i = c_i + r_i t_i``, ``t_i in [-1, 1]``; then ``Q(t) = Q_0 + sum t_i Q_i``,
``I <= Q(v) <= tau I`` (minimize ``tau``), the corner LMIs ``<= -eps I`` and the
convexity LMIs ``a_i + M_i >= eps I``, ``M_i >= eps I`` (strict, so an exact
positive-definiteness test decides them). The conic program is assembled directly
for Clarabel. The solution is mapped back to SI coordinates (``P_0``, ``P_i`` in
the units of phi), and *only* :func:`verify_pdlf` - exact rational arithmetic on
the stored float64 data - can mark a box certified.
"""
from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import scipy.sparse as sp

from hsim.model import params as _hp
from hsim.model.controller import qft as _qft
from hsim.model.closed_loop import STATE_NAMES as _state_names
from hsim.model.valve import z1 as _z1
from hsim.model.valve import z2 as _z2

from certify.exact.checks import _lambda_min_pd, margins_int, subtract_diagonal
from certify.exact.dyadic import dyadic, dyadic_matrix, dyadic_sum, to_float
from certify.exact.linalg import hurwitz_exact, is_psd_exact, pd_int, psd_int
from certify.lmi import DEFAULT_SOLVER_OPTS, scale_vertices
from certify.model.sector import PAPER_EQ61, PRESETS, Region, _z1_ball, _z2_ball, z2_stationary_point
from certify.model.tsmodel import qft_terms, qft_terms_enclosure
from certify.model import coords as _coords
from certify.model.coords import COORDS, PAPER_COORDS, PHYSICAL_COORDS

__all__ = [
    "PolyModel", "SectorBox", "qft_poly_model", "sector_box", 
    "PDLFResult", "PDLFVerification", "solve_pdlf", "verify_pdlf", "frozen_vertices",
    "is_psd_exact", "hurwitz_exact", "COORDS", "DEFAULT_EPS", "SECTOR_PAD", "RoaTarget",
]

#: Strictness margin of every LMI in scaled coordinates (Q(v) >= I, ||At|| ~ 1).
DEFAULT_EPS = 1e-5

#: Relative width below which a phi interval is treated as a point by the solver.
THIN = 1e-9

#: Relative outward pad of the float sector intervals (see :func:`sector_box`).
SECTOR_PAD = 2.0 ** -40



















# ---------------------------------------------------------------------------
# the multi-affine model
# ---------------------------------------------------------------------------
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
            s1 = [_z1_ball(unit, a * u_max, sg, ball(1)) for a in (-1, 1) for sg in (1.0, -1.0)]
            lo, hi = sbox.region.xp
            xs = [ball(lo), ball(hi)]
            if lo < z2_stationary_point(base) < hi:
                xs.append(z2_stationary_point(bb))
            s2 = [_z2_ball(bb, x, ball(1)) for x in xs]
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

    The exact coefficients are enclosed by :func:`certify.model.tsmodel.qft_terms_enclosure`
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


# ---------------------------------------------------------------------------
# theta <-> phi
# ---------------------------------------------------------------------------
def frozen_vertices(theta: Mapping, model: PolyModel) -> np.ndarray:
    """The 4 frozen T-S vertex matrices at theta (sector variables at their vertices), (4, n, n)."""
    phi = _coords.phi(theta, model.base.Pr, model.coords)
    out = []
    for w in model.sector.vertices():
        vals = dict(phi)
        vals.update(dict(zip(model.svars, w)))
        out.append(model.evaluate(vals))
    return np.array(out)


# ---------------------------------------------------------------------------
# LMI assembly for Clarabel
# ---------------------------------------------------------------------------
class _SvecBasis:
    """Clarabel's svec (column-wise upper triangle, off-diagonals * sqrt 2) for n x n."""

    def __init__(self, n):
        iu = [(i, j) for j in range(n) for i in range(j + 1)]
        self.n, self.m = n, len(iu)
        self.I = np.array([i for i, _ in iu])
        self.J = np.array([j for _, j in iu])
        self.w = np.where(self.I == self.J, 1.0, math.sqrt(2.0))
        E = np.zeros((self.m, n, n))
        for q, (i, j) in enumerate(iu):
            E[q, i, j] = 1.0
            E[q, j, i] = 1.0
        self.E = E
        self.S_id = self.svec(E).T                       # (rows m, vars m)
        self.s_I = self.svec(np.eye(n))

    def svec(self, X):
        return X[..., self.I, self.J] * self.w

    def lyap(self, G):
        """svec images of ``X -> G^T X + X G`` for a stack of G: (..., rows m, vars m)."""
        G = np.asarray(G)
        L = np.einsum("...ji,qjk->...qik", G, self.E)
        L = L + np.swapaxes(L, -1, -2)
        return np.swapaxes(self.svec(L), -1, -2)

    def unpack(self, x):
        X = np.zeros((self.n, self.n))
        X[self.I, self.J] = x
        X[self.J, self.I] = x
        return X


_BASES: dict = {}


def _basis(n):
    if n not in _BASES:
        _BASES[n] = _SvecBasis(n)
    return _BASES[n]


class _Builder:
    """Rows ``s = b - A x`` in PSD cones (and scalar non-negative rows); variables are symmetric
    matrices and scalars."""

    def __init__(self, n):
        self.B = _basis(n)
        self.n, self.m = n, self.B.m
        self.nvar = 0
        self.rows = []          # list of (blocks [(col_offset, dense (rows, k) block)], b vector, kind)
        self.nrows = 0

    def matrix_var(self):
        off = self.nvar
        self.nvar += self.m
        return off

    def scalar_var(self):
        off = self.nvar
        self.nvar += 1
        return off

    def lmi(self, blocks, const):
        """Constraint ``const + sum_blocks (block @ x_var) >= 0``; blocks: [(offset, (m, k) array)]."""
        self.rows.append((blocks, self.B.svec(const), "psd"))
        self.nrows += self.m

    def nonneg(self, blocks, const: float):
        """Scalar constraint ``const + sum_blocks (block @ x_var) >= 0``; blocks: [(offset, (1, k) array)]."""
        self.rows.append(([(off, np.asarray(blk, dtype=np.float64).reshape(1, -1)) for off, blk in blocks],
                          np.array([float(const)]), "nn"))
        self.nrows += 1

    def assemble(self):
        """``(A, b, cones)``: ``cones`` is the number of PSD cones if every row block is one, else a
        list of ``("psd", n)`` / ``("nn", k)`` in row order (consecutive scalar rows merged)."""
        ri, ci, vals, b = [], [], [], []
        r0 = 0
        spec = []
        for blocks, bvec, kind in self.rows:
            for off, blk in blocks:
                blk = np.asarray(blk)
                nz = np.nonzero(blk)
                ri.append(nz[0] + r0)
                ci.append(nz[1] + off)
                vals.append(-blk[nz])
            b.append(bvec)
            r0 += len(bvec)
            if kind == "nn" and spec and spec[-1][0] == "nn":
                spec[-1] = ("nn", spec[-1][1] + 1)
            else:
                spec.append(("psd", self.n) if kind == "psd" else ("nn", 1))
        A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(ri), np.concatenate(ci))),
                          shape=(r0, self.nvar))
        cones = len(self.rows) if all(k == "psd" for _, _, k in self.rows) else spec
        return A, np.concatenate(b), cones


_CLARABEL_STATUS = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate",
                    "PrimalInfeasible": "infeasible", "AlmostPrimalInfeasible": "infeasible_inaccurate",
                    "DualInfeasible": "unbounded", "AlmostDualInfeasible": "unbounded_inaccurate"}


def _clarabel_solve(A, b, c, ncones, n, opts):
    import clarabel

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, val in opts.items():
        if key == "verbose":
            settings.verbose = bool(val)
        elif not hasattr(settings, key):
            raise ValueError(f"`solver_opts` has an unknown Clarabel setting {key!r}")
        else:
            setattr(settings, key, val)
    Pq = sp.csc_matrix((A.shape[1], A.shape[1]))
    if isinstance(ncones, (int, np.integer)):
        cones = [clarabel.PSDTriangleConeT(n)] * int(ncones)
    else:
        cones = [clarabel.PSDTriangleConeT(k) if kind == "psd" else clarabel.NonnegativeConeT(k)
                 for kind, k in ncones]
    try:
        sol = clarabel.DefaultSolver(Pq, c, A, b, cones, settings).solve()
    except (RuntimeError, ValueError, ArithmeticError) as exc:
        return "solver_error", None, {"error": str(exc)}
    raw = str(sol.status)
    status = _CLARABEL_STATUS.get(raw, f"solver_error ({raw})")
    x = np.asarray(sol.x, dtype=np.float64) if sol.x is not None else None
    return status, x, {"iterations": int(sol.iterations), "solver_seconds": float(sol.solve_time)}


# ---------------------------------------------------------------------------
# corner enumeration
# ---------------------------------------------------------------------------
def _full_box(model, box):
    """Intervals of every variable: the phi box plus the sector intervals."""
    fb = {c: (float(box[c][0]), float(box[c][1])) for c in model.coords}
    for s, lo, hi in zip(model.svars, model.sector.lo, model.sector.hi):
        fb[s] = (float(lo), float(hi))
    return fb


def _cooccur(terms, a, b) -> bool:
    """Whether every (non-zero) monomial containing a contains b and vice versa."""
    for mono, C in terms.items():
        if np.any(C != 0.0) and ((a in mono) != (b in mono)):
            return False
    return True


def merge_pairs(model, pc, fb) -> list:
    """Pairs ``(c, s)`` (coordinate, sector variable) that enter only as the product ``c s``.

    If P does not depend on ``c`` (``c not in pc``), every monomial of A and of every
    ``dA/dphi_k`` (k in pc) containing ``c`` contains ``s`` and vice versa, and both
    intervals are positive, then every checked expression is affine in ``sigma = c s``
    whose range is ``[c_lo s_lo, c_hi s_hi]``: the two "diagonal" corners
    ``(c_lo, s_lo)`` and ``(c_hi, s_hi)`` replace the four combinations. Physical
    preset: ``(sqrtPs, s1)`` (``sigma`` is z1 / 1, the valve gain at the given P_s).
    """
    out = []
    sets = [model.terms] + [model.derivative(k) for k in pc]
    for c in model.coords:
        if c in pc or fb[c][0] <= 0.0:
            continue
        for s in model.svars:
            if fb[s][0] <= 0.0 or any(s in p for p in out):
                continue
            if all(_cooccur(t, c, s) for t in sets) and model.depends_on(c):
                out.append((c, s))
                break
    return out


def _points(names, fb, merged, fixed=None):
    """Corner value dicts over the variables ``names`` (merged pairs take 2 diagonal values)."""
    axes = []
    done = set()
    for c, s in merged:
        if c in names and s in names:
            axes.append([{c: fb[c][0], s: fb[s][0]}, {c: fb[c][1], s: fb[s][1]}])
            done.update((c, s))
    for v in names:
        if v not in done:
            axes.append([{v: fb[v][0]}, {v: fb[v][1]}])
    out = []
    for combo in itertools.product(*axes):
        d = dict(fixed or {})
        for part in combo:
            d.update(part)
        out.append(d)
    return out


def _corner_names(model, pc, terms=None):
    """Variables to enumerate for expressions built from ``terms`` (default A) and P."""
    sup = model.support(terms)
    return [v for v in model.variables if v in sup or v in pc]


# ---------------------------------------------------------------------------
# result objects
# ---------------------------------------------------------------------------
@dataclass
class PDLFVerification:
    """Outcome of :func:`verify_pdlf` (the only source of "certified" for a box).

    ``ok`` iff every condition held exactly; ``decay_rate_verified`` iff they held with
    the requested decay rate (``ok`` then also holds). ``reason`` names the first
    failing condition. ``min_eig_P`` / ``max_vertex_eig`` are float estimates for
    reporting (smallest eigenvalue of P over the corners, largest eigenvalue of the
    corner Lyapunov expressions). ``counts`` gives the number of matrices checked per
    condition type. ``complete``: whether the proof covers the whole claimed set (one box:
    True; a coverage file: every box of the partition certified, set by its verifier).
    """

    ok: bool
    reason: str
    decay_rate: float = 0.0
    decay_rate_verified: bool = False
    min_eig_P: float = float("nan")
    max_vertex_eig: float = float("nan")
    counts: dict = field(default_factory=dict)
    seconds: float = 0.0
    complete: bool = True

    def to_dict(self) -> dict:
        return {"ok": bool(self.ok), "reason": self.reason, "decay_rate": float(self.decay_rate),
                "decay_rate_verified": bool(self.decay_rate_verified), "min_eig_P": float(self.min_eig_P),
                "max_vertex_eig": float(self.max_vertex_eig), "counts": dict(self.counts),
                "seconds": float(self.seconds), "complete": bool(self.complete)}


@dataclass
class PDLFResult:
    """Outcome of :func:`solve_pdlf` on one phi box.

    Attributes
    ----------
    status : {"certified", "infeasible", "unverified"}
        ``certified`` only if the solver returned ``optimal`` and :func:`verify_pdlf`
        passed; ``infeasible`` if Clarabel reported the LMIs infeasible.
    P0 : (n, n) ndarray or None
    Pk : dict coord -> (n, n) ndarray
        ``P(phi) = P0 + sum_k phi_k Pk[k]`` (SI, phi units); zero for coordinates P
        does not depend on.
    Mk : dict coord -> (n, n) ndarray
        Slack matrices of the convexity conditions (SI; multiplied by ``delta_k``).
    decay_rate : float
        Exactly verified decay rate [1/s] (NaN if not certified).
    margin : float
        Float estimate of the worst relative margin (reporting).
    """

    status: str
    reason: str
    P0: np.ndarray | None
    Pk: dict
    Mk: dict
    decay_rate: float
    phi_box: dict
    eps: float
    p_coords: tuple
    slack: str
    scaling: dict
    n_solves: int
    solve_seconds: float
    verify_seconds: float
    solver_status: str
    iterations: int | None = None
    tau: float = float("nan")
    verification: PDLFVerification | None = None
    solver_seconds: float = 0.0
    gamma: float = float("nan")

    @property
    def certified(self) -> bool:
        return self.status == "certified"


@dataclass(frozen=True)
class RoaTarget:
    """Region-of-attraction constraints for :func:`solve_pdlf` (SI error coordinates).

    With ``V = e^T P(phi) e`` the solver imposes, at every corner ``v`` of the coordinates P
    depends on, ``P(v) >= c_k c_k^T / b_k^2`` for every face (Schur complement of
    ``[[b_k^2, c_k^T], [c_k, P(v)]] >= 0``: ``{V <= 1}`` lies in ``c_k^T e <= b_k``) and
    ``e0_j^T P(v) e0_j <= gamma`` for every listed initial error, and minimizes
    ``gamma + reg tau``. So ``gamma <= 1`` means (to solver accuracy) that every ``e0_j`` lies
    in ``{V <= 1}`` inside the faces at every corner. The exact decision is made elsewhere
    (:func:`certify.roa.pdlf_box_bound`).

    Attributes
    ----------
    faces : tuple of (c, b)
        ``c`` an (n,) vector, ``b > 0`` the worst-case face offset over the box [m or Pa].
    e0 : tuple of (n,) vectors
        Initial errors [SI], e.g. ``-x_pd [1, 0, kappa, 0, ...]`` at both ends of kappa.
    gamma_max : float or None
        If given, also impose ``gamma <= gamma_max`` (default: gamma is only minimized).
    reg : float
        Weight of ``tau`` (``Q(v) <= tau I``, scaled) in the objective (bounds the condition number).
    step : float
        The design step [m] (recorded only).
    """

    faces: tuple
    e0: tuple
    gamma_max: float | None = None
    reg: float = 1e-5
    step: float = float("nan")

    def check(self, n: int) -> None:
        if not self.faces or not self.e0:
            raise ValueError("RoaTarget: `faces` and `e0` must be non-empty")
        for c, b in self.faces:
            c = np.asarray(c, dtype=np.float64)
            if c.shape != (n,) or not np.all(np.isfinite(c)) or not np.any(c != 0.0):
                raise ValueError(f"RoaTarget: face normal must be a finite non-zero ({n},) vector, got {c!r}")
            if not (math.isfinite(b) and b > 0.0):
                raise ValueError(f"RoaTarget: face offset must be finite and > 0 [m or Pa], got {b!r} "
                                 f"(the equilibrium is on or outside the validity region)")
        for e in self.e0:
            e = np.asarray(e, dtype=np.float64)
            if e.shape != (n,) or not np.all(np.isfinite(e)):
                raise ValueError(f"RoaTarget: initial error must be a finite ({n},) vector, got {e!r}")
        if not (math.isfinite(self.reg) and self.reg >= 0.0):
            raise ValueError(f"RoaTarget: `reg` must be finite and >= 0, got {self.reg!r}")


# ---------------------------------------------------------------------------
# solve
# ---------------------------------------------------------------------------
_SLACK = ("free", "plain")


def _is_thin(lo, hi):
    return not hi - lo > THIN * max(abs(lo), abs(hi))


class _Scaled:
    """State scaling ``D = diag(2**e)`` and time scaling ``2**k``: ``At = D^-1 A D / 2**k`` (exact)."""

    def __init__(self, e, k):
        self.e = np.asarray(e, dtype=int)
        self.k = int(k)
        self.s = np.ldexp(1.0, self.e)

    def A(self, M):
        return np.ldexp(M * self.s[None, :] / self.s[:, None], -self.k) if M.ndim == 2 else \
            np.ldexp(M * self.s[..., None, :] / self.s[..., :, None], -self.k)

    def P_si(self, Q):
        """P = D^-1 Q D^-1 (exact)."""
        return Q / self.s[:, None] / self.s[None, :]

    def L_si(self, X):
        """An LMI-side matrix back to SI: 2**k D^-1 X D^-1 (exact)."""
        return np.ldexp(X / self.s[:, None] / self.s[None, :], self.k)


def _scaling(A_stack, opts):
    """Power-of-two scaling: :func:`certify.lmi.scale_vertices`, then refined so that a common
    P of the given matrices has a unit-order diagonal (one small solve).

    Returns ``(scaling, Q)`` with Q that common P in the refined scaled coordinates, or
    ``(balancing scaling, None)`` if the small solve fails.
    """
    n = A_stack.shape[-1]
    _, e0, k0 = scale_vertices(A_stack)
    sc = _Scaled(e0, k0)
    B = _basis(n)
    bld = _Builder(n)
    q0 = bld.matrix_var()
    tau = bld.scalar_var()
    bld.lmi([(q0, B.S_id)], -np.eye(n))
    bld.lmi([(q0, -B.S_id), (tau, B.s_I[:, None])], np.zeros((n, n)))
    for L in B.lyap(sc.A(A_stack)):
        bld.lmi([(q0, -L)], -1e-6 * np.eye(n))
    A, b, nc = bld.assemble()
    c = np.zeros(bld.nvar)
    c[tau] = 1.0
    st, x, _ = _clarabel_solve(A, b, c, nc, n, opts)
    if x is None or st not in ("optimal", "optimal_inaccurate"):
        return sc, None
    Q = B.unpack(x[q0:q0 + B.m])
    d = np.diag(Q)
    if not np.all(d > 0):
        return sc, None
    de = np.round(-0.5 * np.log2(d)).astype(int)
    e = e0 + de
    s = np.ldexp(1.0, e)
    At = (A_stack * s[None, None, :]) / s[None, :, None]
    nrm = max(float(np.linalg.norm(a, 2)) for a in At)
    k = int(np.round(np.log2(nrm))) if nrm > 0.0 and math.isfinite(nrm) else 0
    r = np.ldexp(1.0, de)
    return _Scaled(e, k), Q * r[:, None] * r[None, :]


def solve_pdlf(model: PolyModel, box: Mapping, *, p_coords=None, slack: str = "free", decay_rate: float = 0.0,
               eps: float = DEFAULT_EPS, solver_opts=None, verify: bool = True, post_decay: bool = True,
               merge: bool = True, lyap_scaling: bool = True, roa: "RoaTarget | None" = None):
    """Search a PDLF on a phi box and verify it exactly.

    Parameters
    ----------
    model : PolyModel
    box : mapping coord -> (lo, hi)
        phi box (:func:`phi_box`); every coordinate of ``model.coords``.
    p_coords : sequence of str, optional
        Coordinates P may depend on (default :data:`DEFAULT_P_COORDS` of the preset);
        coordinates with a thin interval are dropped. ``()`` is a common P.
    slack : {"free", "plain"}
        Convexity conditions: ``"free"``: slack matrices ``M_k >= eps I`` (relaxation,
        docs/pdlf.md); ``"plain"``: the multi-convexity of Gahinet et al. with the fixed
        ``M_k = 2 eps I`` (so that ``a_k + M_k >= eps I`` is a strict inequality).
    decay_rate : float
        Decay rate alpha imposed in the LMIs [1/s] (default 0).
    eps : float
        Strictness margin of every LMI (scaled coordinates, ``Q(v) >= I``).
    solver_opts : dict, optional
        Clarabel settings overriding :data:`certify.lmi.DEFAULT_SOLVER_OPTS`.
    verify : bool
        Run :func:`verify_pdlf` (default; without it nothing is certified).
    post_decay : bool
        After the solve, try to verify the larger decay rate implied by the margins.
    merge : bool
        Use the product structure of :func:`merge_pairs` (fewer corner LMIs).
    lyap_scaling : bool
        Refine the state scaling with a common P at the box centre.
    roa : RoaTarget, optional
        Region-of-attraction constraints (docs/roa.md Sec. 8): at every corner ``v`` of the
        P coordinates ``P(v) >= c_k c_k^T / b_k^2`` (``{V <= 1}`` inside the faces) and
        ``e0_j^T P(v) e0_j <= gamma``; the objective becomes ``gamma + reg tau`` and the
        normalization ``Q(v) >= I`` becomes ``Q(v) >= eps I`` (the ROA constraints fix the
        scale of P). The solver's ``gamma`` is returned in :attr:`PDLFResult.gamma`; the
        exact ROA decision is :func:`certify.roa.pdlf_box_bound` on the result.

    Returns
    -------
    PDLFResult
    """
    if roa is not None and not isinstance(roa, RoaTarget):
        raise ValueError(f"`roa` must be a RoaTarget or None, got {type(roa).__name__}")
    if slack not in _SLACK:
        raise ValueError(f"`slack` must be one of {_SLACK}, got {slack!r}")
    eps = float(eps)
    if not (math.isfinite(eps) and eps > 0.0):
        raise ValueError(f"`eps` must be finite and > 0, got {eps!r}")
    n = model.n
    fb = _full_box(model, box)
    for c in model.coords:
        lo, hi = fb[c]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"box of `{c}` must be finite with lo <= hi, got {box[c]!r}")
    if p_coords is None:
        p_coords = DEFAULT_P_COORDS[model.preset]
    unknown = set(p_coords) - set(model.coords)
    if unknown:
        raise ValueError(f"`p_coords` must be coordinates of the model {model.coords}, got {sorted(unknown)}")
    opts = dict(DEFAULT_SOLVER_OPTS)
    if solver_opts:
        opts.update(solver_opts)
    # thin intervals are a point for the solver (the exact verification checks both ends)
    thin = {c for c in model.coords if _is_thin(*fb[c])}
    fs = dict(fb)
    for c in thin:
        mid = 0.5 * (fb[c][0] + fb[c][1])
        fs[c] = (mid, mid)
    pc = tuple(c for c in model.coords if c in set(p_coords) and c not in thin and model.depends_on(c))
    merged = merge_pairs(model, pc, fb) if merge else []
    cen = {c: 0.5 * (fs[c][0] + fs[c][1]) for c in model.coords}
    rad = {c: 0.5 * (fs[c][1] - fs[c][0]) for c in model.coords}
    names = [v for v in _corner_names(model, pc) if not (v in thin)]
    fixed = {c: cen[c] for c in model.coords}
    corners = _points(names, fs, merged, fixed)
    Acorn = np.array([model.evaluate(v) for v in corners])
    t_start = time.perf_counter()
    if lyap_scaling:
        centre = dict(fixed)
        sv = _points(list(model.svars), fs, [], centre)
        sc, _ = _scaling(np.array([model.evaluate(v) for v in sv]), opts)
    else:
        sc = _Scaled(*scale_vertices(Acorn)[1:])
    At = sc.A(Acorn)
    B = _basis(n)
    bld = _Builder(n)
    q0 = bld.matrix_var()
    qv = {c: bld.matrix_var() for c in pc}
    mv = {c: bld.matrix_var() for c in pc} if slack == "free" else {}
    tau = bld.scalar_var()
    gam = bld.scalar_var() if roa is not None else None
    alpha_t = math.ldexp(float(decay_rate), -sc.k)
    Mfix = 2.0 * eps if slack == "plain" else 0.0

    def tvals(v):
        return [0.0 if rad[c] == 0 else (v[c] - cen[c]) / rad[c] for c in pc]

    # ROA data in scaled coordinates: P = D^-1 Q D^-1 / sigma (sigma a power of two), so that
    # P >= c c^T / b^2  <=>  Q >= ch ch^T with ch = sqrt(sigma) D c / b, and
    # e0^T P e0 = eh^T Q eh with eh = D^-1 e0 / sqrt(sigma)
    sigma = 1.0
    if roa is not None:
        roa.check(n)
        dc = [np.asarray(c, dtype=np.float64) * sc.s for c, _ in roa.faces]
        sigma = math.ldexp(1.0, int(round(math.log2(min(b * b / float(v @ v) for v, (_, b) in zip(dc, roa.faces))))))
        ch = [math.sqrt(sigma) * v / b for v, (_, b) in zip(dc, roa.faces)]
        eh = [np.asarray(e, dtype=np.float64) / sc.s / math.sqrt(sigma) for e in roa.e0]
        g_e = [np.einsum("ij,qij->q", np.outer(e, e), B.E)[None, :] for e in eh]
    qlow = eps if roa is not None else 1.0
    # (1) qlow I <= Q(v) <= tau I at the corners of the P coordinates (qlow = 1, or eps with the ROA
    #     constraints, which fix the scale); ROA: Q(v) >= ch ch^T, gamma >= eh^T Q(v) eh
    for v in _points(list(pc), fs, [], fixed):
        tv = tvals(v)
        pos = [(q0, B.S_id)] + [(qv[c], t * B.S_id) for c, t in zip(pc, tv)]
        bld.lmi(pos, -qlow * np.eye(n))
        bld.lmi([(q0, -B.S_id)] + [(qv[c], -t * B.S_id) for c, t in zip(pc, tv)] + [(tau, B.s_I[:, None])],
                np.zeros((n, n)))
        if roa is not None:
            for h in ch:
                bld.lmi(pos, -np.outer(h, h))
            for g in g_e:
                bld.nonneg([(gam, np.ones((1, 1))), (q0, -g)] + [(qv[c], -t * g) for c, t in zip(pc, tv)], 0.0)
    if roa is not None and roa.gamma_max is not None:
        bld.nonneg([(gam, -np.ones((1, 1)))], float(roa.gamma_max))
    # (2) corner Lyapunov LMIs: -(At^T Q + Q At + 2 alpha Q + sum M) - eps I >= 0
    lyap = B.lyap(At) + (2.0 * alpha_t) * B.S_id
    constM = -(eps + len(pc) * Mfix) * np.eye(n)
    for v, Lb in zip(corners, lyap):
        tv = tvals(v)
        blocks = [(q0, -Lb)] + [(qv[c], -t * Lb) for c, t in zip(pc, tv) if t != 0.0]
        blocks += [(mv[c], -B.S_id) for c in mv]
        bld.lmi(blocks, constM)
    # (3) convexity along each P coordinate: a_k + M_k >= eps I, M_k >= eps I
    n_mc = 0
    for c in pc:
        dterms = model.derivative(c)
        dn = [v for v in _corner_names(model, (), dterms) if v != c and v not in thin]
        for v in _points(dn, fs, merged, fixed):
            G = sc.A(model.evaluate(v, dterms) * rad[c])
            blocks = [(qv[c], B.lyap(G))]
            if c in mv:
                blocks.append((mv[c], B.S_id))
            bld.lmi(blocks, (Mfix - eps) * np.eye(n))
            n_mc += 1
        if c in mv:
            bld.lmi([(mv[c], B.S_id)], -eps * np.eye(n))
    A, b, ncones = bld.assemble()
    cvec = np.zeros(bld.nvar)
    if roa is None:
        cvec[tau] = 1.0
    else:
        cvec[gam] = 1.0
        cvec[tau] = float(roa.reg)
    t0 = time.perf_counter()
    st, x, info = _clarabel_solve(A, b, cvec, ncones, n, opts)
    t_solve = time.perf_counter() - t0
    n_cones = ncones if isinstance(ncones, int) else sum(1 for kind, _ in ncones if kind == "psd")
    scaling = {"state_exponents": [int(v) for v in sc.e], "time_exponent": int(sc.k),
               "n_cones": int(n_cones), "n_vars": int(bld.nvar), "n_mc": int(n_mc),
               "merged": [list(p) for p in merged], "thin": sorted(thin)}
    if roa is not None:
        scaling["roa_sigma_exponent"] = int(round(math.log2(sigma)))
    gamv = float("nan")

    def res(status, reason, P0=None, Pk=None, Mk=None, dr=float("nan"), ver=None, vsec=0.0, tauv=float("nan")):
        return PDLFResult(status=status, reason=reason, P0=P0, Pk=Pk or {}, Mk=Mk or {}, decay_rate=dr,
                          phi_box={c: fb[c] for c in model.coords}, eps=eps, p_coords=pc, slack=slack,
                          scaling=scaling, n_solves=1, solve_seconds=time.perf_counter() - t_start,
                          verify_seconds=vsec, solver_status=st, iterations=info.get("iterations"), tau=tauv,
                          verification=ver, solver_seconds=t_solve, gamma=gamv)

    if x is None or not np.all(np.isfinite(x)) or st not in ("optimal", "optimal_inaccurate"):
        why = f"solver returned {st}" + (f": {info['error']}" if "error" in info else "")
        return res("infeasible" if st == "infeasible" else "unverified", why)
    m = B.m
    Q0 = B.unpack(x[q0:q0 + m])
    Q = {c: B.unpack(x[qv[c]:qv[c] + m]) for c in pc}
    Mt = {c: B.unpack(x[mv[c]:mv[c] + m]) for c in mv}
    if slack == "plain":
        Mt = {c: Mfix * np.eye(n) for c in pc}
    # back to SI phi coordinates: Q(t) = Q0 + sum t_c Q_c with t_c = (phi_c - cen_c) / rad_c
    P0t = Q0.copy()
    for c in pc:
        P0t = P0t - (cen[c] / rad[c]) * Q[c]
    P0 = _mirror(sc.P_si(P0t) / sigma)
    Pk = {c: np.zeros((n, n)) for c in model.coords}
    Mk = {c: np.zeros((n, n)) for c in model.coords}
    for c in pc:
        Pk[c] = _mirror(sc.P_si(Q[c] / rad[c]) / sigma)
        Mk[c] = _mirror(sc.L_si(Mt[c] / (rad[c] * rad[c])) / sigma)
    tauv = float(x[tau])
    if roa is not None:
        gamv = float(x[gam])
    if not verify:
        return res("unverified", "not verified (verify=False)", P0, Pk, Mk, tauv=tauv)
    t1 = time.perf_counter()
    dr_try = float(decay_rate)
    if post_decay:
        # eps I <= -(L + 2 alpha Q + sum M) and Q <= tau I imply a further eps / (2 tau) (scaled)
        dr_try = float(decay_rate) + 0.5 * math.ldexp(eps / (2.0 * max(tauv, 1.0)), sc.k)
    why = rigor_reason(model)
    if why:
        return res("unverified", f"exact verification failed: {why}", P0, Pk, Mk, tauv=tauv)
    rad = term_radius(model)
    ver = verify_pdlf(model, fb, P0, Pk, Mk, decay_rate=dr_try, merged=merged, term_radius=rad)
    if not ver.decay_rate_verified and dr_try != decay_rate:
        ver = verify_pdlf(model, fb, P0, Pk, Mk, decay_rate=float(decay_rate), merged=merged, term_radius=rad)
    vsec = time.perf_counter() - t1
    if ver.ok and ver.decay_rate_verified:
        return res("certified", "", P0, Pk, Mk, ver.decay_rate, ver, vsec, tauv)
    return res("unverified", f"exact verification failed: {ver.reason}", P0, Pk, Mk, ver=ver, vsec=vsec, tauv=tauv)


def _mirror(X):
    return np.triu(X) + np.triu(X, 1).T


#: Coordinates P(phi) depends on by default (measured: docs/pdlf.md).
DEFAULT_P_COORDS = {"physical": ("beta", "minv", "k"), "paper": ("minv", "k")}


# ---------------------------------------------------------------------------
# exact verification
# ---------------------------------------------------------------------------
def verify_pdlf(model: PolyModel, box: Mapping, P0, Pk: Mapping, Mk: Mapping, *, decay_rate: float = 0.0,
                merged=None, float_diagnostics: bool = True, term_radius: Mapping | None = None) -> PDLFVerification:
    """Exact rational verification of the PDLF conditions 1-3 (module docstring) on a phi box.

    Every float64 input (``P0``, ``Pk``, ``Mk``, the box ends, the decay rate, the model
    coefficients and the sector interval ends) is a dyadic rational and is used exactly;
    corner matrices, Lyapunov expressions and ``delta_k = (hi - lo)^2 / 4`` are formed
    without rounding, definiteness is decided by Sylvester's criterion (Bareiss) and, for
    the ``>= 0`` conditions, by :func:`is_psd_exact` when the PD test fails.

    Parameters
    ----------
    model : PolyModel
    box : mapping coord -> (lo, hi)
        phi box (SI phi units).
    P0 : (n, n) array
    Pk, Mk : mapping coord -> (n, n) array
        Missing coordinates count as zero matrices.
    decay_rate : float
        Checked decay rate alpha [1/s] (>= 0).
    merged : list of (coord, svar), optional
        Product pairs to enumerate by their two diagonal corners; each is re-checked
        against the rule of :func:`merge_pairs` (P independent of the coordinate, the
        pair co-occurring in every monomial, positive intervals) and rejected otherwise.
        Default: all four combinations are checked.
    term_radius : mapping monomial -> (n, n) float array, optional
        Bounds ``|C_exact - C|`` of the model coefficients (:func:`term_radius`). With
        them the true model is ``A + dA`` with ``|dA(v)| <= sum R_mono prod |v|`` at every
        corner (multi-affine, like A), and every condition is tested with the exact
        margins of :func:`certify.exact.checks.margins_int`: (2) ``-(L) - diag(m) > 0``, (3)
        ``a_k + M_k - diag(m) >= 0`` (``a_k`` built from ``dA/dphi_k``, whose error is
        bounded the same way), so a pass proves the conditions for the exact model.

    Returns
    -------
    PDLFVerification
    """
    t0 = time.perf_counter()
    n = model.n
    alpha = float(decay_rate)
    if not (math.isfinite(alpha) and alpha >= 0.0):
        raise ValueError(f"`decay_rate` must be finite and >= 0 [1/s], got {decay_rate!r}")

    def arr(name, X):
        X = np.asarray(X, dtype=np.float64)
        if X.shape != (n, n):
            raise ValueError(f"`{name}` must have shape ({n}, {n}), got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ValueError(f"`{name}` must be finite")
        return X

    P0 = arr("P0", P0)
    Pk = {c: arr(f"Pk[{c}]", Pk[c]) for c in model.coords if c in Pk}
    Mk = {c: arr(f"Mk[{c}]", Mk[c]) for c in model.coords if c in Mk}
    counts = {"P_corners": 0, "lyapunov_corners": 0, "convexity": 0, "slack": 0}

    def fail(reason):
        return PDLFVerification(ok=False, reason=reason, decay_rate=alpha, decay_rate_verified=False,
                                counts=counts, seconds=time.perf_counter() - t0)

    fb = _full_box(model, box)
    for c in model.coords:
        lo, hi = fb[c]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            return fail(f"box of `{c}` is not a finite interval lo <= hi: {box[c]!r}")
    for name, X in [("P0", P0)] + [(f"Pk[{c}]", X) for c, X in Pk.items()] + [(f"Mk[{c}]", X) for c, X in Mk.items()]:
        if not np.array_equal(X, X.T):
            return fail(f"{name} is not exactly symmetric")
    pc = tuple(c for c in model.coords if c in Pk and np.any(Pk[c] != 0.0))
    mc = tuple(c for c in model.coords if c in Mk and np.any(Mk[c] != 0.0))
    allowed = merge_pairs(model, pc, fb)
    merged = [tuple(p) for p in (merged or [])]
    for p in merged:
        if p not in allowed:
            return fail(f"pair {p} may not be merged (P depends on it, it does not enter only as a product, "
                        f"or an interval is not positive)")
    P0e = dyadic_matrix(P0)
    Pke = {c: dyadic_matrix(Pk[c]) for c in pc}
    Mke = {c: dyadic_matrix(Mk[c]) for c in mc}
    ma, ea = dyadic(alpha)

    def delta(c):
        """(hi - lo)^2 / 4 exactly (a dyadic square)."""
        mh, eh = dyadic(fb[c][1])
        ml, el = dyadic(fb[c][0])
        e = min(eh, el)
        w = (mh << (eh - e)) - (ml << (el - e))
        return w * w, 2 * e - 2

    S = None
    if mc:
        parts = []
        for c in mc:
            dm, de = delta(c)
            N, e = Mke[c]
            parts.append((N * dm, e + de))
        S = dyadic_sum(parts)

    def P_at(vals):
        parts = [P0e]
        for c in pc:
            m, e = dyadic(vals[c])
            N, eN = Pke[c]
            parts.append((N * m, eN + e))
        return dyadic_sum(parts)

    Rterms = []
    if term_radius is not None:
        for mono, R in term_radius.items():
            R = np.asarray(R, dtype=np.float64)
            if R.shape != (n, n) or not np.all(np.isfinite(R)) or np.any(R < 0):
                return fail(f"term radius of {mono} must be a finite nonnegative ({n}, {n}) array")
            if mono not in model.terms:
                return fail(f"term radius given for {mono}, which is not a monomial of the model")
            if np.any(R):
                Rterms.append((tuple(mono), R))

    def radius_at(v, terms):
        """Exact (N, e) bound ``sum_mono R_mono prod_{x in mono} |v_x|`` of |dA| at the point v."""
        parts = []
        for mono, R in terms:
            m, e = 1, 0
            for x in mono:
                mv, ev = dyadic(abs(v[x]))
                m, e = m * mv, e + ev
            N, eR = dyadic_matrix(R)
            parts.append((N * m, eR + e))
        return dyadic_sum(parts) if parts else None

    def d_terms(terms, var):
        """Radius terms of dA/d var: a list (not summed in floats, which could round down)."""
        return [(tuple(x for x in mono if x != var), R) for mono, R in terms if var in mono]

    def margin(Pn, pe, rad, Mf):
        RN, re = rad
        return margins_int(np.vectorize(abs, otypes=[object])(Pn), pe, RN, re, Mf)

    # (1) P(v) > 0 at the corners of the coordinates P depends on
    min_eig = math.inf
    for v in _points(list(pc), fb, []):
        N, e = P_at(v)
        counts["P_corners"] += 1
        if not pd_int(N)[0]:
            return fail(f"P is not positive definite at the corner {v}")
        if float_diagnostics:
            min_eig = min(min_eig, _lambda_min_pd(to_float(N, e)))
    # (2) corner Lyapunov conditions (with the decay rate and the slack sum)
    max_eig = -math.inf
    fixed = {c: fb[c][0] for c in model.coords}
    for v in _points(_corner_names(model, pc), fb, merged, fixed):
        Pn, pe = P_at(v)
        An, ae = model.evaluate_exact(v)
        PA = Pn.dot(An)
        parts = [(PA + PA.T, pe + ae)]
        if alpha > 0.0:
            parts.append((Pn * (2 * ma), pe + ea))
        if S is not None:
            parts.append(S)
        Ln, le = dyadic_sum(parts)
        counts["lyapunov_corners"] += 1
        rad = radius_at(v, Rterms)
        if rad is not None and np.any(rad[0] != 0):
            Lneg, _ = subtract_diagonal(-Ln, le, margin(Pn, pe, rad, to_float(Ln, le)))
            counts["rounding_margins"] = counts.get("rounding_margins", 0) + 1
        else:
            Lneg = -Ln
        if not pd_int(Lneg)[0]:
            return fail(f"A^T P + P A + 2 alpha P + sum delta_k M_k is not negative definite at the "
                        f"corner {v} (alpha = {alpha!r} 1/s)")
        if float_diagnostics:
            max_eig = max(max_eig, -_lambda_min_pd(-to_float(Ln, le)))
    # (3) convexity along every coordinate P depends on: M_k >= 0, a_k + M_k >= 0
    for c in mc:
        counts["slack"] += 1
        if not psd_int(Mke[c][0]):
            return fail(f"slack M[{c}] is not positive semidefinite")
    dR = {c: d_terms(Rterms, c) for c in pc}
    for c in pc:
        dterms = model.derivative(c)
        dn = [v for v in _corner_names(model, (), dterms) if v != c]
        Pn, pe = Pke[c]
        for v in _points(dn, fb, merged, fixed):
            Gn, ge = model.evaluate_exact(v, dterms)
            PG = Pn.dot(Gn)
            parts = [(PG + PG.T, pe + ge)]
            if c in Mke:
                parts.append(Mke[c])
            Cn, ce = dyadic_sum(parts)
            counts["convexity"] += 1
            rad = radius_at(v, dR.get(c, []))
            if rad is not None and np.any(rad[0] != 0):
                Cn, _ = subtract_diagonal(Cn, ce, margin(Pn, pe, rad, to_float(Cn, ce)))
                counts["rounding_margins"] = counts.get("rounding_margins", 0) + 1
            if not psd_int(Cn):
                return fail(f"convexity along `{c}` fails: A_k^T P_k + P_k A_k + M_k is not positive "
                            f"semidefinite at {v}")
    return PDLFVerification(ok=True, reason="", decay_rate=alpha, decay_rate_verified=True,
                            min_eig_P=min_eig if math.isfinite(min_eig) else float("nan"),
                            max_vertex_eig=max_eig if math.isfinite(max_eig) else float("nan"),
                            counts=counts, seconds=time.perf_counter() - t0)




