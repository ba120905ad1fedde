"""Tests of certify.model.sector: region, premises, sector bounds (Eqs. 13-22, 27-28, 61)."""
import math

import numpy as np
import pytest

from certify.model.sector import (PAPER_EQ61, Premise, Region, compare_presets, eq21_check, eq61_check,
                            sector_bounds, z2_stationary_point)
from hsim.model.params import nominal
from hsim.model.valve import z1, z2

P0 = nominal()
C_G = P0.Kv * P0.w / math.sqrt(2.0)          # K_v w / sqrt(2) for the double-rod actuator


def _z2_hand(x, beta, V0=234e-6, A=633e-6):
    return beta / (V0 + A * x) + beta / (V0 - A * x)


# ---------------------------------------------------------------------------
# Region

def test_region_defaults_and_dict():
    r = Region()
    assert r.xp == (-0.05, 0.05)
    assert r.pl_frac == pytest.approx(2.0 / 3.0)
    assert r.to_dict() == {"xp": [-0.05, 0.05], "pl_frac": 2.0 / 3.0}
    r.check(P0)


@pytest.mark.parametrize("xp", [(0.05, -0.05), (0.01, 0.01)])
def test_region_inverted_or_empty_xp(xp):
    with pytest.raises(ValueError, match=r"`xp` must satisfy lo < hi \[m\]"):
        Region(xp=xp)


@pytest.mark.parametrize("xp", [(float("nan"), 0.05), (-0.05, float("inf"))])
def test_region_nonfinite_xp(xp):
    with pytest.raises(ValueError, match=r"`xp` must be finite \[m\]"):
        Region(xp=xp)


def test_region_xp_not_a_pair():
    with pytest.raises(ValueError, match="`xp` must be a pair"):
        Region(xp=0.05)


@pytest.mark.parametrize("f", [1.0, 1.5, 0.0, -0.1])
def test_region_pl_frac_outside_open_unit_interval(f):
    with pytest.raises(ValueError, match=r"`pl_frac` must satisfy 0 < pl_frac < 1 \[-\].*got " + repr(f)):
        Region(pl_frac=f)


@pytest.mark.parametrize("f", [float("nan"), float("inf")])
def test_region_pl_frac_nonfinite(f):
    with pytest.raises(ValueError, match="`pl_frac` must be finite"):
        Region(pl_frac=f)


def test_region_pl_frac_just_inside_bounds():
    assert Region(pl_frac=1.0 - 1e-12).pl_frac < 1.0
    assert Region(pl_frac=1e-12).pl_frac > 0.0


def test_region_stroke_both_sides():
    half = 0.5 * P0.L
    Region(xp=(-half, half)).check(P0)                     # exactly the stroke: accepted
    with pytest.raises(ValueError, match=r"`xp` must lie inside the stroke \[-L/2, L/2\]"):
        Region(xp=(-half - 1e-6, 0.05)).check(P0)
    with pytest.raises(ValueError, match="inside the stroke"):
        Region(xp=(-0.05, half + 1e-6)).check(P0)


def test_region_chamber_volumes_both_sides():
    A = P0.A
    # V1 = V01 + A x_p at x_p = -0.05 is zero for V01 = 0.05 A: rejected; slightly larger: accepted
    with pytest.raises(ValueError, match=r"chamber volume V1 = V01 \+ A1 x_p positive"):
        Region().check(P0.replace(V01=0.05 * A))
    Region().check(P0.replace(V01=0.05 * A * (1 + 1e-9)))
    with pytest.raises(ValueError, match=r"chamber volume V2 = V02 - A2 x_p positive"):
        Region().check(P0.replace(V02=0.04 * A))


def test_region_contains_boundary():
    r = Region()
    Ps = 15e6
    assert r.contains(0.05, r.pl_frac * Ps, Ps)
    assert not r.contains(0.0500001, 0.0, Ps)
    assert not r.contains(0.0, r.pl_frac * Ps * (1 + 1e-12), Ps)


# ---------------------------------------------------------------------------
# Premise (Eqs. 27-28)

def test_premise_index1_is_maximum():
    p = Premise("k", 20e3, 36e3)
    assert p.weights(36e3) == (1.0, 0.0)           # S1 is the weight of k1 = k_max
    assert p.weights(20e3) == (0.0, 1.0)
    w1, w2 = p.weights(30e3)
    assert w1 == pytest.approx((30e3 - 20e3) / (36e3 - 20e3), rel=1e-15)    # Eq. 28a
    assert w1 + w2 == pytest.approx(1.0, abs=1e-15)
    assert w1 * 36e3 + w2 * 20e3 == pytest.approx(30e3, rel=1e-15)          # Eq. 27
    assert p.values == (36e3, 20e3)


