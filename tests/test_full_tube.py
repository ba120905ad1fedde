"""The full model's tube (certify.tube.full, the two-block kernel, certify.steps.full): where the answer is known.

* the interval model in the tube's coordinates (P_L, psi = sigma - rho(x_p) P_L) against
  :func:`hsim.model.closed_loop.full_rhs` / ``full_jac`` through the change of coordinates (finite
  differences of the float map, which is independent of the interval code);
* the two-block recursion on ``x' = theta A0 x`` with a neutral third state (the exact flow by ``expm``);
* a full-model tube against independent scipy Radau trajectories (rtol 1e-10) at random theta of the box,
  and a theta outside the box that leaves it;
* the exact entry test ``FullTerminal.contains_split`` on both sides of the band.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from certify.roa.design import relative_box
from certify.steps import terminal as term
from certify.tube.full import model_order_boxes
from certify.tube import engine as E
from certify.tube import full as F
from certify.tube import kernel as kern
from certify.tube import testmodels as tm
from hsim.model import closed_loop as cl
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, nominal

BASE = nominal()
CTRL = qft()
N = 9


def _z(x, params, p):
    """Full-model state -> the tube's coordinates (floats)."""
    return F.psi_of(F.to_tube(x, params.Ps, params.Pr), p)[0]


def _fz(z, th):
    pp = cl.pack(BASE.replace(**dict(zip(UNCERTAIN, th))), CTRL, 0.04)
    ol, oh = np.empty(N), np.empty(N)
    F.f_box(z, z, th, th, pp, ol, oh)
    return 0.5 * (ol + oh)


def _random_full_state(rng):
    x = np.zeros(N)
    x[0], x[1] = rng.uniform(-0.05, 0.05), rng.uniform(-0.1, 0.1)
    x[2:4] = BASE.Ps / 2 + rng.uniform(-3e6, 3e6, size=2)
    x[4], x[5] = rng.uniform(-2e-5, 2e-5), rng.uniform(-1e-3, 1e-3)
    x[6:] = 1e-3 * rng.normal(size=3)
    return x


def test_tube_coordinates_reproduce_the_full_model(rng):
    """f_box / jac_box at thin boxes (psi coordinates) against full_rhs mapped through the coordinates (a central
    difference of the float map along the flow) and central differences of f in z and theta."""
    p = cl.pack(BASE, CTRL, 0.04)
    th = np.array([getattr(BASE, n) for n in UNCERTAIN])
    Jl, Jh, Tl, Th = np.empty((N, N)), np.empty((N, N)), np.empty((N, 6)), np.empty((N, 6))
    for _ in range(30):
        x = _random_full_state(rng)
        z = _z(x, BASE, p)
        assert F.domain_ok(z, z, th, th, p)
        dy = np.empty(N)
        cl.full_rhs(0.0, x, p, dy)
        h = 1e-7
        dz = (_z(x + h * dy, BASE, p) - _z(x - h * dy, BASE, p)) / (2 * h)
        assert np.allclose(_fz(z, th), dz, rtol=1e-6, atol=1e-6 * np.abs(dz))
        F.jac_box(z, z, th, th, p, 0, Jl, Jh, Tl, Th)
        assert np.all(Jl <= Jh) and np.all(Tl <= Th)
        J, T = 0.5 * (Jl + Jh), 0.5 * (Tl + Th)
        for i in range(N):
            hi = max(abs(z[i]) * 1e-6, 1e2 if i in (2, 8) else 1e-9)
            a, b = z.copy(), z.copy()
            a[i] += hi
            b[i] -= hi
            fd = (_fz(a, th) - _fz(b, th)) / (2 * hi)
            assert np.allclose(J[:, i], fd, rtol=1e-3, atol=1e-6 * np.abs(fd).max() + 1e-12), i
        for j in range(6):
            hj = th[j] * 1e-6
            a, b = th.copy(), th.copy()
            a[j] += hj
            b[j] -= hj
            fd = (_fz(z, a) - _fz(z, b)) / (2 * hj)
            assert np.allclose(T[:, j], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max() + 1e-300), UNCERTAIN[j]
    # the rest state is theta-independent in these coordinates; the domain refuses a drop below zero
    z0 = _z(cl.initial_state("full", BASE, CTRL.order), BASE, p)
    assert np.all(z0 == 0.0)
    bad = z0.copy()
    bad[2] = BASE.Ps * 1.01                                   # P_L above P_s: dp_1 < 0 on x_v >= 0
    assert not F.domain_ok(bad, bad, th, th, p)


# ---- the two-block recursion on a linear system --------------------------------------------------------------

