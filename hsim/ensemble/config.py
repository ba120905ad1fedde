"""The configuration of an ensemble (everything recorded with its results and in its fingerprint)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from hsim.ensemble.design import METHODS
from hsim.ensemble.envelope import Envelope
from hsim.model.controller import Controller, as_controller, load_controller, qft
from hsim.model.params import UNCERTAIN, UNITS, Params, load_config, nominal
from hsim.ode.common import MAX_RTOL, validate_count, validate_rtol

__all__ = ["MCConfig", "STEPS"]

#: The steps of Fig. 2 [m].
STEPS = (0.02, 0.03, 0.04)


@dataclass(frozen=True)
class MCConfig:
    """Configuration of an ensemble (all recorded in the output).

    ``n`` random parameter samples (plus the box corners if ``corners``), each
    crossed with every step of ``steps`` [m]; ``t_end`` [s]; ``n_eval`` output
    points; ``rtol`` [-] in [100 eps, 0.1) as for :func:`hsim.simulate`; ``chunk``
    trajectories per chunk; ``store`` random samples (besides the corners) whose
    decimated trajectories (every ``decimate``-th point) are kept; ``controller``
    the loop's controller (default Eq. 53; anything
    :func:`hsim.model.controller.as_controller` accepts, stored as a :class:`Controller`:
    a static gain, python-control / scipy.signal systems, ``(num, den)``, ...; with
    certificates it must be the 3-state controller they record); ``max_steps`` the
    integrator's step limit per trajectory. :meth:`from_toml` reads ``ranges``, ``base``
    and ``controller`` from a run configuration.

    ``ranges`` maps every name of :data:`hsim.model.params.UNCERTAIN` to ``(lo, hi)`` [SI]; a
    degenerate side (``lo == hi``) is a fixed parameter and must equal its value
    in ``base`` (one value simulated and recorded). Every field is validated here,
    so a bad configuration fails before :func:`hsim.ensemble.run` writes anything.
    The certificates are not part of the configuration: they are passed to ``run``
    and recorded (paths and SHA-256) beside it.
    """

    ranges: dict
    n: int = 2000
    seed: int = 1
    method: str = "sobol"
    steps: tuple = STEPS
    corners: bool = True
    t_end: float = 1.0
    n_eval: int = 1001
    rtol: float = 1e-6
    model: str = "full"
    chunk: int = 1024
    store: int = 40
    decimate: int = 5
    range_spec: str = "table3"
    envelope: Envelope = field(default_factory=Envelope)
    base: Params = field(default_factory=nominal)
    controller: Controller = field(default_factory=qft)
    max_steps: int = 200_000

    def __post_init__(self):
        if self.model not in ("full", "reduced"):
            raise ValueError(f"`model` must be 'full' or 'reduced', got {self.model!r}")
        if not isinstance(self.base, Params):
            raise ValueError(f"`base` must be a hsim.model.params.Params, got {type(self.base).__name__}")
        object.__setattr__(self, "controller", qft() if self.controller is None else as_controller(self.controller))
        if self.base.alpha != 1.0:
            raise ValueError(f"the Lyapunov check needs a double-rod actuator: `alpha` must be 1 [-], got {self.base.alpha!r}")
        for name, rule in (("n", 0), ("seed", 0), ("chunk", 1), ("n_eval", 2), ("decimate", 1), ("store", 0),
                           ("max_steps", 1)):
            # plain int: JSON and the fingerprint
            object.__setattr__(self, name, validate_count(name, getattr(self, name), rule))
        if self.method not in METHODS:
            raise ValueError(f"`method` must be one of 'sobol', 'lhs', 'uniform', got {self.method!r}")
        if not isinstance(self.corners, (bool, np.bool_)):
            raise ValueError(f"`corners` must be True or False, got {self.corners!r}")
        object.__setattr__(self, "corners", bool(self.corners))
        if self.n == 0 and not self.corners:
            raise ValueError("`n` must be >= 1 when `corners` is False: the ensemble would be empty")
        object.__setattr__(self, "rtol", validate_rtol(self.rtol, upper=MAX_RTOL))
        self._check_ranges()
        if not self.steps or any(not (abs(s) > 0 and abs(s) < 0.5 * self.base.L) for s in self.steps):
            raise ValueError(f"`steps` must be non-zero and inside the stroke [m], got {self.steps!r}")
        if not (self.t_end > 0 and math.isfinite(self.t_end)):
            raise ValueError(f"`t_end` must be a positive finite time [s], got {self.t_end!r}")

    def _check_ranges(self):
        if not hasattr(self.ranges, "keys") or set(self.ranges) != set(UNCERTAIN):
            got = sorted(self.ranges) if hasattr(self.ranges, "keys") else self.ranges
            raise ValueError(f"`ranges` must map each of {', '.join(UNCERTAIN)} to [lo, hi], got {got!r}")
        for name in UNCERTAIN:
            try:
                lo, hi = (float(v) for v in self.ranges[name])
            except (TypeError, ValueError):
                raise ValueError(f"range of `{name}` must be a pair [lo, hi] [{UNITS[name]}], "
                                 f"got {self.ranges[name]!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"range of `{name}` must be finite with lo <= hi [{UNITS[name]}], got [{lo!r}, {hi!r}]")
            v = getattr(self.base, name)
            if lo == hi and lo != v:
                raise ValueError(f"range of `{name}` is the single value {lo!r} [{UNITS[name]}] but the base value is "
                                 f"{v!r}: a fixed parameter must be simulated and recorded with one value (set it "
                                 "in the base, or give it a range)")

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["ranges"] = {k: list(v) for k, v in self.ranges.items()}
        d["steps"] = list(self.steps)
        d["envelope"] = self.envelope.to_dict()
        d["base"] = self.base.to_dict()
        d["controller"] = self.controller.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "MCConfig":
        """Inverse of :meth:`to_dict` (how a Dask worker rebuilds the configuration)."""
        d = dict(d)
        d["ranges"] = {k: tuple(v) for k, v in d["ranges"].items()}
        d["steps"] = tuple(d["steps"])
        d["envelope"] = Envelope.from_dict(d["envelope"])
        d["base"] = Params(**d["base"])
        d["controller"] = as_controller(d["controller"])
        return cls(**d)

    @classmethod
    def from_toml(cls, path, **fields) -> "MCConfig":
        """The configuration of a run configuration file (TOML) and ``fields`` (any other field of the class).

        ``[params]`` gives ``base``, ``[ranges]`` (required) ``ranges`` (names it omits are fixed
        at the base value), ``[controller]`` (optional; ``num``/``den`` in descending powers of s
        [V/m], ``A``/``B``/``C``/``D`` or ``gain``, :func:`hsim.model.controller.load_controller`)
        the controller, and ``range_spec`` records the path. ``ranges``, ``base`` and
        ``range_spec`` cannot be given in ``fields``; ``controller`` only if the file has no
        ``[controller]`` table (else ``ValueError``: one source for the loop).
        """
        for k in ("ranges", "base", "range_spec"):
            if k in fields:
                raise ValueError(f"`{k}` comes from the run configuration {str(path)!r}; do not pass it as well")
        base, box = load_config(path, allow_controller=True)
        if box is None:
            raise ValueError(f"{path}: no [ranges] table; a Monte Carlo run needs the uncertain ranges")
        ctrl = load_controller(path)
        if ctrl is not None:
            if fields.get("controller") is not None:
                raise ValueError(f"the controller is given twice: by `controller=` and by the [controller] table of "
                                 f"{str(path)!r}; give one")
            fields["controller"] = ctrl
        return cls(ranges=box, base=base, range_spec=str(path), **fields)
