"""Tests of certify.model.tsmodel: vertex matrices, memberships and exactness against hsim.model.closed_loop."""
import itertools

import numpy as np
import pytest

from certify.model.sector import Region, sector_bounds
from certify.model.tsmodel import (VertexModel, equilibrium, memberships, qft_vertices, single_rod_vertices,
                             vertex_eigs)
from hsim.model.controller import Controller, qft
from hsim.model.closed_loop import state_names, pack, reduced_rhs
from hsim.model.params import nominal, ranges

P0 = nominal()
CTRL = qft()


@pytest.fixture(scope="module")
def m4():
    return qft_vertices("table4")


@pytest.fixture(scope="module")
def m4_paper():
    return qft_vertices("table4", preset="paper")


def _rho(i, j, l, n, r, w):
    """Eq. 60: rho = w + 2(r-1) + 4(n-1) + 8(l-1) + 16(j-1) + 32(i-1)."""
    return w + 2 * (r - 1) + 4 * (n - 1) + 8 * (l - 1) + 16 * (j - 1) + 32 * (i - 1)


def test_qft_vertex_layout(m4):
    assert m4.vertices.shape == (64, 8, 8) and m4.vertices.dtype == np.float64
    assert m4.state_names == state_names("reduced", 3)
    assert m4.model == "qft" and m4.preset == "physical"
    assert m4.ranges == ranges("table4")
    assert set(m4.sector) >= {"region", "g1", "g2", "h1", "h2"}
    sb = sector_bounds("table4")
    box = ranges("table4")
    wv2 = P0.omega_v ** 2
    for i, j, l, n, r, w in itertools.product((1, 2), repeat=6):
        rho = _rho(i, j, l, n, r, w)
        lab = m4.labels[rho - 1]
        assert lab == {"g": f"g{i}", "h": f"h{j}", "k": f"k{l}", "d": f"d{n}", "m": f"m{r}", "ksp": f"ksp{w}"}
        g = sb.g1 if i == 1 else sb.g2
        h = sb.h1 if j == 1 else sb.h2
        k = box["k"][2 - l]            # index 1 = maximum
        d = box["d"][2 - n]
        m = box["m"][2 - r]
        ksp = box["ksp"][2 - w]
        A = m4.vertex(rho)
        assert A[1, 0] == pytest.approx(-k / m, rel=1e-15)
        assert A[1, 1] == pytest.approx(-d / m, rel=1e-15)
        assert A[1, 2] == pytest.approx(P0.A / m, rel=1e-15)
        assert A[2, 1] == pytest.approx(-P0.A * h, rel=1e-15)
        assert A[2, 3] == pytest.approx(h * g, rel=1e-15)
        np.testing.assert_allclose(A[4, 5:], ksp * wv2 * CTRL.C.ravel(), rtol=1e-15)
        np.testing.assert_array_equal(A[5:, 0], -CTRL.B.ravel())
        np.testing.assert_array_equal(A[5:, 5:], CTRL.A)
        assert A[0, 1] == 1.0 and A[3, 4] == 1.0
        assert A[4, 3] == -wv2 and A[4, 4] == pytest.approx(-2 * P0.xi_v * P0.omega_v, rel=1e-15)
    # vertex 1 is all maxima; vertex 2 differs only in k_sp; vertex 33 only in g
    assert m4.vertex_values[0]["m"] == pytest.approx(11.4, rel=1e-15)
    assert m4.labels[1]["ksp"] == "ksp2" and m4.labels[32]["g"] == "g2"
    with pytest.raises(ValueError, match="`rho` must be in 1..64"):
        m4.vertex(65)


def test_vertex_eigs(m4):
    ab = vertex_eigs(m4)
    assert ab.shape == (64,)
    for rho in (1, 17, 64):
        assert ab[rho - 1] == pytest.approx(np.linalg.eigvals(m4.vertex(rho)).real.max(), rel=1e-12)
    assert np.all(ab < 0.0)          # every physical table-4 vertex is Hurwitz (LMIs decide the rest)


