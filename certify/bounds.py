r"""Exact sublevel-set bounds: which steps from rest a quadratic Lyapunov function keeps in the region.

The T-S model (Eqs. 58-66) equals the reduced nonlinear loop (Eq. 11) only on the
validity region ``R`` of :class:`certify.model.sector.Region` (``lo <= x_p <= hi``,
``|P_L| <= f P_s``). A sublevel set ``Omega_c = {e : e^T P e <= c}`` of a verified
Lyapunov function proves convergence only if it lies inside ``R``. This module decides,
in exact rational arithmetic, for one parameter box, whether the initial error of a
step lies in such a set (:class:`BoxBound`). What is proven and the derivations are in
``docs/roa.md``; :mod:`certify.roa` applies these bounds to certificates.

Geometry (error coordinates, Eq. 64)
------------------------------------
``e = x - x_eq``, ``x_eq = [x_pd, 0, kappa x_pd, 0, ...]`` with ``kappa = k / A``
[Pa/m]. The four faces ``c^T e <= b`` of ``R`` are (:func:`faces`)::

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
* Common P (:func:`cqlf_box_bound`): theta enters only through ``kappa`` (in ``u`` and
  ``b``) and ``P_s`` (in the P_L faces). ``b`` grows with ``P_s`` (take
  ``P_s,min``); for fixed ``P_s``, ``x_pd^2 w(kappa) q_1`` is convex in kappa
  (``w`` is a quadratic with leading coefficient ``P_33 > 0``) and
  ``b(kappa)^2 - x_pd^2 q_3 w(kappa)`` is concave in kappa (leading coefficient
  ``x_pd^2 (1 - q_3 P_33) <= 0`` by Cauchy-Schwarz, ``q_3 P_33 >= 1``), and ``b``
  is affine in kappa: the two end points of kappa decide every condition *exactly*
  (the test is necessary and sufficient for the whole box).
* Parameter-dependent ``P(phi) = P0 + sum phi_j P_j`` (:func:`pdlf_box_bound`, one box
  of a cover): ``u^T P(phi) u`` is affine in phi for fixed kappa and convex in
  kappa for fixed phi; decoupling the k inside ``u`` from the k-coordinate of phi
  gives the upper bound ``W = max`` over (phi corners) x (kappa ends);
  ``c^T P(phi)^{-1} c`` is convex in phi (matrix-fractional function of an affine
  P), so its maximum ``Q`` is at a phi corner; ``b`` is smallest at ``P_s,min`` and
  a kappa end. Conditions ``(W, Q, b0, b1)`` for both kappa ends then *suffice*
  (a rigorous bound, not necessary). Sharper, and the default (``per_corner``): with the
  common level ``L = x_pd^2 W``, a P_L face needs ``P(phi) >= L c c^T / b^2`` at every theta,
  and ``1 / b^2`` is convex along ``sqrt(P_s - P_r)`` (when ``5 f (P_s - P_r) >= f P_r + b1 x_pd``,
  checked at both kappa ends) and along ``kappa``, so ``v^T P(phi) v - L (c^T v)^2 / b^2`` is concave
  along every coordinate (moving along kappa first, then sqrtPs) and its minimum over the box is at a
  corner: each phi corner is tested
  with its own ``q = c^T P(corner)^{-1} c`` and its own offset ``b`` (its ``P_s`` when P depends
  on ``sqrtPs``, its ``kappa = k / A`` when P depends on ``k``; docs/roa.md Sec. 3). The phi corners are an outward-rounded
  rational enclosure of the image of the theta box (``sqrt(P_s - P_r)``, ``1/m``)
  and ``P`` is evaluated there exactly from the stored ``P0``, ``Pk``.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from certify.exact.dyadic import dyadic_matrix, largest_true, to_fraction_matrix
from certify.exact.linalg import pd_and_inv_diag, pd_and_inv_diag_int, quad
from certify.model import coords as _coords
from certify.model.sector import Region

__all__ = ["Condition", "BoxBound", "faces", "face_offsets", "cqlf_box_bound", "pdlf_box_bound", "quadratic_step_bound",
           "STATE_XP", "STATE_PL"]

#: Indices of x_p and P_L in the reduced / T-S state ``[x_p, v_p, P_L, x_v, v_v, x_c...]``.
STATE_XP, STATE_PL = 0, 2


def _u(kappa):
    """``u = [1, 0, kappa, 0, ...]`` as a sparse dict (``e0 = -x_pd u``)."""
    return {STATE_XP: Fraction(1), STATE_PL: Fraction(kappa)}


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
    pre : (Fraction, Fraction) or None
        ``(p0, p1)``: the condition also requires ``p0 + p1 x_pd >= 0`` (the convexity in ``P_s`` a
        per-corner P_L condition rests on, :func:`pdlf_box_bound`); None: no such requirement.
    """

    face: str
    w: Fraction
    q: Fraction
    b0: Fraction
    b1: Fraction
    theta: dict = field(default_factory=dict, compare=False)
    pre: tuple | None = None

    def b(self, s: Fraction) -> Fraction:
        return self.b0 + self.b1 * s

    def _pre_ok(self, s: Fraction) -> bool:
        return self.pre is None or self.pre[0] + self.pre[1] * s >= 0

    def holds(self, s: Fraction) -> bool:
        b = self.b(s)
        return b >= 0 and self._pre_ok(s) and s * s * self.w * self.q <= b * b

    def level(self, s: Fraction) -> Fraction:
        """``b^2 / q`` (0 if ``b < 0`` or ``pre`` fails): the largest level of a sublevel set inside this face."""
        b = self.b(s)
        return b * b / self.q if b >= 0 and self._pre_ok(s) else Fraction(0)

    def step_estimate(self, direction: int) -> float:
        """Float estimate of the end ``s_j`` of this condition's interval of ``|x_pd|`` (inf if unbounded)."""
        b0, b1 = float(self.b0), float(self.b1) * direction
        r = math.sqrt(float(self.w) * float(self.q))
        lim = [b0 / (r - b1)] if r - b1 > 0 else []
        if b1 < 0:
            lim.append(b0 / -b1)
        if self.pre is not None and float(self.pre[1]) * direction < 0:
            lim.append(float(self.pre[0]) / -(float(self.pre[1]) * direction))
        return min(lim) if lim else math.inf


