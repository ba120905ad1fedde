"""The ``steps`` certificate kind: per step and parameter box, a tube from rest ending in a terminal set.

Layout (HDF5, one file; every dataset float64; ``R`` records, node ranges by offsets):

========== =============== ===================================================================
dataset    shape           content
========== =============== ===================================================================
rec_head   (R, 16)         step index, x_pd [m], node status (NODE_CODES: 1 certified, 0 undecided, 2 split,
                           3 pending), T [s], c [-], node offset, node count, seconds, corner mask (bit j:
                           parameter j bounded at its corners in the matrix measure, else an interval: both
                           sound), tree level, index, split dimension (the partition of certify cover), decay
                           [1/s] (the full model's terminal decay rate alpha, re-verified; NaN for the reduced
                           model; files of 12 columns, written before it, are read as reduced files with NaN),
                           the metric's rate [1/s] and whether it was inherited (1/0), and pl_frac [-], the
                           terminal region's f of a certified record (|P_L| <= f P_s; one of the recipe's
                           candidates ``options.pl_frac``; files written before it are read with the recipe's f)
rec_theta  (R, 6, 2)       the parameter box (UNCERTAIN order) [SI]
rec_thc    (R, 6)          expansion point theta_c of the center [SI]
rec_L      (R, n, n)       metric factor (M = L L^T of the scaled state x / d; block diagonal for the full model)
rec_d      (R, n)          state scale d (powers of two) [SI]
rec_P      (R, e, e)       terminal common P [SI error coordinates of the reduced model, e = 5 + controller order]
node_t     (N,)            tube node times [s] (a record's nodes: node_t[o:o+k])
node_X     (N, n)          center at the nodes [SI, the tube's coordinates: the state order for the reduced
                           model; for the full model x_p, v_p, P_L, x_v, v_v, x_c, psi (certify.tube.full)]
node_F     (N, n)          center derivative [SI/s]
node_S     (N, n, 6)       sensitivities d x / d theta [SI per parameter unit]
node_Sd    (N, n, 6)       their time derivatives
seg_lo     (N - R, n)      tube: lower bound of x over segment [t_k, t_k+1] for every theta in the box
                           (the model's state order, ``state_names``: for the full model P_1, P_2)
seg_hi     (N - R, n)      upper bound (segments of record r: seg_*[o - r : o - r + k - 1])
========== =============== ===================================================================

With a piecewise family (``recipe["options"]["cells"]``, :attr:`certify.steps.solve.StepOptions.cells`) every
record stores one center per cell: ``rec_thc`` (R, C, 6), ``node_X``/``node_F`` (N, C, n), ``node_S``/``node_Sd``
(N, C, n, 6), C the product of the cells over the box's non-degenerate sides, cell c the one at grid index
``(c % m_0, (c // m_0) % m_1, ...)`` (:func:`certify.tube.engine.cell_grid`).

The model (``recipe["options"]["model"]``, :attr:`certify.steps.solve.StepOptions.model`) is the reduced one
(Eq. 11, n = 5 + controller order) or the full one (Eq. 52, n = 6 + controller order). On load
(:func:`_verify`) every record claimed certified is decided again by
:func:`certify.steps.solve.check_record` (terminal P exactly on the rebuilt vertex model, the tube re-run
by the rigorous loop on the stored center and metric and contained in the stored tube, the exact terminal
inclusion; for the full model :func:`certify.steps.full.check_full_record`: the full terminal set re-derived
exactly from the stored P, decay rate and level, the two-block tube); the certified boxes of a step must not overlap; ``coverage`` per step is their exact volume
fraction. ``certified`` needs every step covered completely; otherwise ``partial``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from certify.claims import ClaimInterface
from certify.cover.certificate import _box_volume_exact, first_overlap
from certify.certificate import Certificate, Kind
from certify.pdlf.verify import PDLFVerification

__all__ = ["StepsCertificate", "STEPS", "KIND", "pack", "load", "save", "verifying_kind"]

KIND = "steps"
#: The `model` attribute every steps file carries (the QFT loop; which model's tube: ``recipe["options"]["model"]``).
KIND_MODEL = "qft-steps"
_NAMES = ("Ps", "beta", "m", "d", "ksp", "k")
_HEAD = ("step", "x_pd", "status", "T", "c", "offset", "count", "seconds", "corner_mask", "level", "index", "split_dim",
         "decay", "metric_rate", "metric_inherited", "pl_frac")
#: rec_head columns of the files written before the ``decay`` column (reduced model only), before the two
#: metric columns and before the ``pl_frac`` column; such files load with NaN there (``pl_frac``: the recipe's
#: one terminal fraction).
_LEGACY_HEAD = 12
_LEGACY_METRIC_HEAD = 13
_LEGACY_PL_HEAD = 15
#: Node status codes of rec_head[:, 2] (the partition tree of each step).
NODE_CODES = {"undecided": 0.0, "certified": 1.0, "split": 2.0, "pending": 3.0}
_NODE_NAMES = {v: k for k, v in NODE_CODES.items()}


@dataclass
class StepsCertificate(ClaimInterface):
    """A ``steps`` certificate (:func:`certify.load`): for each step ``x_pd`` of ``extra["steps"]`` and each
    certified parameter box, every constant theta in the box gives a step response from rest of the model
    (``model_name``: reduced, Eq. 11, or full, Eq. 52) that stays in the stored tube up to ``T`` and then
    converges (terminal set).

    ``tube(theta, x_pd)`` -> ``(t, lo, hi)``; ``coverage`` is the smallest per-step coverage;
    ``step_summary()`` the per-step numbers.
    """

    rec_head: np.ndarray
    rec_theta: np.ndarray
    rec_thc: np.ndarray
    rec_L: np.ndarray
    rec_d: np.ndarray
    rec_P: np.ndarray
    node_t: np.ndarray
    node_X: np.ndarray
    node_F: np.ndarray
    node_S: np.ndarray
    node_Sd: np.ndarray
    seg_lo: np.ndarray
    seg_hi: np.ndarray
    kind: str = KIND
    status: str = "unverified"
    state_names: list = field(default_factory=list)
    model: str = KIND_MODEL
    ranges: dict = field(default_factory=dict)
    sector: dict = field(default_factory=dict)
    preset: str = "physical"
    decay_rate: float = float("nan")
    eps: float = float("nan")
    min_eig_P: float = float("nan")
    max_vertex_eig: float = float("nan")
    version: str = ""
    reason: str = ""
    extra: dict = field(default_factory=dict)
    recipe: dict = field(default_factory=dict)

    def __post_init__(self):
        self.verification = None
        self._verified = np.zeros(len(self.rec_head), dtype=bool)
        self._full_terminals = {}       # record -> its full terminal set, re-derived once (terminal())

    # -- the loop and the box --------------------------------------------------------------------------
    @property
    def box(self) -> dict:
        return {k: (float(v[0]), float(v[1])) for k, v in self.ranges.items()}

    @property
    def base(self):
        from hsim.model.params import Params
        return Params(**self.recipe["base"])

    controller = Certificate.controller     # recipe["controller"] (Controller.to_dict), the same reader

    @property
    def options(self):
        from certify.steps.solve import StepOptions
        return StepOptions(**self.recipe["options"])

    @property
    def steps(self) -> list:
        return [float(s) for s in self.recipe["steps"]]

    @property
    def model_name(self) -> str:
        """The model whose steps the file proves: "reduced" (Eq. 11) or "full" (Eq. 52)."""
        return self.options.model

    # -- records ---------------------------------------------------------------------------------------
    def record(self, i: int) -> dict:
        h = self.rec_head[i]
        o, k = int(h[5]), int(h[6])
        so = o - i
        # a piecewise family (StepOptions.cells) stores one center per cell: node_X (N, C, n) -> X (C, k, n)
        cells = self.node_X.ndim == 3
        nodes = {key: getattr(self, f"node_{key}")[o:o + k] for key in ("X", "F", "S", "Sd")}
        if cells:
            nodes = {key: np.moveaxis(v, 1, 0) for key, v in nodes.items()}
        return {"step": int(h[0]), "x_pd": float(h[1]), "status": _NODE_NAMES.get(float(h[2]), "undecided"),
                "level": int(h[9]), "index": int(h[10]), "split_dim": int(h[11]),
                "T": float(h[3]), "c": float(h[4]), "seconds": float(h[7]), "decay": float(h[12]),
                "metric_rate": float(h[13]) if h.size > 13 else math.nan,
                "metric_inherited": bool(h[14] == 1.0) if h.size > 14 and np.isfinite(h[14]) else None,
                "pl_frac": float(h[15]) if h.size > 15 else math.nan,
                "corners": [j for j in range(6) if int(h[8]) >> j & 1] if np.isfinite(h[8]) else [],
                "theta": {n: (float(self.rec_theta[i, j, 0]), float(self.rec_theta[i, j, 1])) for j, n in enumerate(_NAMES)},
                "thc": self.rec_thc[i], "L": self.rec_L[i], "d": self.rec_d[i], **_terminal_fields(self.rec_P[i]),
                "t": self.node_t[o:o + k], **nodes,
                "lo": self.seg_lo[so:so + k - 1], "hi": self.seg_hi[so:so + k - 1]}

    def record_ids(self, x_pd, *, verified: bool = False) -> list:
        """Indices (for :meth:`record`) of the records of the step ``x_pd`` [m], in file order; ``verified``:
        only those that passed the re-verification on load, the records a claim may rest on."""
        if isinstance(x_pd, bool) or not isinstance(x_pd, (int, float, np.floating)) or not math.isfinite(x_pd):
            raise ValueError(f"`x_pd` must be a finite step [m], got {x_pd!r}")
        return [i for i in range(len(self.rec_head)) if self.rec_head[i, 1] == float(x_pd)
                and (not verified or self._verified[i])]

    def is_verified(self, i: int) -> bool:
        """Whether record ``i`` passed the re-verification on load."""
        n = len(self.rec_head)
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < n:
            raise ValueError(f"`i` must be a record index in 0..{n - 1}, got {i!r}")
        return bool(self._verified[i])

    @property
    def coverage(self) -> float:
        if self.status not in ("certified", "partial"):
            return 0.0
        cov = self.extra.get("verified_coverage") or {}
        return float(min(cov.values())) if cov else 0.0

    def step_summary(self) -> list:
        """Per step: x_pd [m], certified (bool), coverage, boxes (certified / total), T range [s]."""
        out = []
        cov = self.extra.get("verified_coverage") or {}
        for s in self.steps:
            ids = self.record_ids(s)
            good = self.record_ids(s, verified=True)
            Ts = [float(self.rec_head[i, 3]) for i in good]
            c = float(cov.get(repr(s), 0.0)) if self.status in ("certified", "partial") else 0.0
            out.append({"x_pd": s, "certified": c == 1.0, "coverage": c, "boxes": len(good), "records": len(ids),
                        "T": [min(Ts), max(Ts)] if Ts else None})
        return out

    def _proven_at(self, th) -> bool:
        return False    # P(theta) of a steps file: see terminal()

    def P(self, theta=None, /, **kw):
        raise ValueError("a steps certificate has one terminal P per step and box: use cert.terminal(theta, x_pd)")

    def _box_of(self, theta, x_pd) -> int:
        th = self.point(theta)
        for i in self.record_ids(x_pd, verified=True):
            ok = all(self.rec_theta[i, j, 0] <= th[n] <= self.rec_theta[i, j, 1] for j, n in enumerate(_NAMES))
            if ok:
                return i
        known = ", ".join(f"{s!r}" for s in self.steps)
        raise ValueError(f"theta = {th} lies in no certified box of the step x_pd = {x_pd!r} m "
                         f"(steps in the file: {known}; status {self.status!r})")

    def tube(self, theta, x_pd):
        """``(t, lo, hi)``: segment boundaries (K+1,) [s] and per segment the box (K, n) [SI, state order]
        that contains x(t, theta) for t in [t_k, t_k+1], for the certified box holding theta and that step.
        Raises ValueError for a theta outside every certified box."""
        rec = self.record(self._box_of(theta, x_pd))
        return rec["t"].copy(), rec["lo"].copy(), rec["hi"].copy()

    def terminal(self, theta, x_pd) -> dict:
        """The terminal set of the box holding theta: P [SI error coordinates], level c, entry time T [s]; for
        the full model also its decay rate ``alpha`` [1/s], the coordinate it bands (``band``: "sigma" = P_1 + P_2 -
        P_s - P_r for the contraction engine, "psi" = sigma - rho(x_p) P_L for the zonotope engine) and that band,
        ``sigma_T`` or ``psi_T`` [Pa] (re-derived exactly from the record, rounded down: docs/steps.md Sec. 6, 9.1).
        With a parameter-dependent terminal P (``options.terminal`` "pdlf") ``P`` is ``P(phi(theta))`` (float, the
        set at this theta), with ``P0`` and ``Pk`` (phi coordinate -> matrix) the exactly verified form."""
        i = self._box_of(theta, x_pd)
        rec = self.record(i)
        out = {"P": rec["P"].copy(), "c": rec["c"], "T": rec["T"], "theta_box": rec["theta"]}
        if "P0" in rec:                  # a parameter-dependent P (options.terminal "pdlf"): P at this theta
            from certify.model import coords as _coords

            th = self.point(theta)
            out["P"] = rec["P0"] + sum(_coords.phi_value(c, th[_coords.THETA_OF[c]], self.base.Pr) * M
                                       for c, M in rec["Pk"].items())
            out.update(P0=rec["P0"].copy(), Pk={c: M.copy() for c, M in rec["Pk"].items()})
        if self.model_name == "full":
            from certify.exact.dyadic import floor_float
            from certify.steps.terminal import full_band, full_terminal, record_pl_frac

            if i not in self._full_terminals:
                opts = self.options
                f, why = record_pl_frac(rec, opts)
                if why:                      # a loaded file's records were decided with their f: not reached
                    raise ValueError(why)
                self._full_terminals[i] = full_terminal(
                    rec["theta"], rec["x_pd"], base=self.base, controller=self.controller, half_width=opts.half_width,
                    pl_frac=f, level=rec["c"], P=rec["P"], decay_rate=rec["decay"], band=full_band(opts))
            band = self._full_terminals[i].band      # the entry band on sigma, or on psi (docs/steps.md Sec. 9.1)
            out.update({"alpha": rec["decay"], "band": band, f"{band}_T": floor_float(self._full_terminals[i].sigma_T)})
        return out

    def scope(self) -> dict:
        if self.model_name == "full":
            return {"claim": ("for every constant theta in each certified box, the full-model (Eq. 52) step "
                              "response from rest stays in the stored tube until T and then converges to an "
                              "equilibrium with x_p = x_pd (exactly verified terminal set: a sublevel set of a common "
                              "P and a band on P_1 + P_2)"),
                    "parameters": "constant", "model": "full (Eq. 52), double rod, turbulent orifice law",
                    "steps": self.steps, "status": self.status}
        terminal = ("set: a sublevel set of a parameter-dependent P(theta)" if self.options.terminal == "pdlf"
                    else "common P")
        return {"claim": ("for every constant theta in each certified box, the reduced-model (Eq. 11) step "
                          "response from rest stays in the stored tube until T and then converges to its "
                          f"equilibrium (exactly verified terminal {terminal})"),
                "parameters": "constant", "model": "reduced (Eq. 11), turbulent orifice law",
                "steps": self.steps, "status": self.status}


#: Matrices per record of ``rec_P`` in a file with a parameter-dependent terminal P (``options.terminal`` "pdlf"):
#: P0, then Pk and Mk of every phi coordinate (certify.model.coords.ORDER).
def _pdlf_width() -> int:
    from certify.model.coords import ORDER

    return 1 + 2 * len(ORDER)


def _terminal_fields(P) -> dict:
    """A record's terminal matrices: ``{"P": P}`` (a common P, e x e), or for a P(phi) (``(1 + 12) x e x e``:
    P0, Pk, Mk in phi order) ``P`` = P0 and ``P0``, ``Pk``, ``Mk`` (dicts coordinate -> e x e)."""
    if P.ndim == 2:
        return {"P": P}
    from certify.model.coords import ORDER

    m = len(ORDER)
    return {"P": P[0], "P0": P[0], "Pk": dict(zip(ORDER, P[1:1 + m])), "Mk": dict(zip(ORDER, P[1 + m:1 + 2 * m]))}


def _state_names(model: str, controller) -> list:
    """The model's state order (``hsim.model.closed_loop.state_names``): the columns of ``seg_lo``/``seg_hi``."""
    from hsim.model import closed_loop as cl

    return list(cl.state_names(model, controller.order))


