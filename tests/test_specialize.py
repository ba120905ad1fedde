"""Specialized kernels (hsim.ode.specialize) give the generic kernel's results bit for bit, step for step.

The reference for every comparison is the generic kernel (:func:`hsim.ode.rosenbrock.integrate`
with first-class functions), which the rest of the suite checks against analytic solutions and
scipy Radau; the specialized kernel runs the same source with the model and size fixed, so the
only acceptable difference is none.
"""
from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest
from numba import njit

import hsim
from hsim.model import closed_loop as m
from hsim.model.controller import qft
from hsim.model.params import nominal, ranges
from hsim.ode.solve import solve, solve_batch
from hsim.ode.specialize import bind, specialize
from hsim.simulation import default_atol


def _same(a, b):
    assert a.status == b.status
    assert a.stats == b.stats
    assert a.t_last == b.t_last
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.y_last, b.y_last)
    np.testing.assert_array_equal(a.counters, b.counters)


def _replace(k, lo_hi):
    import dataclasses
    return dataclasses.replace(nominal(), **{name: (hi if (k >> i) & 1 else lo) for i, (name, (lo, hi))
                                             in enumerate(lo_hi.items())})


@pytest.mark.parametrize("model", ["full", "reduced"])
@pytest.mark.parametrize("case", [(None, 0.04, 1e-6), (0, 0.02, 1e-8), (63, 0.03, 1e-4)])
def test_actuator_bit_identical(model, case):
    k, x_pd, rtol = case
    params = nominal() if k is None else _replace(k, ranges("table3"))
    c = qft()
    rhs, jac, guard = m.MODELS[model]
    y0 = m.initial_state(model, params, c.order)
    kw = dict(t_eval=np.linspace(0, 1, 301), p=m.pack(params, c, x_pd), rtol=rtol,
              atol=default_atol(model, c, rtol), guard=guard, autonomous=True, max_steps=200_000)
    gen = solve(rhs, jac, y0, (0.0, 1.0), **kw)
    spe = solve(rhs, jac, y0, (0.0, 1.0), specialize=True, **kw)
    assert gen.success and gen.stats["nsteps"] > 50
    _same(gen, spe)
    # simulate() runs the specialized kernel: the same trajectory
    tr = hsim.simulate(params, x_pd, model=model, rtol=rtol, t_eval=kw["t_eval"])
    np.testing.assert_array_equal(tr.x, gen.y)


def test_guard_stop_bit_identical():
    """A trajectory that leaves the stroke (20x the QFT gain destabilizes the loop, as in test_simulate)
    stops at the same step with the same refused state."""
    from hsim.model.controller import Controller
    q = qft()
    num, den = q.tf()
    c = Controller.from_tf(np.asarray(num) * 20, den)
    params = nominal()
    rhs, jac, guard = m.MODELS["full"]
    kw = dict(t_eval=np.linspace(0, 2.0, 201), p=m.pack(params, c, 0.02), rtol=1e-6,
              atol=default_atol("full", c, 1e-6), guard=guard, autonomous=True, max_steps=200_000)
    y0 = m.initial_state("full", params, c.order)
    gen = solve(rhs, jac, y0, (0.0, 2.0), **kw)
    spe = solve(rhs, jac, y0, (0.0, 2.0), specialize=True, **kw)
    assert gen.status == 3 and gen.t.size < 201
    _same(gen, spe)


@njit(cache=True)
def _vdp_rhs(t, y, p, dy):
    dy[0] = y[1]
    dy[1] = p[0] * ((1.0 - y[0] * y[0]) * y[1] - y[0]) + 0.1 * np.sin(t)  # forced: non-autonomous


@njit(cache=True)
def _vdp_jac(t, y, p, J):
    J[0, 0] = 0.0
    J[0, 1] = 1.0
    J[1, 0] = p[0] * (-2.0 * y[0] * y[1] - 1.0)
    J[1, 1] = p[0] * (1.0 - y[0] * y[0])


def test_user_model_bit_identical_non_autonomous():
    """A user model (stiff forced Van der Pol, mu = 1000), with the f_t difference of a non-autonomous problem."""
    kw = dict(t_eval=np.linspace(0, 2.0, 51), p=np.array([1000.0]), rtol=1e-6, atol=1e-8)
    gen = solve(_vdp_rhs, _vdp_jac, [2.0, 0.0], (0.0, 2.0), **kw)
    spe = solve(_vdp_rhs, _vdp_jac, [2.0, 0.0], (0.0, 2.0), specialize=True, **kw)
    assert gen.success and gen.stats["nfev"] >= 9 * gen.stats["nsteps"]  # 8 per step + 1 for f_t
    _same(gen, spe)


def test_batch_bit_identical():
    Y0 = np.array([[2.0, 0.0], [1.0, 0.5], [-1.5, 0.2]])
    P = np.array([[10.0], [300.0], [1000.0]])
    kw = dict(t_eval=np.linspace(0, 1.0, 11), rtol=1e-7, atol=1e-9)
    g = solve_batch(_vdp_rhs, _vdp_jac, Y0, (0.0, 1.0), P, **kw)
    s = solve_batch(_vdp_rhs, _vdp_jac, Y0, (0.0, 1.0), P, specialize=True, **kw)
    for key in ("y", "status", "t_last", "n_out", "stats", "counters", "y_last"):
        np.testing.assert_array_equal(g[key], s[key])
    assert np.all(g["status"] == 0)


