"""The rigorous tube engine (certify.tube) on problems whose answer is known independently.

Sources of truth, per section:

* interval primitives (:mod:`certify.tube.interval`): exact rational arithmetic (``fractions.Fraction``:
  every finite float is a rational) for + - * / and squares; square roots by squaring the bounds exactly;
  ``exp`` by python-flint ``arb`` balls at 256 bits; positive definiteness by an exact LDL^T in Fraction
  (all pivots > 0) or an exact witness ``v^T A v <= 0``;
* ``x' = theta A0 x`` (a damped oscillator, :data:`certify.tube.testmodels.LINEAR`): the flow
  ``scipy.linalg.expm(theta A0 t) x0`` (float, relative error ~1e-15: a 1e-12 allowance is stated where used);
* the logistic equation (:data:`certify.tube.testmodels.LOGISTIC`): its closed form
  ``x(t) = 1 / (1 + (1/x0 - 1) exp(-theta t))`` and the crossing time of ``x = 1/2``, ``t* = ln(1/x0 - 1) / theta``;
* the reduced hydraulic loop (:func:`certify.tube.engine.reach`): scipy ``solve_ivp(method="Radau")`` at
  rtol 1e-10 with hsim's per-state scales times 1e-10 as atol, an integrator independent of hsim's Rodas5P.

The centers, sensitivities and metrics given to the kernel are float *proposals* (scipy DOP853 at rtol 1e-12,
closed forms, cvxpy); the kernel trusts none of them, which one test checks by corrupting the center.
The tightness bounds (ratios of the tube's width to the true spread) are measured values with a margin,
stated next to each; they guard against a regression to a valid but useless tube.
"""
from __future__ import annotations

import math
from fractions import Fraction

import flint
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from certify.tube import interval as iv
from certify.tube import kernel as kern
from certify.tube import testmodels as tm
from certify.tube.engine import design_metric, metric_factor, run_kernel

INF = math.inf


def _tube(model, t, X, F, S, Sd, thc, box, p, d, M, pieces=None):
    """run_kernel with the metric M (its float Cholesky factor L defines the norm: M = L L^T exactly)."""
    st, at, lo, hi, r, lam, eps, sd = run_kernel(model, t, X, F, S, Sd, np.asarray(thc, dtype=float), box, p,
                                                 np.asarray(d, dtype=float), metric_factor(M), pieces=pieces)
    return {"status": st, "failed_at": at, "lo": lo, "hi": hi, "r": r, "lam": lam, "eps": eps, "sd": sd}


# ---------------------------------------------------------------------------
# interval primitives against exact rational arithmetic
# ---------------------------------------------------------------------------

_DBL_MAX = float(np.finfo(np.float64).max)
_SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.1, -1.0 / 3.0, 5e-324, -5e-324, 2.2250738585072014e-308, _DBL_MAX, -_DBL_MAX,
            1e154, -1e-160]


def _random_float(rng):
    """Mixed sign; |x| = m 2^e with e subnormal/tiny, moderate, wide or huge (m uniform in [1, 2))."""
    e = int(rng.choice([rng.integers(-1074, -1000), rng.integers(-60, 61), rng.integers(-300, 301),
                        rng.integers(990, 1023)]))
    x = math.ldexp(float(rng.uniform(1.0, 2.0)), e)
    return -x if rng.random() < 0.5 else x


def _random_interval(rng):
    """[a, b] (a <= b): thin, straddling 0, narrow (a few ulps to 1e-3 relative) or two unrelated floats."""
    kind = rng.integers(4)
    a = _random_float(rng) if rng.random() > 0.05 else float(rng.choice(_SPECIAL))
    if kind == 0:
        return a, a
    if kind == 1:
        return -abs(a), abs(_random_float(rng))
    if kind == 2:
        b = a + abs(a) * float(rng.choice([1e-15, 1e-9, 1e-3]))
        b = b if math.isfinite(b) else a
        return (a, b) if a <= b else (b, a)
    b = _random_float(rng)
    return (a, b) if a <= b else (b, a)


def _encloses(lo, hi, exact_values) -> bool:
    """[lo, hi] (floats, maybe infinite) contains every exact rational value."""
    if math.isnan(lo) or math.isnan(hi) or not lo <= hi:
        return False
    for v in exact_values:
        if not (lo == -INF or (lo != INF and Fraction(lo) <= v)):
            return False
        if not (hi == INF or (hi != -INF and v <= Fraction(hi))):
            return False
    return True