def _table_reason(head, steps, n_nodes, n_segs) -> str:
    """Why the record table ``rec_head`` is malformed ("" if it is not): finite integer-valued codes,
    each record's step index naming its ``x_pd``, known node statuses, a certified node not split, and
    the records' node rows tiling ``node_*`` (and their segments ``seg_*``) in order, without gaps
    (a certified record: its K + 1 >= 2 tube nodes and K segments; any other: one NaN node)."""
    col = {nm: j for j, nm in enumerate(_HEAD)}
    ints = ("step", "status", "offset", "count", "level", "index", "split_dim")
    if not np.all(np.isfinite(head[:, [col[c] for c in ints + ("x_pd",)]])):
        return f"`rec_head` has a non-finite value in the columns {list(ints) + ['x_pd']}"
    o = 0
    for i, h in enumerate(head):
        bad = [c for c in ints if h[col[c]] != np.round(h[col[c]])]
        if bad:
            return f"`rec_head` record {i}: column(s) {bad} must be integers, got {[float(h[col[c]]) for c in bad]}"
        s, st, off, k = int(h[0]), float(h[2]), int(h[5]), int(h[6])
        if not (0 <= s < len(steps) and steps[s] == float(h[1])):
            return f"`rec_head` record {i}: step index {s} does not name its x_pd = {float(h[1])!r} m (steps {steps})"
        if st not in _NODE_NAMES:
            return f"`rec_head` record {i}: unknown node status code {st!r} (known: {NODE_CODES})"
        if int(h[9]) < 0 or not (0 <= int(h[10]) < 2 ** min(int(h[9]), 62)):
            return f"`rec_head` record {i}: tree position (level {int(h[9])}, index {int(h[10])}) is not a node"
        if st == NODE_CODES["certified"] and int(h[11]) != -1:
            return f"`rec_head` record {i}: a certified node has split_dim {int(h[11])}, expected -1"
        kmin = 2 if st == NODE_CODES["certified"] else 1
        if off != o or k < kmin or (st != NODE_CODES["certified"] and k != 1):
            return (f"`rec_head` record {i}: node rows [{off}, {off + k}) do not continue the previous records' "
                    f"(expected offset {o}, and {'>= 2 nodes for a certified' if kmin == 2 else '1 node for a'} "
                    "record)")
        o += k
    n_rec_segs = sum(int(h[6]) - 1 for h in head)
    if o != n_nodes or n_rec_segs != n_segs:
        return (f"the records' rows ({o} nodes, {n_rec_segs} segments) do not match the datasets "
                f"(`node_t`: {n_nodes}, `seg_lo`: {n_segs})")
    return ""


