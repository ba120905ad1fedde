"""Test data shared by several test files (imported by name: pytest puts tests/ on sys.path).

``FOURTH_ORDER`` (num, den) [V/m]: Eq. 53 with one more real pole at 200 rad/s, a proper 4-state
controller. The orders 0 and 4 are the ends of the range the tests run (the QFT loop has 3); each order
compiles its own Monte Carlo and batch kernels (~20 s from a cold cache), so every test that needs a
controller of another order uses this one.

``outside_tube(rec, x_pd, seed)``: simulated step responses (hsim's Rodas5P and scipy's Radau, integrators
independent of the tube's arithmetic) at random theta of a steps record's box, counted outside its tube;
``full_radau_outside(rec, x_pd, thetas)`` the same for the full model (Eq. 52) at given theta, per output time.

``head_edit(col, fn)`` / ``add_edit(name, index, delta)`` / ``options_edit(**options)``: edits of a steps file for
the ``tampered`` fixture (a ``rec_head`` column of record 0 mapped by ``fn``; ``delta`` added to one element of a
dataset; options of the recipe set, or removed with :data:`DROP`).
"""
import json

import numpy as np

from hsim.model.controller import QFT_DEN, QFT_NUM

FOURTH_ORDER = (tuple(np.polymul(QFT_NUM, [1 / 200, 1.0])), tuple(np.polymul(QFT_DEN, [1 / 200, 1.0])))


def outside_tube(rec: dict, x_pd: float, seed: int, n: int = 3) -> int:
    """Samples of ``n`` trajectories (each by hsim and by scipy Radau, rtol 1e-9, 600 outputs) at random theta of the
    certified record ``rec``'s box (``certify`` steps record, reduced model) that lie outside its tube."""
    from scipy.integrate import solve_ivp

    from hsim.model import closed_loop as cl
    from hsim.model.controller import qft
    from hsim.model.params import nominal
    from hsim.simulation import simulate
    from hsim_certify.steps_plot import tube_contains

    t, lo, hi = rec["t"], rec["lo"], rec["hi"]
    rng = np.random.default_rng(seed)
    bad = 0
    for _ in range(n):
        th = {k: float(rng.uniform(a, b)) for k, (a, b) in rec["theta"].items()}
        par = nominal().replace(**th)
        te = np.linspace(0.0, t[-1], 600)
        tr = simulate(par, x_pd=x_pd, t_end=float(t[-1]), t_eval=te, model="reduced", rtol=1e-9)
        bad += tube_contains(t, lo, hi, tr.t, tr.x)
        p = cl.pack(par, qft(), x_pd)

        def f(_, y):
            dy = np.zeros(8)
            cl.reduced_rhs(0.0, y, p, dy)
            return dy

        sol = solve_ivp(f, (0.0, float(t[-1])), np.zeros(8), method="Radau", t_eval=te, rtol=1e-9,
                        atol=[1e-12, 1e-11, 1e-4, 1e-15, 1e-12, 1e-12, 1e-14, 1e-16])
        assert sol.success, sol.message
        bad += tube_contains(t, lo, hi, sol.t, sol.y.T)
    return bad


def full_radau_outside(rec: dict, x_pd: float, thetas, n_out: int = 801) -> list:
    """For each theta (name -> value, SI) a boolean array over ``n_out`` output times on [0, T]: where scipy Radau
    on Eq. 52 (rtol 1e-10, the QFT controller, nominal base otherwise) lies outside the record's stored boxes
    (the model's state order, P_1 and P_2)."""
    from scipy.integrate import solve_ivp

    from hsim.model import closed_loop as cl
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    t, lo, hi = rec["t"], rec["lo"], rec["hi"]
    te = np.linspace(0.0, float(t[-1]), n_out)
    k = np.clip(np.searchsorted(t, te, side="right") - 1, 0, len(lo) - 1)
    ctrl, out = qft(), []
    for theta in thetas:
        par = nominal().replace(**theta)
        p = cl.pack(par, ctrl, x_pd)

        def fun(_t, y, p=p):
            dy = np.empty(9)
            cl.full_rhs(_t, y, p, dy)
            return dy

        def jac(_t, y, p=p):
            J = np.empty((9, 9))
            cl.full_jac(_t, y, p, J)
            return J

        sol = solve_ivp(fun, (0.0, float(t[-1])), cl.initial_state("full", par, 3), method="Radau", rtol=1e-10,
                        atol=[1e-12, 1e-11, 1e-4, 1e-4, 1e-15, 1e-12, 1e-12, 1e-14, 1e-16], jac=jac, t_eval=te)
        assert sol.success, sol.message
        out.append(np.any((sol.y.T < lo[k]) | (sol.y.T > hi[k]), axis=1))
    return out


def head_edit(col: int, fn):
    """A ``tampered`` edit: ``rec_head[0, col]`` replaced by ``fn`` of its value."""
    def edit(f):
        h = f["rec_head"][...]
        h[0, col] = fn(h[0, col])
        f["rec_head"][...] = h
    return edit


def add_edit(name: str, index, delta: float):
    """A ``tampered`` edit: ``delta`` added to ``f[name][index]``."""
    def edit(f):
        a = f[name][...]
        a[index] += delta
        f[name][...] = a
    return edit


#: :func:`options_edit`'s value that removes an option from the recipe.
DROP = object()


def options_edit(**options):
    """A ``tampered`` edit: the recipe's ``options`` (a steps file's JSON ``recipe`` attribute) set to ``options``,
    an option given :data:`DROP` removed; the ``sector`` attribute's copy of the terminal region edited alike
    (as a careful forger would: the records' own checks must catch the edit)."""
    def edit(f):
        r = json.loads(f.attrs["recipe"])
        sec = json.loads(f.attrs["sector"])
        for k, v in options.items():
            if v is DROP:
                r["options"].pop(k, None)
            else:
                r["options"][k] = v
                if k in ("pl_frac", "half_width") and "terminal" in sec:
                    sec["terminal"][k] = v
        f.attrs["recipe"] = json.dumps(r)
        f.attrs["sector"] = json.dumps(sec)
    return edit
