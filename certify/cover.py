"""Coverage of a parameter box by exactly verified PDLF certificates (kind ``"pdlf-cover"``).

The uncertainty box (default Table 3) is the root of a binary box tree. Each box
is one independent job (:func:`solve_box`):

1. *refutation*: the frozen T-S vertex matrices ``A(phi(theta), s_w)`` at the box
   corners and centre are tested; a matrix with an eigenvalue of non-negative real
   part (confirmed exactly by :func:`certify.pdlf.hurwitz_exact`) proves that no
   T-S certificate of any kind can exist on the box (the constant sector value
   ``s_w`` is a member of the T-S family). Such a box is split without an LMI solve
   (to separate the certifiable part); at the minimum width it is a *refuted* leaf
   with that witness;
2. a PDLF search (:func:`certify.pdlf.solve_pdlf`) on the box; only a box whose
   stored claim passes :func:`certify.pdlf.verify_pdlf` is *certified*;
3. otherwise the box is split at the midpoint of one dimension (``rule``) and
   its children are processed at the next level, until the normalized width of
   every splittable dimension is at most ``min_width``: then it is *undecided*.

Each sub-box has its own ``P(theta)``: theta never changes in time, so no
continuity between boxes is needed.

Region-of-attraction mode (``CoverConfig(roa_step=S)``, ``certify cover --roa-step S``):
every box LMI also carries the ROA constraints of :class:`certify.pdlf.RoaTarget` for the
step ``S`` (faces of the validity region at the box's worst ``P_s``, ``kappa``; initial error
of the step from rest at both ends of ``kappa``), and a box is *certified* only if, besides
the exact PDLF verification, the exact sufficient test :func:`certify.roa.pdlf_box_bound`
``.ok(S)`` holds - the test :func:`certify.roa.analyze` applies to the finished file. Boxes
that fail are split (rule ``roa``: the dimension whose halving most improves the ROA
bound of the box's own P, docs/roa.md Sec. 8).

Determinism: the tree is a function of the box results only; children of box
``(level, i)`` are ``(level + 1, 2 i)`` (lower half) and ``(level + 1, 2 i + 1)``;
results are ordered by box id, never by completion order, so the tree does not
depend on the number of workers (a ``time_budget`` can only leave more or fewer
boxes *pending*).

Distribution: boxes run as :mod:`dask.distributed` tasks, on a ``LocalCluster``
started by :func:`run_cover` or on an existing scheduler.

Files: the complete coverage certificate is rewritten to a temporary file in the
target directory and moved onto the target with ``os.replace`` after every batch
of finished boxes, so an interrupted run (``kill -9`` included) always leaves the
previous complete, readable file; a restart with the same configuration skips
every finished box.

Loading (:func:`certify.load`) re-verifies every box claimed certified exactly
and every refutation witness exactly; the loaded :class:`CoverCertificate`
offers ``P(theta)``, ``sector_bounds(theta)``, ``vertices(theta)``, ``box_of(theta)``.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
import tomllib
from collections.abc import Mapping
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from pathlib import Path

import h5py
import numpy as np

from hsim.model import params as _hp
from hsim.model.controller import Controller
from hsim.model.controller import qft as _qft

from hsim.io import atomic_path, plain as _plain, remove_stale_temps
from hsim.parallel import local_client

from certify import certificate as _certificate
from certify import pdlf as _pdlf
from certify.model import coords as _coords
from certify.model.sector import PRESETS, Region

__all__ = ["CoverConfig", "CoverCertificate", "CoverBox", "run_cover", "solve_box", "load_cover",
           "plot_coverage", "reproduce_coverage", "reproduce_roa_coverage", "roa_target", "KIND", "RULES",
           "STATUS_CODES", "config_from_toml", "ROA_P_COORDS"]

KIND = "pdlf-cover"
#: Split rules (docs/pdlf.md compares them; ``roa`` only with ``roa_step``, docs/roa.md Sec. 8).
RULES = ("lyapunov", "widest", "roa")
#: Coordinates P(phi) is affine in by default in ROA mode (measured: docs/roa.md Sec. 8).
ROA_P_COORDS = {"physical": ("sqrtPs", "beta", "k", "minv", "ksp"), "paper": ("k", "minv", "ksp")}
#: Weight of the condition bound tau in the ROA objective gamma + reg tau (scaled coordinates).
DEFAULT_ROA_REG = 1e-5
#: Box status codes stored in ``box_status``.
STATUS_CODES = {"pending": 0, "certified": 1, "refuted": 2, "split": 3, "undecided": 4, "unverified": 5}
_CODE_STATUS = {v: k for k, v in STATUS_CODES.items()}
_NAMES = _hp.UNCERTAIN
_WITNESS_LEN = 13   # theta (6), sector vertex index, s (2), eig re, eig im, exact flag, spectral abscissa
_INFO_FIELDS = ("n_solves", "solve_seconds", "verify_seconds", "split_dim", "tau", "iterations",
                "decay_bound", "wall_seconds", "min_eig_P", "max_lyapunov_eig", "eps", "roa_gamma",
                "roa_max_step")
#: Number of ``box_info`` columns of files written before the ROA fields existed (still readable).
_INFO_FIELDS_V1 = 11


# ---------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class CoverConfig:
    """What is covered and how (everything that determines the box tree).

    Attributes
    ----------
    ranges : dict
        Covered theta box ``name -> (lo, hi)`` in the six names of
        :data:`hsim.model.params.UNCERTAIN` (SI).
    preset : {"physical", "paper"}
    xp : (float, float)
        Validity region x_p interval [m].
    pl_frac : float
        Validity region ``|P_L| <= pl_frac P_s`` [-].
    p_coords : tuple of str or None
        Coordinates P(phi) is affine in (None: :data:`certify.pdlf.DEFAULT_P_COORDS`).
    slack : {"free", "plain"}
        Convexity relaxation (:func:`certify.pdlf.solve_pdlf`).
    decay_rate : float
        Decay rate every certified box must have [1/s].
    decay_steps : int
        Extra bisection solves per certified box to raise its certified decay rate
        (default 4, as on the command line).
    eps : float
        LMI margin (scaled coordinates).
    min_width : float
        A dimension whose width is at most ``min_width`` times its root width is not split.
    rule : {"lyapunov", "widest"}
        Split rule: ``"lyapunov"``: the dimension at whose ends the common P of the box
        centre is violated most; ``"widest"``: the widest in normalized terms.
    max_level : int
        Depth limit of the tree (safety; boxes at it are undecided).
    roa_step : float or None
        Region-of-attraction target [m] (> 0): every certified box must also certify the step
        ``roa_step`` from rest exactly (:func:`certify.roa.pdlf_box_bound`); None (default): no
        ROA constraints (then the ROA fields are not part of :meth:`to_dict` / :meth:`key`).
    roa_reg : float
        Weight of the condition bound in the ROA objective ``gamma + roa_reg tau``.
    base : dict
        Fixed parameters (:class:`hsim.model.params.Params` fields; default nominal).
    controller : dict
        ``{"A", "B", "C", "D"}`` of the controller (default Eq. 53).
    """

    ranges: dict
    preset: str = "physical"
    xp: tuple = (-0.05, 0.05)
    pl_frac: float = 2.0 / 3.0
    p_coords: tuple | None = None
    slack: str = "free"
    decay_rate: float = 0.0
    decay_steps: int = 4
    eps: float = _pdlf.DEFAULT_EPS
    min_width: float = 1.0 / 32.0
    rule: str = "lyapunov"
    max_level: int = 40
    roa_step: float | None = None
    roa_reg: float = DEFAULT_ROA_REG
    base: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)

    @classmethod
    def make(cls, ranges="table3", **kw) -> "CoverConfig":
        """Validated configuration; ``ranges`` as for :func:`hsim.model.params.ranges`.

        With ``roa_step`` the defaults of the options not given change to ``p_coords =``
        :data:`ROA_P_COORDS`, ``decay_steps = 0`` and ``rule = "roa"``.
        """
        if kw.get("roa_step") is not None:
            kw["roa_step"] = float(kw["roa_step"])
            if kw.get("p_coords") is None:
                kw["p_coords"] = ROA_P_COORDS.get(kw.get("preset", "physical"), ())
            if kw.get("decay_steps") is None:
                kw["decay_steps"] = 0
            if kw.get("rule") is None:
                kw["rule"] = "roa"
        for key in ("decay_steps", "rule", "roa_step"):
            if key in kw and kw[key] is None:
                del kw[key]
        base = _hp.nominal()
        if isinstance(ranges, (str, Path)) and str(ranges) not in _hp.RANGE_SETS:
            # a TOML run file: its [params] are the fixed parameters (as hsim.model.params.load_config)
            base, _ = _hp.load_config(ranges)
        if kw.get("base"):
            base = _hp.apply_overrides(base, kw["base"])
        box = _hp.ranges(ranges, base=base)
        kw["base"] = base.to_dict()
        if not kw.get("controller"):
            kw["controller"] = _qft().to_dict()
        pc = kw.get("p_coords")
        if pc is None:
            pc = _pdlf.DEFAULT_P_COORDS.get(kw.get("preset", "physical"), ())
        if isinstance(pc, str):
            pc = [s.strip() for s in pc.split(",") if s.strip()]
        kw["p_coords"] = tuple(pc)
        cfg = cls(ranges={k: (float(v[0]), float(v[1])) for k, v in box.items()}, **kw)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"`preset` must be one of {PRESETS}, got {self.preset!r}")
        if self.slack not in ("free", "plain"):
            raise ValueError(f"`slack` must be 'free' or 'plain', got {self.slack!r}")
        if self.rule not in RULES:
            raise ValueError(f"`rule` must be one of {RULES}, got {self.rule!r}")
        if not (isinstance(self.min_width, (int, float)) and 0.0 < self.min_width <= 1.0):
            raise ValueError(f"`min_width` must be in (0, 1] (fraction of the root width) [-], got {self.min_width!r}")
        if not (math.isfinite(self.decay_rate) and self.decay_rate >= 0.0):
            raise ValueError(f"`decay_rate` must be finite and >= 0 [1/s], got {self.decay_rate!r}")
        if not (isinstance(self.decay_steps, int) and self.decay_steps >= 0):
            raise ValueError(f"`decay_steps` must be an integer >= 0, got {self.decay_steps!r}")
        if not (math.isfinite(self.eps) and self.eps > 0.0):
            raise ValueError(f"`eps` must be finite and > 0, got {self.eps!r}")
        if not (isinstance(self.max_level, int) and 0 <= self.max_level <= 60):
            raise ValueError(f"`max_level` must be an integer in [0, 60], got {self.max_level!r}")
        if self.roa_step is not None:
            S = self.roa_step
            if isinstance(S, bool) or not isinstance(S, (int, float)) or not (math.isfinite(S) and S > 0.0):
                raise ValueError(f"`roa_step` must be a finite step > 0 [m], got {S!r}")
            lo, hi = self.xp
            kmax = max(abs(self.ranges["k"][0]), abs(self.ranges["k"][1])) / self.params().A
            if not (hi - S > 0.0 and S - lo > 0.0 and self.pl_frac * self.ranges["Ps"][0] - kmax * S > 0.0):
                raise ValueError(f"`roa_step` = {S!r} [m] puts the equilibrium (x_p = S, P_L = k S / A) on or "
                                 f"outside the validity region x_p in [{lo!r}, {hi!r}] m, |P_L| <= "
                                 f"{self.pl_frac:.6g} P_s for some parameter of the box")
            if not (math.isfinite(self.roa_reg) and self.roa_reg >= 0.0):
                raise ValueError(f"`roa_reg` must be finite and >= 0, got {self.roa_reg!r}")
        elif self.rule == "roa":
            raise ValueError("`rule` = 'roa' needs `roa_step` (a region-of-attraction target [m])")
        coords = _coords.PHYSICAL_COORDS if self.preset == "physical" else _coords.PAPER_COORDS
        if self.p_coords is not None:
            bad = [c for c in self.p_coords if c not in coords]
            if bad:
                raise ValueError(f"`p_coords` must be among {coords} for the {self.preset} preset, got {bad}")
        Region(tuple(self.xp), self.pl_frac)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ranges"] = {k: [float(v[0]), float(v[1])] for k, v in self.ranges.items()}
        d["xp"] = [float(self.xp[0]), float(self.xp[1])]
        d["p_coords"] = None if self.p_coords is None else list(self.p_coords)
        if self.roa_step is None:       # keep the keys of configurations without ROA target unchanged
            del d["roa_step"], d["roa_reg"]
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "CoverConfig":
        d = dict(d)
        d["ranges"] = {k: (float(v[0]), float(v[1])) for k, v in d["ranges"].items()}
        d["xp"] = tuple(d["xp"])
        d["p_coords"] = None if d.get("p_coords") is None else tuple(d["p_coords"])
        return cls(**d)

    def key(self) -> str:
        """SHA-256 of the canonical JSON form (what a resumed run must match)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    # -- derived objects --------------------------------------------------
    def params(self):
        return _hp.Params(**self.base)

    def ctrl(self):
        c = self.controller
        return Controller.from_ss(c["A"], c["B"], c["C"], c["D"], name=c.get("name", "controller"))

    def region(self) -> Region:
        return Region(tuple(self.xp), self.pl_frac)

    def model(self):
        return _pdlf.qft_poly_model(self.preset, self.region(), base=self.params(), controller=self.ctrl(),
                                    ranges=self.ranges)