def test_premise_outside_interval_leaves_unit_interval():
    p = Premise("k", 20e3, 36e3)
    w1, w2 = p.weights(36e3 * (1 + 1e-9))
    assert w1 > 1.0 and w2 < 0.0
    w1, w2 = p.weights(20e3 * (1 - 1e-9))
    assert w1 < 0.0 and w2 > 1.0
    assert w1 + w2 == pytest.approx(1.0, abs=1e-12)


def test_premise_degenerate():
    p = Premise("d", 250.0, 250.0)
    assert p.weights(250.0) == (1.0, 0.0)
    with pytest.raises(ValueError, match="cannot be represented by the degenerate range"):
        p.weights(251.0)


def test_premise_reciprocal_is_affine_in_inverse():
    m_lo, m_hi = 11.0, 11.4
    p = Premise("m", m_lo, m_hi, reciprocal=True)
    assert p.weights(m_hi) == pytest.approx((1.0, 0.0), abs=1e-15)      # vertex m1 = m_max
    assert p.coordinates == (1.0 / m_hi, 1.0 / m_lo)
    rng = np.random.default_rng(7)
    for m in rng.uniform(m_lo, m_hi, 20):
        w1, w2 = p.weights(m)
        assert 0.0 <= w1 <= 1.0 and 0.0 <= w2 <= 1.0
        assert w1 / m_hi + w2 / m_lo == pytest.approx(1.0 / m, rel=1e-14)
        assert w1 == pytest.approx(m_hi * (m - m_lo) / (m * (m_hi - m_lo)), rel=1e-12)
    # affine in 1/m, not in m: at the arithmetic midpoint the weight is not 1/2
    assert p.weights(0.5 * (m_lo + m_hi))[0] != pytest.approx(0.5, abs=1e-6)


