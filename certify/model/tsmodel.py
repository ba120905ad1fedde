"""Takagi-Sugeno vertex models of the actuator (Eqs. 25-30) and the QFT loop (Eqs. 58-66).

A T-S model is a list of vertex matrices ``A_rho`` and membership grades
``q_rho(x, theta) >= 0``, ``sum q_rho = 1``, with ``x' = sum q_rho A_rho x``.
Every premise (a state-dependent function z1, z2 of :mod:`hsim.model.valve`, or an
uncertain constant parameter) is a :class:`certify.model.sector.Premise` with two
vertices, index 1 = maximum; ``q_rho`` is the product of one weight per premise
and the vertex index ``rho`` is the mixed-radix number of the premise indices,
the first premise most significant:

* single-rod actuator, Eq. 30: premises (g, h[, k]), ``rho = l + 2(j-1) + 4(i-1)``;
* QFT closed loop, Eq. 60: premises (g, h, k, d, m, k_sp),
  ``rho = w + 2(r-1) + 4(n-1) + 8(l-1) + 16(j-1) + 32(i-1)``.

The mass enters the model only through ``A/m``, ``k/m``, ``d/m``, which are
affine in ``1/m`` (``k/m`` and ``d/m`` bilinear in ``(k, 1/m)``, ``(d, 1/m)``);
its premise therefore interpolates ``1/m``: vertex ``m1 = m_max`` carries
``1/m_max`` (the smallest ``1/m``), with
``M1(m) = (1/m_min - 1/m)/(1/m_min - 1/m_max) = m_max (m - m_min)/(m (m_max - m_min))``.
With these memberships the representation is exact (zero modelling error) on the
validity region; products of memberships represent the bilinear terms exactly.

QFT loop error coordinates (Eq. 64): ``e = x - x_eq``,
``x_eq = [x_pd, 0, k x_pd / A, 0, 0, 0, 0, 0]`` (the controller has no
integrator, so its equilibrium state is 0 and ``u_v = 0``). State order
``[x_p, v_p, P_L, x_v, v_v, x_c1, x_c2, x_c3]`` (SI: m, m/s, Pa, m, m/s, controller
states).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from hsim.model import params as _hp
from hsim.model.controller import qft as _qft
from hsim.model.closed_loop import state_names as _state_names
from hsim.model.valve import z1 as _z1
from hsim.model.valve import z2 as _z2

from certify.model.sector import Premise, Region, sector_bounds

__all__ = ["VertexModel", "qft_vertices", "single_rod_vertices", "memberships", "equilibrium",
           "vertex_eigs", "QFT_PREMISES", "SINGLE_ROD_PREMISES"]

#: Premise symbols of Eq. 60 in rho order (most significant first) and the parameter each uses.
QFT_PREMISES = ("g", "h", "k", "d", "m", "ksp")
#: Premise symbols of Eq. 30 (``k`` only if the stiffness is uncertain, Eq. 29).
SINGLE_ROD_PREMISES = ("g", "h", "k")


@dataclass(eq=False)
class VertexModel:
    """A polytopic (T-S) model ``x' = sum_rho q_rho A_rho x``.

    Attributes
    ----------
    vertices : (r, n, n) ndarray, float64
        Vertex matrices ``A_rho`` (SI), in rho order.
    state_names : tuple of str
        Names of the n states.
    model : str
        ``"qft"``, ``"single-rod"``, ``"alleyne"`` or ``"haptic"``.
    ranges : dict
        Uncertainty box name -> (lo, hi) (SI).
    sector : dict
        Region and sector values (g/h for the actuator models).
    preset : str
        ``"physical"`` (recomputed bounds) or ``"paper"`` (printed values).
    labels : list of dict
        Per vertex, which extreme each premise takes, e.g.
        ``{"g": "g1", "h": "h2", "k": "k1", ...}``.
    premises : tuple of (str, Premise)
        The premises in rho order (most significant first).
    inputs : (r, n, 1) ndarray or None
        Input matrices ``B_rho`` of an open-loop model (Eq. 26b), else None.
    base : object
        The fixed parameters (``hsim.model.params.Params`` or a case-study dataclass).
    controller : hsim.model.controller.Controller or None
    region : certify.model.sector.Region or None
    notes : tuple of str
        Findings / caveats recorded while building the model.
    recipe : dict
        Plain (JSON) data from which :func:`certify.model.rebuild.rebuild` rebuilds exactly this
        model: ``{"builder": ..., <the builder's arguments>}``. Recorded in certificates.
    """

    vertices: np.ndarray
    state_names: tuple
    model: str
    ranges: dict
    sector: dict
    preset: str
    labels: list
    premises: tuple = ()
    inputs: np.ndarray | None = None
    base: object = None
    controller: object = None
    region: Region | None = None
    notes: tuple = ()
    vertex_values: list = field(default_factory=list)
    recipe: dict = field(default_factory=dict)

    def __post_init__(self):
        v = np.array(self.vertices, dtype=np.float64)
        if v.ndim != 3 or v.shape[1] != v.shape[2] or v.shape[0] < 1:
            raise ValueError(f"`vertices` must have shape (r, n, n), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("`vertices` must be finite")
        self.vertices = v
        self.state_names = tuple(self.state_names)
        if len(self.state_names) != v.shape[1]:
            raise ValueError(f"`state_names` has {len(self.state_names)} names for n = {v.shape[1]} states")
        if len(self.labels) != v.shape[0]:
            raise ValueError(f"`labels` has {len(self.labels)} entries for r = {v.shape[0]} vertices")
        if self.premises and 2 ** len(self.premises) != v.shape[0]:
            raise ValueError(f"{len(self.premises)} premises need 2^{len(self.premises)} vertices, got {v.shape[0]}")

    @property
    def r(self) -> int:
        """Number of vertices."""
        return self.vertices.shape[0]

    @property
    def n(self) -> int:
        """Number of states."""
        return self.vertices.shape[1]

    def vertex(self, rho: int) -> np.ndarray:
        """``A_rho`` with the paper's 1-based index rho."""
        if not 1 <= rho <= self.r:
            raise ValueError(f"`rho` must be in 1..{self.r}, got {rho!r}")
        return self.vertices[rho - 1]

    def combine(self, q) -> np.ndarray:
        """``sum_rho q_rho A_rho`` for membership grades ``q`` (shape (r,))."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self.r,):
            raise ValueError(f"`q` must have shape ({self.r},), got {q.shape}")
        return np.tensordot(q, self.vertices, axes=1)

    def to_dict(self) -> dict:
        """Plain-data description (without the matrices) for certificates and reports."""
        return {"model": self.model, "preset": self.preset, "r": self.r, "n": self.n,
                "state_names": list(self.state_names),
                "ranges": {k: [float(a), float(b)] for k, (a, b) in self.ranges.items()},
                "sector": self.sector, "labels": [dict(l) for l in self.labels],
                "premises": [(s, p.to_dict()) for s, p in self.premises], "notes": list(self.notes)}


# ---------------------------------------------------------------------------
# helpers

def _premise_list(symbols, sb, box):
    """(symbol, Premise) pairs: g, h from the sector bounds, the rest from the box."""
    g, h = sb.premises()
    out = []
    for s in symbols:
        if s == "g":
            out.append(("g", g))
        elif s == "h":
            out.append(("h", h))
        elif s == "m":
            out.append(("m", Premise("m", *box["m"], reciprocal=True)))
        else:
            out.append((s, Premise(s, *box[s])))
    return tuple(out)


def _enumerate(premises):
    """Vertices in rho order: list of (labels, values) with values[symbol] = premise coordinate."""
    out = []
    for idx in itertools.product((0, 1), repeat=len(premises)):
        labels, values = {}, {}
        for (sym, prem), i in zip(premises, idx):
            labels[sym] = f"{sym}{i + 1}"
            values[sym] = prem.coordinates[i]
        out.append((labels, values))
    return out


def _vertex_values_record(premises, vals):
    """Human-readable parameter values at a vertex (m as mass [kg], not 1/m)."""
    rec = {}
    for sym, prem in premises:
        rec[sym] = 1.0 / vals[sym] if prem.reciprocal else vals[sym]
    return rec


def _plain_box(box) -> dict:
    return {str(k): [float(v[0]), float(v[1])] for k, v in dict(box).items()}


def _sector_dict(sb):
    d = sb.to_dict()
    d.pop("ranges", None)
    return d


# ---------------------------------------------------------------------------
# single-rod actuator, Eqs. 25-30

def _single_rod_matrix(val, base, dtype):
    """Eq. 26 at one vertex: ``(A, B)`` from the premise coordinates ``val`` (floats, or balls with
    ``dtype=object`` and a ball-valued ``base``: :func:`enclosure`)."""
    k = val.get("k", base.k)
    g, h = val["g"], val["h"]
    A1, m, d = base.A1, base.m, base.d
    wv = base.omega_v
    A = np.zeros((5, 5), dtype=dtype)
    A[0, 1] = 1.0
    A[1, 0] = -k / m
    A[1, 1] = -d / m
    A[1, 2] = A1 / m
    A[2, 1] = -A1 * h
    A[2, 3] = h * g
    A[3, 4] = 1.0
    A[4, 3] = -wv * wv
    A[4, 4] = -2.0 * base.xi_v * wv
    B = np.zeros((5, 1), dtype=dtype)
    B[4, 0] = base.ksp * wv * wv
    return A, B


def single_rod_vertices(base=None, *, ranges=None, region: Region = Region(), preset: str = "physical") -> VertexModel:
    """Open-loop T-S model of the single-rod actuator (Eqs. 25-26, or 29 with uncertain k).

    ``x' = sum q_rho (A_rho x + B u_v)`` with ``x = [x_p, v_p, P_L, x_v, v_v]``
    in absolute coordinates and::

        A = [[0,        1,         0,    0,        0          ],
             [-k_l/m,  -d/m,       A1/m, 0,        0          ],
             [0,       -A1 h_j,    0,    h_j g_i,  0          ],
             [0,        0,         0,    0,        1          ],
             [0,        0,         0,   -w_v^2,   -2 xi_v w_v ]],   B = [0, 0, 0, 0, k_sp w_v^2]^T

    Parameters
    ----------
    base : hsim.model.params.Params, optional
        Actuator parameters (any ``alpha``); default nominal.
    ranges : mapping, optional
        Uncertain ``Ps`` [Pa], ``beta`` [Pa] (through g, h) and ``k`` [N/m]
        (name -> (lo, hi)). With ``k`` the model is Eq. 29 (8 vertices,
        ``rho = l + 2(j-1) + 4(i-1)``), else Eq. 25 (4 vertices, ``rho = j + 2(i-1)``).
    region : Region
    preset : {"physical", "paper"}

    Raises
    ------
    ValueError
        Names other than Ps, beta, k in ``ranges``; see also
        :func:`certify.model.sector.sector_bounds`.
    """
    base = _hp.nominal() if base is None else base
    ranges = {} if ranges is None else dict(ranges)
    extra = set(ranges) - {"Ps", "beta", "k"}
    if extra:
        raise ValueError(f"single-rod model (Eq. 29) takes uncertain Ps, beta, k only, got {sorted(extra)}")
    box = _hp.ranges(ranges, base=base)
    sb = sector_bounds(box, region, base=base, preset=preset)
    symbols = ("g", "h", "k") if "k" in ranges else ("g", "h")
    premises = _premise_list(symbols, sb, box)
    verts, inputs, labels, values = [], [], [], []
    for lab, val in _enumerate(premises):
        A, B = _single_rod_matrix(val, base, np.float64)
        verts.append(A)
        inputs.append(B)
        labels.append(lab)
        values.append(_vertex_values_record(premises, val))
    return VertexModel(
        vertices=np.array(verts), state_names=_state_names("reduced", 0), model="single-rod",
        ranges=box, sector=_sector_dict(sb), preset=preset, labels=labels, premises=premises,
        inputs=np.array(inputs), base=base, region=region, notes=tuple(sb.notes), vertex_values=values,
        recipe={"builder": "single-rod", "ranges": _plain_box(ranges), "preset": preset,
                "region": region.to_dict(), "base": base.to_dict()})


# ---------------------------------------------------------------------------
# QFT closed loop, Eqs. 58-66

def equilibrium(x_pd: float, k: float, A: float, nc: int = 3) -> np.ndarray:
    """Equilibrium of the QFT loop (Eq. 64): ``[x_pd, 0, k x_pd / A, 0, 0, 0...]``.

    Parameters
    ----------
    x_pd : float
        Desired position [m].
    k : float
        Load stiffness [N/m].
    A : float
        Piston area A1 [m^2].
    nc : int
        Controller order (its equilibrium state is 0: no integrator).
    """
    x = np.zeros(5 + nc)
    x[0] = x_pd
    x[2] = k * x_pd / A
    return x


def _qft_consts(base, ctrl_mats, dtype) -> dict:
    """The vertex-independent data of Eq. 66: ``A1``, ``omega_v``, ``xi_v`` and the controller."""
    Ac, Bc, Cc, Dc = ctrl_mats
    return {"A1": base.A1, "wv": base.omega_v, "xi_v": base.xi_v, "Ac": Ac, "Bc": Bc, "Cc": Cc, "Dc": Dc,
            "n": 5 + Ac.shape[0], "dtype": dtype}


def _qft_matrix(val, c) -> np.ndarray:
    """Eq. 66 at one vertex: ``A_rho`` from the premise coordinates ``val`` (g, h, k, d, minv, ksp).

    The one place the closed-loop matrix is written; floats for :func:`qft_vertices`,
    balls (``dtype=object``) for :func:`enclosure`.
    """
    g, h, k, d, minv, ksp = (val[s] for s in QFT_PREMISES)
    A1, wv = c["A1"], c["wv"]
    n = c["n"]
    A = np.zeros((n, n), dtype=c["dtype"])
    A[0, 1] = 1.0
    A[1, 0] = -k * minv
    A[1, 1] = -d * minv
    A[1, 2] = A1 * minv
    A[2, 1] = -A1 * h
    A[2, 3] = h * g
    A[3, 4] = 1.0
    gain = ksp * wv * wv
    A[4, 0] = -gain * c["Dc"]
    A[4, 3] = -wv * wv
    A[4, 4] = -2.0 * c["xi_v"] * wv
    A[4, 5:] = gain * c["Cc"]
    A[5:, 0] = -c["Bc"]
    A[5:, 5:] = c["Ac"]
    return A


def qft_vertices(ranges="table4", *, preset: str = "physical", region: Region = Region(), base=None,
                 controller=None) -> VertexModel:
    """The 64 vertex matrices of the uncertain QFT closed loop (Eqs. 58-60, 63-66).

    In error coordinates ``e = x - x_eq`` (Eq. 64) the loop is
    ``e' = sum_rho q_rho A_rho e`` with (``lambda = nc`` controller states)::

        row x_p : [0,              1,          0,      0,        0,            0        ]
        row v_p : [-k_l/m_r,      -d_n/m_r,    A/m_r,  0,        0,            0        ]
        row P_L : [0,             -A h_j,      0,      h_j g_i,  0,            0        ]
        row x_v : [0,              0,          0,      0,        1,            0        ]
        row v_v : [-k_sp,w w_v^2 D_c, 0,       0,     -w_v^2,   -2 xi_v w_v,   k_sp,w w_v^2 C_c]
        rows x_c: [-B_c,           0,          0,      0,        0,            A_c      ]

    (``D_c = 0`` for the strictly proper QFT controller), in the rho order of
    Eq. 60, ``rho = w + 2(r-1) + 4(n-1) + 8(l-1) + 16(j-1) + 32(i-1)`` with
    i: g, j: h, l: k, n: d, r: m, w: k_sp and index 1 = maximum. ``P_s`` and
    ``beta`` enter only through g and h.

    Parameters
    ----------
    ranges : str, path or mapping
        Uncertainty box (:func:`hsim.model.params.ranges`), default ``"table4"``.
    preset : {"physical", "paper"}
        Sector bounds (:func:`certify.model.sector.sector_bounds`).
    region : Region
    base : hsim.model.params.Params, optional
        Fixed parameters; default nominal.
    controller : hsim.model.controller.Controller, optional
        Default :func:`hsim.model.controller.qft` (Eq. 53).

    Returns
    -------
    VertexModel
        ``model = "qft"``, 64 vertices of size (5 + nc).

    Raises
    ------
    ValueError
        Bad ranges/region/preset, or a controller with a singular ``A_c`` (an
        integrator: its equilibrium state is not 0 and Eq. 64 does not apply).
    """
    base = _hp.nominal() if base is None else base
    ctrl = _qft() if controller is None else controller
    Ac, Bc, Cc, Dc = _controller_mats(ctrl)
    nc = Ac.shape[0]
    if np.linalg.matrix_rank(Ac) < nc:
        raise ValueError("controller `A` must be nonsingular (no integrator): the equilibrium of Eq. 64 "
                         "assumes the controller state is 0 at rest")
    box = _hp.ranges(ranges, base=base)
    sb = sector_bounds(box, region, base=base, preset=preset)
    premises = _premise_list(QFT_PREMISES, sb, box)
    consts = _qft_consts(base, (Ac, Bc, Cc, Dc), np.float64)
    verts, labels, values = [], [], []
    for lab, val in _enumerate(premises):
        verts.append(_qft_matrix(val, consts))
        labels.append(lab)
        values.append(_vertex_values_record(premises, val))
    return VertexModel(
        vertices=np.array(verts), state_names=_state_names("reduced", nc), model="qft", ranges=box,
        sector=_sector_dict(sb), preset=preset, labels=labels, premises=premises, base=base,
        controller=ctrl, region=region, notes=tuple(sb.notes), vertex_values=values,
        recipe={"builder": "qft", "ranges": _plain_box(box), "preset": preset, "region": region.to_dict(),
                "base": base.to_dict(), "controller": ctrl.to_dict()})


def premise_vertices(premise_ranges, *, base=None, controller=None) -> np.ndarray:
    """The vertex matrices of Eq. 66 at the corners of given premise ranges, shape (64, n, n) [SI].

    For checks against printed premise values (e.g. the paper's Eq. 61 sectors), without a sector
    computation: ``premise_ranges[s] = (a, b)`` for every s of :data:`QFT_PREMISES` (g [m^2/s],
    h [Pa/m^3], k [N/m], d [N s/m], m [kg], ksp [m/V]); corners in the rho order of Eq. 60 with the
    larger value first, the mass entering as 1/m. Fixed parameters ``base`` (default nominal) and
    the controller (default Eq. 53) as in :func:`qft_vertices`.
    """
    base = _hp.nominal() if base is None else base
    consts = _qft_consts(base, _controller_mats(_qft() if controller is None else controller), np.float64)
    out = []
    for corner in itertools.product(*[(max(premise_ranges[s]), min(premise_ranges[s])) for s in QFT_PREMISES]):
        val = dict(zip(QFT_PREMISES, corner))
        val["m"] = 1.0 / val["m"]          # the premise coordinate of m is 1/m
        out.append(_qft_matrix(val, consts))
    return np.array(out)


def _theta_value(theta, name, model):
    lo, hi = model.ranges[name]
    if name in theta:
        v = theta[name]
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise ValueError(f"theta[`{name}`] must be a finite real number [{_hp.UNITS[name]}], got {v!r}")
        return float(v)
    if lo == hi:
        return lo
    raise ValueError(f"theta must give `{name}` [{_hp.UNITS[name]}]: it is uncertain in [{lo!r}, {hi!r}]")


def memberships(x, theta, *, x_pd, model: VertexModel) -> np.ndarray:
    """Membership grades q_rho (Eq. 60a / Eq. 30) at a state and a parameter point.

    ``q_rho = G_i(z1) H_j(z2) S_l(k) N_n(d) M_r(m) W_w(k_sp)`` (only the premises
    of ``model``), with ``z1 = z1(P_L, x_v, P_s, ...)`` and
    ``z2 = z2(x_p, beta, ...)`` from :mod:`hsim.model.valve` and ``M`` affine in 1/m.
    Inside the validity region and the box every grade is in [0, 1] and they sum
    to 1; outside, the grades still sum to 1 (the identity is algebraic) but some
    leave [0, 1] - the T-S model is no longer a convex combination.

    Parameters
    ----------
    x : array_like
        State in absolute coordinates; the first five entries
        ``[x_p [m], v_p [m/s], P_L [Pa], x_v [m], v_v [m/s]]`` are used (a full
        closed-loop state is accepted).
    theta : mapping
        Values of the uncertain parameters (``Ps`` [Pa], ``beta`` [Pa], ``m`` [kg],
        ``d`` [N s/m], ``ksp`` [m/V], ``k`` [N/m]); names whose range is degenerate
        may be omitted.
    x_pd : float or None
        Desired position [m] of the QFT loop: its equilibrium (Eq. 64) must lie in
        the validity region (``x_pd`` in ``region.xp``, ``|k x_pd / A| <= f P_s``),
        since the error model is built around it. ``None`` for the open-loop
        single-rod model (absolute coordinates, no equilibrium; a value is rejected).
    model : VertexModel
        From :func:`qft_vertices` or :func:`single_rod_vertices`.

    Returns
    -------
    (r,) ndarray

    Raises
    ------
    ValueError
        Unsupported model, missing/invalid theta, state of the wrong size, an
        equilibrium outside the region, non-finite values.
    """
    if model.model not in ("qft", "single-rod"):
        raise ValueError(f"memberships: model must be 'qft' or 'single-rod', got {model.model!r}")
    xs = np.asarray(x, dtype=np.float64).ravel()
    if xs.size < 5 or not np.all(np.isfinite(xs[:5])):
        raise ValueError(f"`x` must hold at least the 5 finite plant states, got {x!r}")
    base = model.base
    th = {name: _theta_value(theta, name, model) for name in _hp.UNCERTAIN}
    if model.model == "qft":
        if x_pd is None:
            raise ValueError("`x_pd` [m] is required for the QFT loop (its equilibrium, Eq. 64)")
        xpd = float(x_pd)
        reg = model.region
        peq = th["k"] * xpd / base.A1
        if not math.isfinite(xpd) or not reg.contains(xpd, peq, th["Ps"]):
            raise ValueError(
                f"`x_pd` = {x_pd!r} [m] puts the equilibrium (x_p = x_pd, P_L = k x_pd/A = {peq!r} Pa) "
                f"outside the validity region {reg.to_dict()} for P_s = {th['Ps']!r} Pa")
    elif x_pd is not None:
        raise ValueError(f"`x_pd` must be None for the open-loop single-rod model, got {x_pd!r}")
    xp, PL, xv = float(xs[0]), float(xs[2]), float(xs[3])
    z1v = _z1(PL, xv, th["Ps"], base.Pr, base.Kv, base.w, base.alpha, base.p_lam)[0]
    z2v = _z2(xp, th["beta"], base.V01, base.V02, base.A1, base.A2)[0]
    var = {"g": z1v, "h": z2v, "k": th["k"], "d": th["d"], "m": th["m"], "ksp": th["ksp"]}
    q = np.ones(1)
    for sym, prem in model.premises:
        q = np.kron(q, np.array(prem.weights(var[sym])))
    return q


def vertex_eigs(model: VertexModel) -> np.ndarray:
    """Spectral abscissa ``max Re(eig(A_rho))`` [1/s] of every vertex (numpy), shape (r,)."""
    return np.array([np.max(np.linalg.eigvals(A).real) for A in model.vertices])




def rebuild(recipe: dict) -> VertexModel:
    """The model of a ``"qft"`` or ``"single-rod"`` recipe (:attr:`VertexModel.recipe`)."""
    from hsim.model.controller import Controller

    r = dict(recipe)
    builder = r.get("builder")
    base = _hp.Params(**r["base"])
    region = Region(tuple(r["region"]["xp"]), r["region"]["pl_frac"])
    box = {k: (float(v[0]), float(v[1])) for k, v in r["ranges"].items()}
    if builder == "qft":
        c = r["controller"]
        ctrl = Controller.from_ss(c["A"], c["B"], c["C"], c["D"], name=c.get("name", "controller"))
        return qft_vertices(box, preset=r["preset"], region=region, base=base, controller=ctrl)
    if builder == "single-rod":
        return single_rod_vertices(base, ranges=box, region=region, preset=r["preset"])
    raise ValueError(f"tsmodel.rebuild: unknown builder {builder!r}")


# ---------------------------------------------------------------------------
# Eq. 66 as a multi-affine polynomial in the premise coordinates

def _controller_mats(ctrl, balls: bool = False):
    from certify.exact.rigorous import ball, ball_array

    A, B, C, D = (np.asarray(ctrl.A, float), np.asarray(ctrl.B, float).ravel(), np.asarray(ctrl.C, float).ravel(),
                  float(np.asarray(ctrl.D, float).ravel()[0]))
    if balls:
        return ball_array(A), ball_array(B), ball_array(C), ball(D)
    return A, B, C, D


def _subsets():
    """All subsets of :data:`QFT_PREMISES` as tuples in premise order, by bit mask."""
    return [tuple(s for b, s in enumerate(QFT_PREMISES) if mask >> b & 1) for mask in range(1 << len(QFT_PREMISES))]


def qft_terms(base, controller) -> dict:
    """The coefficients of Eq. 66 as a multi-affine polynomial in ``(g, h, k, d, minv, ksp)``.

    ``A = sum_S C_S prod_{s in S} s``, read off :func:`_qft_matrix` (the one source of
    the closed-loop matrix) at the 0/1 indicator points of the premise coordinates.
    Every entry of Eq. 66 is a single monomial ``c prod_{s in M} s``; this is checked
    exactly: the entry must equal ``c`` (bit for bit) at every indicator point of a
    superset of M and 0 elsewhere, so ``C_M = c`` is exact.

    Returns
    -------
    dict
        ``S -> (n, n) float64`` for the monomials S (tuples in :data:`QFT_PREMISES`
        order) with a non-zero coefficient, ordered by bit mask.
    """
    consts = _qft_consts(base, _controller_mats(controller), np.float64)
    subsets = _subsets()
    vals = np.array([_qft_matrix({s: 1.0 if s in S else 0.0 for s in QFT_PREMISES}, consts) for S in subsets])
    nz = vals != 0.0
    out = {}
    for i, j in zip(*np.nonzero(nz.any(axis=0))):
        masks = np.flatnonzero(nz[:, i, j])
        M = int(masks[np.argmin([bin(m).count("1") for m in masks])])
        sup = [m for m in range(len(subsets)) if m & M == M]
        if sorted(sup) != sorted(masks.tolist()) or np.any(vals[sup, i, j] != vals[M, i, j]):
            raise ValueError(f"qft_terms: entry ({i}, {j}) of Eq. 66 is not a single monomial")
        out.setdefault(M, np.zeros(vals.shape[1:]))[i, j] = vals[M, i, j]
    return {subsets[m]: out[m] for m in sorted(out)}
