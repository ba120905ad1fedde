"""Rebuild a vertex model from the recipe a certificate records, and bound its rounding.

A common-P (``cqlf``) certificate stores the float64 vertex matrices its claim is
about *and* the recipe they were built from (:attr:`certify.model.tsmodel.VertexModel.recipe`:
builder name, ranges, preset, region, fixed parameters, controller). On load,
:func:`check` rebuilds the model from the recipe with the same code that built it,
requires the stored matrices and descriptive attributes to equal the rebuilt ones
exactly, and returns the rigorous entrywise bound of the difference between the
float vertices and the exact ones (:mod:`certify.exact.rigorous`). Anything else - no
recipe, an unknown builder, a recipe the code rejects, a matrix or an attribute
that differs - is a reason, and the file loads as ``unverified``.

The builders are listed explicitly in :data:`BUILDERS` (no registration by import).
"""
from __future__ import annotations

import json

import numpy as np

from hsim.io import plain

from certify.model import cases

from certify.model import enclosure, tsmodel
from certify.exact.rigorous import radius_matrix

__all__ = ["BUILDERS", "rebuild", "vertex_radius", "check"]

#: recipe ``builder`` -> (rebuild(recipe) -> VertexModel, enclosure(model) -> balls of the exact vertices)
BUILDERS = {
    "qft": (tsmodel.rebuild, enclosure.vertex_enclosure),
    "single-rod": (tsmodel.rebuild, enclosure.vertex_enclosure),
    "alleyne": (cases.rebuild, cases.enclosure),
    "haptic": (cases.rebuild, cases.enclosure),
}


def _builder(recipe):
    if not isinstance(recipe, dict) or not recipe:
        raise ValueError("the file records no recipe of its vertex model (written before format 2, or edited)")
    b = recipe.get("builder")
    if b not in BUILDERS:
        raise ValueError(f"recipe `builder` must be one of {sorted(BUILDERS)}, got {b!r}")
    return BUILDERS[b]


def rebuild(recipe: dict):
    """The :class:`certify.model.tsmodel.VertexModel` a recipe describes (ValueError if it cannot be built)."""
    build, _ = _builder(recipe)
    try:
        return build(recipe)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"malformed recipe ({type(exc).__name__}: {exc})") from None


def vertex_radius(model) -> np.ndarray:
    """(r, n, n) float64 bound ``|A_exact - A_rho|`` of the rounding in the model's float vertices."""
    _, enclose = _builder(model.recipe)
    return radius_matrix(enclose(model), model.vertices)


def _canon(x) -> str:
    return json.dumps(plain(x), sort_keys=True)


def check(cert):
    """Rebuild the model of a ``cqlf`` certificate and compare it with the stored data.

    Returns
    -------
    (model, radius, reason)
        ``reason`` is "" if the stored vertices, state names, model name, ranges, sector
        and preset all equal the rebuilt ones exactly; then ``radius`` is
        :func:`vertex_radius`. Otherwise ``model`` / ``radius`` may be None.
    """
    try:
        model = rebuild(cert.recipe)
    except ValueError as exc:
        return None, None, f"the vertex model cannot be rebuilt from the recorded recipe: {exc}"
    V = np.asarray(cert.vertices, dtype=np.float64)
    if V.shape != model.vertices.shape:
        return model, None, (f"stored vertices have shape {V.shape}, the model rebuilt from the recipe "
                             f"{model.vertices.shape}")
    if not np.array_equal(V, model.vertices):
        p = int(np.argmax(np.any(V != model.vertices, axis=(1, 2))))
        return model, None, (f"stored vertex {p} (rho = {p + 1}) differs from the one rebuilt from the recorded "
                             f"recipe")
    fields = {"state_names": (list(cert.state_names), list(model.state_names)), "model": (cert.model, model.model),
              "ranges": (cert.ranges, {k: [v[0], v[1]] for k, v in model.ranges.items()}),
              "sector": (cert.sector, model.sector), "preset": (cert.preset, model.preset)}
    for name, (stored, rebuilt) in fields.items():
        if _canon(stored) != _canon(rebuilt):
            return model, None, f"stored `{name}` differs from the model rebuilt from the recorded recipe"
    try:
        radius = vertex_radius(model)
    except ValueError as exc:
        return model, None, f"cannot enclose the exact vertex matrices: {exc}"
    return model, radius, ""
