"""Kernels specialized to one model: the same Rodas5P body with the model and the state size fixed.

:func:`hsim.ode.rosenbrock.integrate` takes ``rhs``/``jac``/``guard`` as first-class function
values and reads the state size from ``y0``: one compiled kernel serves every model, but each
model call is an indirect call the compiler cannot inline, and every loop over the state has a
run-time trip count. :func:`specialize` compiles the *same* source (``_integrate_impl``) once per
(model, state size) with both fixed: the model's functions become direct calls that LLVM inlines,
and the loops of the LU factorization, the solves and the error norm get a constant trip count.
Nothing of the model is copied: the specialized kernel calls the very ``njit`` functions the
generic one receives. Measured: 2.0x fewer seconds per step on the 9-state actuator
(``python -m scripts.bench.integrator``).

Results are bit-identical to the generic kernel (same operations in the same order; numba does
not contract or reassociate floating point without ``fastmath``), step for step; the tests check
this on both actuator models and on user models.

:func:`bind` is the mechanism, also used for the batch and Monte Carlo kernels: a plain Python
*template* function whose free globals (``RHS``, ``N``, ...) are bound per specialization. Each
result is a new function object with its own qualified name
``<template>__<names>__<digest>``, and numba's on-disk cache is keyed by that name, so each
specialization has its own cache file. ``<digest>`` hashes the bound names and the source files of
the packages that define the template and the bound functions, so editing any of them compiles a
fresh kernel instead of loading a stale one (numba itself only watches the template's file). A
closure over the dispatchers would not do: numba keys a closure's cache entry by its pickled
cells, and a dispatcher pickles with a per-process id, so nothing would ever be reused.
"""
from __future__ import annotations

import functools
import hashlib
import inspect
import sys
import types
from pathlib import Path

import numba
from numba import njit

from hsim.ode.rosenbrock import _integrate_impl

__all__ = ["specialize", "bind"]


def _package_files(obj) -> set[Path]:
    """The .py files of the top-level package defining ``obj`` (or its directory, for a plain module)."""
    py = getattr(obj, "py_func", obj)
    mod = sys.modules.get(getattr(py, "__module__", None) or "")
    try:
        path = Path(inspect.getfile(mod if mod is not None else py)).resolve()
    except (TypeError, OSError):  # built in / interactive: nothing to watch
        return set()
    top = (mod.__name__ if mod is not None else "").split(".")[0]
    root = path.parent
    if mod is not None and "." in mod.__name__:
        for _ in range(mod.__name__.count(".")):
            root = root.parent
        if (root / top).is_dir():
            return set((root / top).rglob("*.py"))
    return set(root.glob("*.py"))


def _digest_files(files) -> str:
    """Hash of the files' contents (re-read only when a file's size or modification time changed)."""
    return _digest_stamped(tuple(sorted((str(f), f.stat().st_mtime_ns, f.stat().st_size) for f in files)))


@functools.lru_cache(maxsize=64)
def _digest_stamped(stamped: tuple) -> str:
    h = hashlib.sha256()
    for name, _, _ in stamped:
        h.update(name.encode())
        h.update(Path(name).read_bytes())
    return h.hexdigest()


def _label(obj) -> str:
    py = getattr(obj, "py_func", obj)
    return f"{getattr(py, '__module__', '')}.{getattr(py, '__qualname__', repr(py))}"


def bind(template, /, *, parallel: bool = False, signature=None, **bound):
    """``numba.njit(cache=True)`` of ``template`` with its globals ``bound`` (njit functions, ints, floats).

    ``template`` is a plain Python function of a module; names it uses that are not in that
    module's globals must be given in ``bound``. The compiled function has its own disk-cache
    entry per distinct ``bound`` (see the module docstring). ``signature`` (optional) compiles
    eagerly for it, as ``numba.njit(signature)``.
    """
    if numba.config.DISABLE_JIT:  # plain Python (debugging, coverage): the template with its globals bound
        g = dict(template.__globals__, **bound)
        return types.FunctionType(template.__code__, g, template.__name__, template.__defaults__)
    files = set(_package_files(template))
    for v in bound.values():
        if callable(v):
            files |= _package_files(v)
    ident = "|".join(f"{k}={_label(v) if callable(v) else repr(v)}" for k, v in sorted(bound.items()))
    key = hashlib.sha256((ident + _digest_files(files)).encode()).hexdigest()[:16]
    short = "_".join(getattr(getattr(v, "py_func", v), "__name__", "") if callable(v) else f"{k}{v}"
                     for k, v in sorted(bound.items()))[:80]
    name = f"{template.__name__}__{short}__{key}"
    g = dict(template.__globals__, **bound)
    fn = types.FunctionType(template.__code__, g, name, template.__defaults__)
    fn.__qualname__ = name
    opts = dict(cache=True, error_model="numpy", parallel=parallel)
    return njit(**opts)(fn) if signature is None else njit(signature, **opts)(fn)


def _integrate_template(y0, t0, t1, t_eval, p, rtol, atol, h0, hmax, max_steps, autonomous, Y, stats, counters,
                        y_last):
    return _integrate_impl(RHS, JAC, GUARD, N, y0, t0, t1, t_eval, p, rtol, atol, h0,  # noqa: F821 (bound)
                           hmax, max_steps, autonomous, Y, stats, counters, y_last)


@functools.lru_cache(maxsize=None)
def specialize(rhs, jac, guard, n: int):
    """An integrator with ``rhs``, ``jac``, ``guard`` (numba.njit dispatchers) and the state size fixed.

    The returned kernel takes the arguments of :func:`hsim.ode.rosenbrock.integrate` without the
    three functions: ``(y0, t0, t1, t_eval, p, rtol, atol, h0, hmax, max_steps, autonomous, Y, stats,
    counters, y_last) -> (status, t_last, n_out)``; ``y0`` must have ``n`` entries (the caller checks).
    It is compiled on first use (5-10 s, then loaded from numba's disk cache in ~0.05 s).
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"`n` (state size) must be a positive integer, got {n!r}")
    return bind(_integrate_template, RHS=rhs, JAC=jac, GUARD=guard, N=int(n))