#: A verification pool (``load(..., workers=N)``) starts only for at least this many records to decide: each
#: worker process imports the package and loads the compiled kernels first (a few seconds).
POOL_MIN_RECORDS = 8


def _check_one(args) -> str:
    """:func:`certify.steps.solve.check_record` of one record ("" or the reason); runs in a worker process."""
    from certify.steps.full import check_full_record
    from certify.steps.solve import check_record

    rec, base, controller, opts = args
    check = check_full_record if opts.model == "full" and opts.engine == "contraction" else check_record
    try:
        return check(rec, base=base, controller=controller, opts=opts)
    except (ValueError, RuntimeError) as exc:
        return str(exc)


def _check_all(recs: list, base, controller, opts, workers: int) -> list:
    """The reasons of :func:`_check_one` for every record, in order: in this process, or with ``workers`` > 1
    and at least :data:`POOL_MIN_RECORDS` records in that many spawned processes (each record is decided on
    its own data alone, so the answers do not depend on ``workers``; an error in a worker propagates)."""
    args = [(r, base, controller, opts) for r in recs]
    if workers <= 1 or len(args) < POOL_MIN_RECORDS:
        return [_check_one(a) for a in args]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(workers, len(args)), mp_context=multiprocessing.get_context("spawn")) as ex:
        return list(ex.map(_check_one, args))


