"""Tests of certify.model.cases: case studies 1 (Alleyne & Liu) and 2 (haptic loop)."""
import math

import numpy as np
import pytest

from certify.model.cases import (DERIVED_HAPTIC, PRINTED_ALLEYNE, PRINTED_HAPTIC, PRINTED_P, _eval_table,
                           alleyne_check, alleyne_error_rhs, alleyne_memberships, alleyne_sector,
                           alleyne_vertices, haptic_audit, haptic_checks, haptic_equilibrium, haptic_memberships,
                           haptic_rhs, haptic_sector, haptic_vertices)
from certify.model.tsmodel import vertex_eigs
from hsim.model.params import CASE1, CASE2

PS_RANGE = (13.8e6, 22.6e6)


# ---------------------------------------------------------------------------
# Case 1

def test_alleyne_sector_hand_values():
    s = alleyne_sector()
    # hand calculation: (2/3) 10.3 MPa = 6.8667 MPa;
    # t1 = 7.28e8 * sqrt(10.3e6 + 6.8667e6) = 7.28e8 * 4143.268 = 3.01630e12 Pa/(m s)
    # t2 = 7.28e8 * sqrt(10.3e6 - 6.8667e6) = 7.28e8 * 1852.926 = 1.34893e12 Pa/(m s)
    assert s["t1"] == pytest.approx(7.28e8 * math.sqrt(10.3e6 * 5.0 / 3.0), rel=1e-14)
    assert s["t1"] == pytest.approx(3.01630e12, rel=1e-5)
    assert s["t2"] == pytest.approx(1.34893e12, rel=1e-5)
    assert s["t1"] > s["t2"] > 0.0
    assert s["k1"] == s["t1"]                         # k1 = max |g1|
    assert s["k2"] == 1000.0
    assert {(p["x"] < 0, p["sgn"]) for p in s["t1_at"]} == {(True, 1.0), (False, -1.0)}


def test_alleyne_vertices_hurwitz():
    for printed in (False, True):
        m = alleyne_vertices(printed=printed)
        assert m.vertices.shape == (2, 2, 2) and m.model == "alleyne"
        assert np.all(vertex_eigs(m) < 0.0)
    m = alleyne_vertices()
    np.testing.assert_array_equal(m.vertex(1), [[-m.sector["k1"], m.sector["t1"]], [0.0, -1000.0]])
    np.testing.assert_array_equal(m.vertex(2), [[-m.sector["k1"], m.sector["t2"]], [0.0, -1000.0]])
    p = alleyne_vertices(printed=True)
    assert p.sector["t1"] == 3.4e12 and p.sector["t2"] == 1.5e12 and p.sector["k1"] == 2.3e12
    assert p.preset == "paper"


