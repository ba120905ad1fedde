"""The terminal set of a zonotope step certificate: candidate fractions f (``StepOptions.pl_frac``), the
parallelotope inclusion tests, and a terminal P shaped for the tube's error (``StepOptions.shaped``).

Numbers: both sides of every exact decision at a level known analytically (the parallelotope of a ball) or at the
record's own level; the shaped terminal set against the common P on the box where only the shaped one certifies
(Table 4's centre, sides 1/2, 40 mm: docs/steps.md Sec. 8), with scipy Radau trajectories inside the stored tube.
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest


def test_terminal_candidates_are_checked_by_name():
    from certify.steps.solve import StepOptions

    for bad, why in (((0.4, 0.9), "strictly decreasing"), ((0.9, 0.9), "strictly decreasing"), ((0.9, 1.0), "0 < pl_frac < 1"),
                     ((0.9, float("nan")), "0 < pl_frac < 1"), ((), "1..8 candidates"), (tuple(0.9 - 0.1 * i for i in range(9)),
                                                                                       "1..8 candidates")):
        with pytest.raises(ValueError, match=f"`pl_frac`.*{why}"):
            StepOptions(pl_frac=bad)
    with pytest.raises(ValueError, match="need the reduced model or the zonotope engine"):
        StepOptions(pl_frac=(0.6, 0.4), model="full")
    assert StepOptions(pl_frac=(0.6, 0.4), model="full", engine="zonotope").pl_fracs == (0.6, 0.4)
    o = StepOptions(pl_frac=[0.9, 0.4])
    assert o.pl_frac == (0.9, 0.4) and o.pl_fracs == (0.9, 0.4) and o.to_dict()["pl_frac"] == [0.9, 0.4]
    assert StepOptions(**o.to_dict()) == o                       # the recipe round trip
    one = StepOptions(pl_frac=[0.4])
    assert one.pl_frac == 0.4 and one.to_dict()["pl_frac"] == 0.4   # one candidate: the recipe of old files


def test_a_box_without_a_common_p_at_any_candidate_names_every_f():
    """Table 4 as one box has a common P on |P_L| <= 0.4 P_s but none on 0.9 or 0.8 (measured): the candidates
    fall back to 0.4; with 0.9 and 0.8 alone the box fails at the terminal set, naming both."""
    from certify.steps.terminal import terminal_set
    from certify.steps.solve import StepOptions
    from hsim.model.controller import qft
    from hsim.model.params import nominal, ranges

    box = ranges("table4")
    base = nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})
    f, P, c, _ = terminal_set(box, 0.04, StepOptions(pl_frac=(0.9, 0.4)), base=base, controller=qft())
    assert f == 0.4 and c > 0 and P.shape == (8, 8)
    f, P, c, why = terminal_set(box, 0.04, StepOptions(pl_frac=(0.9, 0.8)), base=base, controller=qft())
    assert f is None and "f = 0.9: infeasible" in why and "f = 0.8: infeasible" in why


@pytest.mark.parametrize("n, seed", [(2, 0), (8, 1)])
def test_parallelotope_inclusion_both_sides_of_the_level(n, seed):
    """With T = L^T (P = L L^T), the box |T e|_inf <= a is inside {e^T P e <= c} iff n a^2 <= c (its corners are
    at |y|^2 = n a^2): decided at 1 % on either side."""
    from certify.steps.terminal import parallelotope_inclusion

    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    P = M @ M.T + n * np.eye(n)
    T = np.triu(np.linalg.cholesky(P).T)
    c = Fraction(3, 2)
    a = math.sqrt(1.5 / n)
    ok, ratio = parallelotope_inclusion(P, c, T, np.full(n, -0.99 * a), np.full(n, 0.99 * a))
    assert ok and ratio == pytest.approx(0.99 ** 2, rel=1e-6)
    for quick in (False, True):
        ok, ratio = parallelotope_inclusion(P, c, T, np.full(n, -1.01 * a), np.full(n, 1.01 * a), quick=quick)
        assert not ok and ratio > 1.0
    # a rotated parallelotope Q L^T (Q orthogonal) has its corners on the same sphere: the same threshold
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    assert parallelotope_inclusion(P, c, Q @ T, np.full(n, -0.99 * a), np.full(n, 0.99 * a))[0]
    assert not parallelotope_inclusion(P, c, Q @ T, np.full(n, -1.01 * a), np.full(n, 1.01 * a))[0]
    with pytest.raises(ValueError, match="must be square"):
        parallelotope_inclusion(P, c, T[:, :-1], np.zeros(n), np.zeros(n))
    assert parallelotope_inclusion(P, c, T, np.full(n, np.nan), np.zeros(n)) == (False, float("inf"))
    singular = T.copy()
    singular[-1] = 0.0
    assert parallelotope_inclusion(P, c, singular, np.zeros(n), np.zeros(n))[0] is False


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_integer_vertex_form_is_the_fraction_form(seed):
    """The inclusion tests evaluate y^T Q y at the box vertices in integers on a common scale
    (terminal._VertexForm): the same rationals as a direct evaluation in Fractions, at every vertex, for a Q with
    general rational entries and bounds given as floats or Fractions (an indefinite Q included)."""
    import itertools

    from certify.steps.terminal import _VertexForm

    rng = np.random.default_rng(seed)
    n = 4
    Q = [[Fraction(int(rng.integers(-50, 50)), int(rng.integers(1, 40))) for _ in range(n)] for _ in range(n)]
    lo = [float(v) for v in rng.normal(size=n)]
    hi = [Fraction(v) + Fraction(int(rng.integers(1, 9)), int(rng.integers(1, 7))) for v in lo]
    form = _VertexForm(Q, lo, hi)
    for bits in itertools.product((0, 1), repeat=n):
        y = [hi[i] if b else Fraction(lo[i]) for i, b in enumerate(bits)]
        direct = sum((y[i] * Q[i][j] * y[j] for i in range(n) for j in range(n)), Fraction(0))
        v = form.value(bits)
        assert form.fraction(v) == direct
        for c in (direct, direct + Fraction(1, 10**30), direct - Fraction(1, 10**30)):
            assert form.exceeds(v, c) == (direct > c)


# ---- a terminal P shaped for the tube's error (StepOptions.shaped) -------------------------------------------

def _half_box():
    from hsim.model.params import centre_box, nominal, ranges

    box = centre_box(ranges("table4"), 0.5)
    return box, nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})


def _zopts(**kw):
    from certify.steps.solve import StepOptions

    return StepOptions(engine="zonotope", t_max=0.3, pl_frac=0.9, **kw)


@pytest.fixture(scope="module")
def half_file(tmp_path_factory):
    """Table 4's centre, sides 1/2, 40 mm (measured, docs/steps.md Sec. 8): the common P on |P_L| <= 0.9 P_s is
    never reached (its best max V / c 2.5, the tube leaves the domain at 0.31 s); a P shaped for the error at
    0.22 s holds it."""
    from certify.steps import run_steps

    box, base = _half_box()
    path = tmp_path_factory.mktemp("shaped") / "half.h5"
    cert = run_steps(box, [0.04], path, base=base, opts=_zopts(), progress=False, max_boxes=1)
    return path, cert


def test_a_shaped_terminal_set_certifies_where_the_common_one_does_not(half_file):
    import certify
    from loops import outside_tube

    from certify.steps.solve import certify_box
    from hsim.model.controller import qft

    path, cert = half_file
    assert cert.status == "certified" and cert.coverage == 1.0
    again = certify.load(path)
    assert again.status == "certified"
    rec = again.record(0)
    assert 0.15 < rec["T"] < 0.3 and rec["pl_frac"] == 0.9
    assert outside_tube(rec, 0.04, seed=7, n=2) == 0            # scipy Radau at random theta of the box
    box, base = _half_box()
    common = certify_box(box, 0.04, base=base, controller=qft(), opts=_zopts(shaped=False))
    assert common["status"] == "failed" and common["ratio"] > 1.0


def test_the_shaped_p_decides_exactly_at_its_level():
    """The design's float gamma (max V / c over the parallelotope) is the exact decision's ratio; below the
    record's level by that ratio the same zonotope is not inside."""
    from certify.steps.solve import certify_box
    from certify.steps.zono import terminal_inclusion
    from hsim.model.controller import qft

    box, base = _half_box()
    rec = certify_box(box, 0.04, base=base, controller=qft(), opts=_zopts())
    assert rec["status"] == "certified" and rec["terminal"] == "shaped"
    (last,) = [r for r in rec["shaped_tries"] if r["included"]]
    assert last["gamma"] <= 1.0 and last["k"] == len(rec["t"]) - 1
    ok, ratio = terminal_inclusion(rec["P"], rec["c_exact"], rec["final"], 8, 0.04, base.A)
    assert ok and ratio <= 1.0
    lower = rec["c_exact"] * Fraction(ratio) * Fraction(999, 1000)
    assert terminal_inclusion(rec["P"], lower, rec["final"], 8, 0.04, base.A)[0] is False


