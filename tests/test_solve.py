"""The generic Rodas5P solver: convergence orders, published stiff problems, effort budgets, errors."""
import numba as nb
import numpy as np
import pytest
from scipy.linalg import expm

from hsim.ode.solve import solve, solve_batch

# ---- test problems -----------------------------------------------------------


@nb.njit(cache=True)
def lin_rhs(t, y, p, dy):
    n = y.size
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += p[i * n + j] * y[j]
        dy[i] = s


@nb.njit(cache=True)
def lin_jac(t, y, p, J):
    n = y.size
    for i in range(n):
        for j in range(n):
            J[i, j] = p[i * n + j]


@nb.njit(cache=True)
def nl_rhs(t, y, p, dy):
    dy[0] = -y[0] * y[0] + y[1]
    dy[1] = -y[1]


@nb.njit(cache=True)
def nl_jac(t, y, p, J):
    J[0, 0] = -2.0 * y[0]
    J[0, 1] = 1.0
    J[1, 0] = 0.0
    J[1, 1] = -1.0


@nb.njit(cache=True)
def pr_rhs(t, y, p, dy):
    # Prothero-Robinson: y' = lam (y - sin t) + cos t, exact y = sin t
    dy[0] = p[0] * (y[0] - np.sin(t)) + np.cos(t)


@nb.njit(cache=True)
def pr_jac(t, y, p, J):
    J[0, 0] = p[0]


@nb.njit(cache=True)
def rober_rhs(t, y, p, dy):
    dy[0] = -0.04 * y[0] + 1e4 * y[1] * y[2]
    dy[2] = 3e7 * y[1] * y[1]
    dy[1] = -dy[0] - dy[2]


@nb.njit(cache=True)
def rober_jac(t, y, p, J):
    J[0, 0] = -0.04
    J[0, 1] = 1e4 * y[2]
    J[0, 2] = 1e4 * y[1]
    J[2, 0] = 0.0
    J[2, 1] = 6e7 * y[1]
    J[2, 2] = 0.0
    for j in range(3):
        J[1, j] = -J[0, j] - J[2, j]


@nb.njit(cache=True)
def hires_rhs(t, y, p, f):
    f[0] = -1.71 * y[0] + 0.43 * y[1] + 8.32 * y[2] + 0.0007
    f[1] = 1.71 * y[0] - 8.75 * y[1]
    f[2] = -10.03 * y[2] + 0.43 * y[3] + 0.035 * y[4]
    f[3] = 8.32 * y[1] + 1.71 * y[2] - 1.12 * y[3]
    f[4] = -1.745 * y[4] + 0.43 * y[5] + 0.43 * y[6]
    f[5] = -280.0 * y[5] * y[7] + 0.69 * y[3] + 1.71 * y[4] - 0.43 * y[5] + 0.69 * y[6]
    f[6] = 280.0 * y[5] * y[7] - 1.81 * y[6]
    f[7] = -f[6]


@nb.njit(cache=True)
def hires_jac(t, y, p, J):
    J[:, :] = 0.0
    J[0, 0] = -1.71
    J[0, 1] = 0.43
    J[0, 2] = 8.32
    J[1, 0] = 1.71
    J[1, 1] = -8.75
    J[2, 2] = -10.03
    J[2, 3] = 0.43
    J[2, 4] = 0.035
    J[3, 1] = 8.32
    J[3, 2] = 1.71
    J[3, 3] = -1.12
    J[4, 4] = -1.745
    J[4, 5] = 0.43
    J[4, 6] = 0.43
    J[5, 3] = 0.69
    J[5, 4] = 1.71
    J[5, 5] = -0.43 - 280.0 * y[7]
    J[5, 6] = 0.69
    J[5, 7] = -280.0 * y[5]
    J[6, 5] = 280.0 * y[7]
    J[6, 6] = -1.81
    J[6, 7] = 280.0 * y[5]
    for j in range(8):
        J[7, j] = -J[6, j]


@nb.njit(cache=True)
def stop_guard(t, y, p, counters):
    counters[0] += 1
    return 7 if y[0] < 0.5 else 0


M = np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [0.0, 0.5, -1000.0]])  # oscillatory + stiff mode
H = [0.2, 0.1, 0.05, 0.025]


def _fixed(rhs, jac, y0, T, h, **kw):
    # huge tolerances: every step is accepted, so the step size is exactly h
    return solve(rhs, jac, y0, (0.0, T), rtol=1e6, atol=1e6, first_step=h, max_step=h, **kw)


def _slope(errs):
    return np.polyfit(np.log(H), np.log(errs), 1)[0]


# ---- convergence order ---------------------------------------------------------