_MODELS: dict = {}


def _model_of(cfg: CoverConfig):
    k = cfg.key()
    if k not in _MODELS:
        _MODELS[k] = cfg.model()
    return _MODELS[k]


def config_from_toml(path) -> dict:
    """Keyword arguments of :meth:`CoverConfig.make` (and run options) from a TOML run file.

    ``[ranges]`` (as :func:`hsim.model.params.load_config`), ``[params]`` (fixed parameters)
    and ``[run]`` with any of: preset, xp, pl_frac, p_coords, slack, decay_rate,
    decay_steps, eps, min_width, rule, max_level, roa_step, roa_reg, and the run options
    out, workers, time_budget, max_boxes, plot.
    """
    path = Path(path)
    params, box = _hp.load_config(path)
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    run = dict(data.get("run", {}))
    allowed = {"preset", "xp", "pl_frac", "p_coords", "slack", "decay_rate", "decay_steps", "eps", "min_width",
               "rule", "max_level", "roa_step", "roa_reg", "out", "workers", "time_budget", "max_boxes", "plot"}
    bad = set(run) - allowed
    if bad:
        raise ValueError(f"{path}: unknown [run] key(s) {sorted(bad)}; expected {sorted(allowed)}")
    out = {"ranges": box if box is not None else "table3", "base": data.get("params", {})}
    out.update(run)
    if "xp" in out:
        out["xp"] = tuple(out["xp"])
    return out


# ---------------------------------------------------------------------------
# one box (a Dask task)
# ---------------------------------------------------------------------------
def _theta_corners(box):
    names = [n for n in _NAMES]
    out = []
    for bits in range(2 ** len(names)):
        out.append({n: box[n][(bits >> k) & 1] for k, n in enumerate(names)})
    out.append({n: 0.5 * (box[n][0] + box[n][1]) for n in names})
    return out


def refute(theta_box: Mapping, model) -> dict | None:
    """A witness that no T-S certificate exists on the box, or None.

    The frozen vertex matrices at the corners and the centre of the box are tested in
    floats; a candidate with ``max Re eig >= -1e-9 |eig|`` is confirmed exactly
    (:func:`certify.pdlf.hurwitz_exact`, Routh array of the exact characteristic
    polynomial). Returns ``{"theta", "vertex", "s", "eig", "exact": True}`` for the
    first confirmed matrix (corner order, then sector-vertex order).
    """
    for th in _theta_corners(theta_box):
        V = _pdlf.frozen_vertices(th, model)
        for w, A in enumerate(V):
            ev = np.linalg.eigvals(A)
            j = int(np.argmax(ev.real))
            if ev[j].real >= -1e-9 * max(1.0, abs(ev[j])):
                if not _pdlf.hurwitz_exact(A):
                    return {"theta": {k: float(v) for k, v in th.items()}, "vertex": w,
                            "s": [float(x) for x in model.sector.vertices()[w]],
                            "eig": [float(ev[j].real), float(ev[j].imag)], "exact": True}
    return None


def _normalized_widths(theta_box, root):
    out = {}
    for n in _NAMES:
        W = root[n][1] - root[n][0]
        out[n] = (theta_box[n][1] - theta_box[n][0]) / W if W > 0 else 0.0
    return out


def _splittable(theta_box, cfg, model):
    dep = model.support()
    wn = _normalized_widths(theta_box, cfg.ranges)
    out = []
    for n in _NAMES:
        coords = [c for c, info in _coords.COORDS.items() if info[0] == n and c in model.coords]
        if not coords or coords[0] not in dep:
            continue
        if wn[n] > cfg.min_width * (1.0 + 1e-12):
            out.append(n)
    return out, wn


# ---------------------------------------------------------------------------
# region-of-attraction target of a box
# ---------------------------------------------------------------------------
def _roa_faces(theta_box: Mapping, cfg: CoverConfig, model, S: float):
    """Worst-case face offsets over the box for the step S: ``(b_xp, b_PL, kappas)`` (floats).

    The faces of :func:`certify.roa.pdlf_box_bound` (``certify.roa._faces``: offset
    ``b0 + b1 S`` at ``P_s,min`` of the box), minimized over both ends of ``kappa = k / A``.
    """
    from certify import roa as _roa

    A = model.base.A
    kaps = sorted({float(theta_box["k"][0]) / A, float(theta_box["k"][1]) / A})
    off = {_roa.STATE_XP: math.inf, _roa.STATE_PL: math.inf}
    for kk in kaps:
        for _, i, b0, b1 in _roa._faces(cfg.region(), Fraction(float(theta_box["Ps"][0])), Fraction(kk)):
            off[i] = min(off[i], float(b0 + b1 * Fraction(S)))
    return off[_roa.STATE_XP], off[_roa.STATE_PL], kaps