def _terminal_sector(opts) -> dict:
    """The ``sector`` attribute of a steps file: its recipe's terminal region (half-width [m], P_L fraction(s) [-])."""
    return {"terminal": {"half_width": opts.half_width, "pl_frac": opts.to_dict()["pl_frac"]}}


def _fixed_attrs_reason(cert: StepsCertificate, opts, steps) -> str:
    """Why the root attributes that a steps file does not decide by its records differ from what :func:`pack`
    writes for its recipe ("" if none does): the recipe's ``builder``, ``model``, ``preset``, the LMI fields of the other kinds
    (``decay_rate``, ``eps``, ``min_eig_P``, ``max_vertex_eig``: NaN, the terminal sets' own are per record),
    ``sector`` (the recipe's terminal region) and ``extra["steps"]`` (the recipe's steps). A loaded object
    carries these fields, so an edited one must not load as certified."""
    if cert.recipe.get("builder") != "steps":
        return f"the recipe's builder is {cert.recipe.get('builder')!r}, a steps file's is 'steps'"
    if cert.model != KIND_MODEL or cert.preset != "physical":
        return (f"the file's model / preset are {cert.model!r} / {cert.preset!r}; a steps file's are "
                f"{KIND_MODEL!r} / 'physical'")
    for name in ("decay_rate", "eps", "min_eig_P", "max_vertex_eig"):
        v = getattr(cert, name)
        if not (isinstance(v, float) and math.isnan(v)):
            return f"attribute `{name}` of a steps file must be NaN (its terminal sets are per record), got {v!r}"
    from hsim.io import plain

    sector = _terminal_sector(opts)
    if plain(cert.sector) != plain(sector):
        return f"attribute `sector` {cert.sector!r} is not the recipe's terminal region {sector!r}"
    if "steps" in cert.extra and [float(x) for x in cert.extra["steps"]] != list(steps):
        return f"`extra` names the steps {cert.extra['steps']!r}, the recipe {list(steps)!r}"
    return ""