def test_alleyne_exact_and_region_boundary():
    m = alleyne_vertices()
    k1 = m.sector["k1"]
    f = CASE1.pl_frac
    rng = np.random.default_rng(35)
    for _ in range(200):
        x1 = rng.uniform(-f, f) * CASE1.Ps
        x2 = rng.choice([-1.0, 1.0]) * rng.uniform(0.0, 1e-4)
        e = rng.normal(size=2) * [1e6, 1e-5]
        T = alleyne_memberships(x1, x2, m)
        assert np.all(T >= 0.0) and np.all(T <= 1.0) and abs(T.sum() - 1.0) <= 1e-12
        ref = alleyne_error_rhs(e, x1, x2, k1=k1)
        np.testing.assert_allclose(m.combine(T) @ e, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    # boundary |x1| = f P_s is inside, beyond it the grades leave [0, 1]
    assert alleyne_memberships(-f * CASE1.Ps, 1e-5, m).min() >= 0.0
    assert alleyne_memberships(-(f + 0.01) * CASE1.Ps, 1e-5, m).min() < 0.0


def test_alleyne_check_records_printed_values():
    rows = {r["quantity"]: r for r in alleyne_check()}
    t1 = rows["t1 [Pa/(m s)]"]
    assert t1["printed"] == PRINTED_ALLEYNE["t1"] == 3.4e12
    assert t1["rel_diff"] == pytest.approx(3.4e12 / 3.01630e12 - 1.0, rel=1e-4)
    assert rows["t2 [Pa/(m s)]"]["rel_diff"] == pytest.approx(1.5e12 / 1.34893e12 - 1.0, rel=1e-4)
    k1 = rows["k1 = max|g1| [Pa/(m s)]"]
    assert k1["printed"] == 2.3e12 and k1["recomputed"] == pytest.approx(3.01630e12, rel=1e-5)
    assert "gamma sqrt(P_s)" in k1["note"]
    assert rows["P_L bound (2/3) P_s [Pa]"]["recomputed"] == pytest.approx(6.866667e6, rel=1e-6)


def test_eq39_is_a_lyapunov_matrix_for_case1():
    P = PRINTED_P["Eq. 39"]
    assert np.all(np.linalg.eigvalsh(P) > 0.0)
    for printed in (False, True):
        for A in alleyne_vertices(printed=printed).vertices:
            assert np.linalg.eigvalsh(A.T @ P + P @ A).max() < 0.0


# ---------------------------------------------------------------------------
# Case 2: derivation

@pytest.mark.parametrize("F_h", [-20.0, 0.0, 5.0, 30.0])
def test_haptic_equilibrium_cancels_constant_terms(F_h):
    xeq = haptic_equilibrium(F_h)
    dx = haptic_rhs(xeq, F_h=F_h)
    # scale: the largest single term of the rhs at the equilibrium
    scale = max(1.0, CASE2.A / CASE2.ms * abs(xeq[2]), CASE2.kh / CASE2.mm * abs(xeq[4]))
    assert np.all(np.abs(dx) <= 1e-12 * scale)
    assert xeq[2] == pytest.approx(CASE2.ks * xeq[0] / CASE2.A, rel=1e-12)       # Eq. 43b is x3ss
    # u = 0 at the equilibrium: -Kp1 (x1 - x5) - Kp2 x3 = 0
    u0 = -CASE2.Kp1 * (xeq[0] - xeq[4]) - CASE2.Kp2 * xeq[2]
    assert abs(u0) <= 1e-12 * max(1e-30, CASE2.Kp1 * abs(xeq[4]))


def test_haptic_derived_expression_table_matches_rhs_derivation():
    m = haptic_vertices()
    for A, v in zip(m.vertices, m.vertex_values):
        np.testing.assert_allclose(_eval_table(DERIVED_HAPTIC, CASE2, v["h_s"], v["h_c"]), A, rtol=1e-14, atol=0)


def _haptic_samples(rng, Ps_true, n):
    f = CASE2.pl_frac
    bound = f * min(Ps_true, CASE2.Ps)
    for _ in range(n):
        F_h = rng.uniform(-30.0, 30.0)
        xeq = haptic_equilibrium(F_h)
        x = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.3, 0.3), rng.uniform(-bound, bound),
                      rng.choice([-1.0, 1.0]) * rng.uniform(0.0, 2e-4), rng.uniform(-0.05, 0.05),
                      rng.uniform(-0.3, 0.3)])
        yield F_h, xeq, x


@pytest.mark.parametrize("Ps_range", [None, PS_RANGE])
def test_haptic_exact_inside_region(Ps_range):
    m = haptic_vertices(Ps_range=Ps_range)
    rng = np.random.default_rng(40)
    lo, hi = m.ranges["Ps"]
    for _ in range(40):
        Ps = rng.uniform(lo, hi)
        for F_h, xeq, x in _haptic_samples(rng, Ps, 5):
            q = haptic_memberships(x, m, Ps=Ps)
            assert q.shape == (4,) and np.all(q >= 0.0) and np.all(q <= 1.0)
            assert abs(q.sum() - 1.0) <= 1e-12
            ref = haptic_rhs(x, F_h=F_h, Ps=Ps)
            ts = m.combine(q) @ (x - xeq)
            assert np.linalg.norm(ts - ref) <= 1e-12 * np.linalg.norm(ref)