def roa_target(theta_box: Mapping, cfg: CoverConfig, model=None, step: float | None = None) -> "_pdlf.RoaTarget":
    """The ROA constraints of one box for the step ``step`` (default ``cfg.roa_step``) [m].

    Faces ``e_1`` (x_p) and ``e_3`` (P_L) with their smallest offsets over the box
    (:func:`_roa_faces`: ``P_s,min`` of the box, both ends of kappa) and the initial errors
    ``e0 = -S [1, 0, kappa, 0, ...]`` of the step from rest at both ends of kappa: the data
    :func:`certify.roa.pdlf_box_bound` bounds over the box, so that ``gamma <= 1`` in the LMI
    means (to solver accuracy) that its sufficient conditions hold.
    """
    model = _model_of(cfg) if model is None else model
    S = float(cfg.roa_step if step is None else step)
    n = model.n
    b_xp, b_pl, kaps = _roa_faces(theta_box, cfg, model, S)
    e1, e3 = np.zeros(n), np.zeros(n)
    e1[0], e3[2] = 1.0, 1.0
    e0 = []
    for kk in kaps:
        e = np.zeros(n)
        e[0], e[2] = -S, -kk * S
        e0.append(e)
    return _pdlf.RoaTarget(faces=((e1, b_xp), (e3, b_pl)), e0=tuple(e0), reg=float(cfg.roa_reg), step=S)


def _roa_bound(P0, Pk, theta_box, cfg: CoverConfig, model):
    """Exact :func:`certify.roa.pdlf_box_bound` of a box's P (the test :func:`certify.roa.analyze` applies)."""
    from certify import roa as _roa

    return _roa.pdlf_box_bound(P0, Pk, theta_box, region=cfg.region(), A=model.base.A, Pr=model.base.Pr)


def _roa_step_float(P0, Pk, theta_box, cfg: CoverConfig, model) -> float:
    """Float estimate of the largest step the box bound of :func:`certify.roa.pdlf_box_bound`
    certifies for this P on ``theta_box`` (split scores only; never a decision)."""
    coords = [c for c in model.coords if c in Pk and np.any(Pk[c] != 0.0)]
    phi = _coords.phi_box(theta_box, model.base.Pr, model.coords)
    A = model.base.A
    kaps = sorted({float(theta_box["k"][0]) / A, float(theta_box["k"][1]) / A})
    W, q = -math.inf, {0: -math.inf, 2: -math.inf}
    for bits in range(2 ** len(coords)):
        P = np.array(P0, dtype=np.float64)
        for j, c in enumerate(coords):
            P = P + phi[c][(bits >> j) & 1] * Pk[c]
        d = np.sqrt(np.abs(np.diag(P))) + 1e-300
        Pn = P / d[:, None] / d[None, :]
        try:
            Qn = np.linalg.inv(0.5 * (Pn + Pn.T))
        except np.linalg.LinAlgError:
            return 0.0
        if np.linalg.eigvalsh(0.5 * (Pn + Pn.T))[0] <= 0.0:
            return 0.0
        for i in (0, 2):
            q[i] = max(q[i], Qn[i, i] / d[i] ** 2)
        for kk in kaps:
            W = max(W, P[0, 0] + 2.0 * kk * P[0, 2] + kk * kk * P[2, 2])
    lo, hi = cfg.xp
    fps = cfg.pl_frac * float(theta_box["Ps"][0])
    best = math.inf
    for kk in kaps:
        for i, b0, b1 in ((0, hi, -1.0), (0, -lo, 1.0), (2, fps, -kk), (2, fps, kk)):
            r = math.sqrt(max(W * q[i], 0.0))
            if r - b1 > 0.0:
                best = min(best, b0 / (r - b1))
            if b1 < 0.0:
                best = min(best, b0 / -b1)
    return best if math.isfinite(best) else 0.0


def _roa_split_scores(theta_box, cfg, model, cand, result) -> dict:
    """Per candidate dimension: the float ROA step of the box's P on the worse of its two halves."""
    scores = {}
    for n in cand:
        lo, hi = theta_box[n]
        mid = 0.5 * (lo + hi)
        worst = math.inf
        for half in ((lo, mid), (mid, hi)):
            tb = dict(theta_box)
            tb[n] = half
            worst = min(worst, _roa_step_float(result["P0"], result["Pk"], tb, cfg, model))
        scores[n] = worst
    return scores


def choose_split(theta_box: Mapping, cfg: CoverConfig, model, result: Mapping | None = None) -> int:
    """Index (in :data:`hsim.model.params.UNCERTAIN`) of the dimension to halve, or -1 if none.

    ``widest``: the largest width relative to the root box. ``lyapunov``: a common P of
    the 4 frozen vertex matrices at the box centre is computed (scaled coordinates);
    for every splittable dimension the frozen matrices with that dimension at its lower
    and upper end (others at the centre) are formed, and the dimension whose ends give
    the largest ``lambda_max(At^T Q + Q At)`` (the centre certificate violated most)
    is chosen. ``roa`` (ROA mode): with the box's own P (``result["P0"]``, ``["Pk"]``, the
    solution that failed the ROA target), the float estimate of the box bound of
    :func:`certify.roa.pdlf_box_bound` is evaluated on both halves of every splittable
    dimension; the dimension whose worse half has the largest certified step is chosen if
    it improves on the whole box by more than 1e-4 (relative), otherwise (or without a P)
    the ``lyapunov`` rule decides. Ties go to the first dimension in UNCERTAIN order.
    """
    cand, wn = _splittable(theta_box, cfg, model)
    if not cand:
        return -1
    if cfg.rule == "roa" and result is not None and result.get("P0") is not None and cfg.roa_step is not None:
        base_step = _roa_step_float(result["P0"], result["Pk"], theta_box, cfg, model)
        scores = _roa_split_scores(theta_box, cfg, model, cand, result)
        best = max(cand, key=lambda n: (scores[n], -_NAMES.index(n)))
        if scores[best] > base_step * (1.0 + 1e-4):
            return _NAMES.index(best)
    if cfg.rule == "widest":
        best = max(cand, key=lambda n: (wn[n], -_NAMES.index(n)))
        return _NAMES.index(best)
    centre = {n: 0.5 * (theta_box[n][0] + theta_box[n][1]) for n in _NAMES}
    Vc = _pdlf.frozen_vertices(centre, model)
    sc, Q = _pdlf._scaling(Vc, dict(_pdlf.DEFAULT_SOLVER_OPTS, max_threads=1))
    if Q is None:
        best = max(cand, key=lambda n: (wn[n], -_NAMES.index(n)))
        return _NAMES.index(best)
    scores = {}
    for n in cand:
        worst = -math.inf
        for end in (0, 1):
            th = dict(centre)
            th[n] = theta_box[n][end]
            for A in sc.A(_pdlf.frozen_vertices(th, model)):
                L = A.T @ Q + Q @ A
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (L + L.T))[-1]))
        scores[n] = worst
    best = max(cand, key=lambda n: (scores[n], -_NAMES.index(n)))
    return _NAMES.index(best)


def _decay_bound(theta_box, model) -> float:
    """min over box corners/centre and sector vertices of -max Re eig (no quadratic certificate can beat it)."""
    b = math.inf
    for th in _theta_corners(theta_box):
        for A in _pdlf.frozen_vertices(th, model):
            b = min(b, -float(np.max(np.linalg.eigvals(A).real)))
    return b