def test_premise_bad_input():
    with pytest.raises(ValueError, match="lo <= hi"):
        Premise("k", 2.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        Premise("k", float("nan"), 1.0)
    with pytest.raises(ValueError, match="positive"):
        Premise("m", 0.0, 1.0, reciprocal=True)
    with pytest.raises(ValueError, match="`k` must be finite"):
        Premise("k", 0.0, 1.0).weights(float("nan"))


# ---------------------------------------------------------------------------
# sector bounds

def test_sector_table4_hand_values():
    s = sector_bounds("table4")
    # g1 = K_v w/sqrt(2) sqrt(18.6 MPa (1 + 2/3)) = 2.7255e-4 * 5567.76 = 1.51748 m^2/s
    assert s.g1 == pytest.approx(C_G * math.sqrt(18.6e6 * 5.0 / 3.0), rel=1e-14)
    assert s.g1 == pytest.approx(1.51748, rel=1e-5)
    # g2 = K_v w/sqrt(2) sqrt(13.8 MPa (1 - 2/3)) = 2.7255e-4 * 2144.76 = 0.584549 m^2/s
    assert s.g2 == pytest.approx(C_G * math.sqrt(13.8e6 / 3.0), rel=1e-14)
    assert s.g2 == pytest.approx(0.584549, rel=1e-5)
    # h1 = 710 MPa (1/(234e-6 + 633e-6*0.05) + 1/(234e-6 - 633e-6*0.05)) = 6.18146e12 Pa/m^3
    assert s.h1 == pytest.approx(_z2_hand(0.05, 710e6), rel=1e-14)
    assert s.h1 == pytest.approx(6.18146e12, rel=1e-5)
    # h2 = 2 * 690 MPa / 234e-6 m^3 = 5.89744e12 Pa/m^3
    assert s.h2 == pytest.approx(2 * 690e6 / 234e-6, rel=1e-14)
    assert {(p["Ps"], p["PL"], p["sgn_xv"]) for p in s.g1_at} == {(18.6e6, -12.4e6, 1.0), (18.6e6, 12.4e6, -1.0)}
    assert {(p["Ps"], p["sgn_xv"]) for p in s.g2_at} == {(13.8e6, 1.0), (13.8e6, -1.0)}
    assert all(p["PL"] == pytest.approx(p["sgn_xv"] * 9.2e6, rel=1e-15) for p in s.g2_at)
    assert {(p["beta"], p["xp"]) for p in s.h1_at} == {(710e6, -0.05), (710e6, 0.05)}
    assert [(p["beta"], p["xp"]) for p in s.h2_at] == [(690e6, 0.0)]
    assert s.preset == "physical"
    assert any("Eq. 21a" in n for n in s.notes)


def test_sector_table3_beta_range():
    s = sector_bounds("table3")
    assert s.h1 == pytest.approx(_z2_hand(0.05, 1030e6), rel=1e-14)
    assert s.h2 == pytest.approx(2 * 345e6 / 234e-6, rel=1e-14)
    assert s.g1 == sector_bounds("table4").g1       # same P_s range


def _z1_grid(base, ps_range, f, n=21):
    vals = []
    for Ps in np.linspace(*ps_range, n):
        for PL in np.linspace(-f * Ps, f * Ps, 2 * n + 1):
            for sg in (1.0, -1.0):
                vals.append(z1(float(PL), sg, float(Ps), base.Pr, base.Kv, base.w, base.alpha, base.p_lam)[0])
    return np.array(vals)


def _z2_grid(base, beta_range, xp, n=41):
    return np.array([z2(float(x), float(b), base.V01, base.V02, base.A1, base.A2)[0]
                     for b in np.linspace(*beta_range, 5) for x in np.linspace(*xp, n)])


@pytest.mark.parametrize("base,region", [
    (P0, Region()),
    (P0.replace(V01=200e-6, V02=260e-6), Region()),                    # x* = 0.0474 m inside
    (P0.replace(V01=200e-6, V02=260e-6), Region(xp=(-0.05, 0.02))),     # x* clipped to 0.02
    (P0.replace(alpha=0.8, V02=190e-6), Region(pl_frac=0.6)),           # single rod
    (P0.replace(Pr=0.3e6, p_lam=2e5), Region(xp=(-0.1, 0.03), pl_frac=0.5)),
])
def test_sector_bounds_enclose_dense_grid(base, region):
    box = {"Ps": (13.8e6, 18.6e6), "beta": (500e6, 900e6)}
    s = sector_bounds(box, region, base=base)
    zg = _z1_grid(base, box["Ps"], region.pl_frac)
    assert zg.max() == pytest.approx(s.g1, rel=1e-14) and zg.min() == pytest.approx(s.g2, rel=1e-14)
    assert np.all(zg <= s.g1 * (1 + 1e-14)) and np.all(zg >= s.g2 * (1 - 1e-14))
    hg = _z2_grid(base, box["beta"], region.xp)
    assert np.all(hg <= s.h1 * (1 + 1e-14)) and np.all(hg >= s.h2 * (1 - 1e-14))
    assert hg.max() == pytest.approx(s.h1, rel=1e-14)
    assert hg.min() == pytest.approx(s.h2, rel=1e-4)        # the grid misses x* by < half a cell


def test_sector_minimum_at_interior_stationary_point():
    base = P0.replace(V01=200e-6, V02=260e-6)
    xs = z2_stationary_point(base)
    assert xs == pytest.approx((260e-6 - 200e-6) / (2 * P0.A), rel=1e-14)
    s = sector_bounds("table4", base=base)
    assert [p["xp"] for p in s.h2_at] == [xs]
    # clipped: region ends below x*
    s2 = sector_bounds("table4", Region(xp=(-0.05, 0.02)), base=base)
    assert [p["xp"] for p in s2.h2_at] == [0.02]
    assert s2.h2 > s.h2


def test_sector_pl_frac_versus_alpha_both_sides():
    base = P0.replace(alpha=0.5, V02=117e-6)
    with pytest.raises(ValueError, match=r"`pl_frac` = 0.6.* non-positive .*pl_frac < min\(1, alpha\)"):
        sector_bounds("table4", Region(pl_frac=0.6), base=base)
    s = sector_bounds("table4", Region(pl_frac=0.49), base=base)
    assert s.g2 > 0.0


def test_sector_presets():
    p3 = sector_bounds("table3", preset="paper")
    p4 = sector_bounds("table4", preset="paper")
    for k, v in PAPER_EQ61.items():
        assert getattr(p3, k) == v and getattr(p4, k) == v
    assert p4.g1_at == () and p4.preset == "paper"
    assert p4.to_dict()["ranges"]["beta"] == [690e6, 710e6]
    with pytest.raises(ValueError, match="`preset` must be one of"):
        sector_bounds("table4", preset="printed")


def test_sector_bad_ranges_and_region():
    with pytest.raises(ValueError, match="unknown range set"):
        sector_bounds("table5")
    with pytest.raises(ValueError, match="lo <= hi"):
        sector_bounds({"Ps": (18e6, 14e6)})
    with pytest.raises(ValueError, match="finite"):
        sector_bounds({"beta": (float("nan"), 7e8)})
    with pytest.raises(ValueError, match="`region` must be"):
        sector_bounds("table4", (-0.05, 0.05))


def test_sector_degenerate_ranges():
    s = sector_bounds({}, base=P0)            # everything fixed at nominal
    assert s.g1 == pytest.approx(C_G * math.sqrt(P0.Ps * 5.0 / 3.0), rel=1e-14)
    assert s.h2 == pytest.approx(2 * P0.beta / P0.V01, rel=1e-14)
    assert s.g1 > s.g2 and s.h1 > s.h2


# ---------------------------------------------------------------------------
# Eq. 21 and Eq. 61 audits

@pytest.mark.parametrize("base", [P0, P0.replace(alpha=0.8, V02=190e-6), P0.replace(alpha=1.3, V02=300e-6)])
def test_eq21_corrected_derivative_vanishes_printed_does_not(base):
    e = eq21_check(base)
    assert abs(e["dz2_at_x_star"]) <= 1e-12 * e["dz2_scale"]
    assert e["printed_21a_min"] > 0.0                 # printed Eq. 21a has no root
    assert e["z2_21b_printed"] == pytest.approx(e["z2_at_x_star"], rel=1e-12)   # Eq. 21b is right
    assert any("Eq. 21a: sign error" in f for f in e["findings"])
    if e["eq21c_x"] is not None:
        assert e["eq21c_volume_V2"] < 0.0 or base.V01 + base.A1 * e["eq21c_x"] < 0.0


def test_eq22_stroke_end_is_unphysical_for_table3():
    e = eq21_check(P0)
    assert e["eq22_V2_at_L"] == pytest.approx(234e-6 - 633e-6 * 0.61, rel=1e-12)
    assert e["eq22_V2_at_L"] < 0.0
    assert any("Eq. 22b" in f for f in e["findings"])


def test_eq61_recomputed_as_printed():
    e = eq61_check("table4")
    a = e["as_printed"]
    assert a["g1"] == pytest.approx(C_G * math.sqrt(18.6e6 + 2.0 / 3.0 * 18.6e6), rel=1e-14)
    assert a["g2@13.6"] == pytest.approx(C_G * math.sqrt(13.6e6 - 2.0 / 3.0 * 13.6e6), rel=1e-14)
    assert a["g2@13.6"] == pytest.approx(0.580297, rel=1e-5)
    # the printed g are ~1.507 x K_v w/sqrt(2) sqrt(.), not K_v w/sqrt(2) sqrt(.)
    assert e["g_ratio"]["g1"] == pytest.approx(1.5071, abs=1e-4)
    # printed g2 follows from 13.8 MPa (same factor as g1), not from the printed 13.6 MPa
    assert abs(e["g_ratio"]["g2@13.8"] - e["g_ratio"]["g1"]) < 1e-4
    assert abs(e["g_ratio"]["g2@13.6"] - e["g_ratio"]["g1"]) > 1e-2
    assert e["g1_over_g2"]["printed"] == pytest.approx(e["g1_over_g2"]["sqrt@13.8"], rel=1e-4)
    # printed h need beta ~600 MPa with Table 3 volumes, outside Table 4's [690, 710] MPa
    hi = e["h_implied"]
    assert 595e6 < hi["beta_from_h1"] < 610e6 and 595e6 < hi["beta_from_h2"] < 610e6
    assert hi["V0_from_ratio"] == pytest.approx(273.65e-6, rel=1e-4)
    assert _z2_hand(0.05, hi["beta_from_pair"], V0=hi["V0_from_ratio"]) == pytest.approx(PAPER_EQ61["h1"], rel=1e-10)


def test_compare_presets_table4():
    c = compare_presets("table4")
    assert c["ratio"]["g1"] == pytest.approx(2.287 / 1.517479, rel=1e-5)
    assert c["ratio"]["g2"] == pytest.approx(0.881 / 0.584549, rel=1e-5)
    assert c["ratio"]["h1"] == pytest.approx(5.233e12 / 6.181462e12, rel=1e-5)
    assert c["ratio"]["h2"] == pytest.approx(5.163e12 / 5.897436e12, rel=1e-5)
    for k in ("g1", "g2", "h1", "h2"):
        assert c["rel_diff"][k] == pytest.approx(c["ratio"][k] - 1.0, rel=1e-12)
    assert c["paper_is_sector"] == {"z1": False, "z2": False}
    assert c["physical"]["preset"] == "physical" and c["paper"]["preset"] == "paper"
    text = " ".join(c["findings"])
    for eq in ("Eq. 21a", "Eq. 22b", "Eq. 61b", "Eq. 61c"):
        assert eq in text