def _one_ulp_out(lo, hi) -> bool:
    """For a thin operation with a finite result r: lo = r - 1 ulp, hi = r + 1 ulp exactly."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return True
    return float(np.nextafter(np.nextafter(lo, INF), INF)) == hi


def _cases(rng, n=2500):
    out = [((a, a), (b, b)) for a in _SPECIAL for b in _SPECIAL]
    out += [(_random_interval(rng), _random_interval(rng)) for _ in range(n)]
    return out


def test_iadd_isub_enclose_the_exact_result(rng):
    for (al, ah), (bl, bh) in _cases(rng):
        A = (Fraction(al), Fraction(ah))
        B = (Fraction(bl), Fraction(bh))
        lo, hi = iv.iadd(al, ah, bl, bh)
        assert _encloses(lo, hi, [A[0] + B[0], A[1] + B[1]]), ("iadd", al, ah, bl, bh, lo, hi)
        lo2, hi2 = iv.isub(al, ah, bl, bh)
        assert _encloses(lo2, hi2, [A[0] - B[1], A[1] - B[0]]), ("isub", al, ah, bl, bh, lo2, hi2)
        if al == ah and bl == bh:
            assert _one_ulp_out(lo, hi) and _one_ulp_out(lo2, hi2), (al, bl, lo, hi, lo2, hi2)


def test_imul_encloses_the_exact_range(rng):
    """x y is bilinear: its range over a box is the hull of the four corner products (all checked exactly)."""
    for (al, ah), (bl, bh) in _cases(rng):
        corners = [Fraction(a) * Fraction(b) for a in (al, ah) for b in (bl, bh)]
        lo, hi = iv.imul(al, ah, bl, bh)
        assert _encloses(lo, hi, corners), ("imul", al, ah, bl, bh, lo, hi)
        if al == ah and bl == bh:
            assert _one_ulp_out(lo, hi), (al, bl, lo, hi)


def test_idiv_encloses_the_exact_range_and_is_unbounded_across_zero(rng):
    """x / y is monotone in each argument on a box with 0 outside [bl, bh]: the corners bound it."""
    n_regular = 0
    for (al, ah), (bl, bh) in _cases(rng):
        lo, hi = iv.idiv(al, ah, bl, bh)
        if bl <= 0.0 <= bh:
            assert (lo, hi) == (-INF, INF), (al, ah, bl, bh, lo, hi)
            continue
        n_regular += 1
        corners = [Fraction(a) / Fraction(b) for a in (al, ah) for b in (bl, bh)]
        assert _encloses(lo, hi, corners), ("idiv", al, ah, bl, bh, lo, hi)
        if al == ah and bl == bh:
            assert _one_ulp_out(lo, hi), (al, bl, lo, hi)
    assert n_regular > 1000


def test_isq_and_isqrt_enclose_the_exact_result(rng):
    for (al, ah), _ in _cases(rng):
        lo, hi = iv.isq(al, ah)
        exact = [Fraction(al) ** 2, Fraction(ah) ** 2] + ([Fraction(0)] if al <= 0.0 <= ah else [])
        assert _encloses(lo, hi, exact), ("isq", al, ah, lo, hi)
        assert lo >= 0.0          # a square's lower bound is clamped at 0 (down(0) of an underflow would dip below)
        if al == ah:
            assert _one_ulp_out(lo, hi) or lo == 0.0
        # sqrt on the nonnegative part: lo^2 <= al and ah <= hi^2, exactly (sqrt is monotone)
        sl, sh = abs(al), abs(ah)
        sl, sh = min(sl, sh), max(sl, sh)
        rl, rh = iv.isqrt(sl, sh)
        assert 0.0 <= rl <= rh, (sl, sh, rl, rh)
        assert Fraction(rl) ** 2 <= Fraction(sl) and Fraction(sh) <= Fraction(rh) ** 2, (sl, sh, rl, rh)
    for al in (-1e-300, -1.0, -5e-324):
        assert all(math.isnan(v) for v in iv.isqrt(al, 1.0))


def test_exp_upper_bounds_exp_on_its_range():
    """exp_upper(x) >= exp(x) proved with an arb ball of exp(x) at 256 bits (arb(float) is exact), and it is
    at most exp(x) + x^2 for |x| <= 0.1 (Taylor: 1/(1-x) - e^x <= x^2/2 + x^3/(1-x); e^x - (1+x+x^2/2) >= -|x|^3/6)."""
    old = flint.ctx.prec
    flint.ctx.prec = 256
    try:
        rng = np.random.default_rng(7)
        xs = list(np.linspace(-0.5, 0.5, 2001)) + list(rng.uniform(-0.5, 0.5, 500))
        xs += [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e-17, -1e-17, 0.5, -0.5,
               float(np.nextafter(0.5, 0.0)), float(np.nextafter(-0.5, 0.0))]
        for x in xs:
            x = float(x)
            u = iv.exp_upper(x)
            e = flint.arb(x).exp()
            assert flint.arb(u) >= e, (x, u, e)
            if abs(x) <= 0.1:
                assert flint.arb(u) <= e + flint.arb(x) ** 2 + flint.arb(1e-15), (x, u)
    finally:
        flint.ctx.prec = old
    for x in (float(np.nextafter(0.5, 1.0)), -0.6, 2.0, math.nan, INF):
        assert math.isnan(iv.exp_upper(x)), x


def test_mat_vec_encloses_the_exact_range(rng):
    """Row i of A x is a sum of independent bilinear terms a_ij x_j: its exact range is the sum of the
    corner hulls of the terms (computed in Fraction)."""
    for _ in range(200):
        n, m = 3, 4
        Al = rng.normal(size=(n, m)) * 10.0 ** rng.integers(-3, 4)
        Ah = Al + np.abs(rng.normal(size=(n, m))) * rng.choice([0.0, 1e-12, 1e-3, 1.0])
        xl = rng.normal(size=m)
        xh = xl + np.abs(rng.normal(size=m)) * rng.choice([0.0, 1e-9, 1.0])
        yl = np.empty(n)
        yh = np.empty(n)
        iv.mat_vec(Al, Ah, xl, xh, yl, yh)
        for i in range(n):
            lo_ex = Fraction(0)
            hi_ex = Fraction(0)
            for j in range(m):
                c = [Fraction(float(a)) * Fraction(float(x)) for a in (Al[i, j], Ah[i, j]) for x in (xl[j], xh[j])]
                lo_ex += min(c)
                hi_ex += max(c)
            assert _encloses(float(yl[i]), float(yh[i]), [lo_ex, hi_ex])


def _exact_pd(A) -> bool:
    """Positive definiteness of a float symmetric matrix, exactly: LDL^T in Fraction, all pivots > 0."""
    n = A.shape[0]
    a = [[Fraction(float(A[i, j])) for j in range(n)] for i in range(n)]
    for k in range(n):
        if a[k][k] <= 0:
            return False
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            for j in range(k + 1, n):
                a[i][j] -= f * a[k][j]
    return True


def _exact_quadratic_form(A, v) -> Fraction:
    vf = [Fraction(float(x)) for x in v]
    n = A.shape[0]
    return sum(vf[i] * Fraction(float(A[i, j])) * vf[j] for i in range(n) for j in range(n))


@pytest.mark.parametrize("n", [2, 4, 6])
def test_cholesky_pd_both_sides(n, rng):
    B = rng.normal(size=(n, n))
    A = B @ B.T + 0.5 * np.eye(n)
    A = 0.5 * (A + A.T)
    assert _exact_pd(A)
    assert iv.cholesky_pd(A, A)
    # a thin neighbourhood: every |E_ij| <= 1e-9 has |E|_2 <= n 1e-9 < lambda_min(A) (>= 0.5): all PD
    assert iv.cholesky_pd(A - 1e-9, A + 1e-9)
    # shifted past its smallest eigenvalue: an exact witness v^T A' v < 0 proves A' is not PD
    w, V = np.linalg.eigh(A)
    As = A - (w[0] + 1e-6) * np.eye(n)
    assert _exact_quadratic_form(As, V[:, 0]) < 0
    assert not iv.cholesky_pd(As, As)
    # an exactly singular PSD matrix (integer C C^T of rank n-1) and any interval matrix containing it
    C = rng.integers(-3, 4, size=(n, n - 1)).astype(float)
    Sg = C @ C.T                                   # integers: exact in float; rank <= n - 1
    assert not _exact_pd(Sg)
    assert not iv.cholesky_pd(Sg, Sg)
    Ap = Sg + 1e-2 * np.eye(n)
    assert _exact_pd(Ap) and iv.cholesky_pd(Ap, Ap)
    assert not iv.cholesky_pd(np.minimum(Sg, Ap), np.maximum(Sg, Ap))   # the hull contains Sg
    assert not iv.cholesky_pd(Sg - 1e-12, Sg + 1e-12)


# ---------------------------------------------------------------------------
# x' = theta A0 x: the exact flow expm(theta A0 t) x0
# ---------------------------------------------------------------------------

#: damped oscillator q'' + 2 zeta omega q' + omega^2 q = 0, omega = 2 rad/s, zeta = 0.25: A0 Hurwitz
#: (eigenvalues -0.5 +- 1.94 i 1/s), states (q [m], q' [m/s]), from q = 1 m at rest; theta scales time.
A0 = tm.damped_oscillator(2.0, 0.25)
X0_LIN = np.array([1.0, 0.0])
T_LIN, K_LIN = 5.0, 500


def _linear_center(thc, t):
    """Float center at theta_c (DOP853, rtol 1e-12) with the variational equation S' = thc A0 S + A0 x."""
    def rhs(_, z):
        x, s = z[:2], z[2:]
        return np.concatenate([thc * A0 @ x, thc * A0 @ s + A0 @ x])

    sol = solve_ivp(rhs, (t[0], t[-1]), np.concatenate([X0_LIN, [0.0, 0.0]]), method="DOP853", rtol=1e-12,
                    atol=1e-14, t_eval=t)
    assert sol.status == 0
    X = np.ascontiguousarray(sol.y[:2].T)
    S = np.ascontiguousarray(sol.y[2:].T[:, :, None])
    X[0] = X0_LIN                    # exact initial state
    S[0] = 0.0                       # x(0) does not depend on theta
    F = X @ (thc * A0).T
    Sd = np.einsum("ij,kjl->kil", thc * A0, S) + (X @ A0.T)[:, :, None]
    return X, F, S, Sd