def solve_box(cfg_dict: dict, level: int, index: int, theta_box: dict, threads: int = 1) -> dict:
    """Process one box (refutation check, PDLF search, exact verification, split choice).

    A pure function of its arguments (safe to run anywhere, in any order).

    Returns
    -------
    dict
        ``level``, ``index``, ``theta`` (the box), ``status`` ("certified", "refuted",
        "split" or "undecided"), ``phi`` (phi box), ``P0``, ``Pk``, ``Mk`` (arrays or
        None), ``decay_rate``, ``merged``, ``witness``, ``split_dim`` and ``info``.
    """
    t0 = time.perf_counter()
    cfg = CoverConfig.from_dict(cfg_dict)
    model = _model_of(cfg)
    theta_box = {k: (float(v[0]), float(v[1])) for k, v in theta_box.items()}
    out = {"level": int(level), "index": int(index), "theta": theta_box, "status": "split", "phi": None,
           "P0": None, "Pk": None, "Mk": None, "decay_rate": float("nan"), "merged": [], "witness": None,
           "split_dim": -1, "reason": "",
           "info": {"n_solves": 0, "solve_seconds": 0.0, "verify_seconds": 0.0, "tau": float("nan"),
                    "iterations": -1, "decay_bound": float("nan")}}
    wit = refute(theta_box, model)
    if wit is not None:
        # no certificate can exist on this box: isolate the unstable part by splitting
        # (no LMI solve); at the minimum width the box is a refuted leaf with the witness
        out.update(witness=wit, reason="frozen T-S vertex matrix not Hurwitz (exact)")
        d = choose_split(theta_box, cfg, model) if level < cfg.max_level else -1
        out.update(status="split" if d >= 0 else "refuted", split_dim=d)
        out["info"]["wall_seconds"] = time.perf_counter() - t0
        return out
    phi = _coords.phi_box(theta_box, model.base.Pr, model.coords)
    out["phi"] = phi
    opts = {"max_threads": int(threads)}
    info = out["info"]
    target = roa_target(theta_box, cfg, model) if cfg.roa_step is not None else None

    def attempt(alpha):
        """``(result, ok, roa_max_step, reason)``: ``ok`` = certified and, in ROA mode, the step
        proven by the exact box bound (the test :func:`certify.roa.analyze` applies)."""
        r = _pdlf.solve_pdlf(model, phi, p_coords=cfg.p_coords, slack=cfg.slack, decay_rate=alpha, eps=cfg.eps,
                             solver_opts=opts, post_decay=True, roa=target)
        info["n_solves"] += 1
        info["solve_seconds"] += r.solver_seconds
        info["verify_seconds"] += r.verify_seconds
        if target is None or r.P0 is None:
            return r, r.certified, None, r.reason
        info.setdefault("roa_gamma", r.gamma)
        if not r.certified:
            return r, False, None, r.reason
        t1 = time.perf_counter()
        try:
            bb = _roa_bound(r.P0, r.Pk, theta_box, cfg, model)
        except ValueError as exc:
            ok, step, why = False, None, f"ROA bound: {exc}"
        else:
            ok, step = bb.ok(cfg.roa_step), bb.max_step(1)
            why = "" if ok else (f"step {cfg.roa_step!r} m not certified by the exact ROA box bound (largest "
                                 f"certified step of this P: {step!r} m, solver gamma {r.gamma:.6g})")
        info["verify_seconds"] += time.perf_counter() - t1
        return r, ok, step, why

    r, ok, step, why = attempt(cfg.decay_rate)
    if ok:
        best, best_step = r, step
        if cfg.decay_steps > 0:
            lo, hi = best.decay_rate, _decay_bound(theta_box, model)
            info["decay_bound"] = hi
            for _ in range(cfg.decay_steps):
                if not hi > lo:
                    break
                mid = 0.5 * (lo + hi)
                rm, okm, stepm, _ = attempt(mid)
                if okm:
                    best, best_step, lo = rm, stepm, max(mid, rm.decay_rate)
                else:
                    hi = mid
        out.update(status="certified", P0=best.P0, Pk=best.Pk, Mk=best.Mk, decay_rate=float(best.decay_rate),
                   merged=[list(p) for p in best.scaling["merged"]])
        if target is not None:
            info["roa_gamma"] = float(best.gamma)
            info["roa_max_step"] = float(best_step)
        info["tau"] = float(best.tau)
        info["iterations"] = int(best.iterations or -1)
        # margins (float estimates of the exactly verified matrices, reporting only)
        info["min_eig_P"] = float(best.verification.min_eig_P)
        info["max_lyapunov_eig"] = float(best.verification.max_vertex_eig)
        info["eps"] = float(best.eps)
    else:
        out["reason"] = why
        info["iterations"] = int(r.iterations or -1)
        if step is not None:
            info["roa_max_step"] = float(step)
        if level >= cfg.max_level:
            out["status"] = "undecided"
        else:
            sol = {"P0": r.P0, "Pk": r.Pk} if (target is not None and r.P0 is not None) else None
            d = choose_split(theta_box, cfg, model, sol)
            out["split_dim"] = d
            out["status"] = "split" if d >= 0 else "undecided"
    info["wall_seconds"] = time.perf_counter() - t0
    return out


def _children(node: dict) -> list:
    d = node["split_dim"]
    name = _NAMES[d]
    lo, hi = node["theta"][name]
    mid = 0.5 * (lo + hi)
    out = []
    for k, (a, b) in enumerate(((lo, mid), (mid, hi))):
        th = dict(node["theta"])
        th[name] = (a, b)
        out.append({"level": node["level"] + 1, "index": 2 * node["index"] + k, "theta": th})
    return out


