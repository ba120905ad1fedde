r"""Certified region of attraction (ROA) of the QFT loop: which steps are proven to converge.

The T-S model (Eqs. 58-66) equals the reduced nonlinear loop (Eq. 11) only on the
validity region ``R`` of :class:`certify.model.sector.Region` (``lo <= x_p <= hi``,
``|P_L| <= f P_s``). An exactly verified Lyapunov certificate therefore proves
less than "globally asymptotically stable": it proves that every sublevel set
``Omega_c = {e : e^T P e <= c}`` *inside* ``R`` is forward invariant and lies in
the region of attraction of the equilibrium (Boyd, El Ghaoui, Feron &
Balakrishnan 1994, *Linear Matrix Inequalities in System and Control Theory*,
SIAM, Sec. 5.2). This module computes, in exact rational arithmetic, the largest
such level ``c*`` and the largest reference step whose initial error lies inside.
The derivations (and what exactly is proven) are in ``docs/roa.md``.

Geometry (error coordinates, Eq. 64)
------------------------------------
``e = x - x_eq``, ``x_eq = [x_pd, 0, kappa x_pd, 0, ...]`` with ``kappa = k / A``
[Pa/m]. The four faces ``c^T e <= b`` of ``R`` are::

    x_p <= hi      :  e_1 <=  hi - x_pd          (b0 = hi,      b1 = -1)
    x_p >= lo      : -e_1 <= -lo + x_pd          (b0 = -lo,     b1 = +1)
    P_L <= f P_s   :  e_3 <=  f P_s - kappa x_pd (b0 = f P_s,   b1 = -kappa)
    P_L >= -f P_s  : -e_3 <=  f P_s + kappa x_pd (b0 = f P_s,   b1 = +kappa)

i.e. ``b = b0 + b1 x_pd``. ``Omega_c`` lies in the half-space iff ``b >= 0`` and
``c q <= b^2`` with ``q = c^T P^{-1} c`` (``(P^{-1})_11`` or ``(P^{-1})_33``), so

    c*(x_pd) = min_faces b^2 / q.

A step from rest (``x = 0``, controller at 0) starts at ``e0 = -x_pd u``,
``u = [1, 0, kappa, 0, ..., 0]``, with ``V(e0) = x_pd^2 w``, ``w = u^T P u``. It is
certified iff ``V(e0) <= c*(x_pd)``, i.e. iff for every face
``x_pd^2 w q <= b^2`` and ``b >= 0``. Each such *condition* is a tuple
``(w, q, b0, b1)`` of exact rationals (:class:`Condition`).

Monotonicity
------------
For ``s = |x_pd|`` in the chosen direction the condition reads
``s sqrt(w q) <= b0 + b1' s`` and ``b0 + b1' s >= 0`` (``b0 >= 0`` because the
rest state ``x = 0`` lies in ``R``): both are linear in ``s`` and hold at
``s = 0``, so the certified steps of one condition form an interval ``[0, s_j]``
and those of all conditions the interval ``[0, min_j s_j]``. The largest
certified step is found by bisection on the float64 grid with an exact decision
at every candidate; the returned float ``s`` passes the exact test and its
successor fails it, so ``s <= max step < nextafter(s)``: rounded down.

Parameter boxes
---------------
* Common P (kind ``cqlf``): theta enters only through ``kappa`` (in ``u`` and
  ``b``) and ``P_s`` (in the P_L faces). ``b`` grows with ``P_s`` (take
  ``P_s,min``); for fixed ``P_s``, ``x_pd^2 w(kappa) q_1`` is convex in kappa
  (``w`` is a quadratic with leading coefficient ``P_33 > 0``) and
  ``b(kappa)^2 - x_pd^2 q_3 w(kappa)`` is concave in kappa (leading coefficient
  ``x_pd^2 (1 - q_3 P_33) <= 0`` by Cauchy-Schwarz, ``q_3 P_33 >= 1``), and ``b``
  is affine in kappa: the two end points of kappa decide every condition *exactly*
  (the test is necessary and sufficient for the whole box).
* Parameter-dependent ``P(phi) = P0 + sum phi_j P_j`` (kind ``pdlf-cover``, per
  box of a cover): ``u^T P(phi) u`` is affine in phi for fixed kappa and convex in
  kappa for fixed phi; decoupling the k inside ``u`` from the k-coordinate of phi
  gives the upper bound ``W = max`` over (phi corners) x (kappa ends);
  ``c^T P(phi)^{-1} c`` is convex in phi (matrix-fractional function of an affine
  P), so its maximum ``Q`` is at a phi corner; ``b`` is smallest at ``P_s,min`` and
  a kappa end. Conditions ``(W, Q, b0, b1)`` for both kappa ends then *suffice*
  (a rigorous bound, not necessary). The phi corners are an outward-rounded
  rational enclosure of the image of the theta box (``sqrt(P_s - P_r)``, ``1/m``)
  and ``P`` is evaluated there exactly from the stored ``P0``, ``Pk``.

Validity of the claim
---------------------
:func:`analyze` marks a result ``proof = True`` only if the certificate is exactly
verified (``status == "certified"`` after :func:`certify.certificate.load`), its
preset is ``physical`` and, for a common P, its stored vertices are bit-identical
to :func:`certify.model.tsmodel.qft_vertices` rebuilt from the recorded box, region,
preset, base parameters and controller. With the ``paper`` preset the numbers
are computed but are **not** a proof (the printed sector values of Eq. 61 do not
bound z1, z2 on the region).

Choosing P for the region (:func:`design_roa`)
----------------------------------------------
Boyd et al. (1994, Sec. 5.2) pose the invariant-ellipsoid LMIs in
``Q = P^{-1}``: ``A Q + Q A^T < 0``, ``c^T Q c <= b^2``,
``[[gamma, e0^T], [e0, Q]] >= 0``. By Schur complements the same feasible set is,
in P itself, ``A^T P + P A < 0``, ``[[b^2, c^T], [c, P]] >= 0``,
``e0^T P e0 <= gamma``; this module solves the P form (no float inversion of the
solver's matrix before the exact check), in the power-of-two state and time
scaling of :func:`certify.lmi.scale_vertices`, minimizing gamma for a design step
and bisecting on the step. Every candidate is verified exactly
(:func:`certify.exact.checks.verify_cqlf`) and analysed exactly; the result is a normal
``cqlf`` certificate with ``extra["purpose"] = "roa"``.
"""
from __future__ import annotations