def _linear_tube(rel, metric="designed", corrupt=False, pieces=None):
    box = {"theta": (1.0 - rel, 1.0 + rel)}
    t = np.linspace(0.0, T_LIN, K_LIN + 1)
    X, F, S, Sd = _linear_center(1.0, t)
    if corrupt:   # a bad center (nodes off by 1e-3, sensitivities 20 % off): still data, never trusted
        r = np.random.default_rng(3)
        X[1:] += 1e-3 * r.standard_normal(X[1:].shape)
        S[1:] *= 1.2
        F += 1e-2 * r.standard_normal(F.shape)
    d = np.ones(2)
    if metric == "designed":
        M, _ = design_metric([box["theta"][0] * A0, box["theta"][1] * A0], d, lam_lo=-2.0, iters=10)
    else:
        M = np.eye(2)
    return t, box, _tube(tm.LINEAR, t, X, F, S, Sd, [1.0], box, tm.linear_pack(A0), d, M, pieces=pieces)


def _flow(theta, times):
    """expm(theta A0 t) x0 on a uniform grid ``times``: expm at the first time, then powers of the one-step
    propagator expm(theta A0 dt) (the semigroup property; the float products add ~1e-16 per step, so
    < 1e-13 over these <= 1001 steps, inside the 1e-12 allowance of the checks)."""
    times = np.asarray(times, dtype=float)
    x = expm(theta * A0 * times[0]) @ X0_LIN
    out = [x]
    if times.size > 1:
        dt = times[1] - times[0]
        assert np.allclose(np.diff(times), dt, rtol=1e-9, atol=0.0)
        P = expm(theta * A0 * dt)
        for _ in range(times.size - 1):
            x = P @ x
            out.append(x)
    return np.array(out)