# ---------------------------------------------------------------------------
# the certificate object
# ---------------------------------------------------------------------------
class CoverBox:
    """One leaf (or internal node) of the box tree.

    Attributes
    ----------
    id : (int, int)
        ``(level, index)``.
    bounds : dict
        ``name -> (lo, hi)`` in the six names of :data:`hsim.model.params.UNCERTAIN` (SI).
    status : str
        ``certified``, ``refuted``, ``undecided``, ``pending``, ``split`` or
        ``unverified`` (claimed certified/refuted but failed exact re-verification).
    phi_bounds : dict
        ``coord -> (lo, hi)`` (phi units).
    P0 : (n, n) ndarray or None
    Pk : dict coord -> (n, n) ndarray
        ``P(theta) = P0 + sum_k phi_k(theta) Pk[k]`` (:data:`certify.model.coords.COORDS`).
    Mk : dict coord -> (n, n) ndarray
        Convexity slack matrices.
    decay_rate : float
        Certified decay rate [1/s] (NaN unless certified).
    witness : dict or None
        Refutation witness (theta, sector vertex, eigenvalue).
    merged : list
        Product pairs used by the verification.
    info : dict
        Solver statistics and margins: ``n_solves``, ``solve_seconds``, ``verify_seconds``,
        ``split_dim``, ``tau`` (condition bound of the scaled P), ``iterations``,
        ``decay_bound`` (spectral-abscissa bound used by the bisection), ``wall_seconds``,
        ``min_eig_P`` (smallest eigenvalue of P over the corners) and ``max_lyapunov_eig``
        (largest eigenvalue of the corner conditions; float estimates of exactly verified
        matrices), ``eps`` (LMI margin, scaled coordinates).
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @property
    def volume_fraction(self) -> float:
        return self._vol

    def contains(self, theta: Mapping) -> bool:
        return all(self.bounds[n][0] <= theta[n] <= self.bounds[n][1] for n in _NAMES)

    def __repr__(self):
        return f"CoverBox(id={self.id}, status={self.status!r}, decay_rate={self.decay_rate:.4g})"


def _box_volume_exact(theta, root) -> Fraction:
    """Volume of a box as an exact fraction of the root volume (non-degenerate sides of the root).

    Exact, so that boxes tiling the root (midpoint splits, whatever the rounding of the
    midpoints) sum to exactly 1.
    """
    v = Fraction(1)
    for n in _NAMES:
        lo, hi = Fraction(root[n][0]), Fraction(root[n][1])
        if hi > lo:
            v *= (Fraction(theta[n][1]) - Fraction(theta[n][0])) / (hi - lo)
    return v


def _box_volume(theta, root) -> float:
    return float(_box_volume_exact(theta, root))


@dataclass(eq=False)
class CoverCertificate:
    """A ``pdlf-cover`` certificate (what :func:`certify.load` returns for this kind).

    The dataclass fields are the stored datasets (``box_*``, ``model_terms``) and the
    common certificate attributes (``kind``, ``status``, ``ranges``, ``sector``,
    ``preset``, ``reason``, ``extra``, ``decay_rate`` = the smallest certified decay rate,
    ...). Derived attributes:

    coverage : float
        Fraction of the volume of ``ranges`` (over its non-degenerate sides) covered by
        boxes that passed exact re-verification (0 until verified).
    boxes : list of CoverBox
        The leaves of the tree (certified, refuted, undecided, pending, unverified).
    nodes : list of CoverBox
        Every node including the internal (split) ones.
    config : CoverConfig
    coords : tuple of str
        phi coordinates of ``Pk``.
    counts : dict
        Number of leaves per status, nodes, LMI solves.
    """

    box_id: np.ndarray
    box_status: np.ndarray
    box_theta: np.ndarray
    box_phi: np.ndarray
    box_P0: np.ndarray
    box_Pk: np.ndarray
    box_Mk: np.ndarray
    box_decay: np.ndarray
    box_merged: np.ndarray
    box_witness: np.ndarray
    box_info: np.ndarray
    model_terms: np.ndarray
    kind: str
    status: str
    state_names: list
    model: str
    ranges: dict
    sector: dict
    preset: str
    decay_rate: float
    eps: float
    min_eig_P: float
    max_vertex_eig: float
    version: str
    reason: str
    extra: dict
    recipe: dict = field(default_factory=dict)

    _DATASETS = ("box_id", "box_status", "box_theta", "box_phi", "box_P0", "box_Pk", "box_Mk", "box_decay",
                 "box_merged", "box_witness", "box_info", "model_terms")

    def __post_init__(self):
        self.verification = None
        self.verified = False
        ex = self.extra
        for key in ("coords", "svars", "monomials"):
            if key not in ex:
                raise ValueError(f"pdlf-cover certificate: `extra` lacks `{key}`")
        if not isinstance(self.recipe, dict) or self.recipe.get("builder") != "qft-pdlf" or \
                not isinstance(self.recipe.get("config"), dict):
            raise ValueError("pdlf-cover certificate: `recipe` must be {'builder': 'qft-pdlf', 'config': {...}}, "
                             f"got {self.recipe!r:.200}")
        try:
            self.config = CoverConfig.from_dict(self.recipe["config"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"pdlf-cover certificate: malformed `recipe.config` ({exc})") from None
        self.coords = tuple(ex["coords"])
        self.ranges = {k: (float(v[0]), float(v[1])) for k, v in self.ranges.items()}
        self.coverage_claimed = float(ex.get("coverage", float("nan")) or 0.0)
        self.coverage = 0.0
        self._base = None
        self._build_nodes()

    # -- construction from datasets ---------------------------------------
    def _build_nodes(self):
        nb = int(np.asarray(self.box_status).shape[0])
        nc = len(self.coords)
        shapes = {"box_id": (nb, 2), "box_status": (nb,), "box_theta": (nb, 6, 2), "box_phi": (nb, nc, 2),
                  "box_decay": (nb,), "box_merged": (nb, nc), "box_witness": (nb, _WITNESS_LEN),
                  "box_info": (nb, len(_INFO_FIELDS))}
        info_arr = np.asarray(self.box_info)
        if info_arr.ndim == 2 and info_arr.shape[0] == nb and _INFO_FIELDS_V1 <= info_arr.shape[1] < len(_INFO_FIELDS):
            # a file written before the ROA fields existed: the missing columns are NaN
            pad = np.full((nb, len(_INFO_FIELDS) - info_arr.shape[1]), np.nan)
            self.box_info = np.concatenate([info_arr, pad], axis=1)
        for name, shp in shapes.items():
            a = np.asarray(getattr(self, name))
            if a.shape != shp:
                raise ValueError(f"pdlf-cover certificate: `{name}` has shape {a.shape}, expected {shp}")
        n = len(self.state_names)
        for name, shp in (("box_P0", (nb, n, n)), ("box_Pk", (nb, nc, n, n)), ("box_Mk", (nb, nc, n, n))):
            a = np.asarray(getattr(self, name))
            if a.shape != shp:
                raise ValueError(f"pdlf-cover certificate: `{name}` has shape {a.shape}, expected {shp}")
        svars = list(self.extra["svars"])
        nodes = []
        for b in range(nb):
            code = int(self.box_status[b])
            if code not in _CODE_STATUS:
                raise ValueError(f"pdlf-cover certificate: box {b} has unknown status code {code}")
            theta = {nm: (float(self.box_theta[b, k, 0]), float(self.box_theta[b, k, 1]))
                     for k, nm in enumerate(_NAMES)}
            st = _CODE_STATUS[code]
            has_p = st in ("certified", "unverified")
            phi = {c: (float(self.box_phi[b, k, 0]), float(self.box_phi[b, k, 1])) for k, c in enumerate(self.coords)}
            merged = [(c, svars[int(self.box_merged[b, k])]) for k, c in enumerate(self.coords)
                      if self.box_merged[b, k] >= 0]
            w = self.box_witness[b]
            witness = None
            if np.isfinite(w[0]):
                witness = {"theta": {nm: float(w[k]) for k, nm in enumerate(_NAMES)}, "vertex": int(w[6]),
                           "s": [float(w[7]), float(w[8])], "eig": [float(w[9]), float(w[10])],
                           "exact": bool(w[11] == 1.0)}
            info = {f: float(self.box_info[b, k]) for k, f in enumerate(_INFO_FIELDS)}
            node = CoverBox(id=(int(self.box_id[b, 0]), int(self.box_id[b, 1])), bounds=theta, status=st,
                            claimed_status=st, phi_bounds=phi,
                            P0=np.array(self.box_P0[b]) if has_p else None,
                            Pk={c: np.array(self.box_Pk[b, k]) for k, c in enumerate(self.coords)} if has_p else {},
                            Mk={c: np.array(self.box_Mk[b, k]) for k, c in enumerate(self.coords)} if has_p else {},
                            decay_rate=float(self.box_decay[b]), witness=witness, merged=merged, info=info,
                            reason="")
            node._vol = _box_volume(theta, self.ranges)
            nodes.append(node)
        self.nodes = nodes
        self.boxes = [nd for nd in nodes if nd.status != "split"]
        self._model = None

    @property
    def base(self):
        """The fixed parameters (:class:`hsim.model.params.Params`) the certificate was computed for."""
        if getattr(self, "_base", None) is None:
            self._base = self.config.params()
        return self._base

    @property
    def controller(self):
        """The controller (:class:`hsim.model.controller.Controller`)."""
        return self.config.ctrl()

    @property
    def region(self) -> Region:
        """The validity region."""
        return self.config.region()

    @property
    def model_obj(self):
        if self._model is None:
            self._model = self.config.model()
        return self._model

    @property
    def certified(self) -> bool:
        return self.status == "certified"

    @property
    def counts(self) -> dict:
        c = {s: 0 for s in ("certified", "refuted", "undecided", "pending", "unverified")}
        for b in self.boxes:
            c[b.status] = c.get(b.status, 0) + 1
        c["nodes"] = len(self.nodes)
        c["lmi_solves"] = int(sum(v for nd in self.nodes for v in [nd.info.get("n_solves", 0.0)]
                                  if math.isfinite(v)))
        return c

    # -- queries ------------------------------------------------------------
    def _theta(self, theta: Mapping) -> dict:
        base = self.base
        out = {}
        for n in _NAMES:
            if n in theta:
                out[n] = _coords.theta_float(n, theta[n])
            else:
                out[n] = float(getattr(base, n))
        extra = set(theta) - set(_NAMES)
        if extra:
            raise ValueError(f"unknown parameter(s) {sorted(extra)}; expected names of {_NAMES}")
        return out

    def box_of(self, theta: Mapping):
        """The leaf box containing theta (first in box-id order on shared faces), or None.

        Names missing from theta take their base (nominal) value.
        """
        th = self._theta(theta)
        if not all(self.ranges[n][0] <= th[n] <= self.ranges[n][1] for n in _NAMES):
            return None
        hits = [b for b in self.boxes if b.contains(th)]
        if not hits:
            return None
        cert = [b for b in hits if b.status == "certified"]
        return cert[0] if cert else hits[0]

    def P(self, theta: Mapping) -> np.ndarray:
        """Lyapunov matrix ``P(theta)`` (8 x 8, SI error coordinates) of the certified box containing theta.

        Raises
        ------
        ValueError
            theta outside the covered box (the message names the parameter and its
            range), in a box that is not certified (refuted / undecided / pending /
            unverified), or the certificate was not verified.
        """
        th = self._theta(theta)
        for n in _NAMES:
            lo, hi = self.ranges[n]
            if not lo <= th[n] <= hi:
                raise ValueError(f"theta[`{n}`] = {th[n]!r} [{_hp.UNITS[n]}] is outside the covered range "
                                 f"[{lo!r}, {hi!r}]")
        b = self.box_of(th)
        if b is None or b.status != "certified":
            st = "no box" if b is None else f"box {b.id} is {b.status}"
            rng = "" if b is None else ", ".join(f"{n} in [{b.bounds[n][0]:.6g}, {b.bounds[n][1]:.6g}]"
                                                  for n in _NAMES)
            raise ValueError(f"theta = {th} is not in a certified box ({st}: {rng})")
        if not self.verified:
            raise ValueError("certificate boxes were not re-verified (load it with certify.load)")
        if self.status not in ("certified", "partial"):
            raise ValueError(f"the coverage file is {self.status!r} ({self.reason}): no P(theta) is proven")
        phi = _coords.phi(th, self.base.Pr, self.model_obj.coords)
        out = np.array(b.P0, dtype=np.float64)
        for c in self.coords:
            if c in phi:
                out = out + phi[c] * b.Pk[c]
        return 0.5 * (out + out.T)

    def sector_bounds(self, theta: Mapping) -> dict:
        """z1, z2 sector bounds at theta: ``g1 = max z1``, ``g2 = min z1`` [m^2/s], ``h1``, ``h2`` [Pa/m^3].

        Physical preset: ``g = sqrt(Ps - Pr) [s1_lo, s1_hi]``, ``h = beta [s2_lo, s2_hi]``;
        paper preset: the printed Eq. 61 values (theta-independent).
        """
        th = self._theta(theta)
        sb = self.model_obj.sector
        if self.preset == "paper":
            return {"g1": sb.hi[0], "g2": sb.lo[0], "h1": sb.hi[1], "h2": sb.lo[1]}
        r = math.sqrt(th["Ps"] - self.base.Pr)
        return {"g1": r * sb.hi[0], "g2": r * sb.lo[0], "h1": th["beta"] * sb.hi[1], "h2": th["beta"] * sb.lo[1]}

    def vertices(self, theta: Mapping) -> np.ndarray:
        """The 4 frozen T-S vertex matrices at theta, (4, 8, 8), in the order (g1,h1), (g1,h2), (g2,h1), (g2,h2)."""
        return _pdlf.frozen_vertices(self._theta(theta), self.model_obj)

    def scope(self) -> dict:
        """What the file proves (see :meth:`certify.certificate.Certificate.scope`): constant parameters
        only, over the exactly verified boxes."""
        reg = self.region.to_dict()
        S = self.config.roa_step
        claim = (f"V(e) = e^T P(theta) e decreases along the reduced model (Eq. 11) of the QFT position loop "
                 f"(exact T-S form, Eqs. 58-66) with the recorded fixed parameters and controller, for every "
                 f"CONSTANT parameter vector theta in the certified boxes (volume fraction {self.coverage:.6g} of "
                 f"the box), while the state stays in the validity region {reg}; time-varying parameters are NOT "
                 f"covered")
        if S is not None:
            claim += f"; every certified box also proves that the step x_pd = {S:g} m from rest converges"
        if self.preset == "paper":
            claim += "; NOTE: paper preset (printed sector values, not bounds of the physics)"
        if self.status not in ("certified", "partial"):
            claim = f"nothing is proven (status {self.status!r})"
        return {"claim": claim, "parameters": "constant", "model": "reduced (Eq. 11)", "region": reg,
                "set": "certified boxes" if self.status == "partial" else {k: list(v) for k, v in self.ranges.items()},
                "coverage": float(self.coverage), "status": self.status}

    def summary(self) -> dict:
        return {"kind": self.kind, "status": self.status, "coverage": self.coverage, "preset": self.preset,
                "counts": self.counts, "ranges": {k: list(v) for k, v in self.ranges.items()},
                "sector": self.sector, "decay_rate_min": self.decay_rate, "reason": self.reason,
                "complete": bool(self.extra.get("complete", False)), "roa_step": self.config.roa_step}


# ---------------------------------------------------------------------------
# exact re-verification (the registered verifier)
# ---------------------------------------------------------------------------
def _verify_cover(cert: CoverCertificate):
    """Re-verify every box claimed certified or refuted; set per-box statuses and the coverage."""
    t0 = time.perf_counter()
    fails = []

    counts = {"boxes_checked": 0, "witnesses_checked": 0}

    def result(ok, reason, complete=False):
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
                               f"box bound (certify.roa.pdlf_box_bound)")
            if why:
                b.status = "unverified"
                b.reason = why
                fails.append(f"box {b.id}: {why}")
            else:
                cert_boxes.append(b)
        elif b.claimed_status == "refuted":
            w = b.witness
            ok = False
            counts["witnesses_checked"] += 1
            if w is not None and b.contains(w["theta"]) and 0 <= w["vertex"] < 4:
                A = _pdlf.frozen_vertices(w["theta"], model)[w["vertex"]]
                ok = not _pdlf.hurwitz_exact(A)
            if not ok:
                b.status = "unverified"
                b.reason = "refutation witness does not re-verify"
                fails.append(f"box {b.id}: refutation witness does not re-verify")
    # certified boxes must not overlap (coverage is their total volume)
    overlap = False
    if len(cert_boxes) > 1:
        lo = np.array([[b.bounds[n][0] for n in _NAMES] for b in cert_boxes])
        hi = np.array([[b.bounds[n][1] for n in _NAMES] for b in cert_boxes])
        wide = np.array([root[n][1] > root[n][0] for n in _NAMES])
        for i in range(len(cert_boxes)):
            ov = np.minimum(hi[i], hi[i + 1:]) - np.maximum(lo[i], lo[i + 1:])
            inter = np.all(ov[:, wide] > 0.0, axis=1)
            if np.any(inter):
                j = i + 1 + int(np.argmax(inter))
                fails.append(f"boxes {cert_boxes[i].id} and {cert_boxes[j].id} overlap")
                overlap = True
                break
    exact_cov = Fraction(0) if overlap else sum((_box_volume_exact(b.bounds, root) for b in cert_boxes), Fraction(0))
    cert.coverage = float(exact_cov)
    cert.verified = True
    if fails:
        return result(False, "; ".join(fails[:3]) + (f" (+{len(fails) - 3} more)" if len(fails) > 3 else ""))
    if not cert_boxes:
        return result(False, "no box is certified")
    complete = exact_cov == 1
    if not complete:
        c = {st: sum(1 for b in cert.boxes if b.status == st) for st in ("certified", "refuted", "undecided", "pending")}
        cert.reason = (f"partial: exactly verified boxes cover a volume fraction {float(cert.coverage):.6g} of the "
                       f"ranges ({c['certified']} certified, {c['refuted']} refuted, {c['undecided']} undecided, "
                       f"{c['pending']} pending); the claim holds for theta in the certified boxes only")
    return result(True, "", complete)


_certificate.register_kind(KIND, datasets=CoverCertificate._DATASETS, verify=_verify_cover, cls=CoverCertificate)


def load_cover(path) -> CoverCertificate:
    """:func:`certify.load` for a coverage file (ensures the kind is registered); checks the kind."""
    cert = _certificate.load(path)
    if not isinstance(cert, CoverCertificate):
        raise ValueError(f"{path}: not a {KIND!r} certificate (kind {cert.kind!r})")
    return cert


# ---------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------
def _pack(cfg: CoverConfig, model, nodes: list, meta: dict) -> CoverCertificate:
    """Datasets and attributes of the coverage file from the node records."""
    nodes = sorted(nodes, key=lambda nd: (nd["level"], nd["index"]))
    nb, nc, n = len(nodes), len(model.coords), model.n
    ds = {"box_id": np.zeros((nb, 2)), "box_status": np.zeros(nb), "box_theta": np.zeros((nb, 6, 2)),
          "box_phi": np.full((nb, nc, 2), np.nan), "box_P0": np.zeros((nb, n, n)), "box_Pk": np.zeros((nb, nc, n, n)),
          "box_Mk": np.zeros((nb, nc, n, n)), "box_decay": np.full(nb, np.nan), "box_merged": np.full((nb, nc), -1.0),
          "box_witness": np.full((nb, _WITNESS_LEN), np.nan), "box_info": np.full((nb, len(_INFO_FIELDS)), np.nan)}
    vol_cert = Fraction(0)
    decays = []
    for b, nd in enumerate(nodes):
        ds["box_id"][b] = (nd["level"], nd["index"])
        st = nd.get("status", "pending")
        ds["box_status"][b] = STATUS_CODES[st]
        for k, nm in enumerate(_NAMES):
            ds["box_theta"][b, k] = nd["theta"][nm]
        if nd.get("phi"):
            for k, c in enumerate(model.coords):
                ds["box_phi"][b, k] = nd["phi"][c]
        if st == "certified":
            ds["box_P0"][b] = nd["P0"]
            for k, c in enumerate(model.coords):
                ds["box_Pk"][b, k] = nd["Pk"][c]
                ds["box_Mk"][b, k] = nd["Mk"][c]
            ds["box_decay"][b] = nd["decay_rate"]
            for c, s in nd.get("merged", []):
                ds["box_merged"][b, model.coords.index(c)] = model.svars.index(s)
            vol_cert += _box_volume_exact(nd["theta"], cfg.ranges)
            decays.append(nd["decay_rate"])
        w = nd.get("witness")
        if w:
            ds["box_witness"][b, :6] = [w["theta"][nm] for nm in _NAMES]
            ds["box_witness"][b, 6] = w["vertex"]
            ds["box_witness"][b, 7:9] = w["s"]
            ds["box_witness"][b, 9:11] = w["eig"]
            ds["box_witness"][b, 11] = 1.0 if w.get("exact") else 0.0
        info = nd.get("info") or {}
        for k, f in enumerate(_INFO_FIELDS):
            v = nd.get("split_dim", -1) if f == "split_dim" else info.get(f, np.nan)
            ds["box_info"][b, k] = float(v) if v is not None else np.nan
    ds["model_terms"] = np.array([model.terms[m] for m in model.terms])
    n_cert = sum(1 for nd in nodes if nd.get("status") == "certified")
    counts = {s: sum(1 for nd in nodes if nd.get("status", "pending") == s) for s in STATUS_CODES}
    extra = {"config_key": cfg.key(), "coords": list(model.coords),
             "svars": list(model.svars), "monomials": [list(m) for m in model.terms],
             "coordinates": {c: {"theta": _coords.COORDS[c][0], "unit": _coords.COORDS[c][1],
                                 "definition": _coords.COORDS[c][2]} for c in model.coords},
             "P_formula": "P(theta) = P0 + sum_k phi_k(theta) Pk[k]",
             "coverage": float(vol_cert), "counts": counts,
             "lmi_solves": int(sum((nd.get("info") or {}).get("n_solves", 0) for nd in nodes)), **meta}
    sector = model.sector.to_dict()
    attrs = dict(kind=KIND, status=("certified" if vol_cert == 1 else "partial") if n_cert else "unverified",
                 state_names=list(model.state_names), model="qft-pdlf", ranges={k: list(v) for k, v in cfg.ranges.items()},
                 sector=sector, preset=cfg.preset, decay_rate=float(min(decays)) if decays else float("nan"),
                 eps=float(cfg.eps), min_eig_P=float("nan"), max_vertex_eig=float("nan"),
                 version=_certificate.package_version(), reason="" if n_cert else "no box certified yet",
                 extra=_plain(extra), recipe={"builder": "qft-pdlf", "config": _plain(cfg.to_dict())})
    return CoverCertificate(**ds, **attrs)


def write_cover(cert: CoverCertificate, path) -> Path:
    """Write the coverage file atomically: the complete file goes to a temporary file in the same
    directory (via :func:`certify.certificate.save`), gets the ``coverage`` attribute, and is
    moved onto the target (:func:`hsim.io.atomic_path`)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        _certificate.save(cert, tmp)
        with h5py.File(tmp, "r+") as f:
            f.attrs["coverage"] = float(cert.extra.get("coverage", float("nan")) or 0.0)
            f.attrs["complete"] = bool(cert.extra.get("complete", False))
            f.attrs["config_key"] = str(cert.extra.get("config_key", ""))
    return path


