"""Parameter-dependent Lyapunov functions (certify.pdlf): model, exact helpers, solve and verify.

Boundaries are tested from both sides: a certified box passes the exact verification and
fails it when the decay rate is raised just past the largest one its matrices support,
when the convexity slack is removed or inflated, or when P is moved past its margin; a box
widened past feasibility is not certified.
"""
import math

import numpy as np
import pytest
import scipy.linalg

from certify import pdlf
from certify.exact.dyadic import to_float
from certify.exact.linalg import hurwitz_exact, is_psd_exact
from certify.model import coords
from certify.model.sector import Region, sector_bounds
from certify.model.tsmodel import qft_vertices
from certify.pdlf.corners import corner_names, full_box, points
from hsim.model import params as hp
from hsim.model.valve import z1, z2

NOM = {"Ps": 17.2e6, "beta": 689e6, "m": 12.3, "d": 250.0, "ksp": 28e-6, "k": 30e3}


def _tbox(**over):
    b = {k: (v, v) for k, v in NOM.items()}
    b.update(over)
    return b


@pytest.fixture(scope="module")
def model():
    return pdlf.qft_poly_model()


@pytest.fixture(scope="module")
def certified(model):
    """beta +-10 %, m +-5 %, others nominal; P affine in (beta, 1/m)."""
    box = coords.phi_box(_tbox(beta=(620e6, 758e6), m=(11.7, 12.9)), model.base.Pr, model.coords)
    r = pdlf.solve_pdlf(model, box, p_coords=("beta", "minv"), post_decay=False)
    assert r.certified, r.reason
    return box, r


# ---------------------------------------------------------------------------
# model
# ---------------------------------------------------------------------------
def test_model_matches_tsmodel_vertices(model, rng):
    for _ in range(3):
        th = {n: float(rng.uniform(*hp.RANGE_SETS["table3"][n])) for n in hp.UNCERTAIN}
        V = pdlf.frozen_vertices(th, model)
        ref = qft_vertices({k: (v, v) for k, v in th.items()}).vertices
        # (g_i, h_j) with the degenerate premises at index 1: rho = 1, 17, 33, 49
        for a, i in zip(V, (0, 16, 32, 48)):
            np.testing.assert_allclose(a, ref[i], rtol=4 * pdlf.SECTOR_PAD, atol=0)


def test_model_is_multiaffine_and_exact(model):
    for mono in model.terms:
        assert len(set(mono)) == len(mono)
    vals = {"sqrtPs": 4000.5, "beta": 7e8, "k": 1e4, "d": 210.0, "minv": 0.08, "ksp": 2.9e-5,
            "s1": 3e-4, "s2": 8600.0}
    N, e = model.evaluate_exact(vals)
    F = to_float(N, e)
    np.testing.assert_allclose(F, model.evaluate(vals), rtol=1e-15, atol=0)
    # dA/dbeta is affine in the rest and does not contain beta
    d = model.derivative("beta")
    assert all("beta" not in m for m in d) and set(model.support(d)) == {"sqrtPs", "s1", "s2"}


def test_sector_box_contains_hsim_valve_values(model, rng):
    base = hp.nominal()
    sb = model.sector
    f = Region().pl_frac
    for _ in range(200):
        Ps = float(rng.uniform(13.8e6, 18.6e6))
        PL = float(rng.uniform(-f * Ps, f * Ps))
        xv = float(rng.choice([-1.0, 1.0]) * rng.uniform(1e-6, 1e-3))
        xp = float(rng.uniform(-0.05, 0.05))
        s1 = z1(PL, xv, Ps, base.Pr, base.Kv, base.w, base.alpha, base.p_lam)[0] / math.sqrt(Ps - base.Pr)
        s2 = z2(xp, 1.0, base.V01, base.V02, base.A1, base.A2)[0]
        assert sb.lo[0] <= s1 <= sb.hi[0] and sb.lo[1] <= s2 <= sb.hi[1]
    # tight: the physical sector bounds of the tsmodel at one P_s, beta are reproduced
    ref = sector_bounds({"Ps": (17.2e6, 17.2e6), "beta": (689e6, 689e6)})
    r = math.sqrt(17.2e6)
    assert r * sb.hi[0] == pytest.approx(ref.g1, rel=1e-11) and r * sb.lo[0] == pytest.approx(ref.g2, rel=1e-11)
    assert 689e6 * sb.hi[1] == pytest.approx(ref.h1, rel=1e-11)
    assert 689e6 * sb.lo[1] == pytest.approx(ref.h2, rel=1e-11)
    assert r * sb.hi[0] > ref.g1 and r * sb.lo[0] < ref.g2        # padded outward