def _check_inside(t, lo, hi, truth, tol):
    """truth(times) -> (len(times), n): inside segment k's box at t_k, the midpoint and t_k+1."""
    K = t.size - 1
    tm_ = 0.5 * (t[:-1] + t[1:])
    x_nodes = truth(t)
    x_mid = truth(tm_)
    worst = math.inf
    for k in range(K):
        for x in (x_nodes[k], x_mid[k], x_nodes[k + 1]):
            margin = min(np.min(x - lo[k]), np.min(hi[k] - x))
            worst = min(worst, margin)
            assert np.all(lo[k] - tol <= x) and np.all(x <= hi[k] + tol), (k, t[k], lo[k], x, hi[k])
    return worst


@pytest.fixture(scope="module")
def linear_tube():
    return _linear_tube(0.1)


def test_linear_tube_contains_the_exact_flow(linear_tube, rng):
    t, box, tb = linear_tube
    assert tb["status"] == kern.OK, kern.FAIL.get(tb["status"])
    assert np.all(tb["lam"] < 0.0)     # a certified contraction rate with the designed metric
    thetas = [box["theta"][0], box["theta"][1], 1.0] + list(rng.uniform(*box["theta"], size=10))
    for th in thetas:
        # 1e-12: allowance for expm's float error (|x| <= 1 m, relative error ~1e-15)
        _check_inside(t, tb["lo"], tb["hi"], lambda s, th=th: _flow(th, s), 1e-12)


@pytest.mark.parametrize("pieces", [2, 3])
def test_linear_tube_on_a_defect_grid_contains_the_exact_flow_and_is_not_wider(linear_tube, pieces, rng):
    """The defect bounded sub-box by sub-box (each around its own center): still an enclosure of the exact
    flow at both ends, the center and random theta, and no wider than the one-box tube (the remainder of each
    sub-box's mean-value form is narrower; the sub-box centers' own defects are the true second-order ones)."""
    t, box, tb1 = linear_tube
    _, _, tb = _linear_tube(0.1, pieces=(pieces,))
    assert tb["status"] == kern.OK, kern.FAIL.get(tb["status"])
    for th in [box["theta"][0], box["theta"][1], 1.0] + list(rng.uniform(*box["theta"], size=10)):
        _check_inside(t, tb["lo"], tb["hi"], lambda s, th=th: _flow(th, s), 1e-12)
    assert np.max(tb["eps"]) <= np.max(tb1["eps"])
    assert np.all(tb["hi"] - tb["lo"] <= (tb1["hi"] - tb1["lo"]) * (1 + 1e-12))


def test_defect_grid_is_validated():
    from certify.tube.engine import check_pieces

    lo, hi = np.array([1.0, 2.0]), np.array([2.0, 2.0])
    assert check_pieces(None, lo, hi).tolist() == [1, 1]
    assert check_pieces((3, 1), lo, hi).tolist() == [3, 1]
    for bad, rule in [((2,), "2 integers"), ((0, 1), "1..16"), ((True, 1), "1..16"), ((2.0, 1), "1..16"),
                      ((17, 1), "1..16"), ((1, 2), "degenerate side")]:
        with pytest.raises(ValueError, match=rule):
            check_pieces(bad, lo, hi)
    with pytest.raises(ValueError, match="at most 4096 sub-boxes"):
        check_pieces((16,) * 4, np.zeros(4), np.ones(4))


