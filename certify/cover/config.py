"""What a coverage run covers and how: :class:`CoverConfig` (everything that determines the box
tree), the TOML run file (:func:`config_from_toml`) and the per-process model cache.

The SHA-256 of the configuration (:meth:`CoverConfig.key`) identifies a run: a file written
for another key is not resumed (:class:`certify.cover.store.ConfigMismatch`).
"""
from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hsim.model import params as _hp
from hsim.model.controller import Controller
from hsim.model.controller import qft as _qft

from certify import pdlf as _pdlf
from certify.model import coords as _coords
from certify.model.sector import PRESETS, Region

__all__ = ["CoverConfig", "config_from_toml", "RULES", "ROA_P_COORDS", "DEFAULT_ROA_REG"]

#: Split rules (docs/pdlf.md compares them; ``roa`` only with ``roa_step``, docs/roa.md Sec. 8).
RULES = ("lyapunov", "widest", "roa", "resolve", "resolve-half")
#: Coordinates P(phi) is affine in by default in ROA mode (measured: docs/roa.md Sec. 8).
ROA_P_COORDS = {"physical": ("sqrtPs", "beta", "k", "minv", "ksp"), "paper": ("k", "minv", "ksp")}
#: Weight of the condition bound tau in the ROA objective gamma + reg tau (scaled coordinates).
DEFAULT_ROA_REG = 1e-5


def tolerance_opts(threads: int, tol: float | None) -> dict:
    """Clarabel settings: ``max_threads`` and, if ``tol`` [-] is given, the gap tolerances ``tol`` and the
    feasibility tolerance ``tol / 10`` (Clarabel's defaults otherwise)."""
    opts = {"max_threads": int(threads)}
    if tol is not None:
        t = float(tol)
        opts.update(tol_gap_abs=t, tol_gap_rel=t, tol_feas=t / 10.0)
    return opts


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
    rule : {"lyapunov", "widest", "roa", "resolve", "resolve-half"}
        Split rule (:func:`certify.cover.split.choose_split`): ``"lyapunov"``: the dimension at
        whose ends the common P of the box centre is violated most; ``"widest"``: the widest in
        normalized terms; ``"roa"``, ``"resolve"`` and ``"resolve-half"`` (ROA mode only): the box's own P
        on the halves, the ROA SDP re-solved on both halves, or re-solved on the half the box's own P
        favours (both where it does not tell them apart).
    max_level : int
        Depth limit of the tree (safety; boxes at it are undecided).
    roa_step : float or None
        Region-of-attraction target [m] (> 0): every certified box must also certify the step
        ``roa_step`` from rest exactly (:func:`certify.bounds.pdlf_box_bound`); None (default): no
        ROA constraints (then the ROA fields are not part of :meth:`to_dict` / :meth:`key`).
    roa_reg : float
        Weight of the condition bound in the ROA objective ``gamma + roa_reg tau``.
    solver_tol : float or None
        Clarabel stopping tolerance of the box SDPs [-] (relative/absolute duality gap; the
        feasibility tolerance is ``solver_tol / 10``). None (default): Clarabel's 1e-8
        (:data:`certify.conic.DEFAULT_SOLVER_OPTS`); then the field is not part of
        :meth:`to_dict` / :meth:`key`. Only the speed changes: the exact verification decides
        every box either way (1e-5 measured: 25-30 % fewer iterations, the same gamma to 4
        digits, docs/roa.md Sec. 8).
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
    solver_tol: float | None = None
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
        elif self.rule in ("roa", "resolve", "resolve-half"):
            raise ValueError(f"`rule` = {self.rule!r} needs `roa_step` (a region-of-attraction target [m])")
        coords = _coords.PHYSICAL_COORDS if self.preset == "physical" else _coords.PAPER_COORDS
        if self.p_coords is not None:
            bad = [c for c in self.p_coords if c not in coords]
            if bad:
                raise ValueError(f"`p_coords` must be among {coords} for the {self.preset} preset, got {bad}")
        if self.solver_tol is not None:
            t = self.solver_tol
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and 0.0 < t < 1.0):
                raise ValueError(f"`solver_tol` must be a tolerance in (0, 1) [-], got {t!r}")
        Region(tuple(self.xp), self.pl_frac)

    def solver_opts(self, threads: int = 1) -> dict:
        """Clarabel settings of the box SDPs (``max_threads`` = ``threads``; :attr:`solver_tol`)."""
        return tolerance_opts(threads, self.solver_tol)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["ranges"] = {k: [float(v[0]), float(v[1])] for k, v in self.ranges.items()}
        d["xp"] = [float(self.xp[0]), float(self.xp[1])]
        d["p_coords"] = None if self.p_coords is None else list(self.p_coords)
        if self.roa_step is None:       # keep the keys of configurations without ROA target unchanged
            del d["roa_step"], d["roa_reg"]
        if self.solver_tol is None:     # likewise for the solver tolerance
            del d["solver_tol"]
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
    decay_steps, eps, min_width, rule, max_level, roa_step, roa_reg, solver_tol, and the run options
    out, workers, time_budget, max_boxes, plot.
    """
    path = Path(path)
    params, box = _hp.load_config(path)
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    run = dict(data.get("run", {}))
    allowed = {"preset", "xp", "pl_frac", "p_coords", "slack", "decay_rate", "decay_steps", "eps", "min_width",
               "rule", "max_level", "roa_step", "roa_reg", "solver_tol", "out", "workers", "time_budget", "max_boxes",
               "plot"}
    bad = set(run) - allowed
    if bad:
        raise ValueError(f"{path}: unknown [run] key(s) {sorted(bad)}; expected {sorted(allowed)}")
    out = {"ranges": box if box is not None else "table3", "base": data.get("params", {})}
    out.update(run)
    if "xp" in out:
        out["xp"] = tuple(out["xp"])
    return out