def test_sector_box_rejects_laminar_regularization():
    with pytest.raises(ValueError, match="p_lam"):
        pdlf.sector_box("physical", base=hp.nominal().replace(p_lam=1e3))


def test_phi_box_encloses_exactly(model):
    b = coords.phi_box(_tbox(Ps=(13.8e6, 18.6e6), m=(11.0, 13.7)), model.base.Pr, model.coords)
    from fractions import Fraction as F
    assert F(b["sqrtPs"][0]) ** 2 <= F(13.8e6) and F(b["sqrtPs"][1]) ** 2 >= F(18.6e6)
    assert F(b["minv"][0]) * F(13.7) <= 1 and F(b["minv"][1]) * F(11.0) >= 1
    assert b["beta"] == (689e6, 689e6)
    # float phi of any theta in the box lies inside the phi box
    for Ps in (13.8e6, 15e6, 18.6e6):
        for m in (11.0, 12.0, 13.7):
            phi = coords.phi(dict(NOM, Ps=Ps, m=m), model.base.Pr, model.coords)
            assert b["sqrtPs"][0] <= phi["sqrtPs"] <= b["sqrtPs"][1]
            assert b["minv"][0] <= phi["minv"] <= b["minv"][1]


def test_paper_model_has_no_Ps_beta():
    mp = pdlf.qft_poly_model("paper")
    assert mp.coords == coords.PAPER_COORDS and mp.svars == ("g", "h")
    # the printed Eq. 61 values, padded outward by SECTOR_PAD so the interval holds decimal and binary values
    lo, hi = (0.881, 5.163e12), (2.287, 5.233e12)
    for k in range(2):
        assert mp.sector.lo[k] < lo[k] and mp.sector.hi[k] > hi[k]
        assert mp.sector.lo[k] == pytest.approx(lo[k], rel=2 * pdlf.SECTOR_PAD)
        assert mp.sector.hi[k] == pytest.approx(hi[k], rel=2 * pdlf.SECTOR_PAD)
    assert pdlf.check_sector_box(mp.sector) == ""


# ---------------------------------------------------------------------------
# exact helpers
# ---------------------------------------------------------------------------
def test_is_psd_exact_both_sides():
    assert is_psd_exact([[1, 1], [1, 1]])                  # singular PSD
    assert is_psd_exact([[0, 0], [0, 2]])                  # zero pivot, zero row
    assert not is_psd_exact([[0, 1], [1, 2]])              # zero pivot, non-zero row
    assert not is_psd_exact([[1, 2], [2, 1]])              # indefinite
    assert is_psd_exact([[2, -1, 0], [-1, 2, -1], [0, -1, 2]])
    with pytest.raises(ValueError, match="symmetric"):
        is_psd_exact([[1, 2], [3, 1]])


def test_hurwitz_exact_both_sides():
    assert hurwitz_exact(np.array([[-1.0, 0.0], [0.0, -2.0]]))
    assert not hurwitz_exact(np.array([[0.0, 1.0], [-1.0, 0.0]]))    # on the imaginary axis
    assert not hurwitz_exact(np.array([[1e-9, 1.0], [-1.0, 1e-9]]))
    assert hurwitz_exact(np.array([[-1e-9, 1.0], [-1.0, -1e-9]]))
    A = np.diag([-1.0, -2.0, -3.0, 0.5])
    assert not hurwitz_exact(A)


def test_frozen_loop_is_hurwitz_exactly(model):
    for A in pdlf.frozen_vertices(NOM, model):
        assert hurwitz_exact(A)


