"""Certified region of attraction (certify.bounds, certify.roa, certify roa / roa-design).

Boundaries are tested on both sides: the largest certified step passes the exact test
and the next float fails it; c* is checked against an independent exact inverse and
moves the right way when P is perturbed. The analytic case (diagonal P) has a closed
form stated next to it. Monte Carlo: reduced-model trajectories (hsim.simulate) started
inside the certified sublevel set never leave it and V = e^T P e does not increase.
"""
import dataclasses
import json
import math
import warnings
from fractions import Fraction
from types import SimpleNamespace

import numpy as np
import pytest

from certify.model import coords
from certify.kinds import load, save
from hsim_certify.cli.certify import main
from hsim_certify.roa_plot import plot_roa, projection_ellipse
from certify.exact.dyadic import ceil_float, floor_float
from certify.exact.linalg import exact_inverse
from certify.bounds import Condition, cqlf_box_bound, pdlf_box_bound, quadratic_step_bound
from certify.roa import analyze, check_trajectory, design_roa, nominal_ranges, relative_box
from certify.model.sector import Region
from hsim.model import params as hp
from hsim.simulation import simulate, simulate_batch

warnings.filterwarnings("ignore", message="Solution may be inaccurate")


# ---------------------------------------------------------------------------
# fixtures: one fast design at the nominal point, one on the +-0.5 % box, one paper-preset design
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def nominal_design():
    """Common P for the frozen nominal point (4 distinct vertices), designed for a 12 mm step."""
    d = design_roa(nominal_ranges(), x_pd=0.012)
    assert d.certificate is not None and d.certified
    return d


@pytest.fixture(scope="module")
def box_design():
    """Common P for the +-0.5 % box around nominal (64 vertices), designed for a 12 mm step."""
    d = design_roa(relative_box(0.005), x_pd=0.012)
    assert d.certificate is not None and d.certified
    return d


@pytest.fixture(scope="module")
def box_file(box_design, tmp_path_factory):
    path = tmp_path_factory.mktemp("roa") / "box.h5"
    save(box_design.certificate, path)
    return path


# ---------------------------------------------------------------------------
# exact helpers
# ---------------------------------------------------------------------------
def test_float_rounding_helpers_bracket_the_exact_value():
    x = Fraction(1, 3)
    lo, hi = floor_float(x), ceil_float(x)
    assert Fraction(lo) <= x <= Fraction(hi) and math.nextafter(lo, math.inf) == hi
    assert floor_float(Fraction(1, 4)) == ceil_float(Fraction(1, 4)) == 0.25      # exactly representable


def test_exact_inverse_and_cramer_diagonal_agree(box_design):
    P = box_design.certificate.P
    Q = exact_inverse(P)
    F = [[Fraction(float(v)) for v in row] for row in P]
    n = len(F)
    # P Q = I exactly
    for i in range(n):
        for j in range(n):
            assert sum(F[i][k] * Q[k][j] for k in range(n)) == (1 if i == j else 0)
    # the Cramer (Bareiss) route of the ROA code gives the same diagonal entries, exactly
    bb = cqlf_box_bound(P, region=box_design.model.region, ranges=box_design.model.ranges, A=hp.nominal().A)
    qs = {c.face: c.q for c in bb.conditions}
    assert qs["x_p <= hi"] == Q[0][0] and qs["P_L <= f P_s"] == Q[2][2]


def test_non_pd_or_asymmetric_P_is_rejected():
    reg = Region(xp=(-0.75, 0.75), pl_frac=0.5)
    rng = {"Ps": (1e6, 1e6), "k": (1.0, 1.0)}
    bad = np.eye(8)
    bad[4, 4] = -1.0
    with pytest.raises(ValueError, match="positive definite"):
        cqlf_box_bound(bad, region=reg, ranges=rng, A=1.0)
    asym = np.eye(8)
    asym[0, 1] = 1e-3
    with pytest.raises(ValueError, match="exactly symmetric"):
        cqlf_box_bound(asym, region=reg, ranges=rng, A=1.0)