def _linear_cells_tube(rel, m, data=None):
    """The linear tube as a piecewise family: ``m`` cells of the box, each with its own center at its midpoint
    (``data(c)`` -> the center of cell c instead: any floats)."""
    from certify.tube.engine import cell_grid

    box = {"theta": (1.0 - rel, 1.0 + rel)}
    t = np.linspace(0.0, T_LIN, K_LIN + 1)
    lo, hi = cell_grid((m,), np.array([box["theta"][0]]), np.array([box["theta"][1]]))
    thc = 0.5 * (lo + hi)
    parts = [_linear_center(float(thc[c, 0]), t) if data is None else data(c) for c in range(m)]
    X, F, S, Sd = (np.array([pt[i] for pt in parts]) for i in range(4))
    d = np.ones(2)
    M, _ = design_metric([box["theta"][0] * A0, box["theta"][1] * A0], d, lam_lo=-2.0, iters=10)
    st, at, tlo, thi, r, lam, eps, sd = run_kernel(tm.LINEAR, t, X, F, S, Sd, thc, box, tm.linear_pack(A0), d,
                                                   metric_factor(M), cells=(m,))
    return t, box, {"status": st, "lo": tlo, "hi": thi, "eps": eps, "r": r}, (lo, hi)


def test_cell_grid_tiles_the_box():
    from certify.tube.engine import cell_grid

    tl, th = np.array([0.1, 2.0, -1.0]), np.array([0.7, 2.0, 3.0])
    lo, hi = cell_grid((3, 1, 2), tl, th)
    assert lo.shape == (6, 3)
    # cell c at grid index (c % 3, c // 3 % 1, c // 3): shared float edges, the box's own ends
    assert np.array_equal(lo[:3, 0], [0.1, 0.1 + 0.6 * (1 / 3), 0.1 + 0.6 * (2 / 3)])
    assert np.array_equal(hi[:3, 0], [lo[1, 0], lo[2, 0], 0.7])
    assert np.all(lo[:, 1] == 2.0) and np.all(hi[:, 1] == 2.0)
    assert np.array_equal(lo[:, 2], [-1.0] * 3 + [1.0] * 3) and np.array_equal(hi[:, 2], [1.0] * 3 + [3.0] * 3)
    with pytest.raises(ValueError, match="degenerate side"):
        cell_grid((1, 2, 1), tl, th)


def test_linear_tube_with_cells_contains_the_exact_flow_and_is_tighter(linear_tube, rng):
    """A piecewise family (4 cells, each with its own center): an enclosure of the exact flow at every cell
    edge and random theta, with a defect bound far below the one-center family's (second order in the cell's
    width: 1/16 of it for a quadratic error; measured 0.068 of the one-box bound) and a tube no wider."""
    t, box, tb1 = linear_tube
    t, box, tb, (lo, hi) = _linear_cells_tube(0.1, 4)
    assert tb["status"] == kern.OK, kern.FAIL.get(tb["status"])
    edges = sorted(set(lo[:, 0]) | set(hi[:, 0]))
    for th in edges + list(rng.uniform(*box["theta"], size=10)):
        _check_inside(t, tb["lo"], tb["hi"], lambda s, th=th: _flow(th, s), 1e-12)
    assert np.max(tb["eps"]) <= 0.1 * np.max(tb1["eps"])
    assert np.all(tb["hi"] - tb["lo"] <= (tb1["hi"] - tb1["lo"]) * (1 + 1e-12))


def test_cells_data_is_not_trusted():
    """Each cell's center is data: give every cell the center of cell 0 (wrong for the other three) and the
    tube is wider but still contains the exact flow of every cell's parameters."""
    t = np.linspace(0.0, T_LIN, K_LIN + 1)
    c0 = _linear_center(0.9 + 0.025, t)
    t, box, tb, (lo, hi) = _linear_cells_tube(0.1, 4, data=lambda c: c0)
    _, _, good, _ = _linear_cells_tube(0.1, 4)
    assert tb["status"] == kern.OK, kern.FAIL.get(tb["status"])
    assert np.max(tb["eps"]) > 10 * np.max(good["eps"])
    for th in (0.9, 0.95, 1.0, 1.05, 1.1):
        _check_inside(t, tb["lo"], tb["hi"], lambda s, th=th: _flow(th, s), 1e-12)


def test_cells_are_validated():
    t = np.linspace(0.0, T_LIN, K_LIN + 1)
    X, F, S, Sd = _linear_center(1.0, t)
    box = {"theta": (0.9, 1.1)}
    args = (tm.LINEAR, t, X[None], F[None], S[None], Sd[None], np.array([[1.0]]), box, tm.linear_pack(A0), np.ones(2),
            np.eye(2))
    with pytest.raises(ValueError, match=r"\(2, K\+1, n\)"):      # one center for two cells
        run_kernel(*args, cells=(2,))
    with pytest.raises(ValueError, match="1..16"):
        run_kernel(*args, cells=(0,))
    with pytest.raises(ValueError, match="finite"):
        run_kernel(*args[:6], np.array([[np.nan]]), *args[7:], cells=(1,))