def _random_state(rng, th, region, xpd_choices):
    f = region.pl_frac
    x = np.array([rng.uniform(*region.xp), rng.uniform(-0.5, 0.5), rng.uniform(-f, f) * th["Ps"],
                  rng.choice([-1.0, 1.0]) * rng.uniform(0.0, 3e-4), rng.uniform(-0.5, 0.5),
                  *rng.uniform(-1e-3, 1e-3, 3)])
    return x, float(rng.choice(xpd_choices))


def _check_exact(model, x, th, xpd, q):
    base = P0.replace(**th)
    dy = np.zeros(8)
    reduced_rhs(0.0, x, pack(base, CTRL, xpd), dy)
    xeq = equilibrium(xpd, th["k"], base.A, 3)
    e = x - xeq
    Aq = model.combine(q)
    ts = Aq @ e
    # relative error on the whole vector
    assert np.linalg.norm(ts - dy) <= 1e-12 * np.linalg.norm(dy)
    # and row by row against a rounding-error scale of the terms involved
    scale = np.abs(np.tensordot(q, np.abs(model.vertices), axes=1)) @ (np.abs(e) + np.abs(xeq)) + np.abs(dy)
    assert np.all(np.abs(ts - dy) <= 1e-12 * scale + 1e-300)


@pytest.mark.parametrize("table", ["table4", "table3"])
def test_qft_exact_inside_region(table):
    model = qft_vertices(table)
    box = ranges(table)
    rng = np.random.default_rng(20150801)
    region = model.region
    xpds = [-0.04, 0.0, 0.02, 0.045]
    seen = set()
    for _ in range(300):
        th = {k: rng.uniform(*box[k]) for k in box}
        x, xpd = _random_state(rng, th, region, xpds)
        seen.add(xpd)
        q = memberships(x, th, x_pd=xpd, model=model)
        assert q.shape == (64,)
        assert np.all(q >= 0.0) and np.all(q <= 1.0)
        assert abs(q.sum() - 1.0) <= 1e-12
        _check_exact(model, x, th, xpd, q)
    assert seen == set(xpds)


def test_qft_exact_on_the_box_corners(m4):
    # parameters at the box corners and states on the region boundary: grades hit 0/1 exactly
    box = ranges("table4")
    rng = np.random.default_rng(3)
    f = m4.region.pl_frac
    for corner in itertools.product((0, 1), repeat=6):
        th = {k: box[k][c] for k, c in zip(box, corner)}
        sg = rng.choice([-1.0, 1.0])
        x = np.array([0.05 * rng.choice([-1, 1]), 0.1, -sg * f * th["Ps"], sg * 1e-4, 0.0, 1e-4, -1e-4, 1e-4])
        q = memberships(x, th, x_pd=0.02, model=m4)
        assert np.all(q >= -1e-15) and np.all(q <= 1.0 + 1e-15)
        assert abs(q.sum() - 1.0) <= 1e-12
        _check_exact(m4, x, th, 0.02, q)


def _nominal_theta():
    """Centre of the table-4 box (the nominal m = 12.3 kg and beta = 689 MPa lie outside it)."""
    return {k: 0.5 * (lo + hi) for k, (lo, hi) in ranges("table4").items()}


def test_qft_outside_region_pressure(m4):
    th = _nominal_theta()
    th["Ps"] = 18.6e6
    f = m4.region.pl_frac
    base_x = np.array([0.0, 0.1, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0])
    inside = base_x.copy()
    inside[2] = -f * th["Ps"]                         # boundary |P_L| = f P_s, x_v >= 0: z1 = g1
    q = memberships(inside, th, x_pd=0.02, model=m4)
    assert np.all(q >= 0.0) and np.all(q <= 1.0)
    outside = base_x.copy()
    outside[2] = -(f + 0.01) * th["Ps"]               # |P_L| > f P_s: z1 > g1
    q = memberships(outside, th, x_pd=0.02, model=m4)
    assert q.min() < 0.0
    assert abs(q.sum() - 1.0) <= 1e-12               # the identity is algebraic, the convexity is lost
    _check_exact(m4, outside, th, 0.02, q)
    # other side: P_s at its minimum, P_L beyond +f P_s, x_v >= 0: z1 < g2
    th["Ps"] = 13.8e6
    low = base_x.copy()
    low[2] = (f + 0.01) * th["Ps"]
    assert memberships(low, th, x_pd=0.0, model=m4).min() < 0.0
    low[2] = f * th["Ps"]
    assert memberships(low, th, x_pd=0.0, model=m4).min() >= 0.0