class ConfigMismatch(ValueError):
    """An existing coverage file was written for another configuration."""


def _read_nodes(path, cfg: CoverConfig) -> list:
    """Finished node records of an existing file for the same configuration (for resuming)."""
    with h5py.File(path, "r") as f:
        key = f.attrs.get("config_key", "")
        key = key.decode() if isinstance(key, bytes) else str(key)
    if key != cfg.key():
        raise ConfigMismatch(f"{path} was written for a different configuration (config_key {key[:12]}... != "
                         f"{cfg.key()[:12]}...); use --restart to overwrite it or choose another --out")
    cert = _certificate.load(path)
    if not isinstance(cert, CoverCertificate):
        raise ValueError(f"{path}: not a {KIND!r} certificate")
    out = []
    for nd in cert.nodes:
        rec = {"level": nd.id[0], "index": nd.id[1], "theta": nd.bounds, "status": nd.status}
        if nd.status == "pending":
            out.append(rec)
            continue
        if nd.status == "unverified":      # a claim that failed re-verification: redo the box
            out.append({"level": nd.id[0], "index": nd.id[1], "theta": nd.bounds, "status": "pending"})
            continue
        info = {k: v for k, v in nd.info.items() if k != "split_dim"}
        rec.update(phi=nd.phi_bounds if np.all(np.isfinite(list(sum(nd.phi_bounds.values(), ())))) else None,
                   P0=nd.P0, Pk=nd.Pk, Mk=nd.Mk, decay_rate=nd.decay_rate, merged=[list(p) for p in nd.merged],
                   witness=nd.witness, split_dim=int(nd.info.get("split_dim", -1)), info=info)
        out.append(rec)
    return out