def _swap_p(f):
    """The record's shaped P replaced by the common P of its box and region (exactly verified, another level)."""
    from certify.steps.terminal import terminal_set

    from hsim.model.controller import qft

    box, base = _half_box()
    _, P, _, _ = terminal_set(box, 0.04, _zopts(), base=base, controller=qft())
    a = f["rec_P"][...]
    a[0] = P
    f["rec_P"][...] = a


@pytest.mark.parametrize("edit, why", [
    (_swap_p, "level c"),                                            # the record's c is not the new P's level
    (lambda f: f["rec_P"].__setitem__((0, 2, 2), f["rec_P"][0, 2, 2] * 0.5), "terminal P"),
])
def test_an_edited_shaped_p_does_not_verify(half_file, edit, why, tampered):
    cert = tampered(half_file[0], edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason


def test_shaped_applies_to_the_zonotope_engine_only():
    from certify.steps.solve import StepOptions

    with pytest.raises(ValueError, match="`shaped` applies to the zonotope engine with the reduced model only"):
        StepOptions(shaped=True)
    with pytest.raises(ValueError, match="`shaped` must be True, False or None"):
        StepOptions(engine="zonotope", shaped=1)
    assert StepOptions(engine="zonotope").to_dict()["shaped"] is True
    assert StepOptions(shaped=False).shaped is False and StepOptions().shaped is False
    # a resolved default survives a copy (dataclasses.replace passes every field again)
    import dataclasses
    assert dataclasses.replace(StepOptions(), t_max=2.0).shaped is False
    assert "shaped" not in StepOptions().to_dict()                 # contraction recipes are unchanged


def test_an_equilibrium_outside_every_candidate_region_is_named():
    """k = 55 kN/m, 40 mm: P_L at the target is k x_pd / A = 3.5 MPa, above f P_s for f = 0.15 and 0.1 (P_s = 16.2
    MPa): no candidate's region holds the equilibrium; one f keeps the short reason, several name each f."""
    from certify.roa.design import relative_box
    from certify.steps.solve import StepOptions
    from certify.steps.terminal import terminal_set
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    base = nominal().replace(k=55e3)
    assert 55e3 * 0.04 / base.A > 0.15 * base.Ps
    box = relative_box(0.005, base)
    one = terminal_set(box, 0.04, StepOptions(pl_frac=0.1), base=base, controller=qft())
    assert one[0] is None and one[3] == "terminal set: the equilibrium leaves the terminal region"
    two = terminal_set(box, 0.04, StepOptions(pl_frac=(0.15, 0.1)), base=base, controller=qft())
    assert two[0] is None and two[3].count("the equilibrium leaves the terminal region") == 2
    assert "f = 0.15: " in two[3] and "f = 0.1: " in two[3]
    ok = terminal_set(box, 0.04, StepOptions(pl_frac=(0.9, 0.1)), base=base, controller=qft())   # the other side
    assert ok[0] == 0.9 and ok[2] > 0