def test_haptic_outside_region():
    m = haptic_vertices(Ps_range=PS_RANGE)
    f = CASE2.pl_frac
    x = np.zeros(6)
    x[3] = 1e-4
    # true P_s = 22.6 MPa: |x3| up to f * 17.2 MPa is inside, beyond it z_c leaves [h_c2, h_c1]
    x[2] = f * CASE2.Ps
    assert haptic_memberships(x, m, Ps=22.6e6).min() >= 0.0
    x[2] = f * CASE2.Ps * 1.05
    assert haptic_memberships(x, m, Ps=22.6e6).min() < 0.0
    # true P_s = 13.8 MPa: the bound is f * 13.8 MPa for z_s
    x[2] = f * 13.8e6
    assert haptic_memberships(x, m, Ps=13.8e6).min() >= 0.0
    x[2] = f * 13.8e6 * 1.05
    assert haptic_memberships(x, m, Ps=13.8e6).min() < 0.0


# ---------------------------------------------------------------------------
# Case 2: stability of the vertices, printed vs derived

@pytest.mark.parametrize("Ps_range", [None, PS_RANGE])
def test_haptic_derived_vertices_hurwitz(Ps_range):
    m = haptic_vertices(Ps_range=Ps_range)
    assert m.vertices.shape == (4, 6, 6) and m.model == "haptic" and m.preset == "physical"
    assert [l for l in m.labels] == [{"h_s": "h_s1", "h_c": "h_c1"}, {"h_s": "h_s1", "h_c": "h_c2"},
                                     {"h_s": "h_s2", "h_c": "h_c1"}, {"h_s": "h_s2", "h_c": "h_c2"}]
    assert np.all(vertex_eigs(m) < 0.0)


@pytest.mark.parametrize("Ps_range,sectors", [(None, None), (PS_RANGE, None), (None, "derived")])
def test_haptic_printed_eq49_has_unstable_vertex(Ps_range, sectors):
    m = haptic_vertices(printed=True, Ps_range=Ps_range, sectors=sectors)
    ab = vertex_eigs(m)
    assert ab.max() > 0.0          # in fact every vertex: the +k_h/m_m of row 6 is a negative spring
    assert np.all(ab > 0.0)


def test_haptic_printed_sector_values():
    m = haptic_vertices(printed=True)
    assert (m.sector["h_s1"], m.sector["h_s2"]) == (5310.0, 2490.0)
    m = haptic_vertices(printed=True, Ps_range=PS_RANGE)
    assert (m.sector["h_s1"], m.sector["h_s2"], m.sector["h_c1"]) == (6137.0, 2144.0, 5310.0)
    with pytest.raises(ValueError, match="printed sector values exist only"):
        haptic_vertices(printed=True, Ps_range=(14e6, 20e6))
    with pytest.raises(ValueError, match="`sectors` must be"):
        haptic_vertices(sectors="paper")


def test_haptic_audit_rows_4_and_6():
    rows = haptic_audit()
    eq49 = {(r["row"], r["col"]) for r in rows if r["equation"] == "Eq. 49"}
    assert eq49 == {(4, 1), (4, 5), (6, 3), (6, 4), (6, 5), (6, 6)}
    eq44 = {(r["row"], r["col"]) for r in rows if r["equation"] == "Eq. 44f"}
    assert eq44 == {(6, 3), (6, 4), (6, 5), (6, 6)}
    r41 = next(r for r in rows if r["equation"] == "Eq. 49" and (r["row"], r["col"]) == (4, 1))
    s = haptic_sector()
    assert r41["printed_value"] == pytest.approx(-CASE2.ksp * CASE2.Kp1 / CASE2.tau, rel=1e-14)
    assert r41["derived_value"] == pytest.approx(-CASE2.ksp * CASE2.Kp1 / CASE2.tau * s["h_c1"], rel=1e-14)
    assert "h_c" in r41["note"]
    r65 = next(r for r in rows if r["equation"] == "Eq. 49" and (r["row"], r["col"]) == (6, 5))
    assert r65["printed_value"] > 0.0 > r65["derived_value"]
    assert r65["derived_value"] == pytest.approx(-(CASE2.Kp3 + CASE2.kh) / CASE2.mm, rel=1e-14)