import functools
import itertools
import math
import time
import warnings
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from hsim.model import params as _hp
from hsim.model.controller import Controller as _Controller
from hsim.model.controller import qft as _qft

from certify.exact.checks import verify_cqlf
from certify.exact.dyadic import ceil_float, dyadic_matrix, floor_float, largest_true, to_fraction_matrix
from certify.exact.linalg import exact_inverse, pd_and_inv_diag, pd_and_inv_diag_int, quad
from certify.model import coords as _coords
from certify.model.sector import Region

__all__ = [
    "Condition", "BoxBound", "RoaAnalysis", "RoaDesign", "analyze", "cqlf_box_bound", "pdlf_box_bound",
    "design_roa", "exact_inverse", "floor_float", "ceil_float", "quadratic_step_bound",
    "projection_ellipse", "check_trajectory", "plot_roa", "nominal_ranges", "relative_box",
    "SCOPE", "NOT_A_PROOF", "DEFAULT_ROA_EPS", "DEFAULT_STEP_TOL", "STATE_XP", "STATE_PL",
]

#: Indices of x_p and P_L in the reduced / T-S state ``[x_p, v_p, P_L, x_v, v_v, x_c...]``.
STATE_XP, STATE_PL = 0, 2

#: Strictness margins tried in turn for the vertex LMIs of the ROA design (scaled coordinates).
DEFAULT_ROA_EPS = (1e-7, 1e-6, 1e-5)
#: Relative stopping tolerance of the step bisection in :func:`design_roa`.
DEFAULT_STEP_TOL = 2e-3
#: Weight of ``t`` (``P_hat <= t I``) in the design objective ``gamma + REG t``: bounds the condition number.
DEFAULT_REG = 1e-5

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


# ---------------------------------------------------------------------------
# exact helpers
# ---------------------------------------------------------------------------














def _u(kappa):
    """``u = [1, 0, kappa, 0, ...]`` as a sparse dict (``e0 = -x_pd u``)."""
    return {STATE_XP: Fraction(1), STATE_PL: Fraction(kappa)}


# ---------------------------------------------------------------------------
# float grid bisection for a monotone (interval-valued) exact predicate
# ---------------------------------------------------------------------------






# ---------------------------------------------------------------------------
# conditions and per-box bounds
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Condition:
    """One exact sufficient (or, for a common P, necessary and sufficient) condition.

    ``x_pd^2 w q <= b^2`` and ``b >= 0`` with ``b = b0 + b1 x_pd``.

    Attributes
    ----------
    face : str
        ``"x_p <= hi"``, ``"x_p >= lo"``, ``"P_L <= f P_s"`` or ``"P_L >= -f P_s"``.
    w : Fraction
        ``V(e0) / x_pd^2`` bound: ``u^T P u`` [P units].
    q : Fraction
        ``c^T P^{-1} c`` bound [1/P units, times m^2 or Pa^2].
    b0, b1 : Fraction
        Face offset ``b = b0 + b1 x_pd`` [m or Pa].
    theta : dict
        Parameter values of the corner the condition belongs to (k [N/m], Ps [Pa]).
    """

    face: str
    w: Fraction
    q: Fraction
    b0: Fraction
    b1: Fraction
    theta: dict = field(default_factory=dict, compare=False)

    def b(self, s: Fraction) -> Fraction:
        return self.b0 + self.b1 * s

    def holds(self, s: Fraction) -> bool:
        b = self.b(s)
        return b >= 0 and s * s * self.w * self.q <= b * b

    def level(self, s: Fraction) -> Fraction:
        """``b^2 / q`` (0 if ``b < 0``): the largest level of a sublevel set inside this face."""
        b = self.b(s)
        return b * b / self.q if b >= 0 else Fraction(0)

    def step_estimate(self, direction: int) -> float:
        """Float estimate of the end ``s_j`` of this condition's interval of ``|x_pd|`` (inf if unbounded)."""
        b0, b1 = float(self.b0), float(self.b1) * direction
        r = math.sqrt(float(self.w) * float(self.q))
        lim = [b0 / (r - b1)] if r - b1 > 0 else []
        if b1 < 0:
            lim.append(b0 / -b1)
        return min(lim) if lim else math.inf


