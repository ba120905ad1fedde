"""CQLF LMI (certify.lmi): scaling, status handling, decay-rate bisection, realistic QFT vertices.

Small cases have analytic answers (stated next to each test). The realistic 8 x 8 sets
are the QFT closed loop of Eq. 66 with the controller of Eq. 53 (hsim.model.controller.qft),
built by the library's one closed-loop matrix (certify.model.tsmodel.premise_vertices) at the
corners of boxes of the premises g, h, k, d, m, k_sp; that matrix is checked here against
the Jacobian of the nonlinear reduced model (Eq. 11) by central differences.
"""
import math
from types import SimpleNamespace

import numpy as np
import pytest

import certify.lmi as lmi
from certify.certificate import Certificate
from certify.exact.checks import verify_cqlf
from certify.lmi import CQLFResult, certify_cqlf, scale_vertices, solve_cqlf, spectral_abscissa_bound
from certify.model.tsmodel import premise_vertices
from hsim.model.closed_loop import pack, reduced_rhs
from hsim.model.controller import qft
from hsim.model.params import nominal
from hsim.model.valve import z1, z2


def qft_vertices(ranges):
    """Eq. 66 at the corners of premise ranges (:func:`certify.model.tsmodel.premise_vertices`)."""
    return premise_vertices(ranges)


def box(center, rel):
    return (center * (1 + rel), center * (1 - rel))


#: +-0.5 % box around g = 1.0, h = 5.9e12, k = 30e3, d = 250, m = 12.3, ksp = 28e-6
BOX_RANGES = dict(g=box(1.0, 0.005), h=box(5.9e12, 0.005), k=box(30e3, 0.005), d=box(250.0, 0.005),
                  m=box(12.3, 0.005), ksp=box(28e-6, 0.005))
#: the ranges of Table 4 with the sector bounds g, h of the brief
TABLE4_RANGES = dict(g=(1.52, 0.58), h=(6.18e12, 5.89e12), k=(36e3, 20e3), d=(300.0, 200.0),
                     m=(11.4, 11.0), ksp=(30.7e-6, 25.1e-6))


@pytest.fixture(scope="module")
def box_vertices():
    return qft_vertices(BOX_RANGES)


@pytest.fixture(scope="module")
def box_result(box_vertices):
    """One feasibility solve at 5 1/s (cvxpy reference backend)."""
    return solve_cqlf(box_vertices, decay_rate=5.0)


# ---------------------------------------------------------------------------
# scaling
# ---------------------------------------------------------------------------
def test_scaling_is_powers_of_two_and_exact(box_vertices):
    At, e, k = scale_vertices(box_vertices)
    assert e.dtype.kind == "i" and isinstance(k, int)
    s = np.ldexp(1.0, e)
    # exact inverse map: A = 2^k D At D^{-1}
    np.testing.assert_array_equal(np.ldexp(At, k) * s[:, None] / s[None, :], box_vertices)
    # time scaling to the nearest power of two: max ||At||_2 in [2^-1/2, 2^1/2]
    nrm = max(np.linalg.norm(a, 2) for a in At)
    assert 2**-0.5 <= nrm <= 2**0.5
    # the raw matrices span ~1e-6 .. 1e13; the scaled ones do not
    assert np.max(np.abs(box_vertices)) > 1e12


def test_spectral_abscissa_bound_triangular():
    # eigenvalues of triangular matrices are their diagonals: max Re eig = -1 and -0.5
    V = np.array([[[-1.0, 5.0], [0.0, -3.0]], [[-0.5, 0.0], [7.0, -2.0]]])
    bound, worst = spectral_abscissa_bound(V)
    assert bound == pytest.approx(0.5, rel=1e-12) and worst == 1


# ---------------------------------------------------------------------------
# small cases with analytic answers
# ---------------------------------------------------------------------------
def test_single_vertex_decay_rate_reaches_spectral_bound():
    # A = diag(-1, -3): P = diag(p1, p2) certifies every alpha < 1 and none >= 1 (bound = 1)
    res = solve_cqlf(np.array([[[-1.0, 0.0], [0.0, -3.0]]]), bisection_tol=1e-2)
    assert isinstance(res, CQLFResult) and res.certified and res.reason == ""
    assert res.alpha_bound == pytest.approx(1.0, rel=1e-12)
    assert 1.0 - 1.01e-2 <= res.decay_rate < 1.0
    assert res.verification.ok and res.verification.decay_rate_verified
    assert verify_cqlf(res.P, [[[-1.0, 0.0], [0.0, -3.0]]], decay_rate=res.decay_rate).decay_rate_verified
    np.testing.assert_array_equal(res.P, res.P.T)
    assert res.n_solves == len(res.solve_seconds) == len(res.levels) >= 2
    assert res.solver_settings["solver"] == "CLARABEL" and res.solver_settings["tol_feas"] == 1e-8


