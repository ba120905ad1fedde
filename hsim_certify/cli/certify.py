"""The ``certify`` command line (also ``python -m certify``; ``certify --version``).

Each command group lives in its own module under :mod:`hsim_certify.cli.commands` and
exposes ``register(subparsers)``, adding sub-commands whose handlers take the
parsed ``args`` and return an exit code. Modules are discovered automatically.
Every command accepts ``--json`` and then prints one JSON object on stdout. Options shared
with ``hsim`` (``--ranges``, ``--xp-range`` / ``--pl-frac``, ``--time-budget``, ``--seed``)
mean the same in both command lines (:mod:`hsim_certify.cli.commands._common`).
Exit codes: 0 success / certified, 1 ran but not certified, 2 bad input
(ValueError, or an unreadable file: OSError).
"""
from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys

from hsim_certify.cli import commands
from hsim_certify.cli.commands import _common

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="certify", allow_abbrev=False,
                                 description="Stability certificates for the QFT hydraulic loop.")
    _common.add_version(ap)
    sub = _common.subparsers(ap)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        importlib.import_module(f"{commands.__name__}.{info.name}").register(sub)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:
        if getattr(args, "json", False):
            print(json.dumps({"error": str(exc)}))
        else:
            print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
