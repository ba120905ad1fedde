"""Physical parameters of the valve-controlled actuator, in SI units.

The numbers are those of Esfandiari & Sepehri (Trans. CSME 39(3), 2015), Table 3
(the QFT position loop of Karpenko & Sepehri 2008), converted to SI. The actuator is
described with single-rod generality (cap-side area ``A`` = A1, area ratio
``alpha`` = A2/A1, Eqs. 2-10); the double-rod actuator of Eq. 52 is ``alpha = 1``.

Position convention: ``x_p = 0`` is mid-stroke, where the chamber volumes are
``V01`` and ``V02``; the stroke is ``[-L/2, L/2]``.

Uncertainty sets map each name of :data:`UNCERTAIN` to a closed interval
``(lo, hi)``. Named sets: ``table3`` (the QFT design ranges, Table 3) and
``table4`` (the ranges the paper certified, Table 4). A TOML file with a
``[ranges]`` table is accepted wherever a named set is; names it omits are fixed
at the base value (its ``[params]`` table over the nominal point). Its optional
``[controller]`` table (``num``/``den``, ``A``/``B``/``C``/``D`` or ``gain``) is read by
:func:`hsim.model.controller.load_controller`.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "Params", "nominal", "ranges", "centre_box", "UNCERTAIN", "UNITS", "RANGE_SETS",
    "load_config", "read_toml", "parse_overrides", "apply_overrides", "range_box_volume_fraction",
    "AlleyneParams", "HapticParams", "CASE1", "CASE2",
]

#: The uncertain parameters of Table 3, in the order used everywhere (vertex
#: ordering, sample arrays, HDF5 attributes).
UNCERTAIN = ("Ps", "beta", "m", "d", "ksp", "k")

#: SI unit of every field of :class:`Params`, used in messages and file attributes.
UNITS = {
    "A": "m^2", "alpha": "-", "L": "m", "Kv": "m^(3/2)/kg^(1/2)", "w": "m",
    "xi_v": "-", "omega_v": "rad/s", "Ps": "Pa", "Pr": "Pa", "m": "kg",
    "d": "N*s/m", "beta": "Pa", "ksp": "m/V", "k": "N/m", "V01": "m^3",
    "V02": "m^3", "p_lam": "Pa",
}

_POSITIVE = ("A", "alpha", "L", "Kv", "w", "omega_v", "Ps", "m", "beta", "ksp", "V01", "V02")
_NONNEGATIVE = ("xi_v", "Pr", "d", "k", "p_lam")


def _fail(name: str, value, rule: str) -> ValueError:
    unit = UNITS.get(name, "-")
    return ValueError(f"`{name}` must be {rule} [{unit}], got {value!r}")


@dataclass(frozen=True)
class Params:
    """Parameters of the actuator and its load (all SI).

    Parameters
    ----------
    A : float
        Cap-side effective piston area A1 [m^2].
    alpha : float
        Area ratio A2/A1 [-]; 1 for a double-rod actuator.
    L : float
        Stroke [m]; the piston moves in ``[-L/2, L/2]``.
    Kv : float
        Orifice flow coefficient sqrt(2/rho)*C_d [m^(3/2)/kg^(1/2)].
    w : float
        Orifice area gradient [m].
    xi_v : float
        Valve damping ratio [-].
    omega_v : float
        Valve natural frequency [rad/s].
    Ps, Pr : float
        Supply and return pressure [Pa].
    m : float
        Load mass [kg].
    d : float
        Total viscous damping [N*s/m].
    beta : float
        Effective bulk modulus [Pa].
    ksp : float
        Spool position gain [m/V].
    k : float
        Load stiffness [N/m].
    V01, V02 : float
        Chamber volumes at mid-stroke ``x_p = 0`` [m^3].
    p_lam : float
        Laminar regularization pressure of the orifice law [Pa]; 0 (default, as in
        the paper) is the pure turbulent law sqrt(dp) with negative dp clamped to 0.
    """

    A: float = 633e-6
    alpha: float = 1.0
    L: float = 0.61
    Kv: float = 0.0292
    w: float = 13.2e-3
    xi_v: float = 0.9
    omega_v: float = 2.0 * math.pi * 150.0
    Ps: float = 17.2e6
    Pr: float = 0.0
    m: float = 12.3
    d: float = 250.0
    beta: float = 689e6
    ksp: float = 28e-6
    k: float = 30e3
    V01: float = 234e-6
    V02: float = 234e-6
    p_lam: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise _fail(f.name, v, "a real number")
            if not math.isfinite(v):
                raise _fail(f.name, v, "finite")
            object.__setattr__(self, f.name, float(v))
        for name in _POSITIVE:
            if not getattr(self, name) > 0:
                raise _fail(name, getattr(self, name), "positive")
        for name in _NONNEGATIVE:
            if not getattr(self, name) >= 0:
                raise _fail(name, getattr(self, name), "non-negative")
        if not self.Ps > self.Pr:
            raise _fail("Ps", self.Ps, f"greater than Pr = {self.Pr!r}")

    @property
    def A1(self) -> float:
        """Cap-side area [m^2]."""
        return self.A

    @property
    def A2(self) -> float:
        """Rod-side area [m^2]."""
        return self.alpha * self.A

    def replace(self, **changes) -> "Params":
        """Copy with fields changed (validated); unknown names raise ``ValueError``."""
        return apply_overrides(self, changes)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def nominal() -> Params:
    """Nominal parameters of Table 3 (SI)."""
    return Params()


# Table 3 (QFT design ranges) and Table 4 (ranges with feasible LMIs), SI units.
RANGE_SETS: dict[str, dict[str, tuple[float, float]]] = {
    "table3": {
        "Ps": (13.8e6, 18.6e6), "beta": (345e6, 1030e6), "m": (11.0, 13.7),
        "d": (200.0, 300.0), "ksp": (25e-6, 31e-6), "k": (0.0, 60e3),
    },
    "table4": {
        "Ps": (13.8e6, 18.6e6), "beta": (690e6, 710e6), "m": (11.0, 11.4),
        "d": (200.0, 300.0), "ksp": (25.1e-6, 30.7e-6), "k": (20e3, 36e3),
    },
}


def _check_interval(name: str, value) -> tuple[float, float]:
    if name not in UNCERTAIN:
        raise ValueError(f"unknown uncertain parameter `{name}`; expected one of {', '.join(UNCERTAIN)}")
    try:
        lo, hi = value
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise ValueError(f"range of `{name}` must be a pair [lo, hi] [{UNITS[name]}], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"range of `{name}` must be finite [{UNITS[name]}], got [{lo!r}, {hi!r}]")
    if not lo <= hi:
        raise ValueError(f"range of `{name}` must have lo <= hi [{UNITS[name]}], got [{lo!r}, {hi!r}]")
    # every point of the box must be a valid parameter set
    for v in (lo, hi):
        Params(**{name: v})
    return lo, hi


def _ranges_from_mapping(mapping: Mapping, base: Params) -> dict[str, tuple[float, float]]:
    out = {}
    for name in mapping:
        out[name] = _check_interval(name, mapping[name])
    for name in UNCERTAIN:
        if name not in out:
            v = getattr(base, name)
            out[name] = (v, v)
    return {name: out[name] for name in UNCERTAIN}


def centre_box(box, frac: float) -> dict[str, tuple[float, float]]:
    """The box around the centre of ``box`` (name -> (lo, hi), SI) with every side ``frac`` (0 < frac <= 1) of
    its side, e.g. ``centre_box(ranges("table4"), 0.25)``."""
    frac = float(frac)
    if not (math.isfinite(frac) and 0.0 < frac <= 1.0):
        raise ValueError(f"`frac` must satisfy 0 < frac <= 1 [-], got {frac!r}")
    out = {}
    for n, (lo, hi) in box.items():
        if not (math.isfinite(float(lo)) and math.isfinite(float(hi)) and float(lo) <= float(hi)):
            raise ValueError(f"`box[{n!r}]` must be a finite (lo, hi) with lo <= hi, got ({lo!r}, {hi!r})")
        c, h = 0.5 * (float(lo) + float(hi)), 0.5 * (float(hi) - float(lo)) * frac
        out[n] = (c - h, c + h)
    return out


def ranges(spec="table3", *, base: Params | None = None) -> dict[str, tuple[float, float]]:
    """Uncertainty box as an ordered mapping name -> (lo, hi), in :data:`UNCERTAIN` order.

    Parameters
    ----------
    spec : str, path or mapping
        ``"table3"``, ``"table4"``, ``"nominal"`` (the degenerate box at ``base``: every
        range ``(v, v)``), a TOML file with a ``[ranges]`` table, or a mapping name -> (lo, hi). Names not given are fixed at ``base`` (for a TOML
        file: its ``[params]`` over the nominal point).
    base : Params, optional
        Point that fixes the omitted names; default nominal.

    Raises
    ------
    ValueError
        Unknown set or name, non-finite or inverted interval, a bound that is not
        a physically valid parameter value.
    """
    base = nominal() if base is None else base
    if isinstance(spec, Mapping):
        return _ranges_from_mapping(spec, base)
    if isinstance(spec, str) and spec in RANGE_SETS:
        return dict(RANGE_SETS[spec])
    if isinstance(spec, str) and spec == "nominal":
        return {n: (getattr(base, n), getattr(base, n)) for n in UNCERTAIN}
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        params, box = load_config(path, allow_controller=True)   # the box does not depend on the controller
        if box is None:
            raise ValueError(f"{path}: no [ranges] table")
        return box
    raise ValueError(f"unknown range set {spec!r}; expected 'table3', 'table4', 'nominal' or a TOML file with a [ranges] table")


def range_box_volume_fraction(inner: Mapping, outer: Mapping) -> float:
    """Volume of ``inner`` as a fraction of ``outer`` over the non-degenerate sides of ``outer``."""
    frac = 1.0
    for name in UNCERTAIN:
        lo, hi = outer[name]
        if hi > lo:
            a, b = inner[name]
            frac *= max(0.0, min(b, hi) - max(a, lo)) / (hi - lo)
    return frac


def _coerce(name: str, value) -> float:
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise _fail(name, value, "a real number") from None
    return value


def apply_overrides(params: Params, overrides: Mapping) -> Params:
    """Return ``params`` with ``overrides`` applied; unknown names raise ``ValueError``."""
    fields = {f.name for f in dataclasses.fields(Params)}
    for name in overrides:
        if name not in fields:
            raise ValueError(f"unknown parameter `{name}`; expected one of {', '.join(sorted(fields))}")
    return dataclasses.replace(params, **{n: _coerce(n, v) for n, v in overrides.items()})


def parse_overrides(items) -> dict[str, float]:
    """Parse CLI items ``["k=60e3", "m=12"]`` into ``{"k": 60000.0, "m": 12.0}``."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
        out[name] = _coerce(name, value.strip())
    return out