def test_commuting_diagonal_vertices():
    # diag(-1, -3) and diag(-2, -1) share P = I; the decay rate is limited by min_rho(-abscissa) = 1
    V = np.array([[[-1.0, 0.0], [0.0, -3.0]], [[-2.0, 0.0], [0.0, -1.0]]])
    res = solve_cqlf(V, bisection_tol=1e-2)
    assert res.certified and 0.99 - 1e-12 <= res.decay_rate < 1.0


def test_fixed_decay_rate_inside_and_past_the_bound():
    A = np.array([[[-1.0, 0.0], [0.0, -3.0]]])
    ok = solve_cqlf(A, decay_rate=0.5)
    assert ok.certified and ok.decay_rate == 0.5 and ok.n_solves == 1
    # alpha = 1.5 exceeds the spectral abscissa bound 1: no P exists
    bad = solve_cqlf(A, decay_rate=1.5)
    assert bad.status == "infeasible" and not bad.certified
    assert bad.reason.startswith("solver returned infeasible at alpha=1.5")
    assert "spectral-abscissa bound" in bad.reason and math.isnan(bad.decay_rate)


def test_hurwitz_vertices_without_common_lyapunov_function():
    # A1 = [[-1, 10], [0, -1]], A2 = A1^T are Hurwitz, but (A1 + A2)/2 = [[-1, 5], [5, -1]] has the
    # eigenvalue 4 > 0; a CQLF of the vertices would be one of every convex combination.
    V = np.array([[[-1.0, 10.0], [0.0, -1.0]], [[-1.0, 0.0], [10.0, -1.0]]])
    res = solve_cqlf(V)
    assert res.status == "infeasible" and res.reason == "solver returned infeasible at alpha=0"
    assert res.alpha_bound == pytest.approx(1.0)


def test_unstable_vertex_makes_the_set_infeasible():
    # diag(0.5, -1) has the eigenvalue +0.5: no P > 0 with A^T P + P A < 0
    V = np.array([[[-1.0, 0.0], [0.0, -3.0]], [[0.5, 0.0], [0.0, -1.0]]])
    res = solve_cqlf(V)
    assert res.status == "infeasible"
    assert "vertex 1 (rho = 2) has max Re eig = 0.5 >= 0" in res.reason
    assert res.alpha_bound == pytest.approx(-0.5)


def test_direct_clarabel_backend_agrees_on_small_cases():
    A = np.array([[[-1.0, 2.0], [0.0, -3.0]], [[-2.0, 0.0], [1.0, -1.0]]])
    a = solve_cqlf(A, bisection_tol=1e-2)
    b = solve_cqlf(A, bisection_tol=1e-2, backend="clarabel")
    assert a.certified and b.certified and b.backend == "clarabel"
    assert b.decay_rate == pytest.approx(a.decay_rate, abs=1e-2 * a.alpha_bound)
    V = np.array([[[-1.0, 10.0], [0.0, -1.0]], [[-1.0, 0.0], [10.0, -1.0]]])
    assert solve_cqlf(V, backend="clarabel").status == "infeasible"