#: x' = theta A0 x: a damped oscillator (q [m], q' [m/s]) and a neutral third state driven by it and feeding
#: back into q'' (eigenvalues -0.51 +- 1.93 i and +0.015 1/s): no common metric contracts all three states.
A3 = np.array([[0.0, 1.0, 0.0], [-4.0, -1.0, 0.2], [0.3, 0.1, 0.0]])
X3 = np.array([1.0, 0.0, 0.0])
TWO_BLOCK = dataclasses.replace(tm.LINEAR, neutral=1)


def _flow3(theta, times):
    return np.array([expm(theta * A3 * s) @ X3 for s in times])


@pytest.fixture(scope="module")
def two_block():
    t = np.linspace(0.0, 4.0, 401)
    sol = solve_ivp(lambda _, z: np.concatenate([A3 @ z[:3], A3 @ z[3:] + A3 @ z[:3]]), (0, 4.0),
                    np.concatenate([X3, np.zeros(3)]), method="DOP853", rtol=1e-12, atol=1e-14, t_eval=t)
    X = np.ascontiguousarray(sol.y[:3].T)
    S = np.ascontiguousarray(sol.y[3:].T[:, :, None])
    X[0], S[0] = X3, 0.0
    Fd = X @ A3.T
    Sd = np.einsum("ij,kjl->kil", A3, S) + (X @ A3.T)[:, :, None]
    box = {"theta": (0.98, 1.02)}
    M1, _ = E.design_metric([0.98 * A3[:2, :2], 1.02 * A3[:2, :2]], np.ones(2), lam_lo=-2.0, iters=10)
    L = E.metric_factor(np.block([[M1, np.zeros((2, 1))], [np.zeros((1, 2)), np.eye(1)]]))
    cpl = np.empty((400, 2))
    out = E.run_kernel(TWO_BLOCK, t, X, Fd, S, Sd, np.array([1.0]), box, tm.linear_pack(A3), np.ones(3), L,
                       r_init=(0.0, 0.0), couplings=cpl)
    return t, box, out, cpl, (X, Fd, S, Sd, L)


def test_two_block_tube_contains_the_exact_flow_and_is_not_vacuous(two_block, rng):
    t, box, (st, at, lo, hi, r, lam, eps, sd), cpl, _ = two_block
    assert st == kern.OK, kern.FAIL.get(st)
    assert r.shape == (401, 2) and lam.shape == eps.shape == cpl.shape == (400, 2)
    assert np.all(lam[:, 0] < 0.0)                      # the oscillator block contracts in its metric
    assert np.all(lam[:, 1] <= 1e-12)                   # the neutral block: d x3'/d x3 = 0
    assert np.all(cpl[:, 0] > 0.0) and np.all(cpl[:, 1] > 0.0)
    tm_ = 0.5 * (t[:-1] + t[1:])
    for th in [0.98, 1.02, 1.0] + list(rng.uniform(0.98, 1.02, size=6)):
        xn, xm = _flow3(th, t), _flow3(th, tm_)
        for k in range(t.size - 1):
            for x in (xn[k], xm[k], xn[k + 1]):
                assert np.all(lo[k] - 1e-12 <= x) and np.all(x <= hi[k] + 1e-12), (th, k)
    # the other side: the flow at theta = 1.1 (outside the box) leaves the tube
    xo = _flow3(1.1, t)
    assert any(np.any(xo[k] < lo[k]) or np.any(xo[k] > hi[k]) for k in range(t.size - 1))


def test_a_two_block_model_needs_a_block_diagonal_metric_and_two_radii(two_block):
    t, box, _, _, (X, Fd, S, Sd, L) = two_block
    args = (TWO_BLOCK, t[:3], X[:3], Fd[:3], S[:3], Sd[:3], np.array([1.0]), box, tm.linear_pack(A3), np.ones(3))
    Lc = L.copy()
    Lc[2, 0] = 0.1
    with pytest.raises(ValueError, match="block diagonal"):
        E.run_kernel(*args, Lc, r_init=(0.0, 0.0))
    with pytest.raises(ValueError, match="pair"):
        E.run_kernel(*args, L, r_init=0.0)


# ---- the full model against scipy Radau ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def full_tube():
    box = relative_box(0.0025)
    t = np.linspace(0.0, 0.12, 601)
    X, Fd, S, Sd, thc, p, d, M = E.propose("full", BASE, CTRL, 0.04, t, box, jac_points=30, iters=5, metric="corners")
    st, at, lo, hi, r, lam, eps, sd = E.run_kernel("full", t, X, Fd, S, Sd, thc, box, p, d, E.metric_factor(M),
                                                   r_init=(0.0, 0.0))
    assert st == kern.OK, kern.FAIL.get(st)
    flo, fhi = model_order_boxes(lo, hi, p, box, BASE.Pr)
    return box, t, flo, fhi