def _faces(region: Region, Ps_lo: Fraction, kappa: Fraction):
    lo, hi = Fraction(region.xp[0]), Fraction(region.xp[1])
    fps = Fraction(region.pl_frac) * Ps_lo
    return [("x_p <= hi", STATE_XP, hi, Fraction(-1)), ("x_p >= lo", STATE_XP, -lo, Fraction(1)),
            ("P_L <= f P_s", STATE_PL, fps, -kappa), ("P_L >= -f P_s", STATE_PL, fps, kappa)]


@dataclass
class BoxBound:
    """Exact ROA data of one quadratic Lyapunov function over one parameter box.

    Attributes
    ----------
    conditions : list of Condition
    bounds : dict
        The parameter box name -> (lo, hi) (SI).
    kind : str
        ``"cqlf"`` (conditions necessary and sufficient) or ``"pdlf"`` (sufficient).
    label : str
    """

    conditions: list
    bounds: dict
    kind: str = "cqlf"
    label: str = ""

    def ok(self, x_pd) -> bool:
        """Exact decision: is the step ``x_pd`` [m] certified on the whole box?"""
        s = Fraction(x_pd)
        return all(c.holds(s) for c in self.conditions)

    def c_star(self, x_pd) -> Fraction:
        """Exact worst-case level ``min_theta c*(x_pd, theta)`` (a lower bound for ``pdlf``)."""
        s = Fraction(x_pd)
        return min(c.level(s) for c in self.conditions)

    def v0(self, x_pd) -> Fraction:
        """Exact worst-case ``V(e0) = x_pd^2 max w`` (an upper bound for ``pdlf``)."""
        s = Fraction(x_pd)
        return s * s * max(c.w for c in self.conditions)

    def binding(self, x_pd) -> Condition:
        """The condition with the smallest slack ``b - |x_pd| sqrt(w q)`` (float, for reporting)."""
        s = float(x_pd)
        return min(self.conditions, key=lambda c: float(c.b(Fraction(x_pd))) - abs(s) * math.sqrt(float(c.w * c.q)))

    def max_step(self, direction: int = 1) -> float:
        """Largest float ``|x_pd|`` [m] certified in ``direction`` (+1 or -1), rounded down."""
        if direction not in (1, -1):
            raise ValueError(f"`direction` must be +1 or -1, got {direction!r}")
        est = min(c.step_estimate(direction) for c in self.conditions)
        if not math.isfinite(est):  # pragma: no cover - the x_p faces always bound the step
            raise RuntimeError("internal: unbounded certified step")
        hi = max(2.0 * est, 1e-300)
        while self.ok(direction * hi):  # pragma: no cover - the estimate is never off by 2x
            hi *= 2.0
        return largest_true(lambda t: self.ok(direction * t), hi)


def cqlf_box_bound(P, *, region: Region, ranges, A: float, label: str = "") -> BoxBound:
    """Exact conditions of a common P over a parameter box (necessary and sufficient).

    Parameters
    ----------
    P : (n, n) array_like
        Exactly symmetric positive definite Lyapunov matrix [SI error coordinates].
    region : Region
    ranges : mapping
        Needs ``Ps`` [Pa] and ``k`` [N/m] as (lo, hi).
    A : float
        Piston area A1 [m^2] (``kappa = k / A``).

    Raises
    ------
    ValueError
        P not exactly symmetric and positive definite.
    """
    Pa = np.asarray(P, dtype=np.float64)
    if not np.array_equal(Pa, Pa.T):
        raise ValueError("`P` must be exactly symmetric")
    F = to_fraction_matrix(Pa, name="P")
    pd, qd = pd_and_inv_diag(F, (STATE_XP, STATE_PL))
    if not pd:
        raise ValueError("`P` must be positive definite (exact test failed)")
    Ps_lo = Fraction(float(ranges["Ps"][0]))
    Af = Fraction(float(A))
    conds = []
    for k in sorted({float(ranges["k"][0]), float(ranges["k"][1])}):
        kappa = Fraction(k) / Af
        w = quad(F, _u(kappa))
        for face, i, b0, b1 in _faces(region, Ps_lo, kappa):
            conds.append(Condition(face, w, qd[i], b0, b1, {"k": k, "Ps": float(Ps_lo)}))
    bounds = {"Ps": tuple(map(float, ranges["Ps"])), "k": tuple(map(float, ranges["k"]))}
    return BoxBound(conds, bounds, "cqlf", label)


# --- parameter-dependent P over a box -----------------------------------------------
#: phi coordinate -> theta name (P(phi) = P0 + sum_c phi_c Pk[c], the convention of certify.pdlf).