def _verify(cert: StepsCertificate, workers: int = 1):
    t0 = time.perf_counter()

    def result(ok, reason, complete=False):
        return PDLFVerification(ok=ok, reason=reason, decay_rate=0.0, decay_rate_verified=ok,
                                seconds=time.perf_counter() - t0, complete=complete)

    try:
        base, controller, opts, steps = cert.base, cert.controller, cert.options, cert.steps
    except (KeyError, TypeError, ValueError) as exc:
        return result(False, f"the recipe does not describe the loop: {exc}")
    why = _fixed_attrs_reason(cert, opts, steps)
    if why:
        return result(False, why)
    R = len(cert.rec_head)
    n = len(cert.state_names)
    if cert.rec_head.ndim == 2:
        cert._head_width = int(cert.rec_head.shape[1])     # the columns the file describes (_describe)
    if opts.model == "reduced" and cert.rec_head.ndim == 2 and cert.rec_head.shape[1] == _LEGACY_HEAD:
        cert.rec_head = np.column_stack([cert.rec_head, np.full(R, np.nan)])   # written before the decay column
    if cert.rec_head.ndim == 2 and cert.rec_head.shape[1] == _LEGACY_METRIC_HEAD:
        cert.rec_head = np.column_stack([cert.rec_head, np.full((R, 2), np.nan)])   # before the metric columns
    if cert.rec_head.ndim == 2 and cert.rec_head.shape[1] == _LEGACY_PL_HEAD:
        # written before the pl_frac column: every record used the recipe's one f (NaN if it names several,
        # which such a file cannot: those records then fail)
        fs = opts.pl_fracs
        cert.rec_head = np.column_stack([cert.rec_head, np.full(R, fs[0] if len(fs) == 1 else np.nan)])
    names = _state_names(opts.model, controller)
    if list(cert.state_names) != names:
        return result(False, f"the file's state names {list(cert.state_names)} are not the {opts.model} model's "
                             f"{names}")
    ne = 5 + controller.order
    C = math.prod(opts.cells_of(cert.box))      # cells of a piecewise family: one center each (StepOptions.cells)
    lead = (C,) if C > 1 else ()
    shapes = {"rec_head": (R, len(_HEAD)), "rec_theta": (R, 6, 2), "rec_thc": (R,) + lead + (6,), "rec_L": (R, n, n),
              "rec_d": (R, n), "rec_P": (R, _pdlf_width(), ne, ne) if opts.terminal == "pdlf" else (R, ne, ne)}
    for name, shp in shapes.items():
        if getattr(cert, name).shape != shp:
            return result(False, f"dataset `{name}` has shape {getattr(cert, name).shape}, expected {shp}")
    for name, nd in (("node_X", 2), ("node_F", 2), ("node_S", 3), ("node_Sd", 3)):
        arr = getattr(cert, name)
        if arr.ndim != nd + len(lead) or arr.shape[0] != len(cert.node_t) or arr.shape[1:1 + len(lead)] != lead:
            return result(False, f"dataset `{name}` has shape {arr.shape}, expected {len(cert.node_t)} nodes"
                                 + (f" x {C} cells (the options' cells {list(opts.cells)})" if C > 1 else "")
                                 + f" x {nd - 1} more axes")
    why = _table_reason(cert.rec_head, steps, len(cert.node_t), len(cert.seg_lo))
    if why:
        return result(False, why)
    root = cert.box
    recs = {i: cert.record(i) for s in steps for i in cert.record_ids(s)}
    # record -> decided by check_record (the certified records inside the file's ranges)
    inside = {i: all(root[nm][0] <= r["theta"][nm][0] <= r["theta"][nm][1] <= root[nm][1] for nm in _NAMES)
              for i, r in recs.items() if r["status"] == "certified"}
    todo = [i for i, ok in inside.items() if ok]
    reasons = dict(zip(todo, _check_all([recs[i] for i in todo], base, controller, opts, workers)))
    cov = {}
    fails = []
    for s_idx, s in enumerate(steps):
        good = []
        for i in cert.record_ids(s):
            if i not in inside:
                continue
            if not inside[i]:
                fails.append(f"record {i}: its box is not inside the file's ranges")
                continue
            why = reasons[i]
            if why:
                fails.append(f"record {i} (x_pd = {s!r} m): {why}")
                continue
            good.append(i)
        pair = first_overlap([cert.record(i)["theta"] for i in good], root)
        if pair is not None:
            fails.append(f"records {good[pair[0]]} and {good[pair[1]]}: certified boxes of the same step overlap")
            continue
        cert._verified[good] = True
        cov[repr(s)] = float(sum((_box_volume_exact(cert.record(i)["theta"], root) for i in good), Fraction(0)))
    cert.extra["verified_coverage"] = cov
    if fails:
        return result(False, "; ".join(fails[:3]) + (f" (and {len(fails) - 3} more)" if len(fails) > 3 else ""))
    # no certified record (every box failed, split or pending): a consistent file that proves nothing, partial
    # with coverage 0 (not unverified: nothing was tampered with)
    complete = any(cert._verified) and all(v == 1.0 for v in cov.values())
    if not complete:
        # the file's reason is its writer's prose: a partial load states what the exact checks found instead
        found = ("no record certified (coverage 0)" if not any(cert._verified) else
                 "the exactly verified boxes cover a volume fraction of the ranges of "
                 + ", ".join(f"{float(s) * 1e3:g} mm: {c:.6g}" for s, c in cov.items()))
        cert.reason = f"partial: {found}; the claim holds for theta in the certified boxes only"
    return result(True, "", complete=complete)