# ---------------------------------------------------------------------------
# analytic case
# ---------------------------------------------------------------------------
def test_diagonal_P_closed_form_max_step_is_exact():
    # P = diag(1, 1, 3, 1, ...), kappa = k/A = 1: w = u^T P u = 1 + 3 = 4, (P^-1)_11 = 1.
    # Face x_p <= 0.75: s sqrt(w q1) = 2 s <= 0.75 - s  =>  s* = 0.25 exactly (a float);
    # the P_L faces (f P_s = 5e5 Pa) are far away. c*(0.25) = (0.75 - 0.25)^2 / 1 = 0.25 = V(e0) = 0.25^2 * 4.
    P = np.diag([1.0, 1.0, 3.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    bb = cqlf_box_bound(P, region=Region(xp=(-0.75, 0.75), pl_frac=0.5), ranges={"Ps": (1e6, 1e6), "k": (1.0, 1.0)},
                        A=1.0)
    assert bb.max_step(1) == 0.25 and bb.max_step(-1) == 0.25
    assert bb.ok(0.25) and bb.ok(-0.25)
    assert not bb.ok(math.nextafter(0.25, 1.0)) and not bb.ok(math.nextafter(-0.25, -1.0))
    assert bb.c_star(0.25) == Fraction(1, 4) == bb.v0(0.25)
    assert bb.binding(0.25).face == "x_p <= hi"


def test_quadratic_bound_is_respected(nominal_design):
    an = nominal_design.analysis
    # Cauchy-Schwarz: no centred ellipsoid certifies more than hi/2 (here 0.025 m)
    assert an.quadratic_bound() == 0.025
    assert 0.0 < an.max_step() < an.quadratic_bound()
    assert quadratic_step_bound(Region(xp=(-0.02, 0.08)), hp.ranges("table4"), hp.nominal().A) == 0.04


# ---------------------------------------------------------------------------
# a real certificate: both sides of every boundary
# ---------------------------------------------------------------------------
def test_max_step_boundary_both_sides(box_design):
    an = box_design.analysis
    s = an.max_step()
    assert an.proof and an.reasons == []
    assert an.ok(s) and not an.ok(math.nextafter(s, 1.0))
    assert an.ok(s * (1 - 1e-9)) and not an.ok(s * (1 + 1e-9))
    assert an.ok(0.012)                               # the design step
    sn = an.max_step(-1)
    assert an.ok(-sn) and not an.ok(math.nextafter(-sn, -1.0))
    rep = an.report(s)
    assert rep["certified"] and rep["V0"] <= rep["c_star"] * (1 + 1e-12)
    rep2 = an.report(math.nextafter(s, 1.0))
    assert not rep2["certified"]


def test_c_star_exact_and_perturbed_P(box_design):
    an = box_design.analysis
    P = an.P
    x = 0.01
    cs = an.c_star_exact(x)
    # independent exact value: min over faces and box corners of b^2 / (P^-1)_ii, with the full exact inverse
    Q = exact_inverse(P)
    reg, A = an.region, Fraction(an.A)
    fps = Fraction(reg.pl_frac) * Fraction(an.ranges["Ps"][0])
    s = Fraction(x)
    cands = [(Fraction(reg.xp[1]) - s) ** 2 / Q[0][0], (s - Fraction(reg.xp[0])) ** 2 / Q[0][0]]
    for k in an.ranges["k"]:
        kap = Fraction(k) / A
        cands += [(fps - kap * s) ** 2 / Q[2][2], (fps + kap * s) ** 2 / Q[2][2]]
    assert cs == min(cands)
    assert Fraction(an.c_star(x)) <= cs < Fraction(math.nextafter(an.c_star(x), math.inf))
    # perturbed P: P' = P + delta e_i e_i^T (delta > 0) shrinks (P^-1)_ii, so c* can only grow;
    # P' = P - delta e_i e_i^T makes it shrink. The exact values move strictly with the binding face.
    face = an.boxes[0].binding(x).face
    i = 0 if face.startswith("x_p") else 2
    for sign in (+1, -1):
        Pp = P.copy()
        Pp[i, i] = P[i, i] * (1 + sign * 1e-6)
        csp = cqlf_box_bound(Pp, region=reg, ranges=an.ranges, A=an.A).c_star(x)
        assert (csp > cs) if sign > 0 else (csp < cs)


def test_theta_point_decisions_and_box_worst_case(box_design):
    an = box_design.analysis
    s = an.max_step()
    # the box worst case is a corner in (k, Ps): every corner passes at s, some corner fails just above
    corners = [{"k": k, "Ps": ps} for k in an.ranges["k"] for ps in an.ranges["Ps"]]
    assert all(an.theta_ok(th, s) for th in corners)
    above = math.nextafter(s, 1.0)
    assert not all(an.theta_ok(th, above) for th in corners)
    # an interior point is certified at the box's max step and a bit beyond (it is not the worst case)
    mid = {"k": sum(an.ranges["k"]) / 2, "Ps": sum(an.ranges["Ps"]) / 2}
    assert an.theta_ok(mid, s * (1 + 1e-4))


# ---------------------------------------------------------------------------
# validity of the claim: paper preset, model check, status
# ---------------------------------------------------------------------------
def test_paper_preset_is_not_a_proof():
    d = design_roa(nominal_ranges(), preset="paper", x_pd=0.003)
    an = d.analysis
    assert an.ok(0.003)                       # the arithmetic says "inside"...
    rep = an.report(0.003)
    assert rep["step_inside_sublevel_set"] and not rep["certified"] and not rep["proof"]
    assert rep["scope"].startswith("NOT A PROOF")


def test_model_check_catches_tampered_ranges(box_design, tmp_path):
    cert = box_design.certificate
    tampered = dataclasses.replace(cert, ranges={**cert.ranges, "k": [20e3, 40e3]})
    an = analyze(tampered)
    assert not an.proof and any("model check failed" in r for r in an.reasons)
    assert not an.report(0.001)["certified"]


def test_saved_certificate_round_trip(box_design, box_file):
    cert = load(box_file)
    assert cert.certified and cert.extra["purpose"] == "roa"
    an = analyze(box_file)
    assert an.proof and an.max_step() == box_design.analysis.max_step()
    assert cert.extra["roa"]["max_step"] == an.max_step()


def test_unverified_certificate_is_not_a_proof(box_design):
    cert = box_design.certificate
    bad = dataclasses.replace(cert, status="unverified", reason="test")
    an = analyze(bad)
    assert not an.proof and not an.report(0.001)["certified"]


def test_wrong_kind_and_model_raise():
    with pytest.raises(ValueError, match="kind must be 'cqlf' or 'pdlf-cover'"):
        analyze(SimpleNamespace(kind="other"))
    with pytest.raises(ValueError, match="only the QFT loop"):
        analyze(SimpleNamespace(kind="cqlf", model="alleyne"))


def test_design_rejects_step_outside_region():
    with pytest.raises(ValueError, match="outside the validity region"):
        design_roa(nominal_ranges(), x_pd=0.06)
    with pytest.raises(ValueError, match="positive design step"):
        design_roa(nominal_ranges(), x_pd=-0.01)


# ---------------------------------------------------------------------------
# coverage (pdlf-cover) path, against the documented API with a stand-in object
# ---------------------------------------------------------------------------
class _Box:
    def __init__(self, bounds, P0, Pk, status="certified"):
        self.bounds, self.P0, self.Pk, self.status = bounds, P0, Pk, status


class _Cover:
    """Stand-in for the coverage certificate: P(phi) = P0 + sum phi_c Pk[c] per box."""

    kind = "pdlf-cover"
    preset = "physical"
    status = "certified"
    reason = ""
    verified = True

    def __init__(self, boxes, region, ranges, coverage=1.0):
        from hsim.model.params import nominal

        self.boxes, self.sector, self.ranges, self.coverage = boxes, region, ranges, coverage
        self.base = nominal()

    def box_of(self, theta):
        for b in self.boxes:
            if all(lo <= theta[n] <= hi for n, (lo, hi) in b.bounds.items()):
                return b
        raise ValueError("not covered")

    def P(self, theta):
        b = self.box_of(theta)
        out = np.array(b.P0, dtype=float)
        for c, M in b.Pk.items():
            v = theta[coords.THETA_OF[c]]
            out = out + (math.sqrt(v) if c == "sqrtPs" else (1.0 / v if c == "minv" else v)) * M
        return out


def _split_k(ranges):
    lo, hi = ranges["k"]
    mid = 0.5 * (lo + hi)
    return [{**ranges, "k": (lo, mid)}, {**ranges, "k": (mid, hi)}]


def test_cover_with_constant_P_matches_common_P(box_design):
    an = box_design.analysis
    boxes = [_Box(b, an.P, {}) for b in _split_k(an.ranges)]
    cover = _Cover(boxes, an.region, an.ranges)
    ac = analyze(cover)
    assert ac.kind == "pdlf-cover" and ac.proof and len(ac.boxes) == 2
    # with P constant the cover bound can only be more conservative (kappa decoupled), never larger
    assert 0.0 < ac.max_step() <= an.max_step()
    s = ac.max_step()
    assert ac.ok(s) and not ac.ok(math.nextafter(s, 1.0))
    rep = ac.report(s)
    assert rep["certified"] and rep["coverage"] == 1.0


def test_cover_bound_is_sound_for_theta_dependent_P(box_design):
    # P(phi) = P_common (1 + c_k (k - k0) + c_m (1/m - 1/m0)): rational phi, so P(theta) is exact at every theta
    an = box_design.analysis
    P = an.P
    k0, m0 = 30e3, 12.3
    Pk = {"k": 2e-6 * P, "minv": 0.5 * P}
    P0 = P - k0 * Pk["k"] - (1.0 / m0) * Pk["minv"]
    P0 = np.triu(P0) + np.triu(P0, 1).T
    bounds = an.ranges
    cover = _Cover([_Box(bounds, P0, Pk)], an.region, an.ranges)
    ac = analyze(cover)
    s = ac.max_step()
    assert s > 0.0 and ac.ok(s) and not ac.ok(math.nextafter(s, 1.0))
    rng = np.random.default_rng(7)
    for _ in range(12):
        th = {n: float(rng.uniform(lo, hi)) for n, (lo, hi) in bounds.items()}
        # the exact per-theta check with the exactly evaluated P(theta) must pass at the box's bound
        F = Fraction
        Pth = [[F(float(P0[i, j])) + F(th["k"]) * F(float(Pk["k"][i, j])) + F(1) / F(th["m"]) * F(float(Pk["minv"][i, j]))
                for j in range(8)] for i in range(8)]
        Q = exact_inverse(Pth)
        kap = F(th["k"]) / F(an.A)
        u = {0: F(1), 2: kap}
        w = sum(u[i] * Pth[i][j] * u[j] for i in u for j in u)
        fps = F(an.region.pl_frac) * F(th["Ps"])
        x = F(s)
        for q, b in ((Q[0][0], F(an.region.xp[1]) - x), (Q[2][2], fps - kap * x), (Q[2][2], fps + kap * x)):
            assert b >= 0 and x * x * w * q <= b * b


def test_per_corner_pl_faces_are_sound_and_sharper(box_design):
    # P(phi) = P_common (1 - a (sqrtPs - s0)) (1 + 1e-6 (k - k0)) over the P_s and k ranges of Table 3 with the
    # rest at +-0.5 %: the worst q = c^T P^-1 c sits at high P_s, where the P_L face is far (b = f P_s - kappa x_pd).
    # The per-corner test (docs/roa.md Sec. 3) uses each corner's own q and b: never less than the decoupled test,
    # here more; at its largest step every theta (P_s with a rational sqrt(P_s), so P(theta) is exact) satisfies
    # the inequality the proof rests on, L q(theta) <= b(theta)^2 with L = x_pd^2 max W, in exact arithmetic.
    an = box_design.analysis
    bounds = dict(an.ranges, Ps=(13.8e6, 18.6e6), k=(0.0, 60e3))
    s0, k0, a = math.sqrt(16.2e6), 30e3, 4e-5
    Pc = an.P
    P0 = Pc * (1 + a * s0) * (1 - 1e-6 * k0)
    Pk = {"sqrtPs": -a * Pc * (1 - 1e-6 * k0), "k": 1e-6 * Pc * (1 + a * s0)}   # the cross term a 1e-6 dropped
    sym = {c: np.triu(M) + np.triu(M, 1).T for c, M in Pk.items()}
    P0 = np.triu(P0) + np.triu(P0, 1).T
    per = pdlf_box_bound(P0, sym, bounds, region=an.region, A=an.A)
    dec = pdlf_box_bound(P0, sym, bounds, region=an.region, A=an.A, per_corner=False)
    s = per.max_step()
    assert s > dec.max_step() > 0.0
    assert per.ok(s) and not per.ok(math.nextafter(s, 1.0)) and not dec.ok(s)
    F = Fraction
    W = max(c.w for c in per.conditions)
    x = F(s)
    rng = np.random.default_rng(11)
    lo_s, hi_s = math.sqrt(bounds["Ps"][0]), math.sqrt(bounds["Ps"][1])
    for phs in [lo_s * (1 + 1e-15), hi_s * (1 - 1e-15)] + list(rng.uniform(lo_s, hi_s, 10)):
        for kk in (0.0, 60e3, float(rng.uniform(0.0, 60e3))):
            ps = F(float(phs)) ** 2                        # P_s with an exact rational square root (P_r = 0)
            Pth = [[F(float(P0[i, j])) + F(float(phs)) * F(float(sym["sqrtPs"][i, j])) + F(kk) * F(float(sym["k"][i, j]))
                    for j in range(8)] for i in range(8)]
            q = exact_inverse(Pth)[2][2]
            kap = F(kk) / F(an.A)
            fps = F(an.region.pl_frac) * ps
            for b in (fps - kap * x, fps + kap * x):
                assert b >= 0 and x * x * W * q <= b * b
            u = {0: F(1), 2: kap}
            assert sum(u[i] * Pth[i][j] * u[j] for i in u for j in u) <= W          # V(e0) <= x_pd^2 W


def test_a_condition_with_a_precondition_fails_where_it_fails():
    F = Fraction
    c = Condition("P_L <= f P_s", F(1), F(1), F(10), F(0), {}, (F(1), F(-1)))   # needs 1 - x_pd >= 0
    assert c.holds(F(1, 2)) and c.holds(F(1)) and not c.holds(F(3, 2)) and c.level(F(3, 2)) == 0
    assert c.step_estimate(1) == 1.0 and c.step_estimate(-1) == 10.0
    assert Condition("P_L <= f P_s", F(1), F(1), F(10), F(0)).holds(F(3, 2))


def test_cover_convention_check_and_uncovered_boxes(box_design):
    an = box_design.analysis

    class _Wrong(_Cover):
        def P(self, theta):
            return 2.0 * super().P(theta)

    with pytest.raises(ValueError, match="another convention"):
        analyze(_Wrong([_Box(an.ranges, an.P, {})], an.region, an.ranges))
    boxes = [_Box(b, an.P, {}) for b in _split_k(an.ranges)]
    boxes[1].status = "infeasible"
    ac = analyze(_Cover(boxes, an.region, an.ranges, coverage=0.5))
    assert not ac.proof and any("coverage" in r for r in ac.reasons)
    assert not ac.report(0.001)["certified"]


def test_cover_sqrt_ps_enclosure_is_outward():
    lo, hi = coords.phi_interval_exact("sqrtPs", 13.8e6, 18.6e6, 0.0)
    assert lo * lo <= Fraction(13.8e6) and hi * hi >= Fraction(18.6e6)                 # outward
    assert Fraction(13.8e6) - lo * lo < Fraction(1, 2 ** 60) and hi * hi - Fraction(18.6e6) < Fraction(1, 2 ** 60)
    lo, hi = coords.phi_interval_exact("minv", 11.0, 13.7, 0.0)
    assert lo == Fraction(1) / Fraction(13.7) and hi == Fraction(1, 11)


def test_real_coverage_file_if_available(tmp_path, capsys):
    # integration with certify.cover (skipped if that module is not importable): a one-box cover
    cover = pytest.importorskip("certify.cover")
    cfg = cover.CoverConfig.make({"k": (29e3, 31e3)}, min_width=1 / 8)
    out = tmp_path / "cover.h5"
    cover.run_cover(cfg, out, workers=0, progress=False)
    ac = analyze(out)
    assert ac.kind == "pdlf-cover" and ac.proof and ac.coverage == 1.0
    s = ac.max_step()
    assert 0.0 < s < ac.quadratic_bound() and ac.ok(s) and not ac.ok(math.nextafter(s, 1.0))
    assert main(["roa", str(out), "--x-pd", str(s), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["certified"] is True
    assert main(["roa", str(out), "--x-pd", str(math.nextafter(s, 1.0)), "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["certified"] is False


# ---------------------------------------------------------------------------
# Monte Carlo cross-check on the reduced model
# ---------------------------------------------------------------------------
RTOL = 1e-8
#: Allowed increase of V between output points, relative to V(0). The integrator keeps the local
#: error of each state below rtol * |x| (+ atol); x includes the equilibrium (|x_eq|^2_P = V(e0) at
#: the start), so the error of V = e^T P e is of order 2 rtol V(0). 10 rtol leaves a safety factor 5;
#: observed increases are negative (V decreases at every output point).
V_TOL = 10 * RTOL


def test_monte_carlo_inside_stays_inside_and_V_decreases(box_design):
    an = box_design.analysis
    seed = 20261214
    rng = np.random.default_rng(seed)
    N = 12
    samples = {n: rng.uniform(lo, hi, N) for n, (lo, hi) in an.ranges.items()}
    s_max = an.max_step()
    steps = s_max * rng.uniform(0.2, 1.0, N)
    steps[0] = s_max                                     # the boundary step itself
    res = simulate_batch(samples, steps, t_end=1.0, model="reduced", rtol=RTOL)
    for i in range(N):
        th = {n: float(samples[n][i]) for n in samples}
        assert an.theta_ok(th, steps[i])
        tr = res.trajectory(i)
        assert tr.status == "success"
        chk = check_trajectory(an.P, tr, x_pd=steps[i], k=th["k"], A=an.A, region=an.region, Ps=th["Ps"],
                               c_star=an.c_star(steps[i]))
        assert chk["inside_region"], (i, th)
        assert chk["max_rel_increase"] <= V_TOL, (i, chk["max_rel_increase"])
        assert chk["max_V_over_c"] <= 1.0 + V_TOL
        assert chk["V"][-1] < 1e-3 * chk["V"][0]          # converging


def test_monte_carlo_outside_is_reported(box_design):
    an = box_design.analysis
    s = 1.5 * an.max_step()
    th = {n: 0.5 * (lo + hi) for n, (lo, hi) in an.ranges.items()}
    assert not an.ok(s) and not an.theta_ok(th, s)
    p = hp.nominal().replace(**th)
    tr = simulate(p, x_pd=s, t_end=1.0, model="reduced", rtol=RTOL)
    chk = check_trajectory(an.P, tr, x_pd=s, k=th["k"], A=an.A, region=an.region, Ps=th["Ps"],
                           c_star=an.c_star(s))
    assert chk["V"][0] > an.c_star(s)                    # starts outside the certified sublevel set
    assert chk["max_V_over_c"] > 1.0


# ---------------------------------------------------------------------------
# plots and command line
# ---------------------------------------------------------------------------
def test_projection_ellipse_matches_support_function(box_design):
    P = box_design.analysis.P
    c = 0.7
    pts = projection_ellipse(P, c)
    Q = np.linalg.inv(P)
    # the extent of {e^T P e <= c} along x_p is sqrt(c (P^-1)_11), along P_L sqrt(c (P^-1)_33)
    assert np.max(pts[:, 0]) == pytest.approx(math.sqrt(c * Q[0, 0]), rel=1e-4)
    assert np.max(pts[:, 1]) == pytest.approx(math.sqrt(c * Q[2, 2]), rel=1e-4)


def test_plot_roa_writes_png(box_design, tmp_path):
    out = tmp_path / "ellipse.png"
    res = plot_roa(box_design.analysis, out, n_traj=1, seed=3, t_end=0.5, extra_steps=(0.02,))
    assert out.stat().st_size > 10_000
    cert = [t for t in res["trajectories"] if t["certified"]]
    assert cert and all(t["inside_region"] and t["max_rel_increase"] <= V_TOL for t in cert)
    assert any(not t["certified"] for t in res["trajectories"])        # the 0.02 m step is not certified


def test_cli_roa_json_yes_no(box_file, capsys):
    assert main(["roa", str(box_file), "--x-pd", "0.01", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["certified"] is True and out["V0"] <= out["c_star"] and out["proof"] is True
    assert main(["roa", str(box_file), "--x-pd", "0.04", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["certified"] is False and out["V0"] > out["c_star"]
    assert main(["roa", str(box_file), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"c_star", "max_step", "certified"} and out["max_step"] > 0.01
    assert main(["roa", str(box_file)]) == 0
    text = capsys.readouterr().out
    assert "largest certified step" in text and "REDUCED model" in text


def test_cli_roa_design_and_bad_input(tmp_path, capsys):
    out = tmp_path / "nom.h5"
    assert main(["roa-design", "--x-pd", "0.012", "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["certified"] and res["max_step"] > 0.012 and out.exists()
    assert main(["roa", str(tmp_path / "missing.h5"), "--json"]) == 2
    assert "not found" in json.loads(capsys.readouterr().out)["error"]
    assert main(["roa-design", "--pl-frac", "1.5", "--json"]) == 2
    assert "pl_frac" in json.loads(capsys.readouterr().out)["error"]
    assert main(["roa-design", "--ranges", "table4", "--rel-width", "0.1", "--json"]) == 2


def test_the_PL_face_binds_at_the_largest_step(nominal_design, tmp_path):
    """scripts.reproduce.roa_faces (docs/roa.md Sec. 2): at the largest certified step the sublevel set through
    the rest state touches the P_L <= f P_s face exactly (its P_L half-width equals the room to the face: that is
    c*), the x_p face has room to spare, and a 40 mm step does not fit; the simulated P_L stays far inside."""
    from scripts.reproduce.roa_faces import faces
    path = tmp_path / "nominal.h5"
    save(nominal_design.certificate, path)
    r = faces(path)
    first, last = r["rows"][0], r["rows"][-1]
    assert r["binding_at_max_step"] == "P_L <= f P_s" and first["certified"]
    assert first["halfwidth_PL_Pa"] == pytest.approx(first["room_PL_Pa"], rel=1e-9)
    assert first["halfwidth_xp_m"] < first["room_xp_m"]
    assert r["max_step_m"] < r["quadratic_bound_m"]            # the X/2 bound is not what binds
    assert last["x_pd_m"] == 0.04 and not last["certified"] and last["halfwidth_PL_Pa"] > last["room_PL_Pa"]
    assert all(w["simulated_max_abs_PL_Pa"] < 0.25 * w["halfwidth_PL_Pa"] for w in r["rows"])