# ---------------------------------------------------------------------------
# status handling with a scripted backend
# ---------------------------------------------------------------------------
class ScriptedLMI:
    """Stand-in backend: returns scripted (status, Pt) answers level by level."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.alphas = []

    def solve(self, At, alpha_t, eps, opts):
        self.alphas.append(alpha_t)
        status, Pt = self.answers.pop(0) if len(self.answers) > 1 else self.answers[0]
        return status, Pt, {"iterations": 0, "solver_seconds": 0.0}


def _scripted(monkeypatch, answers):
    fake = ScriptedLMI(answers)
    monkeypatch.setattr(lmi, "_cvxpy_lmi", lambda r, n: fake)
    return fake


# A = -I (scaled: At = -I, k = 0, D = I): P = I certifies every alpha < 1 exactly
MINUS_I = -np.eye(2)[None]


def test_optimal_inaccurate_is_never_certified(monkeypatch):
    _scripted(monkeypatch, [("optimal_inaccurate", np.eye(2))])
    res = solve_cqlf(MINUS_I)
    assert res.status == "unverified"
    assert res.reason == "solver returned optimal_inaccurate at alpha=0"
    assert res.P is not None and res.verification is None


def test_optimal_but_exactly_failing_P_is_never_certified(monkeypatch):
    _scripted(monkeypatch, [("optimal", -np.eye(2))])         # -I is not positive definite
    res = solve_cqlf(MINUS_I)
    assert res.status == "unverified"
    assert res.reason == ("P failed exact verification at alpha=0: "
                          "P is not positive definite (pivot 1 = -1)")


def test_solver_error_is_unverified(monkeypatch):
    _scripted(monkeypatch, [("solver_error", None)])
    res = solve_cqlf(MINUS_I)
    assert res.status == "unverified" and res.reason == "solver returned solver_error at alpha=0"
    assert res.P is None


def test_bisection_keeps_the_best_exactly_verified_level(monkeypatch):
    # level alpha=0: valid P; every later level: "optimal" with a P that fails exactly
    fake = _scripted(monkeypatch, [("optimal", np.eye(2)), ("optimal", np.diag([1.0, -1.0]))])
    res = solve_cqlf(MINUS_I, bisection_tol=0.1)
    assert res.certified and res.decay_rate == 0.0
    np.testing.assert_array_equal(res.P, np.eye(2))
    assert all(lv["verified"] is False for lv in res.levels[1:])
    assert len(fake.alphas) == res.n_solves and fake.alphas[1] == 0.5   # first midpoint of [0, 1]


def test_bisection_treats_inaccurate_levels_as_failed(monkeypatch):
    _scripted(monkeypatch, [("optimal", np.eye(2)), ("optimal", np.eye(2)), ("optimal_inaccurate", np.eye(2))])
    res = solve_cqlf(MINUS_I, bisection_tol=0.1)
    # level 0.5 verified (P = I certifies alpha < 1), then every further midpoint is inaccurate
    assert res.certified and res.decay_rate == 0.5
    assert [lv["solver_status"] for lv in res.levels[:3]] == ["optimal", "optimal", "optimal_inaccurate"]


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kw, match", [
    ({"vertices": np.zeros((3, 2))}, r"`vertices` must have shape \(r, n, n\) with n >= 1, got \(3, 2\)"),
    ({"vertices": np.zeros((4, 2, 3))}, r"`vertices` must have shape \(r, n, n\) with n >= 1, got \(4, 2, 3\)"),
    ({"vertices": np.zeros((0, 2, 2))}, r"`vertices` must contain at least one vertex matrix"),
    ({"vertices": np.full((1, 2, 2), np.inf)}, r"`vertices` must be finite, got vertices\[0, 0, 0\] = inf"),
    ({"eps": 0.0}, r"`eps` must be finite and > 0, got 0.0"),
    ({"decay_rate": -1.0}, r"`decay_rate` must be None or finite and >= 0 \[1/s\], got -1.0"),
    ({"bisection_tol": -1e-3}, r"`bisection_tol` must be finite and > 0"),
    ({"max_bisection": -1}, r"`max_bisection` must be an integer >= 0, got -1"),
    ({"backend": "mosek"}, r"`backend` must be one of \('cvxpy', 'clarabel'\), got 'mosek'"),
    ({"solver_opts": {"tol_feass": 1e-9}}, r"`solver_opts` has unknown Clarabel setting\(s\) \['tol_feass'\]"),
])
def test_solve_cqlf_rejects(kw, match):
    kw = {"vertices": MINUS_I, **kw}
    with pytest.raises(ValueError, match=match):
        solve_cqlf(kw.pop("vertices"), **kw)


# ---------------------------------------------------------------------------
# realistic 8 x 8 QFT vertex sets (Eq. 66)
# ---------------------------------------------------------------------------
def test_box_is_certified_at_5_per_second(box_vertices, box_result):
    res = box_result
    assert res.certified, res.reason
    assert res.decay_rate == 5.0 and res.alpha_bound > 10.0
    v = verify_cqlf(res.P, box_vertices, decay_rate=5.0, symmetrize=False)
    assert v.ok and v.decay_rate_verified and all(v.vertex_ok)
    assert v.min_eig_P > 0 and v.max_vertex_eig < 0
    assert res.scaling["exact_similarity"] and res.scaling["time_exponent"] == 11
    assert res.eps == lmi.DEFAULT_EPS


def test_box_P_perturbed_past_boundary_fails(box_vertices, box_result):
    P = box_result.P.copy()
    # a PD matrix has P_02^2 < P_00 P_22 (2 x 2 principal minor); 1.01 sqrt(P_00 P_22) violates it
    P[0, 2] = P[2, 0] = 1.01 * math.sqrt(P[0, 0] * P[2, 2])
    v = verify_cqlf(P, box_vertices)
    assert not v.ok and v.reason.startswith("P is not positive definite")
    # a PD matrix has a positive diagonal
    P = box_result.P.copy()
    P[4, 4] = 0.0
    assert verify_cqlf(P, box_vertices).reason.startswith("P is not positive definite")


def test_box_widened_by_an_unstable_vertex_fails(box_vertices, box_result):
    # shifting the worst vertex by (alpha_bound + 1) I moves its slowest eigenvalue to Re = +1
    bound, worst = spectral_abscissa_bound(box_vertices)
    bad = box_vertices[worst] + (bound + 1.0) * np.eye(8)
    V = np.concatenate([box_vertices, bad[None]])
    v = verify_cqlf(box_result.P, V)
    assert not v.ok and v.vertex_ok[:64] == [True] * 64 and v.vertex_ok[64] is False
    assert v.reason.startswith("vertex 64 (rho = 65): A^T P + P A is not negative definite")
    res = solve_cqlf(V, decay_rate=0.0, backend="clarabel")
    assert res.status == "infeasible" and "has max Re eig = 1 >= 0" in res.reason


def _scaled_lambda_max(res):
    """lambda_max of the scaled ``Pt = D P D`` (``D = diag(2^e)``, certify.lmi docstring): the SDP's ``t``."""
    s = np.ldexp(1.0, res.scaling["state_exponents"])
    return np.linalg.eigvalsh(s[:, None] * res.P * s[None, :])[-1]