def faces(region: Region, Ps_lo: Fraction, kappa: Fraction) -> list:
    """The four faces of the validity region in error coordinates, exact.

    Parameters
    ----------
    region : Region
    Ps_lo : Fraction
        Supply pressure [Pa] of the P_L faces (the smallest of the box: the worst case).
    kappa : Fraction
        ``k / A`` [Pa/m].

    Returns
    -------
    list of (face, state index, b0, b1)
        Face ``c^T e <= b0 + b1 x_pd`` (``b0`` [m or Pa], ``b1`` [-] or [Pa/m]) on the state
        :data:`STATE_XP` or :data:`STATE_PL`.
    """
    lo, hi = Fraction(region.xp[0]), Fraction(region.xp[1])
    fps = Fraction(region.pl_frac) * Ps_lo
    return [("x_p <= hi", STATE_XP, hi, Fraction(-1)), ("x_p >= lo", STATE_XP, -lo, Fraction(1)),
            ("P_L <= f P_s", STATE_PL, fps, -kappa), ("P_L >= -f P_s", STATE_PL, fps, kappa)]


def face_offsets(region: Region, Ps_lo: Fraction, kappas, x_pd) -> dict:
    """``face -> (state index, b)``: each face of :func:`faces` with its smallest exact offset ``b = b0 + b1 x_pd``
    over the ``kappas`` [Pa/m] (e.g. both ends of a box's ``k / A``), at the supply pressure ``Ps_lo`` [Pa]."""
    s = Fraction(x_pd)
    out = {}
    for kap in kappas:
        for face, i, b0, b1 in faces(region, Ps_lo, Fraction(kap)):
            b = b0 + b1 * s
            out[face] = (i, min(b, out[face][1]) if face in out else b)
    return out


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
        for face, i, b0, b1 in faces(region, Ps_lo, kappa):
            conds.append(Condition(face, w, qd[i], b0, b1, {"k": k, "Ps": float(Ps_lo)}))
    bounds = {"Ps": tuple(map(float, ranges["Ps"])), "k": tuple(map(float, ranges["k"]))}
    return BoxBound(conds, bounds, "cqlf", label)