# ---------------------------------------------------------------------------
# the driver
# ---------------------------------------------------------------------------
@dataclass
class CoverRun:
    """Outcome of :func:`run_cover` (the written file plus run statistics)."""

    path: Path
    coverage: float
    counts: dict
    lmi_solves: int
    seconds: float
    complete: bool
    workers: int | str
    resumed: int
    levels: int
    stopped_by: str = ""

    def to_dict(self) -> dict:
        return {"path": str(self.path), "coverage": self.coverage, "counts": self.counts,
                "lmi_solves": self.lmi_solves, "seconds": self.seconds, "complete": self.complete,
                "workers": self.workers, "resumed_boxes": self.resumed, "levels": self.levels,
                "stopped_by": self.stopped_by}


def incomplete_note(stopped_by: str) -> str:
    """What a report says about a coverage stage that a budget stopped ("" if none did)."""
    if stopped_by == "time":
        return "incomplete: stopped by its time budget; rerun to resume"
    if stopped_by == "boxes":
        return "incomplete: stopped by its box budget (--max-boxes); raise it and rerun to resume"
    return ""


def run_cover(cfg: CoverConfig, out, *, workers: int = 2, scheduler: str | None = None,
              time_budget: float | None = None, max_boxes: int | None = None, progress: bool = True,
              restart: bool = False, plot=None, write_interval: float = 2.0, client=None) -> CoverRun:
    """Cover ``cfg.ranges`` with certified boxes, writing ``out`` after every batch.

    Parameters
    ----------
    cfg : CoverConfig
    out : path
        HDF5 coverage file; if it exists and was written for the same configuration,
        its finished boxes are kept and skipped (resume).
    workers : int
        Local Dask workers (:func:`hsim.parallel.local_client`: one thread each, no dashboard,
        an orderly shutdown); 0 runs in-process.
    scheduler : str, optional
        Address of an existing Dask scheduler (then ``workers`` is ignored).
    time_budget : float, optional
        Seconds after which no further box is started; unfinished boxes stay *pending*
        (reported, resumable). The result then depends on the machine's speed: prefer
        ``max_boxes``.
    max_boxes : int, optional
        Count budget: at most this many box solves in the file (resumed ones included).
        Boxes are solved level by level in box-id order, so the result does not depend
        on the machine's speed or the number of workers.
    progress : bool
        tqdm progress bar on stderr.
    restart : bool
        Ignore (overwrite) an existing file.
    plot : path, optional
        Coverage map PNG written at the end.
    client : distributed.Client, optional
        Use this client (tests).
    """
    t_start = time.perf_counter()
    out = Path(out)
    if max_boxes is not None and (isinstance(max_boxes, bool) or not isinstance(max_boxes, int) or max_boxes < 1):
        raise ValueError(f"`max_boxes` must be an integer >= 1 (box solves), got {max_boxes!r}")
    if time_budget is not None and not (isinstance(time_budget, (int, float)) and math.isfinite(time_budget)
                                        and time_budget > 0):
        raise ValueError(f"`time_budget` must be a finite number of seconds > 0, got {time_budget!r}")
    model = _model_of(cfg)
    nodes: dict = {}
    resumed = 0
    if out.parent.exists():
        remove_stale_temps(out)
    if out.exists() and not restart:
        for rec in _read_nodes(out, cfg):
            nodes[(rec["level"], rec["index"])] = rec
            resumed += rec["status"] != "pending"
    if not nodes:
        nodes[(0, 0)] = {"level": 0, "index": 0, "theta": dict(cfg.ranges), "status": "pending"}
    # expand split nodes whose children are missing (a file written mid-level)
    for key in sorted(list(nodes)):
        nd = nodes[key]
        if nd["status"] == "split":
            for ch in _children(nd):
                k2 = (ch["level"], ch["index"])
                if k2 not in nodes:
                    nodes[k2] = dict(ch, status="pending")
    cfgd = cfg.to_dict()
    meta = {"workers": scheduler or workers, "time_budget": time_budget, "max_boxes": max_boxes}
    last_write = [0.0]
    stopped = [""]

    def write(final=False):
        m = dict(meta, complete=final and not any(nd["status"] == "pending" for nd in nodes.values()),
                 wall_seconds=time.perf_counter() - t_start, stopped_by=stopped[0])
        write_cover(_pack(cfg, model, list(nodes.values()), m), out)
        last_write[0] = time.perf_counter()

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(nodes), initial=resumed, unit="box", desc="certify cover", dynamic_ncols=True)

    def finish(res):
        key = (res["level"], res["index"])
        nodes[key] = res
        if bar is not None:
            cov = sum(_box_volume(nd["theta"], cfg.ranges) for nd in nodes.values() if nd.get("status") == "certified")
            bar.set_postfix(coverage=f"{100 * cov:.2f}%")
            bar.update(1)

    def expand(res):
        if res["status"] == "split":
            for ch in _children(res):
                nodes[(ch["level"], ch["index"])] = dict(ch, status="pending")
                if bar is not None:
                    bar.total += 1
                    bar.refresh()

    stack = ExitStack()
    cl = client
    levels = 0
    budget_hit = False
    try:
        has_work = any(nd["status"] == "pending" for nd in nodes.values())
        if (workers or scheduler) and cl is None and has_work:
            cl = stack.enter_context(local_client(workers, scheduler=scheduler))
        write()
        while True:
            pending = sorted(k for k, nd in nodes.items() if nd["status"] == "pending")
            if not pending:
                break
            if time_budget is not None and time.perf_counter() - t_start >= time_budget:
                budget_hit, stopped[0] = True, "time"
                break
            if max_boxes is not None:
                left_boxes = max_boxes - sum(1 for nd in nodes.values() if nd["status"] != "pending")
                if left_boxes <= 0:
                    budget_hit, stopped[0] = True, "boxes"
                    break
                pending = pending[:left_boxes]
            levels += 1
            batch_results = []
            if cl is None:
                for k in pending:
                    if time_budget is not None and time.perf_counter() - t_start >= time_budget:
                        budget_hit, stopped[0] = True, "time"
                        break
                    nd = nodes[k]
                    r = solve_box(cfgd, nd["level"], nd["index"], nd["theta"], threads=0)
                    finish(r)
                    batch_results.append(r)
                    if time.perf_counter() - last_write[0] >= write_interval:
                        write()
            else:
                from distributed import wait
                futs = [cl.submit(solve_box, cfgd, nodes[k]["level"], nodes[k]["index"], nodes[k]["theta"], 1,
                                  pure=False, key=f"cover-box-{k[0]}-{k[1]}-{cfg.key()[:8]}-{time.time_ns()}")
                        for k in pending]
                not_done = set(futs)
                while not_done:
                    left = None if time_budget is None else time_budget - (time.perf_counter() - t_start)
                    if left is not None and left <= 0.0:
                        budget_hit, stopped[0] = True, "time"
                        for f2 in not_done:
                            f2.cancel()
                        break
                    tmo = write_interval if left is None else max(0.05, min(write_interval, left))
                    try:
                        done, not_done = wait(not_done, timeout=tmo, return_when="FIRST_COMPLETED")
                    except TimeoutError:
                        done = set()
                    for fut in sorted(done, key=lambda f: f.key):
                        r = fut.result()
                        finish(r)
                        batch_results.append(r)
                    if done and time.perf_counter() - last_write[0] >= write_interval:
                        write()
            # the tree grows only after the level, in box-id order (determinism)
            for r in sorted(batch_results, key=lambda x: (x["level"], x["index"])):
                expand(r)
            write()
            if budget_hit:
                break
        if not stopped[0] and max_boxes is not None and any(nd["status"] == "pending" for nd in nodes.values()):
            stopped[0] = "boxes"
        write(final=True)
    finally:
        if bar is not None:
            bar.close()
        stack.close()
    cert = load_cover(out)
    if plot:
        plot_coverage(cert, plot)
    return CoverRun(path=out, coverage=cert.coverage, counts=cert.counts, lmi_solves=cert.counts["lmi_solves"],
                    seconds=time.perf_counter() - t_start, complete=bool(cert.extra.get("complete")),
                    workers=scheduler or workers, resumed=resumed, levels=levels, stopped_by=stopped[0])


def _run_or_replace(cfg: CoverConfig, out: Path, **kw):
    """:func:`run_cover`, resuming ``out``; a file of another configuration is replaced.
    Returns ``(result, restarted)``."""
    try:
        return run_cover(cfg, out, **kw), False
    except ConfigMismatch:
        return run_cover(cfg, out, restart=True, **kw), True