# ---------------------------------------------------------------------------
# solve and verify
# ---------------------------------------------------------------------------
def _alpha_star(model, box, r):
    """Largest alpha with -(L + sum delta M) - 2 alpha P > 0 at every checked corner (float)."""
    fb = full_box(model, box)
    pc = tuple(c for c in model.coords if np.any(r.Pk[c] != 0))
    merged = [tuple(p) for p in r.scaling["merged"]]
    s = np.ldexp(1.0, np.array(r.scaling["state_exponents"]))
    S = sum((0.25 * (fb[c][1] - fb[c][0]) ** 2) * r.Mk[c] for c in pc)
    best = math.inf
    fixed = {c: fb[c][0] for c in model.coords}
    for v in points(corner_names(model, pc), fb, merged, fixed):
        P = r.P0 + sum(v[c] * r.Pk[c] for c in pc)
        A = model.evaluate(v)
        L = A.T @ P + P @ A + S
        D = np.diag(s)
        w = scipy.linalg.eigh(-(D @ L @ D), 2.0 * (D @ P @ D), eigvals_only=True)
        best = min(best, float(w[0]))
    return best


def test_certified_box_verifies_and_decay_boundary(model, certified):
    box, r = certified
    ver = pdlf.verify_pdlf(model, box, r.P0, r.Pk, r.Mk, merged=r.scaling["merged"])
    assert ver.ok and ver.decay_rate_verified, ver.reason
    assert ver.counts["lyapunov_corners"] > 0 and ver.counts["convexity"] > 0
    a = _alpha_star(model, box, r)
    assert a > 0
    below = pdlf.verify_pdlf(model, box, r.P0, r.Pk, r.Mk, decay_rate=0.98 * a, merged=r.scaling["merged"])
    above = pdlf.verify_pdlf(model, box, r.P0, r.Pk, r.Mk, decay_rate=1.02 * a, merged=r.scaling["merged"])
    assert below.ok and below.decay_rate_verified
    assert not above.decay_rate_verified and "not negative definite" in above.reason


def test_lifted_and_coefficient_forms_solve_the_same_problem(model, certified):
    """The lifted form (one matrix variable per P corner, tied by equalities) is the same SDP: at the
    decay rate the lifted solve certified, the coefficient form certifies too, with the same objective (the
    condition bound tau) to the solver's tolerance, and each corner LMI touches fewer variables."""
    from certify import conic
    box, r = certified
    alpha = 0.5 * r.decay_rate
    seen = []
    orig = conic.solve

    def spy(A, b, c, cones, opts):
        seen.append(A)
        return orig(A, b, c, cones, opts)

    res = {}
    for lift in (True, False):
        conic.solve, seen[:] = spy, []
        try:
            res[lift] = pdlf.solve_pdlf(model, box, p_coords=("beta", "minv"), post_decay=False, decay_rate=alpha,
                                        lift=lift)
        finally:
            conic.solve = orig
        res[lift, "A"] = seen[-1].tocsr()
    assert res[True].certified and res[False].certified
    assert res[True].tau == pytest.approx(res[False].tau, rel=1e-5)
    assert res[True].scaling["n_cones"] == res[False].scaling["n_cones"]
    # the widest row of the lifted problem touches fewer variables than the coefficient form's
    width = {k: int(np.diff(res[k, "A"].indptr).max()) for k in (True, False)}
    assert width[True] < width[False]


def test_slack_boundaries(model, certified):
    box, r = certified
    # without the slack the convexity condition fails (the free slack is what makes the box pass)
    zero = {c: np.zeros_like(M) for c, M in r.Mk.items()}
    v0 = pdlf.verify_pdlf(model, box, r.P0, r.Pk, zero, merged=r.scaling["merged"])
    assert not v0.ok and "convexity" in v0.reason
    # an inflated slack breaks the corner conditions
    big = {c: 1e3 * M for c, M in r.Mk.items()}
    v1 = pdlf.verify_pdlf(model, box, r.P0, r.Pk, big, merged=r.scaling["merged"])
    assert not v1.ok and "negative definite" in v1.reason
    # a negative slack is rejected
    neg = dict(r.Mk)
    c = next(c for c in r.Mk if np.any(r.Mk[c] != 0))
    neg[c] = -r.Mk[c]
    assert "semidefinite" in pdlf.verify_pdlf(model, box, r.P0, r.Pk, neg, merged=r.scaling["merged"]).reason


