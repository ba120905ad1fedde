"""The full model's terminal set (certify.steps.terminal.full_terminal, docs/steps.md Sec. 6).

Both sides of every boundary: the +-0.5 % box at 40 mm gets a set whose every condition holds exactly; the
reduced set's own level (far larger) is refused because the drift bound exceeds the band; a state box just
inside the entry band is contained and one just outside is not. The theorem itself is checked against the
full nonlinear model (Eq. 52, hsim's Rodas5P at rtol 1e-10, independent of the bound's arithmetic): from the
boundary of the set, at the corners and at random parameters of the box, in the directions that drive the
drift hardest, V decays at least at the verified rate, sigma = P_1 + P_2 - P_s - P_r moves by less than the
drift bound, and the state converges to x_p = x_pd.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from certify.roa.design import relative_box
from certify.steps import terminal as term
from hsim.model import closed_loop as cl
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, nominal
from hsim.ode.solve import solve_batch

X_PD = 0.04
BASE = nominal()
CTRL = qft()


@pytest.fixture(scope="module")
def box():
    return relative_box(0.005)


@pytest.fixture(scope="module")
def ft(box):
    return term.full_terminal(box, X_PD, base=BASE, controller=CTRL)


def _full_state(theta, e, sigma):
    """Full-model state [x_p, v_p, P1, P2, x_v, v_v, x_c] with reduced error e and P1 + P2 - Ps - Pr = sigma."""
    pl = e[2] + theta["k"] * X_PD / BASE.A
    mid = theta["Ps"] + BASE.Pr + sigma
    return np.array([X_PD + e[0], e[1], 0.5 * (mid + pl), 0.5 * (mid - pl), *e[3:]])


def _errors(Y, theta):
    """Reduced error (N, 8) and sigma (N,) of full states (N, 9)."""
    E = np.column_stack([Y[:, 0] - X_PD, Y[:, 1], Y[:, 2] - Y[:, 3] - theta["k"] * X_PD / BASE.A, Y[:, 4:]])
    return E, Y[:, 2] + Y[:, 3] - theta["Ps"] - BASE.Pr


def _from_boundary(ft, box, axes, n_dirs, n_thetas, seed, sigma0):
    """Full-model runs (hsim, rtol 1e-10, 3 s, 3001 outputs) from the boundary of ``ft``'s set: ``e^T P e = 0.999 c``
    along the extreme points of the ellipsoid in the error coordinates ``axes`` (both signs) and ``n_dirs`` random
    directions, at 8 of the box's corners and ``n_thetas`` random parameters (``seed``); the band coordinate is
    +-0.999 of the entry band (alternating sign per parameter) and ``sigma0(theta, e, band value)`` the start's
    sigma. Returns (the parameters per run, solve_batch's output, the output times)."""
    P = np.array(ft.P)
    Pinv = np.linalg.inv(P)
    c = float(ft.c)
    rng = np.random.default_rng(seed)
    dirs = []
    for i in axes:
        d = Pinv[:, i] / math.sqrt(Pinv[i, i])
        dirs += [d, -d]
    for _ in range(n_dirs):
        z = rng.standard_normal(8)
        dirs.append(np.linalg.solve(np.linalg.cholesky(P).T, z / np.linalg.norm(z)))
    thetas = [{n: box[n][b] for n, b in zip(UNCERTAIN, bits)} for bits in itertools.product((0, 1), repeat=6)][::9]
    thetas += [{n: rng.uniform(*box[n]) for n in UNCERTAIN} for _ in range(n_thetas)]
    Y0, Pp, cases = [], [], []
    for j, th in enumerate(thetas):
        for d in dirs:
            e = math.sqrt(0.999 * c) * d                         # on the boundary: e^T P e = 0.999 c
            b0 = 0.999 * float(ft.sigma_T) * (1 if j % 2 else -1)
            Y0.append(_full_state(th, e, sigma0(th, e, b0)))
            Pp.append(cl.pack(BASE.replace(**th), CTRL, X_PD))
            cases.append(th)
    t = np.linspace(0.0, 3.0, 3001)
    out = solve_batch(cl.full_rhs, cl.full_jac, np.array(Y0), (0.0, 3.0), np.array(Pp), t_eval=t, rtol=1e-10,
                      atol=1e-14, guard=cl.full_guard, specialize=True)
    assert np.all(out["status"] == 0) and np.all(out["n_out"] == t.size)
    return cases, out, t


def test_the_nominal_box_gets_an_exactly_verified_full_terminal_set(ft, box):
    assert ft.ok, ft.reason
    assert 0 < ft.c <= ft.c_reduced and ft.alpha > 0
    assert 0 < ft.drift < ft.sigma_bar and ft.sigma_T == ft.sigma_bar - ft.drift
    # the default level leaves at least half the band for entering, and is the largest such c_reduced 2^-j
    assert ft.sigma_T >= ft.sigma_bar / 2
    bigger = term.full_terminal(box, X_PD, base=BASE, controller=CTRL, level=2 * ft.c)
    assert not bigger.ok or bigger.sigma_T < bigger.sigma_bar / 2


def test_larger_levels_are_refused_by_the_band_and_by_the_drift_bound(ft, box):
    # the reduced set's own level: its ellipsoid touches the P_L face (the face that binds every quadratic
    # certificate, docs/roa.md), so no band is left for sigma
    whole = term.full_terminal(box, X_PD, base=BASE, controller=CTRL, level=ft.c_reduced)
    assert not whole.ok and "no band" in whole.reason
    quarter = term.full_terminal(box, X_PD, base=BASE, controller=CTRL, level=ft.c_reduced / 4)
    assert not quarter.ok and "drift bound" in quarter.reason
    assert quarter.drift > quarter.sigma_bar > 0
    lo = hi = _full_state({n: 0.5 * sum(box[n]) for n in UNCERTAIN}, np.zeros(8), 0.0)
    assert quarter.contains(lo, hi) == (False, math.inf)            # a refused set contains nothing


def test_contains_decides_the_entry_band_on_both_sides(ft, box):
    ps_lo = box["Ps"][0]
    theta = {n: 0.5 * sum(box[n]) for n in UNCERTAIN}
    inside, outside = [], []
    for rel in (1.0 - 1e-9, 1.0 + 1e-9):
        # P1 + P2 = Ps_lo + Pr + rel sigma_T: the box's largest sigma is rel sigma_T (at Ps = Ps_lo)
        x = _full_state(theta, np.zeros(8), 0.0)
        s = float(ft.sigma_T) * rel
        x[2] = x[3] = 0.5 * (ps_lo + BASE.Pr + s)
        x[2] += 0.5 * theta["k"] * X_PD / BASE.A
        x[3] -= 0.5 * theta["k"] * X_PD / BASE.A
        (inside if rel < 1 else outside).append(ft.contains(x, x))
    assert inside[0][0] and not outside[0][0]
    assert outside[0][1] > 1.0 >= inside[0][1] - 1e-6
    far = _full_state(theta, np.zeros(8), 0.0)
    far[0] += 2.0 * math.sqrt(float(ft.c) * np.linalg.inv(ft.P)[0, 0])   # x_p outside {V <= c}
    assert not ft.contains(far, far)[0]
    with pytest.raises(ValueError, match="lo <= hi"):
        ft.contains(far, far - 1.0)
    with pytest.raises(ValueError, match="9 states"):                    # a reduced-model box is refused
        ft.contains(far[[0, 1, 2, 4, 5, 6, 7, 8]], far[[0, 1, 2, 4, 5, 6, 7, 8]])


def test_full_model_trajectories_obey_the_theorem(ft, box):
    """From the set's boundary: V <= c exp(-2 alpha t), |sigma(t) - sigma(0)| <= drift, x_p -> x_pd."""
    P = np.array(ft.P)
    Pinv = np.linalg.inv(P)
    c, alpha, drift = float(ft.c), float(ft.alpha), float(ft.drift)
    # x_v (drives sigma), x_p, P_L: the ellipsoid's extreme points; sigma(0) = +-0.999 sigma_T
    cases, out, t = _from_boundary(ft, box, (3, 0, 2), 6, 4, 20261223, lambda th, e, s0: s0)
    worst_v, worst_s = 0.0, 0.0
    for k, th in enumerate(cases):
        E, sig = _errors(out["y"][k], th)
        V = np.einsum("ti,ij,tj->t", E, P, E)
        assert abs(V[0] / c - 0.999) < 1e-9
        worst_v = max(worst_v, float(np.max(V / (c * np.exp(-2.0 * alpha * t)))))
        worst_s = max(worst_s, float(np.max(np.abs(sig - sig[0]))))
        assert np.all(np.abs(sig) <= float(ft.sigma_bar))
        assert abs(E[-1, 0]) < 1e-3 * math.sqrt(c * Pinv[0, 0])  # x_p -> x_pd
    assert worst_v <= 1.0 + 1e-6                                 # the verified decay rate holds
    assert 0.0 < worst_s <= drift                                # sigma moves, and by less than the bound


def _rho(x_p):
    return (BASE.V02 - BASE.V01 - 2.0 * BASE.A * x_p) / (BASE.V01 + BASE.V02)


@pytest.fixture(scope="module")
def ft_psi(box):
    return term.full_terminal(box, X_PD, base=BASE, controller=CTRL, band="psi", entry_share=0.05)


def test_the_psi_band_allows_a_larger_level_on_both_sides(ft_psi, box):
    """The psi band (docs/steps.md Sec. 9.1) on the same box, step and P: its level is larger than the sigma band's
    at the same entry share (measured 32x at 40 mm), and twice that level is refused or leaves less than the share."""
    sig = term.full_terminal(box, X_PD, base=BASE, controller=CTRL, entry_share=0.05)
    assert ft_psi.ok and ft_psi.band == "psi" and sig.ok and sig.band == "sigma"
    assert ft_psi.c >= 8 * sig.c and ft_psi.sigma_T == ft_psi.sigma_bar - ft_psi.drift
    bigger = term.full_terminal(box, X_PD, base=BASE, controller=CTRL, band="psi", level=2 * ft_psi.c)
    assert not bigger.ok or bigger.sigma_T < 0.05 * bigger.sigma_bar
    with pytest.raises(ValueError, match="`band` must be one of"):
        term.full_terminal(box, X_PD, base=BASE, controller=CTRL, band="P_L")


def test_contains_bands_psi_on_both_sides(ft_psi, box):
    """A full state whose psi is just inside / outside the band: psi = sigma - rho(x_p) P_L, at the box's P_s."""
    theta = {n: 0.5 * sum(box[n]) for n in UNCERTAIN}
    pl = theta["k"] * X_PD / BASE.A
    out = []
    for rel in (1.0 - 1e-6, 1.0 + 1e-6):
        psi = float(ft_psi.sigma_T) * rel
        x = _full_state(dict(theta, Ps=box["Ps"][0]), np.zeros(8), psi + _rho(X_PD) * pl)
        lo, hi = x.copy(), x.copy()
        out.append(ft_psi.contains(lo, hi))
    assert out[0][0] and not out[1][0] and out[1][1] > 1.0


def test_full_model_trajectories_obey_the_psi_band_theorem(ft_psi, box):
    """From the boundary of S_psi (|psi| = 0.999 psi_T, V = 0.999 c): V <= c exp(-2 alpha t), |sigma| <= sigma_bar,
    |psi(t) - psi(0)| <= drift, x_p -> x_pd (full model, hsim rtol 1e-10, 3 s)."""
    ft = ft_psi
    P = np.array(ft.P)
    Pinv = np.linalg.inv(P)
    c, alpha, drift = float(ft.c), float(ft.alpha), float(ft.drift)
    # x_v and v_p (drive psi), x_p, P_L; psi(0) = +-0.999 psi_T, so sigma(0) = psi(0) + rho(x_p) P_L
    cases, out, t = _from_boundary(ft, box, (3, 1, 0, 2), 4, 3, 20261225,
                                   lambda th, e, p0: p0 + _rho(X_PD + e[0]) * (e[2] + th["k"] * X_PD / BASE.A))
    worst_v, worst_p = 0.0, 0.0
    for k, th in enumerate(cases):
        E, sig = _errors(out["y"][k], th)
        psi = sig - _rho(out["y"][k][:, 0]) * (out["y"][k][:, 2] - out["y"][k][:, 3])
        V = np.einsum("ti,ij,tj->t", E, P, E)
        assert abs(V[0] / c - 0.999) < 1e-9 and abs(abs(psi[0]) / float(ft.sigma_T) - 0.999) < 1e-6
        worst_v = max(worst_v, float(np.max(V / (c * np.exp(-2.0 * alpha * t)))))
        worst_p = max(worst_p, float(np.max(np.abs(psi - psi[0]))))
        assert np.all(np.abs(sig) <= float(ft.sigma_bar))
        assert abs(E[-1, 0]) < 1e-3 * math.sqrt(c * Pinv[0, 0])
    assert worst_v <= 1.0 + 1e-6
    assert 0.0 < worst_p <= drift


@pytest.mark.parametrize("kw, msg", [
    ({"base": BASE.replace(alpha=0.9)}, "`base.alpha` must be 1"),
    ({"base": BASE.replace(p_lam=1e5)}, "`base.p_lam` must be 0"),
    ({"entry_share": 1.0}, "`entry_share` must satisfy 0 <= entry_share < 1"),
    ({"entry_share": math.nan}, "`entry_share` must satisfy"),
    ({"level": -1.0}, "`level` must satisfy 0 < level <="),
    ({"level": math.nan}, "`level` must be a finite positive number"),
    ({"level": 1.0}, "`level` must satisfy 0 < level <= 0.000"),
])
def test_bad_input_is_refused_naming_the_field(box, kw, msg):
    args = {"base": BASE, "controller": CTRL, **kw}
    with pytest.raises(ValueError, match=msg):
        term.full_terminal(box, X_PD, **args)