def test_box_direct_clarabel_agrees(box_vertices, box_result):
    # both backends solve the same SDP (min t s.t. I <= Pt <= t I and the vertex LMIs at alpha = 5 1/s)
    # with Clarabel at tol_gap_rel = tol_feas = 1e-8 (certify.conic.DEFAULT_SOLVER_OPTS): the optimal
    # value t* = lambda_max(Pt) is unique, so the two agree to a few 1e-8 (measured 7.5e-9); 1e-6 allows
    # 100x that. (The minimizer Pt itself is not unique: measured 1e-3 apart, not compared.)
    res = solve_cqlf(box_vertices, decay_rate=5.0, backend="clarabel")
    assert res.certified and box_result.certified and res.decay_rate == box_result.decay_rate == 5.0
    assert res.scaling == box_result.scaling
    t_a, t_b = _scaled_lambda_max(box_result), _scaled_lambda_max(res)
    assert t_b == pytest.approx(t_a, rel=1e-6)
    assert t_a > 10.0      # a non-trivial optimum (measured 20.06; Pt >= I alone gives t >= 1)


def test_eq66_is_the_jacobian_of_the_reduced_model(fd_jac):
    # At rest with a zero step (x = 0, x_pd = 0) every term of Eq. 11 holding a derivative of z1 or z2
    # multiplies x_v = 0 or z1 x_v - A v_p = 0, so the Jacobian of the nonlinear reduced model there is
    # Eq. 66 with g = z1(P_L = 0, x_v = 0) and h = z2(x_p = 0) (and z1 is the same for x_v < 0 and > 0
    # at P_L = 0 with alpha = 1, so central differences apply).
    par = nominal()
    g = z1(0.0, 0.0, par.Ps, par.Pr, par.Kv, par.w, par.alpha, par.p_lam)[0]
    h = z2(0.0, par.beta, par.V01, par.V02, par.A1, par.A2)[0]
    point = {"g": g, "h": h, "k": par.k, "d": par.d, "m": par.m, "ksp": par.ksp}
    A = qft_vertices({s: (v, v) for s, v in point.items()})[0]
    J = fd_jac(reduced_rhs, np.zeros(8), pack(par, qft(), 0.0))
    scale = np.abs(J).max(axis=1, keepdims=True)
    np.testing.assert_allclose(A / scale, J / scale, rtol=0, atol=1e-9)
    # non-zeros of Eq. 66: rows x_p 1, v_p 3, P_L 2, x_v 1, v_v 2 + 2 (C_c = [0, 2.76e6, 6.9e7]),
    # controller 1 (B_c = [1, 0, 0]) + 5 (companion A_c)
    assert np.count_nonzero(A) == np.count_nonzero(J) == 17