def test_monte_carlo_kernel_matches_generic_solver():
    """The Monte Carlo kernel (specialized) records the same x_p as the generic batch solver."""
    from hsim.ensemble.kernel import DECIMATED, simulate_checked
    samples = {"beta": np.array([5e8, 9e8]), "m": np.array([10.0, 16.0])}
    out = simulate_checked(samples, np.array([0.02, 0.04]), t_end=0.5, n_eval=101, decimate=5)
    c = qft()
    rhs, jac, guard = m.MODELS["full"]
    from hsim.simulation import pack_batch
    P = pack_batch(samples, 2, np.array([0.02, 0.04]), nominal(), c)
    Y0 = np.tile(m.initial_state("full", nominal(), 3), (2, 1))
    g = solve_batch(rhs, jac, Y0, (0.0, 0.5), P, t_eval=np.linspace(0, 0.5, 101), rtol=1e-6,
                    atol=default_atol("full", c, 1e-6), guard=guard, autonomous=True, max_steps=200_000)
    np.testing.assert_array_equal(out["stats"], g["stats"])
    ix = [d.name for d in DECIMATED].index("x_p")
    np.testing.assert_array_equal(out["dec"][:, :, ix], g["y"][:, ::5, 0])
    # the per-trajectory maxima, recomputed from the generic solver's states (the same floats, bit for bit)
    from hsim.ensemble.kernel import METRIC_INDEX
    y, B = g["y"], nominal()
    ps = B.Ps - B.Pr
    met = out["metrics"]
    np.testing.assert_array_equal(met[:, METRIC_INDEX["max_PL_over_Ps"]], np.max(np.abs(y[:, :, 2] - y[:, :, 3]), axis=1) / ps)
    np.testing.assert_array_equal(met[:, METRIC_INDEX["max_xv"]], np.max(np.abs(y[:, :, 4]), axis=1))
    np.testing.assert_array_equal(met[:, METRIC_INDEX["sum_pressure_drift"]],
                                  np.max(np.abs(y[:, :, 2] + y[:, :, 3] - B.Ps - B.Pr), axis=1) / ps)


def test_specialize_rejects_bad_size():
    rhs, jac, guard = m.MODELS["full"]
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="state size"):
            specialize(rhs, jac, guard, bad)


def _template_for_bind(x):
    return x * K  # noqa: F821 (bound)


def test_bind_distinct_names_and_values():
    a = bind(_template_for_bind, K=2.0)
    b = bind(_template_for_bind, K=3.0)
    assert a(1.5) == 3.0 and b(1.5) == 4.5
    assert a.py_func.__qualname__ != b.py_func.__qualname__
    assert bind(_template_for_bind, K=2.0).py_func.__qualname__ == a.py_func.__qualname__


def test_cache_name_follows_the_model_source(tmp_path, monkeypatch):
    """Editing a model's source file gives a new kernel name, so a stale disk cache is never loaded
    (numba keys its cache by that name and watches only the template's own file)."""
    src = ("from numba import njit\n"
           "@njit(cache=True)\ndef rhs(t, y, p, dy):\n    dy[0] = -{k} * y[0]\n"
           "@njit(cache=True)\ndef jac(t, y, p, J):\n    J[0, 0] = -{k}\n")
    mod = tmp_path / "user_decay_model.py"
    monkeypatch.syspath_prepend(str(tmp_path))
    names, finals = [], []
    for k in (1.0, 2.0):
        mod.write_text(src.format(k=k))
        sys.modules.pop("user_decay_model", None)
        importlib.invalidate_caches()
        um = importlib.import_module("user_decay_model")
        sol = solve(um.rhs, um.jac, [1.0], (0.0, 1.0), rtol=1e-10, atol=1e-12)
        from hsim.ode.solve import compile_problem
        names.append(specialize(*compile_problem(um.rhs, um.jac), 1).py_func.__qualname__)  # not compiled here
        finals.append(sol.y[-1, 0])
    sys.modules.pop("user_decay_model", None)
    assert names[0] != names[1]
    np.testing.assert_allclose(finals, np.exp([-1.0, -2.0]), rtol=1e-8)  # analytic solution y = exp(-k t)


def test_specialize_flag_must_be_a_bool():
    for bad in ("yes", 1, None):
        with pytest.raises(ValueError, match="`specialize` must be True or False"):
            solve(_vdp_rhs, _vdp_jac, [2.0, 0.0], (0.0, 0.1), p=[10.0], specialize=bad)
        with pytest.raises(ValueError, match="`specialize` must be True or False"):
            solve_batch(_vdp_rhs, _vdp_jac, [[2.0, 0.0]], (0.0, 0.1), [[10.0]], specialize=bad)