def test_P_moved_past_its_margin_fails(model, certified):
    box, r = certified
    pc = [c for c in model.coords if np.any(r.Pk[c] != 0)]
    fb = full_box(model, box)
    s = np.ldexp(1.0, np.array(r.scaling["state_exponents"]))
    # the corner with the smallest eigenvalue of P (in scaled coordinates, D P D)
    worst = None
    for v in points(pc, fb, []):
        P = r.P0 + sum(v[c] * r.Pk[c] for c in pc)
        w, U = np.linalg.eigh(P * s[:, None] * s[None, :])
        if worst is None or w[0] < worst[0]:
            worst = (w[0], U[:, 0])
    lam, u = worst
    u_si = u * s                   # D u: the direction in SI coordinates
    for t, ok in ((1.05, False), (0.0, True)):
        P0 = r.P0 - t * lam * np.outer(u_si, u_si)
        P0 = np.triu(P0) + np.triu(P0, 1).T
        ver = pdlf.verify_pdlf(model, box, P0, r.Pk, r.Mk, merged=r.scaling["merged"])
        assert ver.ok is ok, ver.reason
        if not ok:
            assert "P is not positive definite" in ver.reason
    # a single flipped entry of P_beta
    Pk = dict(r.Pk)
    Pk["beta"] = Pk["beta"].copy()
    Pk["beta"][2, 2] *= -1e6
    assert not pdlf.verify_pdlf(model, box, r.P0, Pk, r.Mk, merged=r.scaling["merged"]).ok


def test_merge_rules_are_enforced(model, certified):
    box, r = certified
    assert ("sqrtPs", "s1") in [tuple(p) for p in r.scaling["merged"]]
    bad = pdlf.verify_pdlf(model, box, r.P0, r.Pk, r.Mk, merged=[("beta", "s2")])
    assert not bad.ok and "may not be merged" in bad.reason
    # without merging, all four combinations are checked: still certified (more matrices)
    full = pdlf.verify_pdlf(model, box, r.P0, r.Pk, r.Mk)
    assert full.ok and full.counts["lyapunov_corners"] > \
        pdlf.verify_pdlf(model, box, r.P0, r.Pk, r.Mk, merged=r.scaling["merged"]).counts["lyapunov_corners"]


def test_widened_box_is_not_certified(model):
    # a common P exists for beta, m +-1 % but not +-10 % (the lightly damped hydraulic mode)
    small = coords.phi_box(_tbox(beta=(689e6 * 0.99, 689e6 * 1.01), m=(12.3 * 0.99, 12.3 * 1.01)), model.base.Pr, model.coords)
    wide = coords.phi_box(_tbox(beta=(620e6, 758e6), m=(11.7, 12.9)), model.base.Pr, model.coords)
    assert pdlf.solve_pdlf(model, small, p_coords=()).certified
    assert not pdlf.solve_pdlf(model, wide, p_coords=()).certified


def test_certified_P_is_a_lyapunov_function_inside(model, certified, rng):
    """Sampled interior points (parameters and sector values): P > 0 and A^T P + P A < 0 (float check)."""
    box, r = certified
    fb = full_box(model, box)
    s = np.ldexp(1.0, np.array(r.scaling["state_exponents"]))
    for _ in range(50):
        v = {c: float(rng.uniform(*fb[c])) for c in fb}
        P = r.P0 + sum(v[c] * r.Pk[c] for c in model.coords)
        A = model.evaluate(v)
        L = A.T @ P + P @ A
        assert np.linalg.eigvalsh(P * s[:, None] * s[None, :])[0] > 0
        assert np.linalg.eigvalsh(L * s[:, None] * s[None, :])[-1] < 0


def test_bad_input(model):
    box = coords.phi_box(_tbox(), model.base.Pr, model.coords)
    with pytest.raises(ValueError, match="slack"):
        pdlf.solve_pdlf(model, box, slack="bogus")
    with pytest.raises(ValueError, match="p_coords"):
        pdlf.solve_pdlf(model, box, p_coords=("Ps",))
    with pytest.raises(ValueError, match="decay_rate"):
        pdlf.verify_pdlf(model, box, np.eye(8), {}, {}, decay_rate=-1.0)
    with pytest.raises(ValueError, match="shape"):
        pdlf.verify_pdlf(model, box, np.eye(7), {}, {})
    v = pdlf.verify_pdlf(model, box, np.triu(np.ones((8, 8))), {}, {})
    assert not v.ok and "symmetric" in v.reason