def _pk_dict(Pk):
    if isinstance(Pk, dict):
        return {str(c): np.asarray(v, dtype=np.float64) for c, v in Pk.items()}
    arr = np.asarray(Pk, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[0] != len(_coords.ORDER):
        raise ValueError(f"`Pk` must be a dict coord -> (n, n) or an array of shape (6, n, n), got {arr.shape}")
    return dict(zip(_coords.ORDER, arr))


def pdlf_box_bound(P0, Pk, bounds, *, region: Region, A: float, Pr: float = 0.0, label: str = "",
                   check=None, per_corner: bool = True) -> BoxBound:
    """Sufficient exact conditions for ``P(phi) = P0 + sum_c phi_c Pk[c]`` over one parameter box.

    Parameters
    ----------
    P0 : (n, n) array_like
    Pk : mapping coord -> (n, n) array_like
        Coordinates among ``sqrtPs`` [Pa^(1/2)], ``beta`` [Pa], ``k`` [N/m], ``d`` [N s/m],
        ``minv`` [1/kg], ``ksp`` [m/V] (:data:`certify.model.coords.THETA_OF`); a sequence of
        6 matrices is read in that order.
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
    per_corner : bool
        P_L faces tested per phi corner with that corner's ``q``, ``P_s`` and ``kappa`` (default; module
        docstring); False: the decoupled worst case (``Q`` the largest ``q``, ``P_s,min``, both kappa ends
        with every corner), which every per-corner condition is implied by.

    Raises
    ------
    ValueError
        P not positive definite at some corner of the enclosure, or the convention check fails.
    """
    if not isinstance(per_corner, (bool, np.bool_)):
        raise ValueError(f"`per_corner` must be True or False, got {per_corner!r}")
    P0 = np.asarray(P0, dtype=np.float64)
    Pk = _pk_dict(Pk)
    unknown = set(Pk) - set(_coords.THETA_OF)
    if unknown:
        raise ValueError(f"`Pk` has unknown coordinate(s) {sorted(unknown)}; expected names in {_coords.ORDER}")
    coords = [c for c in _coords.ORDER if c in Pk and np.any(Pk[c] != 0.0)]
    if check is not None:
        centre = {name: 0.5 * (float(lo) + float(hi)) for name, (lo, hi) in bounds.items()}
        Pc = P0.copy()
        for c in coords:
            Pc = Pc + _coords.phi_value(c, centre[_coords.THETA_OF[c]], Pr) * Pk[c]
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
    Ps_lo = Fraction(float(bounds["Ps"][0]))
    Prf = Fraction(float(Pr))
    per = []   # per corner: (q_PL, P_s of the corner's offset, kappas of the corner's offset)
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
        at = dict(zip(coords, corner))
        per.append((qd[STATE_PL], at["sqrtPs"] ** 2 + Prf if "sqrtPs" in at else Ps_lo,
                    [at["k"] / Af] if "k" in at else kappas))
    conds = []
    for kap in kappas:
        for face, i, b0, b1 in faces(region, Ps_lo, kap):
            if i == STATE_XP or not per_corner:
                conds.append(Condition(face, W, Qmax[i], b0, b1, {"k": float(kap * Af), "Ps": float(Ps_lo)}))
    if per_corner:
        f = Fraction(region.pl_frac)
        # 1/b^2 convex along sqrtPs on the box: 6 f phi^2 >= b, i.e. 5 f phi_lo^2 - f P_r - b1 x_pd >= 0
        conv0 = 5 * f * ivals["sqrtPs"][0] ** 2 - f * Prf if "sqrtPs" in ivals else None
        for q, Ps_v, kaps_v in per:
            for kap in kaps_v:
                for face, i, b0, b1 in faces(region, Ps_v, kap):
                    if i == STATE_PL:
                        conds.append(Condition(face, W, q, b0, b1, {"k": float(kap * Af), "Ps": float(Ps_v)},
                                               None if conv0 is None else (conv0, -b1)))
    return BoxBound(conds, {k: tuple(map(float, v)) for k, v in bounds.items()}, "pdlf", label)


def quadratic_step_bound(region: Region, ranges, A: float, direction: int = 1) -> float:
    """Upper bound [m] on the step any centred quadratic sublevel certificate can give.

    For every ``P > 0``: ``(u^T P u)(e_1^T P^{-1} e_1) >= 1`` and
    ``(u^T P u)(e_3^T P^{-1} e_3) >= kappa^2`` (Cauchy-Schwarz), so the x_p face needs
    ``2 s <= hi`` (``-lo`` for negative steps) and the P_L face ``2 kappa_max s <= f P_s,min``:
    the ellipsoid is centred on the equilibrium and contains both ``e0`` and ``-e0``.
    Holds also for a parameter-dependent P (per theta, at the worst corner).

    Parameters
    ----------
    region : Region
    ranges : mapping
        Needs ``Ps`` [Pa] and ``k`` [N/m] as (lo, hi).
    A : float
        Piston area [m^2].
    direction : int
        +1 (positive steps) or -1.
    """
    lim_x = (region.xp[1] if direction > 0 else -region.xp[0]) / 2.0
    kappa = float(ranges["k"][1]) / A
    lim_p = region.pl_frac * float(ranges["Ps"][0]) / (2.0 * kappa) if kappa > 0 else math.inf
    return min(lim_x, lim_p)