def _radau(theta):
    from hsim.simulation import default_atol

    params = BASE.replace(**theta)
    p = cl.pack(params, CTRL, 0.04)
    atol = default_atol("full", CTRL, 1e-10)

    def fun(_t, y):
        dy = np.empty(N)
        cl.full_rhs(_t, y, p, dy)
        return dy

    def jac(_t, y):
        J = np.empty((N, N))
        cl.full_jac(_t, y, p, J)
        return J

    return fun, jac, cl.initial_state("full", params, CTRL.order), atol


def test_full_tube_contains_independent_radau_trajectories_and_not_a_theta_outside(full_tube):
    box, t, lo, hi = full_tube
    te = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])]))
    rng = np.random.default_rng(20261223)
    thetas = [{n: float(rng.uniform(*box[n])) for n in UNCERTAIN} for _ in range(4)]
    thetas.append({n: box[n][1] for n in UNCERTAIN})
    for theta in thetas:
        fun, jac, y0, atol = _radau(theta)
        sol = solve_ivp(fun, (0.0, float(t[-1])), y0, method="Radau", rtol=1e-10, atol=atol, jac=jac, t_eval=te)
        assert sol.status == 0, sol.message
        Y, tol = sol.y.T, 1e3 * atol
        for k in range(t.size - 1):
            for y in Y[2 * k:2 * k + 3]:
                assert np.all(lo[k] - tol <= y) and np.all(y <= hi[k] + tol), (theta, k)
    outside = {n: 0.5 * sum(box[n]) for n in UNCERTAIN}
    outside["Ps"] = box["Ps"][1] * 1.02                 # 2 % above the box: its step is not in the tube
    fun, jac, y0, atol = _radau(outside)
    sol = solve_ivp(fun, (0.0, float(t[-1])), y0, method="Radau", rtol=1e-10, atol=atol, jac=jac, t_eval=te)
    Y = sol.y.T
    assert any(np.any(Y[2 * k] < lo[k]) or np.any(Y[2 * k] > hi[k]) for k in range(t.size - 1))


# ---- the exact entry test ------------------------------------------------------------------------------------

def test_contains_split_decides_the_band_on_both_sides_and_agrees_with_contains():
    box = relative_box(0.005)
    ft = term.full_terminal(box, 0.04, base=BASE, controller=CTRL)
    assert ft.ok, ft.reason
    k = 0.5 * sum(box["k"])
    e = np.array([0.04, 0.0, k * 0.04 / BASE.A, 0, 0, 0, 0, 0])
    sT = float(ft.sigma_T)
    assert ft.contains_split(e, e, -sT * (1 - 1e-9), sT * (1 - 1e-9))[0]
    assert not ft.contains_split(e, e, -sT * (1 - 1e-9), sT * (1 + 1e-9))[0]
    far = e.copy()
    far[0] += 2.0 * math.sqrt(float(ft.c) * np.linalg.inv(ft.P)[0, 0])
    assert not ft.contains_split(far, far, 0.0, 0.0)[0]
    ps = box["Ps"][0]
    x = np.array([0.04, 0.0, 0.5 * (ps + BASE.Pr + e[2]), 0.5 * (ps + BASE.Pr - e[2]), 0, 0, 0, 0, 0])
    s_lo, s_hi = 0.0, float(box["Ps"][1] - box["Ps"][0])   # the sigma range of that full box over P_s
    assert ft.contains(x, x)[0] == ft.contains_split(e, e, -s_hi, s_lo)[0] is True
    with pytest.raises(ValueError, match="reduced-model state boxes"):
        ft.contains_split(x, x, 0.0, 0.0)


@pytest.mark.parametrize("box, x_pd, message", [
    ({"Ps": (1.8e7, 1.7e7)}, 0.02, "range of `Ps` must have lo <= hi [Pa], got [18000000.0, 17000000.0]"),
    ({"beta": (float("nan"), 7e8)}, 0.02, "range of `beta` must be finite"),
    ({"Ps": (1.7e7, 1.72e7)}, 0.5, "x_pd = 0.5 m must lie inside the stroke"),
    ({"Ps": (1.7e7, 1.72e7)}, float("nan"), "`steps` must be finite positive positions x_pd [m], got nan"),
])
def test_certify_full_box_rejects_bad_input_by_name(box, x_pd, message):
    from certify.steps.full import certify_full_box

    with pytest.raises(ValueError) as err:
        certify_full_box(box, x_pd, base=BASE, controller=CTRL)
    assert message in str(err.value)