@pytest.mark.parametrize("rel, max_ratio", [(0.1, 9.0), (0.01, 2.5)])
def test_linear_tube_is_tight(rel, max_ratio):
    """Final-segment width / the true hull over that segment (theta on a 101-point grid, 11 times).
    The excess is second order in the box (the family is first order in theta), so the ratio tends to 1
    as the box shrinks (the rest: the ball of the remainder, bounded with a contraction rate below the true
    decay rate). Measured (q, q'): 7.1 / 3.4 at +-10 %, 1.86 / 1.23 at +-1 %; bounds with margin."""
    t, box, tb = _linear_tube(rel)
    assert tb["status"] == kern.OK
    ths = np.linspace(*box["theta"], 101)
    xs = np.concatenate([_flow(th, np.linspace(t[-2], t[-1], 11)) for th in ths])
    spread = xs.max(axis=0) - xs.min(axis=0)
    ratio = (tb["hi"][-1] - tb["lo"][-1]) / spread
    assert np.all(ratio >= 1.0) and np.all(ratio <= max_ratio), ratio


def test_linear_tube_with_a_poor_center_or_metric_is_wide_but_valid(linear_tube, rng):
    """The center and the metric are proposals: a corrupted center or the identity metric (not contracting
    for this system) give wider tubes that still contain every exact flow."""
    _, box, good = linear_tube
    for kw in ({"corrupt": True}, {"metric": "identity"}):
        t, box, tb = _linear_tube(0.1, **kw)
        assert tb["status"] == kern.OK, (kw, kern.FAIL.get(tb["status"]))
        assert np.all(tb["hi"][-1] - tb["lo"][-1] > good["hi"][-1] - good["lo"][-1]), kw
        for th in [box["theta"][0], box["theta"][1]] + list(rng.uniform(*box["theta"], size=4)):
            _check_inside(t, tb["lo"], tb["hi"], lambda s, th=th: _flow(th, s), 1e-12)


# ---------------------------------------------------------------------------
# logistic x' = theta x (1 - x): closed form
# ---------------------------------------------------------------------------

X0_LOG, THC_LOG, BOX_LOG = 0.1, 2.0, {"theta": (1.9, 2.1)}
T_LOG, K_LOG = 6.0, 600


def _logistic_tube(x_max=INF):
    t = np.linspace(0.0, T_LOG, K_LOG + 1)
    X = tm.logistic_exact(t, THC_LOG, X0_LOG)[:, None]
    S = tm.logistic_sens(t, THC_LOG, X0_LOG)[:, None, None]
    X[0] = X0_LOG
    S[0] = 0.0
    F = THC_LOG * X * (1.0 - X)
    # d/dt (t x (1 - x)) = x (1 - x) + t (1 - 2 x) x'
    Sd = (X * (1.0 - X) + t[:, None] * (1.0 - 2.0 * X) * F)[:, :, None]
    return t, _tube(tm.LOGISTIC, t, X, F, S, Sd, [THC_LOG], BOX_LOG, np.array([x_max]), np.ones(1), np.eye(1))


def test_logistic_tube_contains_the_closed_form_and_is_tight(rng):
    t, tb = _logistic_tube()
    assert tb["status"] == kern.OK, kern.FAIL.get(tb["status"])
    for th in [1.9, 2.1, 2.0] + list(rng.uniform(1.9, 2.1, size=10)):
        # 1e-13: allowance for the float evaluation of the closed form (|x| <= 1)
        _check_inside(t, tb["lo"], tb["hi"], lambda s, th=th: tm.logistic_exact(s, th, X0_LOG)[:, None], 1e-13)
    # tightness: width / true hull (theta grid of 201, 5 times per segment) on every 50th segment and the
    # last one; measured 1.05 at t = 0 rising to 1.75 at t = 6 s (1.10 at t = 1 s, near the largest spread)
    ths = np.linspace(1.9, 2.1, 201)
    for k in list(range(0, K_LOG, 50)) + [K_LOG - 1]:
        xs = np.array([tm.logistic_exact(np.linspace(t[k], t[k + 1], 5), th, X0_LOG) for th in ths])
        ratio = (tb["hi"][k, 0] - tb["lo"][k, 0]) / (xs.max() - xs.min())
        assert 1.0 <= ratio <= 2.5, (k, t[k], ratio)


def test_logistic_tube_fails_where_it_must_leave_the_domain():
    """Domain x < 1/2: the solution with theta = 2.1 reaches 1/2 at t* = ln(1/x0 - 1) / 2.1 = ln 9 / 2.1
    (closed form), so any valid tube must fail on the segment containing t* or before. Measured: on that
    very segment, [1.04, 1.05] s (t* = 1.046 s)."""
    t, tb = _logistic_tube(x_max=0.5)
    t_star = math.log(1.0 / X0_LOG - 1.0) / 2.1
    k_star = int(np.searchsorted(t, t_star, side="right")) - 1
    assert tb["status"] == kern.FAIL_DOMAIN
    k = tb["failed_at"]
    assert k <= k_star, (k, t[k], t_star)
    assert t[k] >= t_star - 0.05, (t[k], t_star)           # not much earlier than it must (tightness)
    assert np.all(np.isfinite(tb["hi"][:k])) and np.all(tb["hi"][:k, 0] < 0.5)
    assert np.all(np.isnan(tb["hi"][k:]))