def test_qft_outside_region_position(m4):
    th = _nominal_theta()
    th["beta"] = 710e6
    x = np.array([0.05, 0.1, 1e6, 1e-4, 0.0, 0.0, 0.0, 0.0])
    q = memberships(x, th, x_pd=0.02, model=m4)
    assert np.all(q >= 0.0) and np.all(q <= 1.0)
    x[0] = 0.06                                       # beyond the region: z2 > h1
    q = memberships(x, th, x_pd=0.02, model=m4)
    assert q.min() < 0.0
    x[0] = -0.06
    assert memberships(x, th, x_pd=0.02, model=m4).min() < 0.0


def test_qft_parameter_outside_box(m4):
    th = _nominal_theta()
    x = np.array([0.0, 0.1, 1e6, 1e-4, 0.0, 0.0, 0.0, 0.0])
    th["k"] = 36e3
    assert memberships(x, th, x_pd=0.02, model=m4).min() >= 0.0
    th["k"] = 37e3
    assert memberships(x, th, x_pd=0.02, model=m4).min() < 0.0
    th["k"] = 30e3
    th["m"] = 11.5                                    # above m_max = 11.4
    assert memberships(x, th, x_pd=0.02, model=m4).min() < 0.0


def test_paper_preset_not_exact_sector(m4_paper):
    # the paper's g, h do not bound the physical z1, z2: a physical state has grades outside [0, 1]
    box = ranges("table4")
    rng = np.random.default_rng(11)
    region = m4_paper.region
    for _ in range(20):
        th = {k: rng.uniform(*box[k]) for k in box}
        x, xpd = _random_state(rng, th, region, [0.0, 0.03])
        q = memberships(x, th, x_pd=xpd, model=m4_paper)
        # z2 >= 2 * 690 MPa / 234 cm^3 = 5.90e12 > h1(paper) = 5.233e12 everywhere in the region
        assert q.min() < 0.0 or q.max() > 1.0
        assert abs(q.sum() - 1.0) <= 1e-12
        _check_exact(m4_paper, x, th, xpd, q)     # algebraic identity only


def test_memberships_bad_input(m4):
    th = _nominal_theta()
    x = np.zeros(8)
    with pytest.raises(ValueError, match="`x_pd` = 0.06 .* outside the validity region"):
        memberships(x, th, x_pd=0.06, model=m4)
    with pytest.raises(ValueError, match="outside the validity region"):
        memberships(x, th, x_pd=float("nan"), model=m4)
    with pytest.raises(ValueError, match="`x_pd` \\[m\\] is required"):
        memberships(x, th, x_pd=None, model=m4)
    memberships(x, th, x_pd=0.05, model=m4)            # on the region boundary: accepted
    del th["k"]
    with pytest.raises(ValueError, match="theta must give `k`"):
        memberships(x, th, x_pd=0.0, model=m4)
    th["k"] = float("nan")
    with pytest.raises(ValueError, match="theta\\[`k`\\] must be a finite real number"):
        memberships(x, th, x_pd=0.0, model=m4)
    with pytest.raises(ValueError, match="at least the 5 finite plant states"):
        memberships(np.zeros(3), _nominal_theta(), x_pd=0.0, model=m4)


def test_qft_vertices_bad_input():
    with pytest.raises(ValueError, match="must be nonsingular"):
        qft_vertices("table4", controller=Controller.from_tf([1.0, 2.0], [1.0, 3.0, 0.0]))
    with pytest.raises(ValueError, match="`pl_frac` must satisfy"):
        qft_vertices("table4", region=Region(pl_frac=1.0))
    with pytest.raises(ValueError, match="`preset` must be one of"):
        qft_vertices("table4", preset="nope")


def test_vertex_model_validation():
    with pytest.raises(ValueError, match=r"shape \(r, n, n\)"):
        VertexModel(np.zeros((2, 3, 4)), ("a",) * 3, "x", {}, {}, "physical", [{}, {}])
    with pytest.raises(ValueError, match="state_names"):
        VertexModel(np.zeros((2, 3, 3)), ("a",) * 2, "x", {}, {}, "physical", [{}, {}])
    with pytest.raises(ValueError, match="labels"):
        VertexModel(np.zeros((2, 3, 3)), ("a",) * 3, "x", {}, {}, "physical", [{}])
    with pytest.raises(ValueError, match="finite"):
        VertexModel(np.full((1, 2, 2), np.nan), ("a", "b"), "x", {}, {}, "physical", [{}])