def test_haptic_sector_and_printed_checks():
    s = haptic_sector()
    # sqrt(17.2 MPa (1 +- 2/3)) = 5354.13, 2394.44 Pa^0.5
    assert s["h_s1"] == pytest.approx(5354.126, rel=1e-6) and s["h_s2"] == pytest.approx(2394.438, rel=1e-6)
    assert (s["h_c1"], s["h_c2"]) == (s["h_s1"], s["h_s2"])
    sr = haptic_sector(Ps_range=PS_RANGE)
    assert sr["h_s1"] == pytest.approx(6137.318, rel=1e-6) and sr["h_s2"] == pytest.approx(2144.761, rel=1e-6)
    assert (sr["h_c1"], sr["h_c2"]) == (s["h_c1"], s["h_c2"])      # controller keeps the nominal P_s
    checks = {r["equation"] + ": " + r["quantity"]: r for r in haptic_checks()}
    a = checks["Eq. 48a: h_s1 = h_c1 [Pa^0.5]"]
    b = checks["Eq. 48b: h_s2 = h_c2 [Pa^0.5]"]
    assert not a["consistent"] and not b["consistent"]
    assert "5357.2" in a["note"] and "5310.4" in a["note"]          # 11.5 MPa vs the 11 MPa used
    assert "2387.5" in b["note"] and "2490.0" in b["note"]
    assert all(r["consistent"] for k, r in checks.items() if k.startswith("Eq. 51"))
    assert checks["Eq. 45a: 9C/(7A) < Kp2/Kp1"]["consistent"]
    assert not checks["Eq. 43: labels of Eq. 43b, 43c"]["consistent"]


@pytest.mark.parametrize("bad,match", [
    ((22e6, 14e6), "0 < lo <= hi"),
    ((float("nan"), 20e6), "finite"),
    ((18e6, 20e6), "contain the nominal"),
    (13.8e6, "pair"),
])
def test_haptic_bad_ps_range(bad, match):
    with pytest.raises(ValueError, match=match):
        haptic_vertices(Ps_range=bad)


# ---------------------------------------------------------------------------
# printed Lyapunov matrices

def test_printed_p_shapes_and_definiteness():
    assert {k: v.shape for k, v in PRINTED_P.items()} == {
        "Eq. 39": (2, 2), "Eq. 50": (6, 6), "Eq. 51": (6, 6), "Eq. 67": (8, 8)}
    for k, P in PRINTED_P.items():
        np.testing.assert_array_equal(P, P.T)
    for k in ("Eq. 39", "Eq. 50", "Eq. 51"):
        assert np.linalg.eigvalsh(PRINTED_P[k]).min() > 0.0
    # Eq. 67 as printed is indefinite: P11 P33 - P13^2 = 2.78 * 315.7 - 441.4^2 < 0
    P = PRINTED_P["Eq. 67"]
    assert P[0, 0] * P[2, 2] - P[0, 2] ** 2 < 0.0
    assert np.linalg.eigvalsh(P).min() < 0.0
    assert PRINTED_HAPTIC["h1"] == 5310.0


# ---------------------------------------------------------------------------
# LMI certification (certify.lmi, Eq. 32)

@pytest.mark.parametrize("Ps_range", [None, PS_RANGE])
def test_haptic_derived_certifiable_printed_not(Ps_range):
    from certify.lmi import certify_cqlf, solve_cqlf

    derived = haptic_vertices(Ps_range=Ps_range)
    res = solve_cqlf(derived.vertices, decay_rate=0.0, backend="clarabel")
    assert res.certified
    cert = certify_cqlf(derived, decay_rate=0.0, backend="clarabel")
    assert cert.certified and cert.model == "haptic" and cert.preset == "physical"
    printed = solve_cqlf(haptic_vertices(printed=True, Ps_range=Ps_range).vertices, decay_rate=0.0,
                         backend="clarabel")
    assert not printed.certified and printed.status == "infeasible"


def test_alleyne_certifiable():
    from certify.lmi import solve_cqlf

    for printed in (False, True):
        assert solve_cqlf(alleyne_vertices(printed=printed).vertices, decay_rate=0.0, backend="clarabel").certified