def test_box_decay_rate_maximization(box_vertices):
    # coarse bisection (tol 5 % of alpha_bound): known certifiable at ~5 1/s, bound ~10.3 1/s
    res = solve_cqlf(box_vertices, bisection_tol=0.05, backend="clarabel")
    assert res.certified
    assert 5.0 <= res.decay_rate < res.alpha_bound
    assert verify_cqlf(res.P, box_vertices, decay_rate=res.decay_rate).decay_rate_verified


def test_table4_ranges_are_not_certified():
    # with g in [0.58, 1.52] m^2/s and h in [5.89e12, 6.18e12] Pa/m^3 Clarabel reports Eq. 32
    # infeasible already at alpha = 0 (every vertex is Hurwitz: the CQLF is what fails)
    V = qft_vertices(TABLE4_RANGES)
    assert spectral_abscissa_bound(V)[0] > 0
    res = solve_cqlf(V, decay_rate=0.0, backend="clarabel")
    assert res.status == "infeasible" and not res.certified


@pytest.mark.slow
def test_box_backends_agree_on_maximal_decay_rate(box_vertices):
    a = solve_cqlf(box_vertices, bisection_tol=1e-2)
    b = solve_cqlf(box_vertices, bisection_tol=1e-2, backend="clarabel")
    assert a.certified and b.certified
    assert abs(a.decay_rate - b.decay_rate) <= 2e-2 * a.alpha_bound


# ---------------------------------------------------------------------------
# certify_cqlf glue
# ---------------------------------------------------------------------------
def _stand_in(vertices, **over):
    attrs = dict(vertices=vertices, state_names=["x1", "x2"], model="test-2x2",
                 ranges={"a": (1.0, 2.0)}, sector={"g1": np.float64(1.5), "pts": np.arange(2)},
                 preset="physical")
    attrs.update(over)
    return SimpleNamespace(**attrs)


def test_certify_cqlf_builds_a_certificate():
    # case study 1 (Eq. 36): upper-triangular vertices with diagonal (-k1, -k2), k1 = 3.39e12 1/s,
    # k2 = 1000 1/s, so the decay rate is below the spectral-abscissa bound k2
    from certify.model.cases import alleyne_vertices

    model = alleyne_vertices()
    cert = certify_cqlf(model, bisection_tol=0.05)
    assert isinstance(cert, Certificate)
    assert cert.kind == "cqlf" and cert.status == "certified" and cert.reason == ""
    assert cert.ranges == {"Ps": [model.base.Ps, model.base.Ps]} and cert.sector["k2"] == 1000.0
    assert cert.state_names == ["e1", "e2"] and cert.model == "alleyne" and cert.preset == "physical"
    assert cert.recipe == model.recipe and cert.recipe["builder"] == "alleyne"
    assert 0.0 < cert.decay_rate < 1000.0 and cert.eps == lmi.DEFAULT_EPS
    assert cert.min_eig_P > 0 and cert.max_vertex_eig < 0
    assert cert.extra["alpha_bound"] == pytest.approx(1000.0) and cert.extra["backend"] == "cvxpy"
    assert cert.verification.decay_rate_verified and cert.verification.rounding_margin


def test_certify_cqlf_infeasible_has_nan_P():
    # Eq. 49 as printed: every vertex is unstable (+35..40 1/s, test_cases.py), so no P exists
    from certify.model.cases import haptic_vertices

    cert = certify_cqlf(haptic_vertices(printed=True))
    assert cert.status == "infeasible" and np.isnan(cert.P).all() and math.isnan(cert.decay_rate)


def test_certify_cqlf_rejects_incomplete_models():
    m = _stand_in(MINUS_I)
    del m.sector
    with pytest.raises(ValueError, match=r"`model` is missing attribute\(s\) 'sector'"):
        certify_cqlf(m)
    with pytest.raises(ValueError, match=r"`model.state_names` must have 2 entries to match the vertices, got 3"):
        certify_cqlf(_stand_in(MINUS_I, state_names=["a", "b", "c"]))
    # bare matrices are not a certificate: nothing says what physics they are (solve_cqlf takes them)
    with pytest.raises(ValueError, match=r"`model` has no `recipe`"):
        certify_cqlf(_stand_in(MINUS_I))
