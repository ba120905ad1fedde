"""Shared pieces of the command modules: --json output."""
from __future__ import annotations

import json

from hsim.io import json_default, plain


def emit(args, result: dict, text: str) -> None:
    """One JSON object on stdout with --json (strict JSON: non-finite floats become null), else the text."""
    if getattr(args, "json", False):
        print(json.dumps(plain(result, finite_only=True), default=json_default))
    else:
        print(text)


def add_json(p) -> None:
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