# ---------------------------------------------------------------------------
# single-rod actuator, Eqs. 25-30

SR = P0.replace(alpha=0.8, V02=190e-6)


def test_single_rod_layout():
    m = single_rod_vertices(SR)
    assert m.vertices.shape == (4, 5, 5) and m.inputs.shape == (4, 5, 1)
    assert [l for l in m.labels] == [{"g": "g1", "h": "h1"}, {"g": "g1", "h": "h2"},
                                     {"g": "g2", "h": "h1"}, {"g": "g2", "h": "h2"}]
    m8 = single_rod_vertices(SR, ranges={"k": (0.0, 60e3)})
    assert m8.vertices.shape == (8, 5, 5)
    sb = sector_bounds({"k": (0.0, 60e3)}, base=SR)
    for i, j, l in itertools.product((1, 2), repeat=3):
        rho = l + 2 * (j - 1) + 4 * (i - 1)              # Eq. 30
        A = m8.vertex(rho)
        k = 60e3 if l == 1 else 0.0
        g = sb.g1 if i == 1 else sb.g2
        h = sb.h1 if j == 1 else sb.h2
        assert A[1, 0] == pytest.approx(-k / SR.m, abs=1e-15)
        assert A[2, 1] == pytest.approx(-SR.A1 * h, rel=1e-15)
        assert A[2, 3] == pytest.approx(h * g, rel=1e-15)
        assert m8.inputs[rho - 1][4, 0] == pytest.approx(SR.ksp * SR.omega_v ** 2, rel=1e-15)
    with pytest.raises(ValueError, match="`x_pd` must be None for the open-loop"):
        memberships(np.zeros(5), {"k": 1e3}, x_pd=0.0, model=m8)
    with pytest.raises(ValueError, match="takes uncertain Ps, beta, k only"):
        single_rod_vertices(SR, ranges={"m": (11.0, 12.0)})


def test_single_rod_exact_against_reduced_rhs():
    box = {"Ps": (14e6, 18e6), "beta": (600e6, 800e6), "k": (0.0, 60e3)}
    region = Region(pl_frac=0.6)                      # f < alpha = 0.8
    m = single_rod_vertices(SR, ranges=box, region=region)
    rng = np.random.default_rng(25)
    for _ in range(200):
        th = {k: rng.uniform(*v) for k, v in box.items()}
        base = SR.replace(**th)
        x = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.5, 0.5), rng.uniform(-0.6, 0.6) * th["Ps"],
                      rng.uniform(-3e-4, 3e-4), rng.uniform(-0.5, 0.5), *rng.uniform(-1e-3, 1e-3, 3)])
        xpd = 0.01
        q = memberships(x, th, x_pd=None, model=m)
        assert q.shape == (8,) and np.all(q >= 0.0) and np.all(q <= 1.0)
        assert abs(q.sum() - 1.0) <= 1e-12
        dy = np.zeros(8)
        reduced_rhs(0.0, x, pack(base, CTRL, xpd), dy)
        u = float(CTRL.C.ravel() @ x[5:] + CTRL.D[0, 0] * (xpd - x[0]))
        ts = m.combine(q) @ x[:5] + np.tensordot(q, m.inputs, axes=1).ravel() * u
        assert np.linalg.norm(ts - dy[:5]) <= 1e-12 * np.linalg.norm(dy[:5])


def test_vertex_model_feeds_the_lmi(m4):
    # the LMI code consumes .vertices, .state_names, .model, .ranges, .sector, .preset
    from certify.lmi import certify_cqlf

    cert = certify_cqlf(m4, decay_rate=0.0, backend="clarabel")
    assert cert.model == "qft" and cert.preset == "physical"
    assert cert.ranges == {k: [lo, hi] for k, (lo, hi) in ranges("table4").items()}
    assert cert.sector["g1"] == m4.sector["g1"]
    assert not cert.certified          # Eq. 32 is infeasible for the physical table-4 sectors