def test_linear_convergence_against_expm():
    y0 = np.array([1.0, 0.5, 1.0])
    exact = expm(2.0 * M) @ y0
    errs = []
    for h in H:
        s = _fixed(lin_rhs, lin_jac, y0, 2.0, h, p=M.ravel(), autonomous=True)
        assert s.stats["nsteps"] == round(2.0 / h) and s.stats["nreject"] == 0
        errs.append(np.abs(s.y[-1] - exact).max())
    # Rodas5P's stability function matches exp(z) to O(z^7) (test_tableau.py), so on a linear
    # constant-coefficient system the global error is O(h^6)
    assert abs(_slope(errs) - 6.0) <= 0.5


def test_nonlinear_convergence_order_5():
    ref = solve(nl_rhs, nl_jac, [1.0, 1.0], (0, 2), rtol=1e-13, atol=1e-15, autonomous=True).y[-1]
    errs = [np.abs(_fixed(nl_rhs, nl_jac, [1.0, 1.0], 2.0, h, autonomous=True).y[-1] - ref).max() for h in H]
    assert abs(_slope(errs) - 5.0) <= 0.5


def test_nonautonomous_convergence_order_5():
    # exercises c_i and d_i (time-derivative terms, f_t by forward difference)
    errs = [abs(_fixed(pr_rhs, pr_jac, [0.0], 2.0, h, p=np.array([-10.0])).y[-1, 0] - np.sin(2.0)) for h in H]
    assert abs(_slope(errs) - 5.0) <= 0.5


def test_dense_output_between_steps():
    # non-stiff oscillator: inside a step of size h the interpolant cannot resolve a transient
    # much faster than 1/h (the stiff mode of M), so the order is measured without it
    M2 = M[:2, :2]
    y0 = np.array([1.0, 0.5])
    errs = []
    for h in H:
        te = (np.arange(0, round(2.0 / h)) + 0.37) * h
        s = _fixed(lin_rhs, lin_jac, y0, 2.0, h, p=M2.ravel(), t_eval=te, autonomous=True)
        exact = np.array([expm(t * M2) @ y0 for t in te])
        errs.append(np.abs(s.y - exact).max())
    # 4th-order interpolant: local error O(h^5) is at most of the size of the global error
    assert _slope(errs) >= 4.5


def test_adaptive_error_tracks_tolerance():
    y0 = np.array([1.0, 0.5, 1.0])
    te = np.linspace(0, 2, 41)
    exact = np.array([expm(t * M) @ y0 for t in te])
    for rtol in (1e-4, 1e-6, 1e-8, 1e-10):
        s = solve(lin_rhs, lin_jac, y0, (0, 2), t_eval=te, p=M.ravel(), rtol=rtol, atol=rtol * 1e-3, autonomous=True)
        assert s.success
        assert np.abs(s.y - exact).max() < 20 * rtol


# ---- published stiff problems (Mazzia & Magherini, Test Set for IVP Solvers, Univ. Bari) ----

ROBER_T = 1e11
ROBER_REF = np.array([0.2083340149701255e-7, 0.8333360770334713e-13, 0.9999999791665050])
ROBER_40 = np.array([0.7158270687, 9.185534764e-6, 0.2841637457])  # Hairer & Wanner II, 10 digits
HIRES_T = 321.8122
HIRES_REF = np.array([0.7371312573325668e-3, 0.1442485726316185e-3, 0.5888729740967575e-4,
                      0.1175651343283149e-2, 0.2386356198831331e-2, 0.6238968252742796e-2,
                      0.2849998395185769e-2, 0.2850001604814231e-2])


@pytest.mark.parametrize("rtol, max_steps", [(1e-6, 500), (1e-8, 1200), (1e-10, 4000)])
def test_robertson(rtol, max_steps):
    s = solve(rober_rhs, rober_jac, [1.0, 0.0, 0.0], (0.0, ROBER_T), rtol=rtol, atol=rtol * 1e-6, autonomous=True)
    assert s.success
    rel = np.abs(s.y[-1] / ROBER_REF - 1)
    assert rel.max() < 1000 * rtol
    # effort budget (measured: 382 / 957 / 3279 steps): a regression in step control shows here
    assert s.stats["nsteps"] <= max_steps
    assert s.stats["nfev"] <= 9 * max_steps
    s40 = solve(rober_rhs, rober_jac, [1.0, 0.0, 0.0], (0.0, 40.0), rtol=rtol, atol=rtol * 1e-6, autonomous=True)
    assert np.abs(s40.y[-1] / ROBER_40 - 1).max() < max(100 * rtol, 2e-9)


@pytest.mark.parametrize("rtol, max_steps", [(1e-6, 350), (1e-8, 1300), (1e-10, 4500)])
def test_hires(rtol, max_steps):
    y0 = np.array([1, 0, 0, 0, 0, 0, 0, 0.0057])
    s = solve(hires_rhs, hires_jac, y0, (0.0, HIRES_T), rtol=rtol, atol=rtol * 1e-4, autonomous=True)
    assert s.success
    assert np.abs(s.y[-1] / HIRES_REF - 1).max() < 100 * rtol
    # measured: 295 / 1110 / 3986 steps
    assert s.stats["nsteps"] <= max_steps
    assert s.stats["njev"] == s.stats["nsteps"]
    assert s.stats["nlu"] == s.stats["nsteps"] + s.stats["nreject"]