# ---------------------------------------------------------------------------
# the reduced hydraulic loop against an independent integrator
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def reduced_tube():
    from certify.roa.design import relative_box
    from certify.tube.engine import reach

    box = relative_box(0.005)
    return box, reach(box, 0.04, t_end=0.3, segments=1500, jac_points=30)   # the metric of certify steps


def _radau_inside(box, tube, seed):
    """Five random theta in the box (seeded): scipy Radau (rtol 1e-10, atol = 1e-10 x hsim's state scales,
    analytic Jacobian) at every segment boundary and midpoint lies in the tube's boxes (allowance 1e3 x atol)."""
    from hsim.model import closed_loop as cl
    from hsim.model.controller import qft
    from hsim.model.params import nominal
    from hsim.simulation import default_atol

    ctrl = qft()
    atol = default_atol("reduced", ctrl, 1e-10)
    rng = np.random.default_rng(seed)
    t = tube.t
    te = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])]))
    for _ in range(5):
        theta = {nm: float(rng.uniform(*box[nm])) for nm in box}
        params = nominal().replace(**theta)
        p = cl.pack(params, ctrl, 0.04)
        y0 = cl.initial_state("reduced", params, ctrl.order)
        n = y0.size

        def fun(_t, y, p=p, n=n):
            dy = np.empty(n)
            cl.reduced_rhs(_t, y, p, dy)
            return dy

        def jac(_t, y, p=p, n=n):
            J = np.empty((n, n))
            cl.reduced_jac(_t, y, p, J)
            return J

        sol = solve_ivp(fun, (0.0, float(t[-1])), y0, method="Radau", rtol=1e-10, atol=atol, jac=jac, t_eval=te)
        assert sol.status == 0, sol.message
        Y = sol.y.T
        tol = 1e3 * atol
        for k in range(t.size - 1):
            for row in (2 * k, 2 * k + 1, 2 * k + 2):    # t_k, the midpoint, t_k+1
                y = Y[row]
                ok = np.all(tube.lo[k] - tol <= y) and np.all(y <= tube.hi[k] + tol)
                assert ok, (theta, k, te[row], tube.lo[k], y, tube.hi[k])


def test_reduced_tube_contains_independent_radau_trajectories(reduced_tube):
    """``reach(relative_box(0.005), 0.04, t_end=0.3, segments=1500)`` (~25 s, ~20 s of it the metric LMI)
    against :func:`_radau_inside`. The measured smallest margin is > 3e5 x atol in every state (and
    >= 1.6e-4 of the box width), so the integrator allowance decides nothing."""
    box, tube = reduced_tube
    assert tube.ok, tube.message
    _radau_inside(box, tube, 20261215)


def test_reduced_tube_on_a_defect_grid_is_tighter_and_still_contains_radau(reduced_tube):
    """The same center and metric, the defect bounded on the 2^6 grid of the box (each sub-box around its own
    center): the largest defect bound falls (measured: to 0.64 of the one-box bound), the tube is nowhere
    wider, and the independent Radau trajectories (other seeds) still lie inside."""
    from certify.tube.engine import reach

    box, tube = reduced_tube
    grid = reach(box, 0.04, t_end=0.3, segments=1500, metric=(tube.M, tube.d), pieces=(2,) * 6)
    assert grid.ok, grid.message
    assert np.max(grid.eps) <= 0.7 * np.max(tube.eps)
    assert np.all(grid.hi - grid.lo <= (tube.hi - tube.lo) * (1 + 1e-12))
    _radau_inside(box, grid, 20261216)


# ---------------------------------------------------------------------------
# the cutting-plane metric design (a float proposal: tested against a known optimum)
# ---------------------------------------------------------------------------

def test_float_measure_is_the_symmetric_part_eigenvalue_in_the_metric():
    """mu_M(J) = lambda_max(sym(L^T J L^-T)), M = L L^T: for M = I it is lambda_max((J + J^T) / 2), and it
    is invariant under the similarity that maps the metric to the identity (J -> L^T J L^-T, M -> I)."""
    from certify.tube.engine import float_measures

    rng = np.random.default_rng(7)
    J = rng.standard_normal((5, 4, 4))
    d = np.ones(4)
    ref = np.linalg.eigvalsh(0.5 * (J + np.swapaxes(J, 1, 2)))[:, -1]
    np.testing.assert_allclose(float_measures(J, d, np.eye(4)), ref, rtol=1e-12)
    B = rng.standard_normal((4, 4))
    M = B @ B.T + 4 * np.eye(4)
    L = np.linalg.cholesky(M)
    Jt = L.T @ J @ np.linalg.inv(L).T
    np.testing.assert_allclose(float_measures(J, d, M), float_measures(Jt, d, np.eye(4)), rtol=1e-10)