def _pk_dict(Pk):
    if isinstance(Pk, dict):
        return {str(c): np.asarray(v, dtype=np.float64) for c, v in Pk.items()}
    arr = np.asarray(Pk, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[0] != len(_coords.ORDER):
        raise ValueError(f"`Pk` must be a dict coord -> (n, n) or an array of shape (6, n, n), got {arr.shape}")
    return dict(zip(_coords.ORDER, arr))


def pdlf_box_bound(P0, Pk, bounds, *, region: Region, A: float, Pr: float = 0.0, label: str = "",
                   check=None) -> BoxBound:
    """Sufficient exact conditions for ``P(phi) = P0 + sum_c phi_c Pk[c]`` over one parameter box.

    Parameters
    ----------
    P0 : (n, n) array_like
    Pk : mapping coord -> (n, n) array_like
        Coordinates among ``sqrtPs`` [Pa^(1/2)], ``beta`` [Pa], ``k`` [N/m], ``d`` [N s/m],
        ``minv`` [1/kg], ``ksp`` [m/V] (:data:`_coords.THETA_OF`); a sequence of 6 matrices is read in that order.
    bounds : mapping
        The theta box name -> (lo, hi) (SI); needs ``Ps`` and ``k`` and every theta behind a coordinate of Pk.
    region : Region
    A : float
        Piston area [m^2].
    Pr : float
        Return pressure [Pa] (``sqrtPs = sqrt(P_s - P_r)``).
    check : callable, optional
        ``check(theta) -> (n, n)`` float P at a theta (e.g. ``cover.P``): compared with the affine
        form at the box centre (relative 1e-9) to catch a different coordinate convention.

    Raises
    ------
    ValueError
        P not positive definite at some corner of the enclosure, or the convention check fails.
    """
    P0 = np.asarray(P0, dtype=np.float64)
    Pk = _pk_dict(Pk)
    unknown = set(Pk) - set(_coords.THETA_OF)
    if unknown:
        raise ValueError(f"`Pk` has unknown coordinate(s) {sorted(unknown)}; expected names in {_coords.ORDER}")
    coords = [c for c in _coords.ORDER if c in Pk and np.any(Pk[c] != 0.0)]
    if check is not None:
        centre = {}
        for name, (lo, hi) in bounds.items():
            centre[name] = 0.5 * (float(lo) + float(hi))
        Pc = P0.copy()
        for c in coords:
            v = centre[_coords.THETA_OF[c]]
            Pc = Pc + _coords.phi_value(c, v, Pr) * Pk[c]
        ref = np.asarray(check(centre), dtype=np.float64)
        scale = np.sqrt(np.abs(np.outer(np.diag(ref), np.diag(ref)))) + 1e-300
        if not np.all(np.abs(Pc - ref) <= 1e-9 * scale):
            raise ValueError("coverage box: P(theta) != P0 + sum_c phi_c Pk[c] with phi = (sqrt(Ps - Pr), beta, k, "
                             "d, 1/m, ksp) at the box centre; the certificate uses another convention")
    def ints(M):   # (nested ints N, e >= 0) with M == N / 2**e
        N, e = dyadic_matrix(M)
        return N.tolist(), -e

    I0, e0 = ints(P0)
    Ik = {c: ints(Pk[c]) for c in coords}
    ivals = {c: _coords.phi_interval_exact(c, *bounds[_coords.THETA_OF[c]], Pr) for c in coords}
    n = P0.shape[0]
    Af = Fraction(float(A))
    klo, khi = (Fraction(float(v)) for v in bounds["k"])
    kappas = sorted({klo / Af, khi / Af})
    E = max([e0] + [Ik[c][1] for c in coords])
    W, Qmax = None, {STATE_XP: None, STATE_PL: None}
    for corner in itertools.product(*(ivals[c] for c in coords)):
        # exact integer form of the corner matrix: P(phi) = N / (2^E L), L = lcm of the phi denominators
        L = 1
        for phi in corner:
            L = math.lcm(L, phi.denominator)
        f0 = L << (E - e0)
        N = [[v * f0 for v in row] for row in I0]
        for c, phi in zip(coords, corner):
            Gc, ec = Ik[c]
            fc = phi.numerator * (L // phi.denominator) << (E - ec)
            for i in range(n):
                Ni, Gi = N[i], Gc[i]
                for j in range(n):
                    if Gi[j]:
                        Ni[j] += fc * Gi[j]
        den = L << E
        pd, qd = pd_and_inv_diag_int(N, den, (STATE_XP, STATE_PL))
        if not pd:
            raise ValueError(f"P(phi) is not positive definite at the enclosure corner "
                             f"{dict(zip(coords, map(float, corner)))}")
        for kap in kappas:
            a, b = STATE_XP, STATE_PL
            w = (N[a][a] + 2 * kap * N[a][b] + kap * kap * N[b][b]) / den       # u^T P u, exact
            W = w if W is None or w > W else W
        for i in (STATE_XP, STATE_PL):
            Qmax[i] = qd[i] if Qmax[i] is None or qd[i] > Qmax[i] else Qmax[i]
    Ps_lo = Fraction(float(bounds["Ps"][0]))
    conds = []
    for kap in kappas:
        for face, i, b0, b1 in _faces(region, Ps_lo, kap):
            conds.append(Condition(face, W, Qmax[i], b0, b1, {"k": float(kap * Af), "Ps": float(Ps_lo)}))
    return BoxBound(conds, {k: tuple(map(float, v)) for k, v in bounds.items()}, "pdlf", label)


def quadratic_step_bound(region: Region, ranges, A: float, direction: int = 1) -> float:
    """Upper bound [m] on the step any centred quadratic sublevel certificate can give.

    For every ``P > 0``: ``(u^T P u)(e_1^T P^{-1} e_1) >= 1`` and
    ``(u^T P u)(e_3^T P^{-1} e_3) >= kappa^2`` (Cauchy-Schwarz), so the x_p face needs
    ``2 s <= hi`` (``-lo`` for negative steps) and the P_L face ``2 kappa_max s <= f P_s,min``:
    the ellipsoid is centred on the equilibrium and contains both ``e0`` and ``-e0``.
    Holds also for a parameter-dependent P (per theta, at the worst corner).
    """
    lim_x = (region.xp[1] if direction > 0 else -region.xp[0]) / 2.0
    kappa = float(ranges["k"][1]) / A
    lim_p = region.pl_frac * float(ranges["Ps"][0]) / (2.0 * kappa) if kappa > 0 else math.inf
    return min(lim_x, lim_p)


# ---------------------------------------------------------------------------
# analysis of a certificate
# ---------------------------------------------------------------------------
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
    boxes : list of BoxBound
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
        A path is loaded with :func:`certify.certificate.load` (which re-verifies it).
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
        from certify.certificate import load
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
    notes.append("per box: V(e0) bounded over (phi corners) x (kappa ends), c^T P^-1 c maximized over phi "
                 "corners (convex), faces at P_s,min and kappa ends: sufficient conditions")
    return RoaAnalysis(kind="pdlf-cover", boxes=boxes, region=region, ranges=ranges, A=base.A, preset=preset,
                       proof=not reasons, reasons=reasons, notes=notes, coverage=coverage, P=None, base=base,
                       decay_rate=float(getattr(cover, "decay_rate", float("nan"))), source=source)


# ---------------------------------------------------------------------------
# ROA design LMI (P form, Boyd et al. 1994 Sec. 5.2)
# ---------------------------------------------------------------------------
class _RoaLMI:
    """One compiled cvxpy problem per (r, n): min gamma + reg t over the scaled P_hat.

    Constraints (scaled coordinates, see :func:`design_roa`)::

        At_rho^T Ph + Ph At_rho <= -eps I         (every vertex)
        [[beta_i, e_i^T], [e_i, Ph]] >= 0          (i = x_p, P_L: (Ph^{-1})_ii <= beta_i)
        trace(E_j Ph) <= gamma                     (E_j = e0_j e0_j^T, both kappa ends)
        Ph <= t I
    """

    def __init__(self, r, n):
        import cvxpy as cp

        self.cp = cp
        I = np.eye(n)
        self.P = cp.Variable((n, n), symmetric=True, name="Ph")
        self.gamma = cp.Variable(name="gamma")
        self.t = cp.Variable(name="t")
        self.A = [cp.Parameter((n, n), name=f"A{p}") for p in range(r)]
        self.eps = cp.Parameter(nonneg=True, name="eps")
        self.reg = cp.Parameter(nonneg=True, name="reg")
        self.beta = [cp.Parameter((1, 1), nonneg=True, name=f"beta{i}") for i in range(2)]
        self.E = [cp.Parameter((n, n), PSD=True, name=f"E{j}") for j in range(2)]
        cons = [self.P << self.t * I]
        for a in self.A:
            cons.append(a.T @ self.P + self.P @ a + self.eps * I << 0)
        for bi, idx in zip(self.beta, (STATE_XP, STATE_PL)):
            ei = I[idx][None, :]
            cons.append(cp.bmat([[bi, ei], [ei.T, self.P]]) >> 0)
        for Ej in self.E:
            cons.append(cp.trace(Ej @ self.P) <= self.gamma)
        self.problem = cp.Problem(cp.Minimize(self.gamma + self.reg * self.t), cons)

    def solve(self, At, beta, E, eps, reg, opts):
        cp = self.cp
        for a, v in zip(self.A, At):
            a.value = v
        for p, v in zip(self.beta, beta):
            p.value = np.array([[v]])
        for p, v in zip(self.E, E):
            p.value = v
        self.eps.value = eps
        self.reg.value = reg
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": the status is recorded, and only the exact check certifies
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=cp.CLARABEL, **opts)
        except cp.error.SolverError as exc:
            return "solver_error", None, str(exc)
        Ph = None if self.P.value is None else np.array(self.P.value, dtype=np.float64)
        return str(self.problem.status), Ph, ""


@functools.lru_cache(maxsize=8)
def _roa_lmi(r, n):
    return _RoaLMI(r, n)


@dataclass
class RoaDesign:
    """Outcome of :func:`design_roa`.

    Attributes
    ----------
    certificate : certify.certificate.Certificate or None
        ``kind = "cqlf"`` with ``extra["purpose"] = "roa"``; None if no candidate passed
        the exact verification.
    analysis : RoaAnalysis or None
        Exact analysis of the certificate.
    max_step : float
        Largest certified step of the best P [m] (0 if none).
    target : float or None
        Requested design step [m] (None: maximized).
    solves : list of dict
        One entry per SDP solve: design step, eps, solver status, gamma, exactly verified,
        exact max step, seconds.
    model : certify.model.tsmodel.VertexModel
    """

    certificate: object
    analysis: RoaAnalysis | None
    max_step: float
    target: float | None
    solves: list
    model: object
    seconds: float = 0.0

    @property
    def certified(self) -> bool:
        """True iff a P was exactly verified and (for a target step) the target is certified."""
        if self.certificate is None or self.analysis is None:
            return False
        return self.analysis.ok(self.target) if self.target is not None else self.max_step > 0.0


def nominal_ranges(base=None) -> dict:
    """The frozen nominal point as a degenerate box name -> (v, v) (SI)."""
    base = _hp.nominal() if base is None else base
    return {n: (getattr(base, n), getattr(base, n)) for n in _hp.UNCERTAIN}


def relative_box(rel: float, base=None) -> dict:
    """Box ``v (1 -+ rel)`` around the base point for every uncertain parameter (k = 0 stays 0)."""
    rel = float(rel)
    if not (math.isfinite(rel) and 0.0 <= rel < 1.0):
        raise ValueError(f"`rel` must satisfy 0 <= rel < 1 [-], got {rel!r}")
    base = _hp.nominal() if base is None else base
    return {n: (getattr(base, n) * (1.0 - rel), getattr(base, n) * (1.0 + rel)) for n in _hp.UNCERTAIN}


def _decay_estimate(Ph, At, k):
    """Float estimate [1/s] of the largest alpha with A^T P + P A + 2 alpha P < 0 (scaled data)."""
    import scipy.linalg

    best = math.inf
    for a in At:
        M = -(a.T @ Ph + Ph @ a)
        M = 0.5 * (M + M.T)
        try:
            lam = scipy.linalg.eigh(M, 0.5 * (Ph + Ph.T), eigvals_only=True)[0]
        except (np.linalg.LinAlgError, ValueError):
            return 0.0
        best = min(best, 0.5 * lam)
    return max(0.0, math.ldexp(best, k))


def design_roa(ranges="table4", *, region: Region = Region(), preset: str = "physical", base=None,
               controller=None, x_pd=None, eps=DEFAULT_ROA_EPS, reg: float = DEFAULT_REG,
               step_tol: float = DEFAULT_STEP_TOL, max_solves: int = 24, solver_opts=None) -> RoaDesign:
    """Choose a common P that certifies the largest step (or a given step) for a box and region.

    Solves, in the scaled coordinates of :func:`certify.lmi.scale_vertices`
    (``At = D^{-1} A D / 2**k``, ``P = D^{-1} Ph D^{-1} / sigma``, all factors powers of two)::

        min gamma + reg t   s.t.  At^T Ph + Ph At <= -eps I (vertices),  Ph <= t I,
                                  (Ph^{-1})_ii <= beta_i = b_i^2 / (d_i^2 sigma) (i = x_p, P_L),
                                  et0^T Ph et0 <= gamma  (et0 = D^{-1} e0 / sqrt(sigma), kappa ends)

    so ``gamma`` is ``max V(e0)`` for the design step and ``{V <= 1}`` lies inside the region
    (``b_i`` the smallest face offset of state i over the box). Each solution is mapped
    back exactly, verified exactly (:func:`certify.exact.checks.verify_cqlf` on all vertices) and
    analysed exactly (:class:`RoaAnalysis`); the margins ``eps`` are tried in turn until
    one verifies. Without ``x_pd`` the design step is bisected between 0 and
    :func:`quadratic_step_bound`, keeping the P with the largest exactly certified step.

    Parameters
    ----------
    ranges : str, path or mapping
        Parameter box (:func:`hsim.model.params.ranges`; see also :func:`nominal_ranges`, :func:`relative_box`).
    region : Region
    preset : {"physical", "paper"}
    base : hsim.model.params.Params, optional
    controller : hsim.model.controller.Controller, optional
    x_pd : float, optional
        Design step [m] (positive); default: maximize.
    eps : float or sequence of float
        Strictness margins of the vertex LMIs (scaled), tried in order.
    reg : float
        Weight of the condition-number term.
    step_tol : float
        Relative tolerance of the bisection on the step.
    max_solves : int
        Budget of SDP solves.
    solver_opts : dict, optional
        Clarabel settings (default :data:`certify.lmi.DEFAULT_SOLVER_OPTS`).

    Returns
    -------
    RoaDesign

    Raises
    ------
    ValueError
        Bad box/region/preset, a non-positive design step, or a step whose equilibrium leaves the region.
    """
    from certify.certificate import Certificate
    from hsim.io import plain as _jsonable

    from certify.lmi import DEFAULT_SOLVER_OPTS, scale_vertices
    from certify.model.tsmodel import qft_vertices

    t_start = time.perf_counter()
    base = _hp.nominal() if base is None else base
    ctrl = _qft() if controller is None else controller
    model = qft_vertices(ranges, preset=preset, region=region, base=base, controller=ctrl)
    from certify.model.rebuild import vertex_radius
    radius = vertex_radius(model)
    box = {k: (float(a), float(b)) for k, (a, b) in model.ranges.items()}
    eps_list = (float(eps),) if np.ndim(eps) == 0 else tuple(float(e) for e in eps)
    if not eps_list or any(not (math.isfinite(e) and e > 0.0) for e in eps_list):
        raise ValueError(f"`eps` must be positive margins, got {eps!r}")
    opts = dict(DEFAULT_SOLVER_OPTS)
    opts.update(solver_opts or {})
    V = model.vertices
    Vu = np.unique(V.reshape(V.shape[0], -1), axis=0).reshape(-1, V.shape[1], V.shape[2])
    At, e, k = scale_vertices(Vu)
    d = np.ldexp(1.0, e)
    n = V.shape[1]
    lmi = _roa_lmi(At.shape[0], n)
    A1 = base.A
    Ps_lo = box["Ps"][0]
    kaps = [box["k"][0] / A1, box["k"][1] / A1]
    ubound = quadratic_step_bound(region, box, A1, 1)
    if x_pd is not None:
        x_pd = float(x_pd)
        if not (math.isfinite(x_pd) and x_pd > 0.0):
            raise ValueError(f"`x_pd` must be a positive design step [m], got {x_pd!r}")

    solves = []
    best = {"P": None, "step": 0.0, "an": None, "ver": None, "row": None, "Ph": None}

    def face_offsets(s):
        bx = min(region.xp[1] - s, s - region.xp[0])
        bp = min(region.pl_frac * Ps_lo - kk * s for kk in kaps)
        return bx, bp

    def attempt(s):
        bx, bp = face_offsets(s)
        if not (bx > 0.0 and bp > 0.0):
            raise ValueError(f"design step x_pd = {s!r} m puts the equilibrium on or outside the validity region "
                             f"{region.to_dict()}")
        bsq = (bx * bx / (d[STATE_XP] ** 2), bp * bp / (d[STATE_PL] ** 2))
        sigma = 2.0 ** round(math.log2(min(bsq)))
        beta = (bsq[0] / sigma, bsq[1] / sigma)
        E = []
        for kk in kaps:
            e0 = np.zeros(n)
            e0[STATE_XP], e0[STATE_PL] = -s, -kk * s
            et = e0 / d / math.sqrt(sigma)
            E.append(np.outer(et, et))
        row = None
        for ep in eps_list:
            t0 = time.perf_counter()
            st, Ph, err = lmi.solve(At, beta, E, ep, reg, opts)
            dt = time.perf_counter() - t0
            row = {"x_pd": s, "eps": ep, "solver_status": st, "gamma": None, "verified": False,
                   "max_step": 0.0, "seconds": dt, "error": err}
            solves.append(row)
            if Ph is None or not np.all(np.isfinite(Ph)) or not st.startswith("optimal"):
                continue
            Ph = np.triu(Ph) + np.triu(Ph, 1).T
            P = Ph / d[:, None] / d[None, :] / sigma           # exact: powers of two
            row["gamma"] = float(max(np.trace(Ej @ Ph) for Ej in E))
            ver = verify_cqlf(P, V, symmetrize=False, radius=radius)
            row["verified"] = bool(ver.ok)
            if not ver.ok:
                row["error"] = ver.reason
                continue
            bb = cqlf_box_bound(P, region=region, ranges=box, A=A1)
            ms = bb.max_step(1)
            row["max_step"] = ms
            if ms > best["step"]:
                best.update(P=P, step=ms, ver=ver, row=row, Ph=Ph)
            return ms
        return 0.0

    if x_pd is not None:
        attempt(x_pd)
    else:
        lo, hi = 0.0, ubound
        while len(solves) < max_solves and hi - lo > step_tol * hi:
            mid = 0.5 * (lo + hi)
            ms = attempt(mid)
            lo = max(lo, ms if ms >= mid else lo, best["step"])
            if ms < mid:
                hi = mid
    cert = an = None
    if best["P"] is not None:
        P = best["P"]
        rate_est = _decay_estimate(best["Ph"], At, k)
        rate, ver = 0.0, best["ver"]
        for f in (0.9, 0.5, 0.1):
            if rate_est <= 0.0:
                break
            v = verify_cqlf(P, V, decay_rate=f * rate_est, symmetrize=False, radius=radius)
            if v.ok and v.decay_rate_verified:
                rate, ver = f * rate_est, v
                break
        bb = cqlf_box_bound(P, region=region, ranges=box, A=A1)
        ms = bb.max_step(1)
        roa = {"x_pd_design": best["row"]["x_pd"], "gamma": best["row"]["gamma"], "eps": best["row"]["eps"],
               "solver_status": best["row"]["solver_status"], "max_step": ms,
               "c_star_at_max_step": floor_float(bb.c_star(ms)), "region": region.to_dict(),
               "quadratic_bound": ubound, "target": x_pd, "reg": reg, "n_solves": len(solves),
               "scaling": {"state_exponents": [int(x) for x in e], "time_exponent": int(k)},
               "formulation": "P form of Boyd et al. 1994 Sec. 5.2 (equivalent to the Q = P^-1 form)"}
        extra = {"purpose": "roa", "roa": roa, "solver_settings": {"solver": "CLARABEL", "backend": "cvxpy", **opts}}
        cert = Certificate(P=P, vertices=V, kind="cqlf", status="certified", state_names=list(model.state_names),
                           model="qft", ranges={kk: [a, b] for kk, (a, b) in box.items()},
                           sector=_jsonable(dict(model.sector)), preset=preset, decay_rate=float(rate),
                           eps=float(best["row"]["eps"]), min_eig_P=float(ver.min_eig_P),
                           max_vertex_eig=float(ver.max_vertex_eig), reason="", extra=_jsonable(extra),
                           recipe=_jsonable(dict(model.recipe)), verification=ver)
        an = analyze(cert, base=base, controller=ctrl)
    return RoaDesign(certificate=cert, analysis=an, max_step=an.max_step(1) if an else 0.0, target=x_pd,
                     solves=solves, model=model, seconds=time.perf_counter() - t_start)


# ---------------------------------------------------------------------------
# cross-checks and plots
# ---------------------------------------------------------------------------
def projection_ellipse(P, c: float, idx=(STATE_XP, STATE_PL), n_points: int = 361) -> np.ndarray:
    """Boundary of the projection of ``{e : e^T P e <= c}`` on two coordinates.

    The projection is the ellipse ``{y : y^T (E P^{-1} E^T)^{-1} y <= c}`` (``E`` selects
    ``idx``); returned as points ``(n_points, 2)`` relative to the centre (float).
    """
    P = np.asarray(P, dtype=np.float64)
    d = np.sqrt(np.diag(P))
    Ps = P / d[:, None] / d[None, :]                 # equilibrate: P = D Ps D
    Q = np.linalg.inv(Ps) / d[:, None] / d[None, :]
    S = Q[np.ix_(idx, idx)] * float(c)
    L = np.linalg.cholesky(0.5 * (S + S.T))
    t = np.linspace(0.0, 2.0 * math.pi, n_points)
    return (L @ np.vstack([np.cos(t), np.sin(t)])).T


def check_trajectory(P, traj, *, x_pd, k, A, region: Region, Ps: float, c_star: float | None = None) -> dict:
    """V(t) = e^T P e along a simulated trajectory (reduced model) and region containment.

    Parameters
    ----------
    P : (n, n) array
    traj : hsim.simulate.Trajectory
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


def plot_roa(analysis: RoaAnalysis, path, *, x_pd=None, n_traj: int = 6, seed: int = 0, t_end: float = 1.0,
             title=None, extra_steps=()) -> dict:
    """Plot the certified sublevel sets projected on (x_p, P_L) with the validity region and trajectories.

    For a common P (``cqlf``): one ellipse ``{V <= c*}`` and one ``{V <= V(e0)}`` per end of
    the k range (the equilibrium ``(x_pd, k x_pd / A)`` moves with k), the validity region at
    ``P_s,min`` and reduced-model trajectories from rest for the box corners in (k, P_s) and
    ``n_traj`` random parameter points (``seed``). Steps in ``extra_steps`` (e.g. the Fig. 2
    steps) are simulated too and drawn dashed if they are not certified.

    Returns a dict with the trajectories' check results (V non-increasing, inside region).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hsim.simulate import simulate

    if analysis.kind != "cqlf" or analysis.P is None or not analysis.boxes:
        raise ValueError("plot_roa: needs a common-P (cqlf) analysis with a usable P")
    xs = analysis.max_step(1) if x_pd is None else float(x_pd)
    P = analysis.P
    reg = analysis.region
    Ps_lo = analysis.ranges["Ps"][0]
    base = analysis.base
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    lo, hi = reg.xp
    fp = reg.pl_frac * Ps_lo / 1e6
    ax.add_patch(matplotlib.patches.Rectangle((lo, -fp), hi - lo, 2 * fp, fill=False, ec="k", lw=1.2,
                                              label=f"validity region (P_s = {Ps_lo / 1e6:g} MPa)"))
    ks = sorted({analysis.ranges["k"][0], analysis.ranges["k"][1]})
    cs = analysis.c_star(xs)
    for kk in ks:
        ctr = np.array([xs, kk * xs / analysis.A])
        u = np.zeros(P.shape[0])
        u[STATE_XP], u[STATE_PL] = 1.0, kk / analysis.A
        v0 = xs * xs * float(u @ P @ u)
        for c, sty, lab in ((cs, "-", "{V <= c*}"), (v0, ":", "{V <= V(e0)}")):
            if c <= 0:
                continue
            pts = projection_ellipse(P, c) + ctr
            ax.plot(pts[:, 0], pts[:, 1] / 1e6, sty, color="tab:blue" if kk == ks[0] else "tab:purple",
                    label=f"{lab}, k = {kk / 1e3:g} kN/m")
        ax.plot(*ctr * [1, 1e-6], "x", color="k")
    rng = np.random.default_rng(seed)
    pts_theta = []
    for kk in ks:
        for ps in sorted({analysis.ranges["Ps"][0], analysis.ranges["Ps"][1]}):
            th = {nm: 0.5 * (a + b) for nm, (a, b) in analysis.ranges.items()}
            th.update(k=kk, Ps=ps)
            pts_theta.append(th)
    for _ in range(n_traj):
        pts_theta.append({nm: float(rng.uniform(a, b)) if b > a else a for nm, (a, b) in analysis.ranges.items()})
    checks = []
    steps = [(xs, True)] + [(float(s), analysis.ok(s) and analysis.proof) for s in extra_steps]
    for s, certified in steps:
        for th in pts_theta:
            p = base.replace(**th)
            tr = simulate(p, x_pd=s, t_end=t_end, model="reduced", rtol=1e-8, controller=analysis.controller)
            chk = check_trajectory(P, tr, x_pd=s, k=th["k"], A=analysis.A, region=reg, Ps=th["Ps"],
                                   c_star=analysis.c_star(s) if certified else None)
            chk.pop("V")
            chk.update(x_pd=s, theta=th, certified=bool(analysis.theta_ok(th, s)))
            checks.append(chk)
            ax.plot(tr.x[:, 0], tr.x[:, 2] / 1e6, "-" if chk["certified"] else "--", lw=0.7,
                    color="tab:green" if chk["certified"] else "tab:red", alpha=0.8)
    ax.plot([], [], "-", color="tab:green", lw=0.7, label="reduced-model trajectories (certified step)")
    if extra_steps:
        ax.plot([], [], "--", color="tab:red", lw=0.7, label="trajectories of steps not certified")
    ax.plot([0], [0], "o", color="k", ms=4, label="start (rest)")
    ax.set_xlabel("x_p [m]")
    ax.set_ylabel("P_L [MPa]")
    tag = "" if analysis.proof else "  (NOT A PROOF)"
    ax.set_title(title or f"certified sublevel sets, step {xs:.5g} m, preset {analysis.preset}{tag}", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return {"x_pd": xs, "c_star": cs, "trajectories": checks}