# ---- outcomes and bad input ----------------------------------------------------

def test_status_codes():
    s = solve(rober_rhs, rober_jac, [1.0, 0.0, 0.0], (0.0, ROBER_T), rtol=1e-6, atol=1e-12, max_steps=20,
              autonomous=True)
    assert s.status == 2 and "maximum number of solver steps" in s.message and s.t_last < ROBER_T
    # guard stop: y0 decays as exp(-t) past 0.5 at t = ln 2
    A = np.array([[-1.0]])
    s = solve(lin_rhs, lin_jac, [1.0], (0.0, 5.0), t_eval=np.linspace(0, 5, 51), p=A.ravel(), rtol=1e-8,
              atol=1e-12, guard=stop_guard, autonomous=True)
    assert s.status == 3 and s.y_last[0] < 0.5 and np.log(2) <= s.t_last < 1.0
    assert s.t[-1] <= np.log(2) and np.all(np.isfinite(s.y)) and s.counters[0] >= 1


def test_batch_equals_single_calls():
    A = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    P = np.stack([A.ravel() * f for f in (0.5, 1.0, 2.0)])
    Y0 = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    te = np.linspace(0, 2, 11)
    out = solve_batch(lin_rhs, lin_jac, Y0, (0, 2), P, t_eval=te, rtol=1e-8, atol=1e-12, autonomous=True)
    for k in range(3):
        s = solve(lin_rhs, lin_jac, Y0[k], (0, 2), t_eval=te, p=P[k], rtol=1e-8, atol=1e-12, autonomous=True)
        np.testing.assert_array_equal(out["y"][k], s.y)
        assert out["status"][k] == s.status


def py_rhs(t, y, p, dy):
    dy[0] = -y[0]


@pytest.mark.parametrize("kwargs, message", [
    (dict(rtol=-1.0), r"`rtol` must be a positive finite number, got -1.0"),
    (dict(rtol=1e-20), r"`rtol` must be >= "),
    (dict(atol=[1e-9, 1e-9]), r"`atol` must be a scalar or have shape \(1,\), got shape \(2,\)"),
    (dict(atol=-1.0), r"`atol` must be finite and non-negative"),
    (dict(t_eval=[0.0, 3.0]), r"`t_eval` must lie within t_span \[0.0, 2.0\] s"),
    (dict(t_eval=[1.0, 0.5]), r"`t_eval` must be finite and non-decreasing"),
    (dict(p=[np.nan]), r"`p` must be finite"),
    (dict(max_steps=0), r"`max_steps` must be a positive integer"),
])
def test_bad_input(kwargs, message):
    base = dict(p=[-1.0])
    base.update(kwargs)
    with pytest.raises(ValueError, match=message):
        solve(lin_rhs, lin_jac, [1.0], (0.0, 2.0), **base)


def test_bad_problem():
    with pytest.raises(ValueError, match=r"`rhs` must be a numba.njit function"):
        solve(py_rhs, lin_jac, [1.0], (0.0, 1.0))
    with pytest.raises(ValueError, match=r"`y0` must be finite"):
        solve(lin_rhs, lin_jac, [np.nan], (0.0, 1.0), p=[-1.0])
    with pytest.raises(ValueError, match=r"`t_span` must be finite with t1 > t0 \[s\], got \(1.0, 0.0\)"):
        solve(lin_rhs, lin_jac, [1.0], (1.0, 0.0), p=[-1.0])


def test_layout_is_time_major_the_transpose_of_solve_ivp():
    """hsim.solve's y is (n_t, n) (row k: the state at t[k]); scipy's solve_ivp y is (n, n_t). Both within
    1e-8 of the exact solution expm(A t) y0 at rtol 1e-10, atol 1e-12 (|y| <= 1)."""
    from scipy.integrate import solve_ivp
    A = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    y0 = np.array([1.0, 0.0])
    te = np.linspace(0.0, 2.0, 11)
    s = solve(lin_rhs, lin_jac, y0, (0.0, 2.0), t_eval=te, p=A.ravel(), rtol=1e-10, atol=1e-12, autonomous=True)
    r = solve_ivp(lambda t, y: A @ y, (0.0, 2.0), y0, t_eval=te, rtol=1e-10, atol=1e-12, method="Radau")
    exact = np.stack([expm(A * t) @ y0 for t in te])            # (n_t, n)
    assert s.y.shape == exact.shape == (11, 2) and r.y.shape == (2, 11)
    np.testing.assert_allclose(s.y, exact, rtol=0, atol=1e-8)
    np.testing.assert_allclose(r.y.T, exact, rtol=0, atol=1e-8)
