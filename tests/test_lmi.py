"""CQLF LMI (certify.lmi): scaling, status handling, objectives, warm start, decay-rate bisection,
realistic QFT vertices.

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
from certify.lmi import (CQLFResult, certify_cqlf, float_decay_rate, scale_vertices, solve_cqlf,
                         spectral_abscissa_bound)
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
    assert res.n_solves == len(res.solve_seconds) == len(res.levels) >= 1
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
    """Every solve (either objective) returns the next scripted answer."""
    fake = ScriptedLMI(answers)
    monkeypatch.setattr(lmi, "_cvxpy_lmi", lambda r, n, objective="condition": fake)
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
    # (warm start off: P = I would prove alpha = 1 - 2^-20 at once, below)
    fake = _scripted(monkeypatch, [("optimal", np.eye(2)), ("optimal", np.diag([1.0, -1.0]))])
    res = solve_cqlf(MINUS_I, bisection_tol=0.1, warm_start=False)
    assert res.certified and res.decay_rate == 0.0
    np.testing.assert_array_equal(res.P, np.eye(2))
    assert all(lv["verified"] is False for lv in res.levels[1:])
    assert len(fake.alphas) == res.n_solves and fake.alphas[1] == 0.5   # first midpoint of [0, 1]
    # objective "auto": every failing level is solved twice, feasibility then condition
    assert [lv["objective"] for lv in res.levels[:3]] == ["feasibility", "feasibility", "condition"]


def test_bisection_treats_inaccurate_levels_as_failed(monkeypatch):
    _scripted(monkeypatch, [("optimal", np.eye(2)), ("optimal", np.eye(2)), ("optimal_inaccurate", np.eye(2))])
    res = solve_cqlf(MINUS_I, bisection_tol=0.1, warm_start=False)
    # level 0.5 verified (P = I certifies alpha < 1), then every further midpoint is inaccurate
    assert res.certified and res.decay_rate == 0.5
    assert [lv["solver_status"] for lv in res.levels[:3]] == ["optimal", "optimal", "optimal_inaccurate"]


# ---------------------------------------------------------------------------
# objectives: feasibility first, the conditioned fallback, both decided by the exact check
# ---------------------------------------------------------------------------
class _FeasibilityScripted:
    """The feasibility solves scripted (answers in turn, the last repeated), the conditioned solve real."""

    def __init__(self, monkeypatch, *answers):
        real = lmi._cvxpy_lmi
        self.fake = ScriptedLMI(answers)
        monkeypatch.setattr(lmi, "_cvxpy_lmi",
                            lambda r, n, objective="condition": self.fake if objective == "feasibility"
                            else real(r, n, objective))


DIAG13 = np.array([[[-1.0, 0.0], [0.0, -3.0]]])     # certifiable for every alpha < 1


def test_feasibility_first_needs_one_solve_on_the_box(box_vertices, box_result):
    # the +-0.5 % box at 5 1/s: the feasibility solution passes the exact check, no fallback
    res = box_result
    assert res.certified and res.objective == "auto" and res.n_solves == 1
    assert res.levels[0]["objective"] == "feasibility" and res.levels[0]["verified"] is True
    assert verify_cqlf(res.P, box_vertices, decay_rate=5.0, symmetrize=False).decay_rate_verified


def test_feasibility_first_certifies_table4_paper_in_one_solve():
    # the 64-vertex Table 4 solve of issue 14 (paper preset, alpha = 0): certified by the feasibility problem
    from certify.model.tsmodel import qft_vertices as ts_qft

    m = ts_qft("table4", preset="paper")
    res = solve_cqlf(m.vertices, decay_rate=0.0, backend="clarabel")
    assert res.certified and res.n_solves == 1 and res.levels[0]["objective"] == "feasibility"
    assert res.distinct_vertices == 64 and res.verification.n_vertices == 64


def test_fallback_runs_when_the_exact_check_rejects_the_feasibility_P(monkeypatch):
    # constructed: the feasibility solve returns "optimal" with P = diag(1, -1), which the exact check
    # rejects (pivot 2 = -1); the conditioned solve (real) then gives a P that passes
    _FeasibilityScripted(monkeypatch, ("optimal", np.diag([1.0, -1.0])))
    res = solve_cqlf(DIAG13, decay_rate=0.5)
    assert res.certified and res.n_solves == 2 and res.decay_rate == 0.5
    assert [(lv["objective"], lv["verified"]) for lv in res.levels] == [("feasibility", False), ("condition", True)]
    assert "P is not positive definite (pivot 2 = -1)" in res.levels[0]["reason"]
    assert verify_cqlf(res.P, DIAG13, decay_rate=0.5, symmetrize=False).decay_rate_verified


def test_fallback_failing_too_is_not_certified(monkeypatch):
    # both objectives give a P that the exact check rejects: unverified, with the last reason
    _scripted(monkeypatch, [("optimal", np.diag([1.0, -1.0]))])
    res = solve_cqlf(DIAG13, decay_rate=0.5)
    assert res.status == "unverified" and res.n_solves == 2
    assert [lv["objective"] for lv in res.levels] == ["feasibility", "condition"]


@pytest.mark.parametrize("status, fallback", [("infeasible", False), ("infeasible_inaccurate", True),
                                              ("optimal_inaccurate", True), ("solver_error", True)])
def test_fallback_boundary(monkeypatch, status, fallback):
    # a clean "infeasible" ends the level (the conditioned problem has the same feasible set); every
    # other status without an exactly verified P is re-solved with the conditioned objective
    _FeasibilityScripted(monkeypatch, (status, np.eye(2) if "optimal" in status else None))
    res = solve_cqlf(DIAG13, decay_rate=0.5)
    assert res.n_solves == (2 if fallback else 1)
    assert res.certified == fallback
    assert res.levels[0]["solver_status"] == status and res.levels[0]["verified"] is None


@pytest.mark.parametrize("status, fallback", [("solver_error", False), ("infeasible_inaccurate", False),
                                              ("optimal_inaccurate", True)])
def test_fallback_boundary_at_bisection_levels(monkeypatch, status, fallback):
    # after the first level the conditioned problem is tried only if the feasibility solve returned a
    # candidate P (measured: its solver errors come above the optimum, docs/lmi.md); level 0 gives
    # P = I (verified for diag(-1, -3) at 0), the one bisection level 0.5 then gets `status`
    _FeasibilityScripted(monkeypatch, ("optimal", np.eye(2)), (status, np.eye(2) if "optimal" in status else None))
    res = solve_cqlf(DIAG13, warm_start=False, max_bisection=1)
    assert [lv["alpha"] for lv in res.levels] == [0.0] + [0.5] * (2 if fallback else 1)
    assert res.certified and res.decay_rate == (0.5 if fallback else 0.0)


def test_single_objectives_solve_one_problem_per_level():
    for obj in ("feasibility", "condition"):
        res = solve_cqlf(DIAG13, decay_rate=0.5, objective=obj, backend="clarabel")
        assert res.certified and res.n_solves == 1 and res.levels[0]["objective"] == obj


def test_cvxpy_backend_has_no_history():
    # cvxpy's default warm_start=True re-uses the Clarabel solver of the previous solve of the same
    # compiled problem (measured here: P differs by 1.8e-15 after solving another set in between);
    # certify.lmi passes warm_start=False, so the same call gives bitwise the same P whatever came before
    A = np.array([[[-1.0, 2.0], [0.0, -3.0]], [[-2.0, 0.0], [1.0, -1.0]]])
    B = np.array([[[-5.0, 1.0], [-3.0, -0.5]], [[-1.0, 4.0], [0.0, -2.0]]])
    first = solve_cqlf(A, decay_rate=0.3, objective="feasibility").P
    solve_cqlf(B, decay_rate=0.3, objective="feasibility")
    np.testing.assert_array_equal(solve_cqlf(A, decay_rate=0.3, objective="feasibility").P, first)


# ---------------------------------------------------------------------------
# warm start: the generalized-eigenvalue rate of each P, checked exactly
# ---------------------------------------------------------------------------
def test_float_decay_rate_analytic():
    # P = I: alpha(P) = min_rho lambda_min(-(A + A^T)) / 2; diag(-1, -3) -> 1, with diag(-2, -0.5) -> 0.5
    assert float_decay_rate(np.eye(2), DIAG13) == pytest.approx(1.0, rel=1e-15)
    two = np.concatenate([DIAG13, np.diag([-2.0, -0.5])[None]])
    assert float_decay_rate(np.eye(2), two) == pytest.approx(0.5, rel=1e-15)
    # [[-1, 2], [0, -1]]: -(A + A^T) = [[2, -2], [-2, 2]] has eigenvalues 0 and 4 -> alpha = 0
    assert float_decay_rate(np.eye(2), [[[-1.0, 2.0], [0.0, -1.0]]]) == pytest.approx(0.0, abs=1e-15)
    # P = diag(1, 4), A = diag(-1, -3): the pencil (diag(2, 24), diag(2, 8)) has eigenvalues 1, 3 -> 1
    assert float_decay_rate(np.diag([1.0, 4.0]), DIAG13) == pytest.approx(1.0, rel=1e-15)
    assert math.isnan(float_decay_rate(np.diag([1.0, -1.0]), DIAG13))      # not PD


def test_warm_start_shrink_is_exactly_on_the_right_side():
    # A = -I, P = I: alpha(P) = 1 exactly; -(A^T P + P A + 2 alpha P) = 2 (1 - alpha) I is singular at 1
    shrink = 1.0 - 2.0 ** -20
    assert verify_cqlf(np.eye(2), MINUS_I, decay_rate=shrink).decay_rate_verified
    assert not verify_cqlf(np.eye(2), MINUS_I, decay_rate=1.0).decay_rate_verified


def test_warm_start_jumps_to_the_rate_of_the_first_P(monkeypatch):
    # the first solve (alpha = 0) returns P = I for A = -I: verified at 1 - 2^-20, which is within
    # bisection_tol of alpha_bound = 1, so no further level is solved
    _scripted(monkeypatch, [("optimal", np.eye(2))])
    res = solve_cqlf(MINUS_I, bisection_tol=0.1)
    assert res.certified and res.decay_rate == 1.0 - 2.0 ** -20 and res.n_solves == 1
    assert res.levels[0]["alpha"] == 0.0 and res.levels[0]["alpha_verified"] == res.decay_rate
    assert res.verification.decay_rate == res.decay_rate and res.verification.decay_rate_verified
    # without the warm start the same answers need the bisection: 0.5, 0.75, 0.875, 0.9375
    cold = solve_cqlf(MINUS_I, bisection_tol=0.1, warm_start=False)
    assert cold.decay_rate == 0.9375 and cold.n_solves == 5


def test_warm_start_falls_back_to_the_level_when_its_rate_fails(monkeypatch):
    # an over-estimated alpha(P) (2 > 1, the true rate of P = I for A = -I) fails the exact check; the
    # level is then checked at the alpha solved (0), which passes
    _scripted(monkeypatch, [("optimal", np.eye(2))])
    monkeypatch.setattr(lmi, "float_decay_rate", lambda P, V: 2.0)
    res = solve_cqlf(MINUS_I, bisection_tol=0.1, max_bisection=0)
    assert res.certified and res.decay_rate == 0.0 and res.levels[0]["alpha_verified"] == 0.0


def test_warm_start_real_solver_single_vertex():
    # diag(-1, -3): bound 1; the warm start reaches it within the tolerance in fewer solves than without
    warm = solve_cqlf(DIAG13, backend="clarabel")
    cold = solve_cqlf(DIAG13, backend="clarabel", warm_start=False)
    assert warm.certified and cold.certified
    assert 1.0 - 1e-2 <= warm.decay_rate < 1.0 and 1.0 - 1e-2 <= cold.decay_rate < 1.0
    assert warm.n_solves < cold.n_solves
    assert verify_cqlf(warm.P, DIAG13, decay_rate=warm.decay_rate, symmetrize=False).decay_rate_verified


def test_identical_vertices_are_solved_once_and_all_checked():
    # 64 copies of diag(-1, -3) plus one diag(-2, -0.5): 2 distinct LMIs, the exact check on all 65
    V = np.concatenate([np.repeat(DIAG13, 64, axis=0), np.diag([-2.0, -0.5])[None]])
    res = solve_cqlf(V, decay_rate=0.25, backend="clarabel")
    assert res.certified and res.distinct_vertices == 2
    assert res.verification.n_vertices == 65 and len(res.verification.vertex_ok) == 65
    # the same set with an unstable 66th vertex (+0.5): the float solve may not see it, the exact check must
    bad = np.concatenate([V, np.diag([0.5, -1.0])[None]])
    assert not verify_cqlf(res.P, bad).ok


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
    ({"objective": "min_t"}, r"`objective` must be one of \('auto', 'feasibility', 'condition'\), got 'min_t'"),
    ({"warm_start": 1}, r"`warm_start` must be True or False, got 1"),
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


def test_box_direct_clarabel_agrees(box_vertices):
    # both backends solve the same SDP (min t s.t. I <= Pt <= t I and the vertex LMIs at alpha = 5 1/s)
    # with Clarabel at tol_gap_rel = tol_feas = 1e-8 (certify.conic.DEFAULT_SOLVER_OPTS): the optimal
    # value t* = lambda_max(Pt) is unique, so the two agree to a few 1e-8 (measured 7.5e-9); 1e-6 allows
    # 100x that. (The minimizer Pt itself is not unique: measured 1e-3 apart, not compared.)
    ref = solve_cqlf(box_vertices, decay_rate=5.0, objective="condition")
    res = solve_cqlf(box_vertices, decay_rate=5.0, backend="clarabel", objective="condition")
    assert res.certified and ref.certified and res.decay_rate == ref.decay_rate == 5.0
    assert [lv["objective"] for lv in res.levels + ref.levels] == ["condition"] * 2
    assert res.scaling == ref.scaling
    t_a, t_b = _scaled_lambda_max(ref), _scaled_lambda_max(res)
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