def _describe(cert: StepsCertificate) -> dict:
    """Self-description (:attr:`certify.certificate.Kind.describe`): state and parameter units, the tube's
    formula, and the axes, columns and units of every dataset (docs/file-format.md)."""
    from certify.describe import _loop_units
    from certify.model.coords import ORDER
    from hsim.model.params import UNITS

    names = list(cert.state_names)
    units = [u for u, _ in _loop_units(names, cert.controller)]
    th_units = [UNITS[n] for n in _NAMES]
    # a file written before the metric (or decay) columns describes its own, fewer rec_head columns
    width = int(getattr(cert, "_head_width", 0) or len(_HEAD))
    state = {"columns": names, "units": units}
    tnames, tunits = names, units          # the center's coordinates (node_*): the tube's
    if cert.model_name == "full":
        from certify.tube.engine import tube_state_names

        tnames = list(tube_state_names("full", cert.controller.order))
        tunits = [u for u, _ in _loop_units(tnames[:-1], cert.controller)] + ["Pa"]    # psi [Pa]
    per_theta = [[f"({u})/({v})" for v in th_units] for u in tunits]
    center = {"columns": tnames, "units": tunits}
    # a piecewise family (StepOptions.cells): one center per cell, cell c of the uniform grid at index
    # (c % m_0, (c // m_0) % m_1, ...) of the record's box (certify.tube.engine.cell_grid)
    cell = ["cell"] if cert.node_X.ndim == 3 else []
    return {
        "": {"state_units": units, "theta_names": list(_NAMES), "theta_units": th_units, "time_unit": "s",
             "tube_formula": "for record r (o = rec_head[r, offset], k = rec_head[r, count]) and theta in rec_theta[r]: "
                             "seg_lo[o - r + j] <= x(t, theta) <= seg_hi[o - r + j] for t in [node_t[o + j], "
                             "node_t[o + j + 1]], j < k - 1 (state order state_names, SI)"},
        "rec_head": {"axes": ["record", "field (columns)"], "columns": list(_HEAD[:width]),
                     "units": ["-", "m", "-", "s", "-", "-", "-", "s", "-", "-", "-", "-", "1/s", "1/s", "-", "-"][:width],
                     "names": {str(v): k for k, v in NODE_CODES.items()}},
        "rec_theta": {"axes": ["record", "parameter (columns)", "bound: 0 lo, 1 hi"], "columns": list(_NAMES),
                      "units": th_units, "columns_axis": 1},
        "rec_thc": {"axes": ["record", *cell, "parameter (columns)"], "columns": list(_NAMES), "units": th_units},
        "rec_L": {"axes": ["record", "row: scaled state x_i / d_i", "column: scaled state"]},
        "rec_d": {"axes": ["record", "state (columns)"], **center},
        "rec_P": ({"axes": ["record", "matrix: P0, then Pk and Mk per phi coordinate (columns)", "row: error state",
                            "column: error state (V = e^T P(phi) e dimensionless, P(phi) = P0 + sum_j phi_j Pk[j])"],
                   "columns": ["P0", *(f"Pk:{c}" for c in ORDER), *(f"Mk:{c}" for c in ORDER)], "columns_axis": 1}
                  if cert.rec_P.ndim == 4 else
                  {"axes": ["record", "row: error state", "column: error state (V = e^T P e dimensionless)"]}),
        "node_t": {"axes": ["node"], "unit": "s"},
        "node_X": {"axes": ["node", *cell, "state (columns)"], **center},
        "node_F": {"axes": ["node", *cell, "state (columns)"], "columns": tnames, "units": [f"({u})/s" for u in tunits]},
        "node_S": {"axes": ["node", *cell, "state", "parameter (columns)"], "columns": list(_NAMES),
                   "columns_axis": 2 + len(cell), "units": per_theta},
        "node_Sd": {"axes": ["node", *cell, "state", "parameter (columns)"], "columns": list(_NAMES),
                    "columns_axis": 2 + len(cell),
                    "units": [[f"{x}/s" for x in row] for row in per_theta]},
        "seg_lo": {"axes": ["segment", "state (columns)"], **state},
        "seg_hi": {"axes": ["segment", "state (columns)"], **state},
    }