def reproduce_coverage(out, *, ranges_spec="table3", preset: str = "physical", workers: int = 2,
                       time_budget: float | None = None, max_boxes: int | None = 64, progress: bool = True,
                       maps_dir=None, scheduler: str | None = None, **config) -> dict:
    """The coverage run of the main job (``hsim reproduce``): run (or resume) and summarize.

    Parameters
    ----------
    out : path
        Coverage file. An existing file for the same configuration is resumed; one written
        for another configuration is replaced (recorded as ``"restarted"``).
    ranges_spec : str, path or mapping
        Covered box (default Table 3).
    preset : {"physical", "paper"}
    workers, time_budget, max_boxes, progress, scheduler
        As for :func:`run_cover` (``time_budget`` in seconds, None: none; ``max_boxes`` a count).
    maps_dir : path, optional
        Directory of the coverage map PNG (``<stem>_map.png``); default next to ``out``.
    **config
        Further :class:`CoverConfig` fields (defaults: those of ``certify cover``).

    Returns
    -------
    dict
        ``out``, ``status``, ``coverage``, ``counts``, ``lmi_solves``, ``seconds``,
        ``complete``, ``decay_rate_min``, ``decay_rate_max``, ``maps`` (list of PNG paths),
        ``preset``, ``ranges``, ``workers``, ``time_budget``, ``reason``, ``restarted``.
    """
    out = Path(out)
    cfg = CoverConfig.make(ranges_spec, preset=preset, **config)
    maps_dir = out.parent if maps_dir is None else Path(maps_dir)
    plot = maps_dir / f"{out.stem}_map.png"
    res, restarted = _run_or_replace(cfg, out, workers=workers, scheduler=scheduler, time_budget=time_budget,
                                     max_boxes=max_boxes, progress=progress, plot=plot)
    cert = load_cover(out)
    decays = [b.decay_rate for b in cert.boxes if b.status == "certified"]
    return {"out": str(out), "status": cert.status, "coverage": cert.coverage, "counts": cert.counts,
            "lmi_solves": cert.counts["lmi_solves"], "seconds": res.seconds, "complete": res.complete,
            "decay_rate_min": min(decays) if decays else None, "decay_rate_max": max(decays) if decays else None,
            "maps": [str(plot)], "preset": preset, "ranges": str(ranges_spec) if not isinstance(ranges_spec, Mapping)
            else {k: list(v) for k, v in cfg.ranges.items()}, "workers": scheduler or workers,
            "time_budget": time_budget, "max_boxes": max_boxes, "stopped_by": res.stopped_by,
            "incomplete": incomplete_note(res.stopped_by), "reason": cert.reason, "restarted": restarted,
            "p_coords": list(cfg.p_coords), "resumed_boxes": res.resumed, "scope": cert.scope()}


def reproduce_roa_coverage(out, ranges_spec="table4", step: float = 0.0105, *, workers: int = 2,
                           time_budget: float | None = None, max_boxes: int | None = 64, progress: bool = False,
                           scheduler: str | None = None, plot=None, **config) -> dict:
    """ROA-targeted coverage (``CoverConfig(roa_step=step)``), confirmed by :func:`certify.roa.analyze`.

    Runs (or resumes) the coverage of ``ranges_spec`` in which every box must certify the step
    ``step`` [m] from rest, then loads the file (exact PDLF and ROA re-verification) and runs the
    exact ROA analysis on it. The step is *certified* only if the loaded file is ``certified``
    with coverage 1 and ``analyze(file).ok(step)`` holds with ``proof`` True.

    Parameters
    ----------
    out : path
        Coverage file (an existing file for another configuration is replaced).
    ranges_spec : str, path or mapping
        Covered box (default Table 4).
    step : float
        Target step [m]; default 10.5 mm (Table 4: 3 boxes, 3 LMI solves, ~40-60 s on 2 workers).
    workers, time_budget, max_boxes, progress, scheduler
        As for :func:`run_cover`.
    plot : path, optional
        Coverage map PNG.
    **config
        Further :class:`CoverConfig` fields (ROA defaults: ``p_coords =`` :data:`ROA_P_COORDS`,
        ``decay_steps = 0``, ``rule = "roa"``).

    Returns
    -------
    dict
        ``out``, ``status`` (of the loaded file), ``coverage``, ``step``, ``certified`` (the
        step is proven for the whole box), ``max_step`` (:meth:`certify.roa.RoaAnalysis.max_step`,
        exact, rounded down), ``proof``, ``reasons``, ``seconds``, ``boxes`` (certified),
        ``counts``, ``lmi_solves``, ``complete``, ``restarted``, ``config``.
    """
    from certify import roa as _roa

    t0 = time.perf_counter()
    out = Path(out)
    cfg = CoverConfig.make(ranges_spec, roa_step=step, **config)
    res, restarted = _run_or_replace(cfg, out, workers=workers, scheduler=scheduler, time_budget=time_budget,
                                     max_boxes=max_boxes, progress=progress, plot=plot)
    cert = load_cover(out)
    an = _roa.analyze(cert)
    ok = bool(an.proof and an.ok(step))
    return {"out": str(out), "status": cert.status, "coverage": cert.coverage, "step": float(step),
            "certified": ok, "max_step": an.max_step(1) if an.boxes else 0.0, "proof": bool(an.proof),
            "reasons": list(an.reasons), "seconds": time.perf_counter() - t0, "run_seconds": res.seconds,
            "boxes": cert.counts["certified"], "counts": cert.counts, "lmi_solves": cert.counts["lmi_solves"],
            "complete": res.complete, "restarted": restarted, "reason": cert.reason,
            "ranges": str(ranges_spec) if not isinstance(ranges_spec, Mapping)
            else {k: list(v) for k, v in cfg.ranges.items()},
            "config": cfg.to_dict(), "workers": scheduler or workers, "time_budget": time_budget,
            "max_boxes": max_boxes, "stopped_by": res.stopped_by, "incomplete": incomplete_note(res.stopped_by)}


# ---------------------------------------------------------------------------
# coverage maps
# ---------------------------------------------------------------------------
_LABELS = {"Ps": ("P_s", 1e-6, "MPa"), "beta": ("beta", 1e-6, "MPa"), "m": ("m", 1.0, "kg"),
           "d": ("d", 1.0, "N s/m"), "ksp": ("k_sp", 1e6, "um/V"), "k": ("k", 1e-3, "kN/m")}


def plot_coverage(cert: CoverCertificate, path, *, grid: int = 120) -> Path:
    """2-D projections of the box tree (corner plot of the 15 parameter pairs).

    Each panel rasterizes the projection onto a pair of parameters: the colour of a
    cell is the fraction of the volume above it (over the other four parameters) that
    is certified (green) or refuted (red); undecided/pending is white. Box outlines of
    the leaves are drawn. Degenerate parameters are skipped.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = cert.ranges
    dims = [n for n in _NAMES if root[n][1] > root[n][0]]
    k = len(dims)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if k < 2:
        fig, ax = plt.subplots(figsize=(4, 2))
        ax.text(0.5, 0.5, f"coverage {100 * cert.coverage:.3g} %", ha="center")
        ax.axis("off")
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path
    fig, axes = plt.subplots(k - 1, k - 1, figsize=(2.6 * (k - 1), 2.6 * (k - 1)), squeeze=False)
    for a in axes.ravel():
        a.set_visible(False)
    for i in range(1, k):
        for j in range(i):
            ax = axes[i - 1, j]
            ax.set_visible(True)
            xn, yn = dims[j], dims[i]
            xs = np.linspace(*root[xn], grid + 1)
            ys = np.linspace(*root[yn], grid + 1)
            cx, cy = 0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1])
            good = np.zeros((grid, grid))
            bad = np.zeros((grid, grid))
            for b in cert.boxes:
                other = 1.0
                for n in dims:
                    if n not in (xn, yn):
                        other *= (b.bounds[n][1] - b.bounds[n][0]) / (root[n][1] - root[n][0])
                mx = (cx >= b.bounds[xn][0]) & (cx <= b.bounds[xn][1])
                my = (cy >= b.bounds[yn][0]) & (cy <= b.bounds[yn][1])
                cell = np.outer(my, mx)
                if b.status == "certified":
                    good += cell * other
                elif b.status == "refuted":
                    bad += cell * other
            rgb = np.ones((grid, grid, 3))
            rgb[..., 0] -= good * 0.8
            rgb[..., 2] -= good * 0.8
            rgb[..., 1] -= bad * 0.8
            rgb[..., 2] -= bad * 0.8
            lx, sx, ux = _LABELS[xn]
            ly, sy, uy = _LABELS[yn]
            ax.imshow(np.clip(rgb, 0, 1), origin="lower", aspect="auto",
                      extent=(root[xn][0] * sx, root[xn][1] * sx, root[yn][0] * sy, root[yn][1] * sy))
            for b in cert.boxes:
                x0, x1 = b.bounds[xn][0] * sx, b.bounds[xn][1] * sx
                y0, y1 = b.bounds[yn][0] * sy, b.bounds[yn][1] * sy
                ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], lw=0.4, color="k", alpha=0.5)
            if i == k - 1:
                ax.set_xlabel(f"{lx} [{ux}]", fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{ly} [{uy}]", fontsize=8)
            ax.tick_params(labelsize=6)
    c = cert.counts
    fig.suptitle(f"pdlf-cover ({cert.preset}): {100 * cert.coverage:.4g} % certified; "
                 f"{c['certified']} certified / {c['refuted']} refuted / {c['undecided'] + c['pending']} undecided",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