def read_toml(path) -> dict:
    """The tables of a TOML file; a missing file or invalid TOML raises ``ValueError`` naming the path."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ValueError(f"configuration file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: invalid TOML: {exc}") from None


def load_config(path, *, allow_controller: bool = False) -> tuple[Params, dict[str, tuple[float, float]] | None]:
    """Read a run configuration (TOML): ``[params]`` overrides and optional ``[ranges]``.

    The base point (nominal with ``[params]`` applied) must lie inside every range.
    Unknown tables or names raise ``ValueError``. A ``[controller]`` table
    (:func:`hsim.model.controller.load_controller` reads it) is refused unless
    ``allow_controller``: a caller that simulates only its own controller must not
    silently ignore the one the file asks for.
    """
    path = Path(path)
    data = read_toml(path)
    unknown = set(data) - {"params", "ranges", "run", "controller"}
    if unknown:
        raise ValueError(f"{path}: unknown table(s) {sorted(unknown)}; expected [params], [ranges], [run], "
                         "[controller]")
    if "controller" in data and not allow_controller:
        raise ValueError(f"{path}: this command does not read the [controller] table (it would simulate or "
                         "certify another controller than the file names); remove the table or use a command "
                         "that takes a controller (hsim.monte_carlo, MCConfig.from_toml)")
    params = apply_overrides(nominal(), data.get("params", {}))
    box = None
    if "ranges" in data:
        box = _ranges_from_mapping(data["ranges"], params)
        for name, (lo, hi) in box.items():
            v = getattr(params, name)
            if not lo <= v <= hi:
                raise ValueError(
                    f"{path}: base value of `{name}` = {v!r} [{UNITS[name]}] must lie inside its range [{lo!r}, {hi!r}]")
    return params, box


# ---------------------------------------------------------------------------
# Case studies 1 and 2 of the paper (Tables 1 and 2), used by `certify`.

@dataclass(frozen=True)
class AlleyneParams:
    """Case study 1 (Alleyne & Liu 2000), Table 1, SI units.

    ``A`` is printed as 3.26e4 m^2 in Table 1, an obvious typo for 3.26e-4 m^2.
    ``k2`` = k_sp/tau = 1000 [1/s] is the controller gain the paper states.
    ``pl_frac`` is the pressure-differential bound |x1| <= pl_frac*Ps of Eq. 38.
    """

    Ps: float = 10.3e6          # supply pressure [Pa]
    alpha: float = 1.51e10      # hydraulic coefficient [N/m^3]
    beta: float = 1.0           # hydraulic coefficient [1/s]
    gamma: float = 7.28e8       # hydraulic coefficient [kg^0.5/(m^1.5 s^2)]
    k: float = 16e3             # load spring stiffness [N/m]
    m: float = 24.0             # mass [kg]
    b: float = 310.0            # viscous damping [N*s/m]
    A: float = 3.26e-4          # piston area [m^2]
    k2: float = 1000.0          # controller gain k_sp/tau [1/s]
    pl_frac: float = 2.0 / 3.0  # |x1| <= pl_frac * Ps [-]


@dataclass(frozen=True)
class HapticParams:
    """Case study 2 (Zarei-nia & Sepehri 2012), Table 2 and the gains of Sec. 3.2, SI units."""

    Ps: float = 17.2e6          # supply pressure [Pa]
    C: float = 2e-13            # hydraulic compliance [m^5/N]
    ks: float = 125e3           # slave spring stiffness [N/m]
    ms: float = 12.3            # slave piston and rod mass [kg]
    d: float = 250.0            # viscous damping [N*s/m]
    A: float = 6.33e-4          # piston area [m^2]
    cd: float = 0.6             # orifice discharge coefficient [-]
    rho: float = 847.15         # fluid density [kg/m^3]
    tau: float = 0.03e-3        # valve time constant [s] (Table 2: 0.03 ms)
    w: float = 0.02075          # orifice area gradient [m]
    ksp: float = 2.79e-5        # valve gain [m/V]
    mm: float = 0.545           # master inertia [kg]
    kd: float = 2.0             # master viscous coefficient [N*s/m]
    kh: float = 1000.0          # human arm stiffness [N/m]
    Kp1: float = 0.05           # controller gains of Eq. 41 (Sec. 3.2)
    Kp2: float = 2e-10
    Kp3: float = 0.0139
    Kp4: float = 4.4e-12
    pl_frac: float = 2.0 / 3.0  # |x3| <= pl_frac * Ps [-]
    Ps_range: tuple[float, float] = (13.8e6, 22.6e6)  # uncertain supply pressure, Sec. 3.2 [Pa]


CASE1 = AlleyneParams()
CASE2 = HapticParams()