#: The kind (:data:`certify.kinds.KINDS`).
STEPS = Kind(KIND, ("rec_head", "rec_theta", "rec_thc", "rec_L", "rec_d", "rec_P", "node_t", "node_X", "node_F",
                    "node_S", "node_Sd", "seg_lo", "seg_hi"), _verify, StepsCertificate, _describe)


def pack(records: list, *, steps, ranges, base, controller, opts, state_names, meta=None) -> StepsCertificate:
    """A StepsCertificate from solved records (:func:`certify.steps.solve.certify_box`, or
    :func:`certify.steps.full.certify_full_box` with ``opts.model == "full"``; ``state_names`` the model's)."""
    from certify.certificate import package_version
    from hsim.io import plain

    n = len(state_names)
    ne = 5 + controller.order                # the terminal P's error coordinates (the reduced model's)
    full = opts.model == "full"
    C = math.prod(opts.cells_of(ranges))     # cells of a piecewise family (StepOptions.cells): one center each
    lead = (C,) if C > 1 else ()
    from certify.model.coords import ORDER

    pdlf = opts.terminal == "pdlf"
    pshape = (_pdlf_width(), ne, ne) if pdlf else (ne, ne)
    heads, th, thc, Ls, ds, Ps = [], [], [], [], [], []
    nodes = {k: [] for k in ("t", "X", "F", "S", "Sd")}
    lo, hi = [], []
    off = 0
    for rec in records:
        ok = rec["status"] == "certified"
        k = len(rec["t"]) if ok else 1
        st = rec.get("status", "undecided")
        heads.append([steps.index(rec["x_pd"]), rec["x_pd"], NODE_CODES.get(st, 0.0), rec.get("T", math.nan),
                      rec.get("c", math.nan), off, k, rec.get("seconds", math.nan),
                      float(sum(1 << int(j) for j in rec.get("corners", []))) if ok else math.nan,
                      float(rec.get("level", 0)), float(rec.get("index", 0)), float(rec.get("split_dim", -1)),
                      float(rec.get("decay", rec.get("terminal_decay", math.nan))) if ok and full else math.nan,
                      float(rec.get("metric_rate", math.nan)),
                      math.nan if rec.get("metric_inherited") is None else float(rec["metric_inherited"]),
                      float(rec.get("pl_frac", math.nan)) if ok else math.nan])
        th.append([rec["theta"][nm] for nm in _NAMES])
        thc.append(rec["thc"] if ok else np.full(lead + (6,), np.nan))
        # the metric of every record that had one (a split node's children inherit it: docs/steps.md Sec. 4)
        has_metric = ok or (st == "split" and "L" in rec)
        Ls.append(rec["L"] if has_metric else np.full((n, n), np.nan))
        ds.append(rec["d"] if has_metric else np.full(n, np.nan))
        if pdlf:
            Ps.append(np.stack([rec["P0"], *(rec["Pk"].get(c, np.zeros((ne, ne))) for c in ORDER),
                                *(rec["Mk"].get(c, np.zeros((ne, ne))) for c in ORDER)]) if ok
                      else np.full(pshape, np.nan))
        else:
            Ps.append(rec["P"] if ok else np.full(pshape, np.nan))
        if ok:
            for key in nodes:
                v = np.asarray(rec[key], dtype=np.float64)
                nodes[key].append(np.moveaxis(v, 0, 1) if C > 1 and key != "t" else v)   # (C, k, ...) -> (k, C, ...)
            lo.append(rec["lo"])
            hi.append(rec["hi"])
        else:
            nodes["t"].append(np.zeros(1))
            for key, shp in (("X", (n,)), ("F", (n,)), ("S", (n, 6)), ("Sd", (n, 6))):
                nodes[key].append(np.full((1,) + lead + shp, np.nan))
        off += k
    cat = lambda xs, shp: np.concatenate(xs) if xs else np.zeros(shp)  # noqa: E731
    fails = [r for r in records if r["status"] in ("undecided", "failed", "split") and r.get("reason")]
    summary = [{"x_pd": s, "records": sum(1 for r in records if r["x_pd"] == s),
                "certified_records": sum(1 for r in records if r["x_pd"] == s and r["status"] == "certified")}
               for s in steps]
    extra = {"steps": list(steps), "summary": summary, "failures": [
        {"x_pd": r["x_pd"], "node": [r.get("level", 0), r.get("index", 0)], "status": r["status"],
         "theta": {k: list(v) for k, v in r["theta"].items()}, "reason": r["reason"],
         "fail_time": r.get("fail_time"), "fail_state": r.get("fail_state")} for r in fails], **(meta or {})}
    recipe = {"builder": "steps", "base": base.to_dict(), "steps": list(steps), "options": opts.to_dict(),
              "controller": controller.to_dict()}
    any_ok = any(r["status"] == "certified" for r in records)
    return StepsCertificate(
        rec_head=np.array(heads, dtype=np.float64).reshape(-1, len(_HEAD)), rec_theta=np.array(th).reshape(-1, 6, 2),
        rec_thc=np.array(thc).reshape((-1,) + lead + (6,)), rec_L=np.array(Ls).reshape(-1, n, n),
        rec_d=np.array(ds).reshape(-1, n), rec_P=np.array(Ps).reshape((-1,) + pshape), node_t=cat(nodes["t"], (0,)),
        node_X=cat(nodes["X"], (0,) + lead + (n,)), node_F=cat(nodes["F"], (0,) + lead + (n,)),
        node_S=cat(nodes["S"], (0,) + lead + (n, 6)), node_Sd=cat(nodes["Sd"], (0,) + lead + (n, 6)),
        seg_lo=cat(lo, (0, n)), seg_hi=cat(hi, (0, n)), status="certified" if any_ok else "partial",
        state_names=list(state_names), ranges={k: [float(v[0]), float(v[1])] for k, v in ranges.items()},
        sector=_terminal_sector(opts),
        version=package_version(), reason="" if any_ok else "no record certified (coverage 0)", extra=plain(extra), recipe=plain(recipe))


def verifying_kind(workers: int = 1) -> Kind:
    """:data:`STEPS` whose verification re-runs the records' tubes in ``workers`` (int >= 1) processes
    (:func:`_check_all`; the result does not depend on it): an entry for a kinds table of
    :func:`certify.certificate.read_file`."""
    import dataclasses
    import functools

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"`workers` must be an integer >= 1 [processes], got {workers!r}")
    return STEPS if workers == 1 else dataclasses.replace(STEPS, verify=functools.partial(_verify, workers=workers))


def load(path, *, workers: int = 1) -> StepsCertificate:
    """A steps certificate, re-verified (:func:`certify.certificate.read_file` restricted to this kind),
    in ``workers`` processes (:func:`verifying_kind`)."""
    from certify.certificate import read_file

    return read_file(path, {KIND: verifying_kind(workers)})


def save(cert: StepsCertificate, path):
    """Write a steps certificate atomically (:func:`certify.certificate.write_file`)."""
    from certify.certificate import write_file
    cert.__dict__.pop("_head_width", None)      # a loaded legacy file was padded: it is written with every column
    return write_file(cert, path, {KIND: STEPS})