def test_cutting_planes_reach_the_known_optimal_contraction_rate():
    """Jacobians J_i = V diag(a_i) V^-1 share an eigenbasis, so the best rate over all of them is the largest
    eigenvalue max_i max(a_i) = -1 1/s (attained by M = V^-T V^-1; no metric does better, since mu_M(J) is at
    least the spectral abscissa). The working set starts from the strongly contracting ones only (rate -3):
    the LMI on them alone leaves candidates far above the rate it designed for; the cutting planes must
    find a metric within the slack of its own rate over *all* candidates, and near -1 (the back-off of
    design_metric ends at 0.8 times the bisected rate: at most -0.8, at least the optimum -1)."""
    from certify.tube.engine import design_metric, design_metric_cut, float_measures

    rng = np.random.default_rng(11)
    n = 4
    V = np.eye(n) + 0.6 * rng.standard_normal((n, n))
    Vi = np.linalg.inv(V)
    a = [np.sort(rng.uniform(-3.0, -3.0 + 2.0 * s, n)) for s in np.linspace(0.0, 1.0, 60)]
    a[-1][-1] = -1.0    # the binding eigenvalue
    Js = np.array([V @ np.diag(ai) @ Vi for ai in a])
    d = np.ones(n)
    start = [0, 1, 2]
    M0, lam0 = design_metric([Js[i] for i in start], d, lam_lo=-6.0, iters=8)
    assert float_measures(Js, d, M0).max() > lam0 + 0.5       # the start set alone misses the binding ones
    M, lam, worst, size = design_metric_cut(Js, d, start, rounds=8, add=8, iters=8, lam_lo=-6.0, re_iters=6)
    assert worst == pytest.approx(float_measures(Js, d, M).max(), rel=1e-12)
    assert worst <= lam + 0.1 * abs(lam) + 1e-9               # its own claim, over every candidate
    assert -1.0 - 1e-6 <= worst <= -0.8 + 0.05                # the optimum -1, backed off by 0.8 (bisection step)
    assert size < len(Js)                                     # a working set, not every candidate


def test_an_inherited_metric_is_taken_only_when_it_contracts_as_its_parent_did():
    """``propose(..., hint=(L, d, rate))``: on a child of a box (k_sp halved) the parent's metric is taken as is
    (no LMI: the same L, the same d) when its worst float measure over the child's candidate Jacobians is
    negative and within INHERIT_SLACK of the parent's own rate; a claimed rate it cannot match (both sides of
    that comparison), a non-contracting claim and a metric of the wrong size are refused or rejected."""
    from certify.roa.design import relative_box
    from certify.tube.engine import INHERIT_SLACK, propose
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    base, ctrl = nominal(), qft()
    box = relative_box(0.005)
    t = np.linspace(0.0, 0.3, 301)
    kw = dict(jac_points=10, iters=5, metric="extremes")
    info = {}
    *_, d0, M0 = propose("reduced", base, ctrl, 0.04, t, box, info=info, **kw)
    rate0 = info["rate"]
    assert info["inherited"] is False and rate0 < 0
    L0 = metric_factor(M0)
    lo, hi = box["ksp"]
    child = dict(box, ksp=(lo, 0.5 * (lo + hi)))
    got = {}
    *_, d1, M1 = propose("reduced", base, ctrl, 0.04, t, child, hint=(L0, d0, rate0), info=got, **kw)
    assert got["inherited"] is True and got["L"] is not L0 and np.array_equal(got["L"], L0)
    assert np.array_equal(d1, d0) and np.array_equal(M1, L0 @ L0.T)
    assert got["rate"] == rate0                    # the designer's rate travels with the metric
    mu = got["measured"]                           # the parent's metric on the child
    assert mu <= rate0 + INHERIT_SLACK * abs(rate0)
    # the boundary: the most negative claimed rate the metric still meets on the child is mu / (1 - slack);
    # a claim just above it is taken, one just below is not
    edge = mu / (1 - INHERIT_SLACK)
    for claim, taken in ((edge * (1 - 1e-9), True), (edge * (1 + 1e-9), False), (0.0, False), (float("nan"), False)):
        g = {}
        propose("reduced", base, ctrl, 0.04, t, child, hint=(L0, d0, claim), info=g, **kw)
        assert g["inherited"] is taken and g["measured"] == mu, (claim, g)
        assert taken or (g["rate"] < 0 and g["rate"] != claim)     # rejected: a metric of its own was designed
    for L_bad, d_bad in ((np.zeros_like(L0), d0), (L0, -d0)):    # no metric (M = 0), no scale: designed anew
        g = {}
        propose("reduced", base, ctrl, 0.04, t, child, hint=(L_bad, d_bad, rate0), info=g, **kw)
        assert g["inherited"] is False and not np.isfinite(g["measured"]) and g["rate"] < 0
    with pytest.raises(ValueError, match="hint"):
        propose("reduced", base, ctrl, 0.04, t, child, hint=(L0[:4, :4], d0[:4], rate0), **kw)
