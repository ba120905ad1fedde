"""Case studies 1 (Alleyne & Liu, Eqs. 33-39) and 2 (Zarei-nia & Sepehri, Eqs. 40-51).

Case 1 - pressure control, error dynamics (Eq. 35)::

    e1' = -k1 e1 + g1 e2,   e2' = -k2 e2,   g1 = gamma sqrt(P_s - sgn(x2) x1)

with T-S model (Eq. 36) ``sum_i T_i [[-k1, t_i], [0, -k2]]`` and t1, t2 the
extremes of g1 over ``|x1| <= (2/3) P_s`` (Eq. 38), recomputed here
(:func:`alleyne_sector`), ``k1 = max |g1| = t1`` and ``k2 = k_sp/tau``.

Case 2 - bilateral haptic control. The closed loop is Eqs. 40-41 with the
square-root factor ``z = sqrt(P_s - sgn(x4) x3)`` appearing in the valve flow
(system side, ``z_s``, true supply pressure) and in the control law (controller
side, ``z_c``, the controller's nominal supply pressure). The vertex matrices
are *derived* from the literal closed-loop equations (:func:`haptic_rhs`) by
freezing ``z_s = h_si`` and ``z_c = h_cj``: with ``F_h = 0`` the equilibrium is
0 and the frozen right-hand side is linear, so its columns are the matrix. In
error coordinates ``e = x - x_eq`` (Eq. 42) the constant terms vanish because
``A x3ss = ks x1ss``, ``-Kp1 (x1ss - x5ss) - Kp2 x3ss = 0`` and
``F_h + Kp3 (x1ss - x5ss) + Kp4 x3ss - kh x5ss = 0``, giving::

    e1' = e2
    e2' = (A e3 - d e2 - ks e1) / ms
    e3' = -(A/C) e2 + (cd w / (C sqrt(rho))) z_s e4
    e4' = -(1/tau) e4 + (ksp/tau) z_c (-Kp1 (e1 - e5) - Kp2 e3)
    e5' = e6
    e6' = (Kp3 (e1 - e5) + Kp4 e3 - kd e6 - kh e5) / mm

Eq. 44f and Eq. 49 differ from this (see :func:`haptic_audit`). The printed
numbers of Eqs. 38, 43, 45, 48 and 51 are checked by :func:`alleyne_check` and
:func:`haptic_checks`. ``PRINTED_P`` holds the Lyapunov matrices of Eqs. 39, 50,
51 and 67 exactly as printed.

All values SI (Pa, m, kg, s, V).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from hsim.model.params import CASE1, CASE2
from hsim.model.valve import orifice_sqrt, sgn

from certify.model.sector import Premise
from certify.model.tsmodel import VertexModel, _enumerate

__all__ = [
    "alleyne_sector", "alleyne_vertices", "alleyne_memberships", "alleyne_error_rhs", "alleyne_check",
    "haptic_rhs", "haptic_equilibrium", "haptic_sector", "haptic_vertices", "haptic_memberships",
    "haptic_audit", "haptic_checks", "PRINTED_P", "PRINTED_ALLEYNE", "PRINTED_HAPTIC",
    "PRINTED_EQ49", "PRINTED_EQ44", "DERIVED_HAPTIC", "HAPTIC_STATES",
]

# ---------------------------------------------------------------------------
# Printed data

#: Lyapunov matrices exactly as printed.
PRINTED_P = {
    "Eq. 39": np.array([[1.17, -0.72],
                        [-0.72, 9.72e8]]),
    "Eq. 50": np.array([[5.21, 0.08, 0.27, 1.99, 2.48, -2.07],
                        [0.08, 7.24, -0.27, -1.49, 0.83, 1.1],
                        [0.27, -0.27, 8.52, 0.78, 0.31, -0.75],
                        [1.99, -1.49, 0.78, 12.19, 8.98, 12.71],
                        [2.48, 0.83, 0.31, 8.98, 349.0, 40.53],
                        [-2.07, 1.1, -0.75, 12.71, 40.53, 813.0]]),
    "Eq. 51": np.array([[11.0, 0.3, 1.5, 3.3, 3.8, 0.8],
                        [0.3, 11.0, -0.4, -1.9, -1.2, 2.1],
                        [1.5, -0.4, 14.0, 1.3, 0.4, 0.1],
                        [3.3, -1.9, 1.3, 18.0, 14.0, 18.0],
                        [3.8, -1.2, 0.4, 14.0, 622.0, 72.0],
                        [0.8, 2.1, 0.1, 18.0, 72.0, 1450.0]]),
    "Eq. 67": np.array([[2.78, -6.5, 441.4, 1283.0, 1387.0, 624.0, 963.0, -15.4],
                        [-6.5, 198.0, -5.4, -232.0, -74.5, -30.0, -47.0, -52.0],
                        [441.4, -5.4, 315.7, 228.4, 119.4, 106.0, 151.1, -7.4],
                        [1283.0, -232.0, 228.4, 2502.0, 1868.0, -451.7, 582.0, -35.9],
                        [1387.0, -74.5, 119.4, 1868.0, 2361.4, 851.3, 1099.5, 231.8],
                        [624.0, -30.0, 106.0, -451.7, 851.3, 2141.0, 1389.0, 821.5],
                        [963.0, -47.0, 151.1, 582.0, 1099.5, 1389.0, 1927.4, 690.8],
                        [-15.4, -52.0, -7.4, -35.9, 231.8, 821.5, 690.8, 855.4]]),
}
for _P in PRINTED_P.values():
    _P.setflags(write=False)

#: Case 1 numbers as printed (Sec. 3.1, Eq. 38): pressure bound [Pa], t1, t2, k1 [Pa/(m s)].
PRINTED_ALLEYNE = {"PL_bound": 7e6, "t1": 3.4e12, "t2": 1.5e12, "k1": 2.3e12}

#: Case 2 numbers as printed (Sec. 3.2): pressure bound [Pa], Eq. 48 and Eq. 51 extremes [Pa^0.5],
#: the uncertain supply-pressure range [Pa].
PRINTED_HAPTIC = {"PL_bound": 11.5e6, "h1": 5310.0, "h2": 2490.0,
                  "Ps_range": (13.8e6, 22.6e6), "h_s1_range": 6137.0, "h_s2_range": 2144.0}

HAPTIC_STATES = ("e1", "e2", "e3", "e4", "e5", "e6")

# Matrices as tables of expressions in the names of Table 2, the gains, h_s and h_c
# (evaluated by _eval_table; one source for the printed expression and its value).
#: Eq. 49 as printed.
PRINTED_EQ49 = (
    ("0", "1", "0", "0", "0", "0"),
    ("-ks/ms", "-d/ms", "A/ms", "0", "0", "0"),
    ("0", "-A/C", "0", "cd*w/(C*sqrt(rho))*h_s", "0", "0"),
    ("-ksp*Kp1/tau", "0", "-ksp*Kp2/tau*h_c", "-1/tau", "ksp*Kp1/tau", "0"),
    ("0", "0", "0", "0", "0", "1"),
    ("Kp3/mm", "0", "(Kp4-Kp3)/mm", "-kd/mm", "kh/mm", "0"),
)
#: Eq. 44 as printed, as a matrix in e with the square root frozen (z_s in 44c, z_c in 44d).
PRINTED_EQ44 = (
    ("0", "1", "0", "0", "0", "0"),
    ("-ks/ms", "-d/ms", "A/ms", "0", "0", "0"),
    ("0", "-A/C", "0", "cd*w/(C*sqrt(rho))*h_s", "0", "0"),
    ("-ksp*Kp1/tau*h_c", "0", "-ksp*Kp2/tau*h_c", "-1/tau", "ksp*Kp1/tau*h_c", "0"),
    ("0", "0", "0", "0", "0", "1"),
    ("Kp3/mm", "0", "(Kp4-Kp3)/mm", "-kd/mm", "-kh/mm", "0"),
)
#: The derived matrix (module docstring) as expressions; tests check it equals the
#: matrix obtained from :func:`haptic_rhs`.
DERIVED_HAPTIC = (
    ("0", "1", "0", "0", "0", "0"),
    ("-ks/ms", "-d/ms", "A/ms", "0", "0", "0"),
    ("0", "-A/C", "0", "cd*w/(C*sqrt(rho))*h_s", "0", "0"),
    ("-ksp*Kp1/tau*h_c", "0", "-ksp*Kp2/tau*h_c", "-1/tau", "ksp*Kp1/tau*h_c", "0"),
    ("0", "0", "0", "0", "0", "1"),
    ("Kp3/mm", "0", "Kp4/mm", "0", "-(Kp3+kh)/mm", "-kd/mm"),
)

_HAPTIC_NAMES = ("C", "ks", "ms", "d", "A", "cd", "rho", "tau", "w", "ksp", "mm", "kd", "kh",
                 "Kp1", "Kp2", "Kp3", "Kp4")


def _eval_table(table, params, h_s, h_c, *, balls: bool = False) -> np.ndarray:
    """The matrix of an expression table; float64, or balls (object array) with ``balls=True``
    (parameters as :func:`certify.exact.rigorous.ball`, h_s and h_c balls)."""
    if balls:
        from certify.exact.rigorous import ball, bsqrt
        ns = {name: ball(getattr(params, name)) for name in _HAPTIC_NAMES}
        ns.update(h_s=h_s, h_c=h_c, sqrt=bsqrt)
        return np.array([[ball(eval(expr, {"__builtins__": {}}, ns)) for expr in row] for row in table], dtype=object)
    ns = {name: float(getattr(params, name)) for name in _HAPTIC_NAMES}
    ns.update(h_s=float(h_s), h_c=float(h_c), sqrt=math.sqrt)
    return np.array([[float(eval(expr, {"__builtins__": {}}, ns)) for expr in row] for row in table])


def _check_frac(f):
    if not (isinstance(f, (int, float)) and math.isfinite(f) and 0.0 < f < 1.0):
        raise ValueError(f"`pl_frac` must satisfy 0 < pl_frac < 1 [-], got {f!r}")


def _check_ps_range(Ps_range, nominal):
    try:
        lo, hi = (float(v) for v in Ps_range)
    except (TypeError, ValueError):
        raise ValueError(f"`Ps_range` must be a pair (lo, hi) [Pa], got {Ps_range!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"`Ps_range` must be finite [Pa], got ({lo!r}, {hi!r})")
    if not 0.0 < lo <= hi:
        raise ValueError(f"`Ps_range` must satisfy 0 < lo <= hi [Pa], got ({lo!r}, {hi!r})")
    if not lo <= nominal <= hi:
        raise ValueError(f"`Ps_range` must contain the nominal P_s = {nominal!r} Pa, got ({lo!r}, {hi!r})")
    return lo, hi


def _root(Ps, s, x):
    """sqrt(P_s - s x) by the orifice law of hsim.model.valve [Pa^0.5]."""
    return orifice_sqrt(float(Ps) - float(s) * float(x), 0.0)[0]


def _sqrt_points(ps_values):
    """Polygon vertices ``(P_s, a, sgn)`` with ``x = a f P_s`` (candidates of :func:`_sqrt_extremes`)."""
    return [(Ps, a, s) for Ps in ps_values for a in (-1.0, 1.0) for s in (1.0, -1.0)]


def _sqrt_extremes(ps_values, f):
    """max/min of sqrt(P_s - sgn * x) over the polygon |x| <= f P_s, P_s in ps_values, both signs.

    The argument is affine in (P_s, x) for each sign and sqrt is monotone, so the
    extremes are at the polygon vertices.
    """
    cands = []
    for Ps, a, s in _sqrt_points(ps_values):
        x = a * f * Ps
        cands.append((_root(Ps, s, x), {"Ps": Ps, "x": x, "sgn": s}))
    vmax = max(c[0] for c in cands)
    vmin = min(c[0] for c in cands)
    if not vmin > 0.0:
        raise ValueError(f"`pl_frac` = {f!r} makes the square-root argument non-positive")
    return (vmax, tuple(p for v, p in cands if v == vmax), vmin, tuple(p for v, p in cands if v == vmin))


# ---------------------------------------------------------------------------
# Case 1: Alleyne & Liu

def alleyne_sector(params=CASE1) -> dict:
    """Extremes t1, t2 of ``g1 = gamma sqrt(P_s - sgn(x2) x1)`` over ``|x1| <= f P_s`` (Eq. 38).

    Returns
    -------
    dict
        ``t1``, ``t2`` [Pa/(m s)], ``t1_at``, ``t2_at`` (points ``{"Ps", "x", "sgn"}``),
        ``k1 = max |g1| = t1``, ``k2`` [1/s], ``pl_frac``, ``PL_bound = f P_s`` [Pa].
    """
    _check_frac(params.pl_frac)
    rmax, at_max, rmin, at_min = _sqrt_extremes([params.Ps], params.pl_frac)
    t1, t2 = params.gamma * rmax, params.gamma * rmin
    return {"t1": t1, "t2": t2, "t1_at": at_max, "t2_at": at_min, "k1": max(abs(t1), abs(t2)),
            "k2": params.k2, "pl_frac": params.pl_frac, "PL_bound": params.pl_frac * params.Ps}


def alleyne_vertices(*, printed: bool = False, params=CASE1) -> VertexModel:
    """T-S model of the Alleyne & Liu error dynamics (Eq. 36): ``[[-k1, t_i], [0, -k2]]``, i = 1, 2.

    Parameters
    ----------
    printed : bool
        False: recomputed t1, t2 and ``k1 = max |g1| = t1``. True: the printed
        ``t1 = 3.4e12``, ``t2 = 1.5e12``, ``k1 = 2.3e12`` (Sec. 3.1).
    params : hsim.model.params.AlleyneParams
    """
    sec = alleyne_sector(params)
    if printed:
        t1, t2, k1 = PRINTED_ALLEYNE["t1"], PRINTED_ALLEYNE["t2"], PRINTED_ALLEYNE["k1"]
    else:
        t1, t2, k1 = sec["t1"], sec["t2"], sec["k1"]
    k2 = params.k2
    prem = (("t", Premise("g1", t2, t1)),)
    verts = [np.array([[-k1, t], [0.0, -k2]]) for t in (t1, t2)]
    sector = {"region": {"pl_frac": params.pl_frac, "x1": [-params.pl_frac * params.Ps, params.pl_frac * params.Ps]},
              "t1": t1, "t2": t2, "k1": k1, "k2": k2}
    return VertexModel(vertices=np.array(verts), state_names=("e1", "e2"), model="alleyne",
                       ranges={"Ps": (params.Ps, params.Ps)}, sector=sector,
                       preset="paper" if printed else "physical", labels=[{"t": "t1"}, {"t": "t2"}],
                       premises=prem, base=params, vertex_values=[{"t": t1}, {"t": t2}],
                       recipe={"builder": "alleyne", "printed": bool(printed), "params": dataclasses.asdict(params)})


def _alleyne_g1(x1, x2, params):
    return params.gamma * _root(params.Ps, sgn(float(x2)), x1)


def alleyne_memberships(x1: float, x2: float, model: VertexModel) -> np.ndarray:
    """Membership grades (T1, T2) of Eq. 37 at pressure differential ``x1`` [Pa] and spool ``x2`` [m]."""
    if model.model != "alleyne":
        raise ValueError(f"alleyne_memberships: model must be 'alleyne', got {model.model!r}")
    (_, prem), = model.premises
    return np.array(prem.weights(_alleyne_g1(x1, x2, model.base)))


def alleyne_error_rhs(e, x1: float, x2: float, *, k1: float, params=CASE1) -> np.ndarray:
    """Nonlinear error dynamics Eq. 35 at the plant state (``x1`` [Pa], ``x2`` [m]).

    ``e1' = -k1 e1 + gamma sqrt(P_s - sgn(x2) x1) e2``, ``e2' = -k2 e2``.
    """
    e = np.asarray(e, dtype=float)
    return np.array([-k1 * e[0] + _alleyne_g1(x1, x2, params) * e[1], -params.k2 * e[1]])


def alleyne_check(params=CASE1) -> list[dict]:
    """Printed Case 1 numbers vs recomputed (Eq. 38 and the k1 of Sec. 3.1).

    Returns
    -------
    list of dict
        Keys ``equation``, ``quantity``, ``printed``, ``recomputed``, ``rel_diff``
        ((printed - recomputed)/recomputed), ``note``.
    """
    sec = alleyne_sector(params)
    P = PRINTED_ALLEYNE
    Ps, g = params.Ps, params.gamma
    t1_7 = g * _root(Ps, 1.0, -P["PL_bound"])
    t2_7 = g * _root(Ps, 1.0, P["PL_bound"])
    g_at_0 = g * _root(Ps, 1.0, 0.0)

    def row(eq, q, printed, rec, note):
        return {"equation": eq, "quantity": q, "printed": printed, "recomputed": rec,
                "rel_diff": (printed - rec) / rec, "note": note}

    return [
        row("Eq. 38", "P_L bound (2/3) P_s [Pa]", P["PL_bound"], sec["PL_bound"],
            "(2/3) x 10.3 MPa = 6.867 MPa, printed as 7 MPa"),
        row("Eq. 38a", "t1 [Pa/(m s)]", P["t1"], sec["t1"],
            f"gamma sqrt(P_s (1 + 2/3)); with the printed 7 MPa: {t1_7:.5g}; neither gives 3.4e12"),
        row("Eq. 38b", "t2 [Pa/(m s)]", P["t2"], sec["t2"],
            f"gamma sqrt(P_s (1 - 2/3)); with the printed 7 MPa: {t2_7:.5g}; neither gives 1.5e12"),
        row("Sec. 3.1", "k1 = max|g1| [Pa/(m s)]", P["k1"], sec["k1"],
            f"printed k1 = 2.3e12 is gamma sqrt(P_s) = {g_at_0:.5g} (g1 at x1 = 0), not max|g1| = t1; "
            "it also contradicts the printed t1 = 3.4e12"),
        row("Eq. 38", "unit of t_i", float("nan"), float("nan"),
            "printed as sqrt(Pa); gamma sqrt(Pa) is in Pa/(m s) (x1' per unit x2)"),
    ]


# ---------------------------------------------------------------------------
# Case 2: Zarei-nia & Sepehri haptic loop

def haptic_rhs(x, params=CASE2, *, F_h: float = 0.0, Ps: float | None = None,
               z_s: float | None = None, z_c: float | None = None) -> np.ndarray:
    """Closed loop of Eqs. 40-41 (slave actuator, master haptic device, control laws).

    Parameters
    ----------
    x : array_like, shape (6,)
        ``[x1 [m], x2 [m/s], x3 [Pa], x4 [m], x5 [m], x6 [m/s]]``.
    params : hsim.model.params.HapticParams
    F_h : float
        Operator force [N].
    Ps : float, optional
        True supply pressure [Pa] of the valve (system side); default
        ``params.Ps``. The control law (41a) always uses the controller's nominal
        ``params.Ps``.
    z_s, z_c : float, optional
        Freeze the system-side / controller-side square-root factor [Pa^0.5]
        (then the right-hand side is affine in x); default: evaluate
        ``sqrt(P_s - sgn(x4) x3)`` by the orifice law.

    Returns
    -------
    (6,) ndarray
    """
    p = params
    x1, x2, x3, x4, x5, x6 = (float(v) for v in np.asarray(x, dtype=float).ravel())
    ps_true = p.Ps if Ps is None else float(Ps)
    s = sgn(x4)
    zs = _root(ps_true, s, x3) if z_s is None else float(z_s)
    zc = _root(p.Ps, s, x3) if z_c is None else float(z_c)
    u = (-p.Kp1 * (x1 - x5) - p.Kp2 * x3) * zc          # Eq. 41a [V]
    Fm = p.Kp3 * (x1 - x5) + p.Kp4 * x3                 # Eq. 41b [N]
    return np.array([
        x2,                                                             # Eq. 40a
        (p.A * x3 - p.d * x2 - p.ks * x1) / p.ms,                       # Eq. 40b
        -p.A / p.C * x2 + p.cd * p.w / (p.C * math.sqrt(p.rho)) * x4 * zs,   # Eq. 40c
        -x4 / p.tau + p.ksp / p.tau * u,                                # Eq. 40d
        x6,                                                             # Eq. 40e (printed "x5' = v6")
        (F_h + Fm - p.kd * x6 - p.kh * x5) / p.mm,                      # Eq. 40e
    ])


def haptic_equilibrium(F_h: float, params=CASE2) -> np.ndarray:
    """Equilibrium (Eqs. 42-43) ``[x1ss, 0, x3ss, 0, x5ss, 0]`` for operator force ``F_h`` [N].

    With ``D = Kp2 Kp3 ks - Kp1 Kp4 ks + Kp1 kh A + Kp2 kh ks``:
    ``x1ss = Kp1 A F_h / D``, ``x3ss = Kp1 ks F_h / D`` (printed as "x2ss", Eq. 43b)
    and ``x5ss = (Kp1 A + Kp2 ks) F_h / D`` (printed as "x3ss", Eq. 43c).
    """
    p = params
    D = p.Kp2 * p.Kp3 * p.ks - p.Kp1 * p.Kp4 * p.ks + p.Kp1 * p.kh * p.A + p.Kp2 * p.kh * p.ks
    F = float(F_h)
    return np.array([p.Kp1 * p.A * F / D, 0.0, p.Kp1 * p.ks * F / D, 0.0,
                     (p.Kp1 * p.A + p.Kp2 * p.ks) * F / D, 0.0])


def haptic_sector(params=CASE2, Ps_range=None) -> dict:
    """Extremes of the square-root factor on the system and controller sides (Eqs. 48, 51).

    ``h_s1, h_s2``: max/min of ``sqrt(P_s - sgn(x4) x3)`` over the polygon
    ``P_s in Ps_range`` (nominal if None), ``|x3| <= f P_s``, both signs.
    ``h_c1, h_c2``: the same for the controller's nominal ``P_s``, ``|x3| <= f P_s,nom``.
    Both representations hold on ``|x3| <= f min(P_s, P_s,nom)`` (the validity
    region; for ``Ps_range = None`` simply ``|x3| <= f P_s``).

    Returns
    -------
    dict
        ``h_s1, h_s2, h_c1, h_c2`` [Pa^0.5], their extremizers, ``Ps_range``,
        ``region``.
    """
    _check_frac(params.pl_frac)
    f = params.pl_frac
    rng = (params.Ps, params.Ps) if Ps_range is None else _check_ps_range(Ps_range, params.Ps)
    ps_vals = [rng[0]] if rng[0] == rng[1] else [rng[0], rng[1]]
    s1, s1_at, s2, s2_at = _sqrt_extremes(ps_vals, f)
    c1, c1_at, c2, c2_at = _sqrt_extremes([params.Ps], f)
    return {"h_s1": s1, "h_s2": s2, "h_c1": c1, "h_c2": c2, "h_s1_at": s1_at, "h_s2_at": s2_at,
            "h_c1_at": c1_at, "h_c2_at": c2_at, "Ps_range": rng,
            "region": {"pl_frac": f, "x3": "|x3| <= pl_frac * min(P_s, P_s_nominal)"}}


def _derived_matrix(params, h_s, h_c) -> np.ndarray:
    """Columns of the frozen closed loop (F_h = 0, equilibrium 0): the exact vertex matrix."""
    cols = [haptic_rhs(np.eye(6)[k], params, F_h=0.0, z_s=h_s, z_c=h_c) for k in range(6)]
    return np.array(cols).T


def haptic_vertices(*, printed: bool = False, Ps_range=None, sectors: str | None = None,
                    params=CASE2) -> VertexModel:
    """The 4 vertices of the haptic loop, ``h_s in {h_s1, h_s2} x h_c in {h_c1, h_c2}``.

    Vertex order ``rho = j + 2(i - 1)`` (i: h_s, j: h_c; index 1 = maximum), as
    in the double sum of Eq. 49.

    Parameters
    ----------
    printed : bool
        False: the matrix derived from Eqs. 40-41 (:func:`haptic_rhs`). True:
        Eq. 49 exactly as printed.
    Ps_range : (float, float), optional
        Uncertain supply pressure [Pa] (Sec. 3.2: 13.8-22.6 MPa): the system-side
        extremes h_s use it, the controller side h_c keeps the controller's
        nominal P_s.
    sectors : {"derived", "printed"}, optional
        Sector values: recomputed (:func:`haptic_sector`) or printed (Eq. 48:
        5310, 2490; with the paper's ``Ps_range``, h_s from Eq. 51: 6137, 2144).
        Default: "printed" if ``printed`` else "derived".
    params : hsim.model.params.HapticParams

    Raises
    ------
    ValueError
        Bad ``Ps_range``; unknown ``sectors``; printed sectors requested for a
        ``Ps_range`` other than the paper's.
    """
    sectors = ("printed" if printed else "derived") if sectors is None else sectors
    if sectors not in ("derived", "printed"):
        raise ValueError(f"`sectors` must be 'derived' or 'printed', got {sectors!r}")
    sec = haptic_sector(params, Ps_range)
    if sectors == "printed":
        P = PRINTED_HAPTIC
        if Ps_range is None:
            hs = (P["h1"], P["h2"])
        elif tuple(float(v) for v in Ps_range) == P["Ps_range"]:
            hs = (P["h_s1_range"], P["h_s2_range"])
        else:
            raise ValueError(f"printed sector values exist only for Ps_range=None or {P['Ps_range']}, "
                             f"got {Ps_range!r}")
        hc = (P["h1"], P["h2"])
    else:
        hs = (sec["h_s1"], sec["h_s2"])
        hc = (sec["h_c1"], sec["h_c2"])
    premises = (("h_s", Premise("z_s", hs[1], hs[0])), ("h_c", Premise("z_c", hc[1], hc[0])))
    verts, labels, values = [], [], []
    for lab, val in _enumerate(premises):
        if printed:
            verts.append(_eval_table(PRINTED_EQ49, params, val["h_s"], val["h_c"]))
        else:
            verts.append(_derived_matrix(params, val["h_s"], val["h_c"]))
        labels.append(lab)
        values.append(dict(val))
    sector = {"region": sec["region"], "h_s1": hs[0], "h_s2": hs[1], "h_c1": hc[0], "h_c2": hc[1],
              "sectors": sectors, "structure": "Eq. 49 printed" if printed else "derived from Eqs. 40-41"}
    notes = ()
    if printed:
        notes = ("Eq. 49 as printed: row 4 drops h_c on the K_p1 terms; row 6 has K_p3 in the e3 column, "
                 "-k_d in the e4 column and +k_h in the e5 column (derived: K_p4, 0, -(K_p3 + k_h), -k_d in e6)",)
    return VertexModel(vertices=np.array(verts), state_names=HAPTIC_STATES, model="haptic",
                       ranges={"Ps": tuple(sec["Ps_range"])}, sector=sector,
                       preset="paper" if printed else "physical", labels=labels, premises=premises,
                       base=params, notes=notes, vertex_values=values,
                       recipe={"builder": "haptic", "printed": bool(printed),
                               "Ps_range": None if Ps_range is None else [float(v) for v in Ps_range],
                               "sectors": sectors, "params": dataclasses.asdict(params)})


def haptic_memberships(x, model: VertexModel, *, Ps: float | None = None) -> np.ndarray:
    """Grades ``H_si(z_s) H_cj(z_c)`` (Eq. 47) at the plant state ``x`` (absolute, shape (6,)).

    ``z_s = sqrt(P_s - sgn(x4) x3)`` with the true ``Ps`` [Pa] (default nominal),
    ``z_c`` with the controller's nominal P_s.
    """
    if model.model != "haptic":
        raise ValueError(f"haptic_memberships: model must be 'haptic', got {model.model!r}")
    p = model.base
    xs = np.asarray(x, dtype=float).ravel()
    ps_true = p.Ps if Ps is None else float(Ps)
    s = sgn(float(xs[3]))
    zs = _root(ps_true, s, xs[2])
    zc = _root(p.Ps, s, xs[2])
    (_, ps_), (_, pc_) = model.premises
    return np.kron(np.array(ps_.weights(zs)), np.array(pc_.weights(zc)))


_AUDIT_NOTES = {
    ("Eq. 49", 4, 1): "drops the square-root factor h_c on the K_p1 term (Eq. 44d has it)",
    ("Eq. 49", 4, 5): "drops the square-root factor h_c on the K_p1 term (Eq. 44d has it)",
    ("Eq. 49", 6, 3): "K_p3 e3 should be K_p3 e5 (F_m = K_p3 (x1 - x5) + K_p4 x3)",
    ("Eq. 49", 6, 4): "-k_d e4 should be -k_d e6 (master damping acts on the master velocity)",
    ("Eq. 49", 6, 5): "sign of k_h flipped (+k_h/m_m makes the master a negative spring) and the -K_p3 of "
                      "K_p3 (e1 - e5) is missing",
    ("Eq. 49", 6, 6): "-k_d/m_m missing (moved to the e4 column)",
    ("Eq. 44f", 6, 3): "K_p3 (e1 - e3) should be K_p3 (e1 - e5)",
    ("Eq. 44f", 6, 4): "-k_d e4 should be -k_d e6",
    ("Eq. 44f", 6, 5): "-K_p3 e5 missing (K_p3 (e1 - e5))",
    ("Eq. 44f", 6, 6): "-k_d e6 missing (written -k_d e4)",
}


def haptic_audit(Ps_range=None, params=CASE2) -> list[dict]:
    """Every matrix entry where the printed Eq. 49 (and Eq. 44) differ from the derivation.

    Both printed matrices are evaluated at the recomputed sector values (so only
    structural differences show) and compared with the derived vertex matrices
    entry by entry (relative tolerance 1e-12) at all four vertices.

    Returns
    -------
    list of dict
        Keys ``equation`` ("Eq. 49" or "Eq. 44f"), ``row``, ``col`` (1-based,
        e1..e6), ``printed_expr``, ``derived_expr``, ``printed_value``,
        ``derived_value`` (at vertex 1: h_s1, h_c1), ``printed_values``,
        ``derived_values`` (all four vertices, rho order), ``note``.
    """
    model = haptic_vertices(Ps_range=Ps_range, params=params)
    out = []
    for eq, table in (("Eq. 49", PRINTED_EQ49), ("Eq. 44f", PRINTED_EQ44)):
        pv = np.array([_eval_table(table, params, v["h_s"], v["h_c"]) for v in model.vertex_values])
        dv = model.vertices
        for i in range(6):
            for j in range(6):
                a, b = pv[:, i, j], dv[:, i, j]
                if np.allclose(a, b, rtol=1e-12, atol=0.0):
                    continue
                out.append({"equation": eq, "row": i + 1, "col": j + 1, "printed_expr": table[i][j],
                            "derived_expr": DERIVED_HAPTIC[i][j], "printed_value": float(a[0]),
                            "derived_value": float(b[0]), "printed_values": a.tolist(),
                            "derived_values": b.tolist(),
                            "note": _AUDIT_NOTES.get((eq, i + 1, j + 1), "differs from the derivation")})
    return out


def haptic_checks(params=CASE2) -> list[dict]:
    """Printed Case 2 numbers vs recomputed (Eqs. 43, 45, 48, 51).

    Returns
    -------
    list of dict
        Keys ``equation``, ``quantity``, ``printed``, ``recomputed``, ``rel_diff``,
        ``consistent`` (bool: printed agrees with the recomputation to its printed
        precision), ``note``.
    """
    p = params
    P = PRINTED_HAPTIC
    sec = haptic_sector(p)
    sec_r = haptic_sector(p, P["Ps_range"])
    bound = p.pl_frac * p.Ps
    r_11p = _root(p.Ps, 1.0, -11e6)
    r_11m = _root(p.Ps, 1.0, 11e6)
    r_115p = _root(p.Ps, 1.0, -11.5e6)
    r_115m = _root(p.Ps, 1.0, 11.5e6)

    def row(eq, q, printed, rec, rtol, note):
        return {"equation": eq, "quantity": q, "printed": printed, "recomputed": rec,
                "rel_diff": (printed - rec) / rec, "consistent": bool(abs(printed - rec) <= rtol * abs(rec)),
                "note": note}

    c45a_l, c45a_r = 9 * p.C / (7 * p.A), p.Kp2 / p.Kp1
    c45b = p.kh * (p.Kp2 * p.A - p.Kp1 * p.C) / (7 * p.Kp2 * p.A - 5 * p.Kp1 * p.C)
    x_eq = haptic_equilibrium(1.0, p)
    return [
        row("Eq. 48", "P_L bound (2/3) P_s [Pa]", P["PL_bound"], bound, 5e-3,
            "(2/3) x 17.2 MPa = 11.47 MPa, printed 11.5 MPa"),
        row("Eq. 48a", "h_s1 = h_c1 [Pa^0.5]", P["h1"], sec["h_s1"], 5e-4,
            f"printed 5310 = sqrt(17.2 + 11 MPa) = {r_11p:.1f} (11 MPa, not 11.5); "
            f"sqrt(17.2 + 11.5 MPa) = {r_115p:.1f}; exact (2/3) P_s: {sec['h_s1']:.1f}"),
        row("Eq. 48b", "h_s2 = h_c2 [Pa^0.5]", P["h2"], sec["h_s2"], 5e-4,
            f"printed 2490 = sqrt(6.2 MPa) = sqrt(17.2 - 11 MPa) = {r_11m:.1f} although the formula reads "
            f"17.2 - 11.5 MPa (= {r_115m:.1f}); exact (2/3) P_s: {sec['h_s2']:.1f}"),
        row("Eq. 51", "h_s1 with P_s in [13.8, 22.6] MPa [Pa^0.5]", P["h_s1_range"], sec_r["h_s1"], 5e-4,
            "sqrt(22.6 MPa (1 + 2/3)): consistent"),
        row("Eq. 51", "h_s2 with P_s in [13.8, 22.6] MPa [Pa^0.5]", P["h_s2_range"], sec_r["h_s2"], 5e-4,
            "sqrt(13.8 MPa (1 - 2/3)) = 2144.8 (printed truncated to 2144); the h_c kept from Eq. 48 "
            "are exact only on |x3| <= (2/3) min(P_s, 17.2 MPa)"),
        {"equation": "Eq. 45a", "quantity": "9C/(7A) < Kp2/Kp1", "printed": c45a_r, "recomputed": c45a_l,
         "rel_diff": float("nan"), "consistent": bool(c45a_l < c45a_r),
         "note": f"{c45a_l:.4g} < {c45a_r:.4g}: {'satisfied' if c45a_l < c45a_r else 'VIOLATED'}"},
        {"equation": "Eq. 45b", "quantity": "Kp3 < kh (Kp2 A - Kp1 C)/(7 Kp2 A - 5 Kp1 C)", "printed": p.Kp3,
         "recomputed": c45b, "rel_diff": float("nan"), "consistent": bool(p.Kp3 < c45b),
         "note": f"{p.Kp3:.4g} < {c45b:.4g}: {'satisfied' if p.Kp3 < c45b else 'VIOLATED'}"},
        row("Eq. 45c", "Kp4 = Kp3 C/A", p.Kp4, p.Kp3 * p.C / p.A, 5e-3, "printed 4.4e-12 rounds Kp3 C/A"),
        {"equation": "Eq. 43", "quantity": "labels of Eq. 43b, 43c", "printed": float("nan"),
         "recomputed": float("nan"), "rel_diff": float("nan"), "consistent": False,
         "note": f"43b (Kp1 ks F_h/D) is x3ss = ks x1ss/A, labelled x2ss (x2ss = 0); 43c is x5ss, labelled "
                 f"x3ss (per unit F_h: x1ss = {x_eq[0]:.4g} m, x3ss = {x_eq[2]:.4g} Pa, x5ss = {x_eq[4]:.4g} m)"},
    ]


# ---------------------------------------------------------------------------
# rigorous enclosures (ball arithmetic) and rebuilding from a recipe

def _sqrt_extremes_balls(ps_values, f):
    """Balls containing the max and min of :func:`_sqrt_extremes` (same candidates, ball arithmetic)."""
    from certify.exact.rigorous import ball, bmax, bmin, bsqrt

    fb = ball(f, "pl_frac")
    vals = [bsqrt(ball(Ps, "Ps") - s * (a * fb * ball(Ps, "Ps")), "P_s - sgn x") for Ps, a, s in _sqrt_points(ps_values)]
    return bmax(vals), bmin(vals)


def enclosure(model: VertexModel) -> np.ndarray:
    """Balls containing the exact vertex matrices of an ``"alleyne"`` or ``"haptic"`` model.

    The same formulas as :func:`alleyne_vertices` / :func:`haptic_vertices` in ball
    arithmetic (:mod:`certify.exact.rigorous`); the derived haptic matrix is evaluated from
    :data:`DERIVED_HAPTIC` (the expression form of the matrix :func:`haptic_rhs` gives;
    tests/test_cases.py checks they agree).
    """
    from certify.exact.rigorous import ball, precision

    r = model.recipe
    p = model.base
    with precision():
        if model.model == "alleyne":
            if r["printed"]:
                t1, t2, k1 = (ball(PRINTED_ALLEYNE[k]) for k in ("t1", "t2", "k1"))
            else:
                rmax, rmin = _sqrt_extremes_balls([p.Ps], p.pl_frac)
                g = ball(p.gamma)
                t1, t2 = g * rmax, g * rmin
                k1 = abs(t1).max(abs(t2))
            k2 = ball(p.k2)
            return np.array([[[-k1, t], [ball(0), -k2]] for t in (t1, t2)], dtype=object)
        if model.model == "haptic":
            sec = model.sector
            if sec["sectors"] == "printed":
                hs = (ball(sec["h_s1"]), ball(sec["h_s2"]))
                hc = (ball(sec["h_c1"]), ball(sec["h_c2"]))
            else:
                rng = (p.Ps, p.Ps) if r["Ps_range"] is None else tuple(r["Ps_range"])
                hs = _sqrt_extremes_balls([rng[0]] if rng[0] == rng[1] else [rng[0], rng[1]], p.pl_frac)
                hc = _sqrt_extremes_balls([p.Ps], p.pl_frac)
            table = PRINTED_EQ49 if r["printed"] else DERIVED_HAPTIC
            return np.array([_eval_table(table, p, hs[i], hc[j], balls=True) for i in (0, 1) for j in (0, 1)],
                            dtype=object)
    raise ValueError(f"cases.enclosure: model must be 'alleyne' or 'haptic', got {model.model!r}")


def rebuild(recipe: dict) -> VertexModel:
    """The model of an ``"alleyne"`` or ``"haptic"`` recipe (:attr:`VertexModel.recipe`)."""
    from hsim.model.params import AlleyneParams, HapticParams

    b = recipe.get("builder")
    if b == "alleyne":
        return alleyne_vertices(printed=bool(recipe["printed"]), params=AlleyneParams(**recipe["params"]))
    if b == "haptic":
        ps = recipe["Ps_range"]
        return haptic_vertices(printed=bool(recipe["printed"]), Ps_range=None if ps is None else tuple(ps),
                               sectors=recipe["sectors"], params=HapticParams(**recipe["params"]))
    raise ValueError(f"cases.rebuild: unknown builder {b!r}")
