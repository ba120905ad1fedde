"""Options and output shared by both command lines (``hsim`` and ``certify``), so that one name
means one thing everywhere.

* ``--json``: one JSON object on stdout (:func:`emit`, :func:`add_json`);
* ``--version``: the installed distribution ``hsim-certify`` (:func:`add_version`);
* ``--ranges``: the same names and TOML files in every command (:data:`RANGE_NAMES`,
  :func:`add_ranges`, :func:`resolve_ranges`);
* ``--xp-range LO HI`` [m] and ``--pl-frac F`` [-]: the validity region (:func:`add_region`,
  :func:`region_kwargs`);
* ``--time-budget S`` [s]: ``none`` (or absent, or 0) is no budget (:func:`time_budget`);
* ``--seed``: default :data:`DEFAULT_SEED` wherever a command draws random numbers (a run is
  reproducible without it, and the seed is recorded in every output);
* ``--param NAME=VALUE``: the help lists every parameter with its SI unit (:func:`param_help`).

Renamed options stay accepted for a while as :class:`Deprecated` aliases: hidden from ``--help``,
they print a note naming the new option on stderr and then behave exactly like it. The parsers
refuse abbreviated option names (``allow_abbrev=False``), so an old or mistyped name is never read
silently as a prefix of another one.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from hsim.io import code_version, json_default, plain

__all__ = ["emit", "add_json", "add_version", "subparsers", "Deprecated", "RANGE_NAMES", "ranges_help",
           "add_ranges", "resolve_ranges", "add_region", "region_kwargs", "time_budget", "add_time_budget",
           "DEFAULT_SEED", "add_seed", "param_help"]

#: ``--ranges`` names accepted by every command: ``nominal`` (every uncertain parameter fixed at the
#: base value) and the named sets of :data:`hsim.model.params.RANGE_SETS` (kept in step by a test).
RANGE_NAMES = ("nominal", "table3", "table4")
_RANGE_TEXT = ("nominal (every uncertain parameter at its nominal value), table3 (Table 3: the QFT design "
               "ranges), table4 (Table 4: the ranges the paper certified) or a TOML file with a [ranges] table "
               "(runs/README.md)")

#: Seed of every command that draws random numbers, when ``--seed`` is not given.
DEFAULT_SEED = 1


def emit(args, result: dict, text: str) -> None:
    """One JSON object on stdout with --json (strict JSON: non-finite floats become null), else the text."""
    if getattr(args, "json", False):
        print(json.dumps(plain(result, finite_only=True), default=json_default))
    else:
        print(text)


def add_json(p) -> None:
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def add_version(ap: argparse.ArgumentParser) -> None:
    """``--version``: the installed version of the distribution ``hsim-certify`` (importlib.metadata)."""
    ap.add_argument("--version", action="version", version=f"{ap.prog} (hsim-certify) {code_version()}")


def subparsers(ap: argparse.ArgumentParser):
    """The sub-command table of a command line; its parsers refuse abbreviated option names."""
    return ap.add_subparsers(dest="command", required=True,
                             parser_class=lambda **kw: argparse.ArgumentParser(allow_abbrev=False, **kw))


class Deprecated(argparse.Action):
    """An old option name: prints a note naming ``new`` on stderr, then stores into ``new``'s destination.

    Hidden from ``--help``; ``dest``, ``type`` and ``nargs`` must be those of the new option.
    """

    def __init__(self, option_strings, dest, *, new: str, **kw):
        kw.setdefault("default", argparse.SUPPRESS)
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kw)
        self.new = new

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"note: {option_string} is deprecated and will be removed; use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


# ---------------------------------------------------------------------------
# --ranges

def ranges_help(default: str, why: str = "") -> str:
    """Help text of ``--ranges``: the accepted names, the default and, if it differs from table3, why."""
    return f"{_RANGE_TEXT}; default {default}" + (f" ({why})" if why else "")


def add_ranges(p, default: str, why: str = "") -> None:
    p.add_argument("--ranges", default=default, metavar="RANGES", help=ranges_help(default, why))


def resolve_ranges(spec, base=None, *, allow_controller: bool = False):
    """The box of a ``--ranges`` value.

    Parameters
    ----------
    spec : str
        One of :data:`RANGE_NAMES` or a TOML file with a ``[ranges]`` table.
    base : hsim.model.params.Params, optional
        Point of ``nominal`` (default the nominal parameters of Table 3); a TOML file brings its own
        (its ``[params]`` over the nominal point).
    allow_controller : bool
        Accept a TOML file with a ``[controller]`` table (the caller reads it); default refuse it
        (:func:`hsim.model.params.load_config`).

    Returns
    -------
    (dict, Params, str)
        The box name -> (lo, hi) in SI units in :data:`hsim.model.params.UNCERTAIN` order, the base
        point, and a label for default file names (the name or the file's stem).

    Raises
    ------
    ValueError
        ``--ranges`` is neither a known name nor a TOML file, or the file has no ``[ranges]`` table.
    """
    from hsim.model.params import load_config, nominal, ranges

    base = nominal() if base is None else base
    spec = str(spec)
    if spec in RANGE_NAMES:
        return ranges(spec, base=base), base, spec
    path = Path(spec)
    if path.suffix != ".toml" and not path.exists():
        raise ValueError(f"`--ranges` must be one of {', '.join(RANGE_NAMES)} or a TOML file with a [ranges] "
                         f"table, got {spec!r}")
    fbase, box = load_config(path, allow_controller=allow_controller)
    if box is None:
        raise ValueError(f"`--ranges` {spec!r}: the file has no [ranges] table")
    return box, fbase, path.stem


# ---------------------------------------------------------------------------
# validity region

def add_region(p, applies: str = "") -> None:
    """``--xp-range LO HI`` [m] and ``--pl-frac F`` [-] (defaults those of certify.model.sector.Region);
    ``--x-lim`` and ``--xp`` are deprecated aliases of ``--xp-range``."""
    pre = f"{applies}: " if applies else ""
    p.add_argument("--xp-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help=f"{pre}validity region LO <= x_p <= HI [m] (x_p = 0 at mid-stroke; default -0.05 0.05)")
    p.add_argument("--pl-frac", type=float, default=None, metavar="F",
                   help="validity region |P_L| <= F P_s, 0 < F < 1 [-] (default 2/3)")
    for old in ("--x-lim", "--xp"):
        p.add_argument(old, dest="xp_range", type=float, nargs=2, action=Deprecated, new="--xp-range")


def region_kwargs(args) -> dict:
    """The :class:`certify.model.sector.Region` keyword arguments given on the command line."""
    kw = {}
    if args.xp_range is not None:
        kw["xp"] = tuple(args.xp_range)
    if args.pl_frac is not None:
        kw["pl_frac"] = args.pl_frac
    return kw


# ---------------------------------------------------------------------------
# --time-budget, --seed, --param

def time_budget(value, option: str = "--time-budget") -> float | None:
    """A time budget [s] from the command line or a run file: None (no budget) or a positive finite float.

    ``None``, ``"none"`` and 0 mean no budget (0 as in GNU ``timeout`` and in ``certify cover``
    before the options were unified).
    """
    if value is None or (isinstance(value, str) and value.strip().lower() == "none"):
        return None
    try:
        s = float(value)
    except (TypeError, ValueError):
        s = math.nan
    if isinstance(value, bool) or not math.isfinite(s) or s < 0.0:
        raise ValueError(f"`{option}` must be a positive finite time [s], or none (no budget), got {value!r}")
    return None if s == 0.0 else s


def add_time_budget(p, what: str) -> None:
    p.add_argument("--time-budget", default=None, metavar="S",
                   help=f"time budget [s] of {what}: what it stops is reported as incomplete and resumes "
                        "when the same command is run again; default none (no budget: the answer does not "
                        "depend on the machine's speed; 0 also means none)")


def add_seed(p, what: str) -> None:
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help=f"seed of {what} (default {DEFAULT_SEED}; recorded with the results)")


def param_help(what: str = "override a parameter") -> str:
    """Help of ``--param``: every parameter of :class:`hsim.model.params.Params` with its SI unit."""
    from hsim.model.params import UNITS

    names = ", ".join(f"{n} [{u}]" for n, u in UNITS.items())
    return f"{what}, in SI units, repeatable, e.g. --param k=60e3; NAME is one of {names}"
