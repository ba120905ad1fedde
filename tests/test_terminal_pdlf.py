"""A parameter-dependent terminal set for the zonotope step certificate (``StepOptions(terminal="pdlf")``,
docs/steps.md Sec. 10): ``{e : e^T P(phi(theta)) e <= c}`` with ``P(phi) = P0 + sum phi_j P_j`` exactly verified
on the terminal region over the box (certify.pdlf), the tube's end decided at every corner of the phi enclosure.

Numbers: the box is Table 3's centre with sides 1/16 at 40 mm (measured: the tube enters at 0.22 s, max V / c =
0.72 there); Table 3's centre with sides 1/4 has no common terminal P at f = 0.9 (docs/steps.md Sec. 8.1) but has a
P(phi). The theorem is checked by trajectories of the true reduced loop (hsim, rtol 1e-10) from the boundary of the
set at corners and random parameters of the box; both sides of the exact decision at the record's own ratio.
"""
from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from loops import options_edit

from hsim.model import closed_loop as cl
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, centre_box, nominal, ranges

X_PD = 0.04
CTRL = qft()


def _box(frac=0.0625):
    box = centre_box(ranges("table3"), frac)
    return box, nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})


def _opts(**kw):
    from certify.steps.solve import StepOptions

    return StepOptions(**{"engine": "zonotope", "terminal": "pdlf", "t_max": 0.3, "pl_frac": 0.9, **kw})


@pytest.fixture(scope="module")
def rec():
    from certify.steps.solve import certify_box

    box, base = _box()
    return certify_box(box, X_PD, base=base, controller=CTRL, opts=_opts())


@pytest.fixture(scope="module")
def pdlf_file(tmp_path_factory):
    from certify.steps import run_steps

    box, base = _box()
    path = tmp_path_factory.mktemp("pdlf") / "pdlf.h5"
    cert = run_steps(box, [X_PD], path, base=base, opts=_opts(), progress=False, max_boxes=1)
    return path, cert


def test_options_name_the_terminal_set_and_refuse_what_it_cannot_do():
    from certify.steps.solve import StepOptions

    assert StepOptions().terminal == "common" and "terminal" not in StepOptions().to_dict()
    o = _opts()
    assert o.shaped is True and o.to_dict()["terminal"] == "pdlf" and StepOptions(**o.to_dict()) == o
    with pytest.raises(ValueError, match="`terminal` must be one of"):
        StepOptions(terminal="pdfl")
    with pytest.raises(ValueError, match="`terminal` 'pdlf'.*zonotope engine"):
        StepOptions(terminal="pdlf")                                  # the contraction engine
    with pytest.raises(ValueError, match="`terminal` 'pdlf'.*model 'full'"):
        StepOptions(terminal="pdlf", engine="zonotope", model="full")


def test_a_p_of_theta_exists_where_no_common_p_does():
    """Table 3's centre, sides 1/4, 40 mm, f = 0.9: the common P's LMI has no exactly verified solution, P(phi) has."""
    from certify.steps.terminal import terminal_set
    from certify.steps.terminal_pdlf import pdlf_terminal_set

    box, base = _box(0.25)
    f, P, _, why = terminal_set(box, X_PD, _opts(terminal="common"), base=base, controller=CTRL)
    assert f is None and "no exactly verified common P" in why
    f, term, why = pdlf_terminal_set(box, X_PD, _opts(), base=base, controller=CTRL)
    assert f == 0.9 and why == "" and term.c > 0
    assert len(term.corners) == 8              # P depends on (beta, k, 1/m): 2^3 corners of the enclosure


def test_the_step_certifies_into_p_of_theta_and_decides_exactly_at_its_level(rec):
    from certify.steps.terminal_pdlf import PdlfTerminal, pdlf_corners
    from certify.steps.zono import pdlf_inclusion

    box, base = _box()
    assert rec["status"] == "certified", rec["reason"]
    assert rec["terminal"] == "pdlf" and rec["pl_frac"] == 0.9 and 0.15 < rec["T"] < 0.3
    term = PdlfTerminal(0.9, rec["P0"], rec["Pk"], rec["Mk"], rec["c_exact"],
                        pdlf_corners(rec["P0"], rec["Pk"], box, base.Pr))
    ok, ratio = pdlf_inclusion(term, rec["final"], 8, X_PD, base.A)
    assert ok and 0.0 < ratio <= 1.0
    lower = PdlfTerminal(0.9, rec["P0"], rec["Pk"], rec["Mk"], rec["c_exact"] * Fraction(ratio) * Fraction(999, 1000),
                         term.corners)
    assert pdlf_inclusion(lower, rec["final"], 8, X_PD, base.A)[0] is False


def _reduced_state(th, e):
    x = np.zeros(8)
    x[:] = e
    x[0] += X_PD
    x[2] += th["k"] * X_PD / nominal().A
    return x


def test_trajectories_from_the_boundary_of_the_set_stay_in_it_and_converge(rec):
    """The theorem (docs/steps.md Sec. 10) on the true reduced loop: from e^T P(theta) e = 0.999 c along the set's
    extreme points in x_p, P_L, x_v and 4 random directions, at 8 corners and 3 random theta of the box, V never
    exceeds its start (to 1e-9) and x_p converges to x_pd."""
    from hsim.ode.solve import solve_batch
    from certify.model import coords as C

    box, base = _box()
    c = float(rec["c_exact"])
    rng = np.random.default_rng(20261225)
    thetas = [{n: box[n][b] for n, b in zip(UNCERTAIN, bits)} for bits in itertools.product((0, 1), repeat=6)][::9]
    thetas += [{n: rng.uniform(*box[n]) for n in UNCERTAIN} for _ in range(3)]
    Y0, Pp, Ps = [], [], []
    for th in thetas:
        P = rec["P0"] + sum(C.phi_value(k, th[C.THETA_OF[k]], base.Pr) * M for k, M in rec["Pk"].items())
        Pinv = np.linalg.inv(P)
        dirs = [s * Pinv[:, i] / math.sqrt(Pinv[i, i]) for i in (0, 2, 3) for s in (1, -1)]
        for _ in range(4):
            z = rng.standard_normal(8)
            dirs.append(np.linalg.solve(np.linalg.cholesky(P).T, z / np.linalg.norm(z)))
        for d in dirs:
            Y0.append(_reduced_state(th, math.sqrt(0.999 * c) * d))
            Pp.append(cl.pack(base.replace(**th), CTRL, X_PD))
            Ps.append((P, th))
    t = np.linspace(0.0, 1.0, 1001)
    out = solve_batch(cl.reduced_rhs, cl.reduced_jac, np.array(Y0), (0.0, 1.0), np.array(Pp), t_eval=t, rtol=1e-10,
                      atol=1e-14, guard=cl.reduced_guard, specialize=True)
    assert np.all(out["status"] == 0) and np.all(out["n_out"] == t.size)
    for k, (P, th) in enumerate(Ps):
        E = out["y"][k] - _reduced_state(th, np.zeros(8))
        V = np.einsum("ti,ij,tj->t", E, P, E)
        assert abs(V[0] / c - 0.999) < 1e-9
        assert np.all(V <= V[0] * (1.0 + 1e-9))
        assert V[-1] < 0.5 * V[0] and abs(E[-1, 0]) < 0.005


def test_the_file_certifies_reloads_and_holds_radau(pdlf_file):
    import certify
    from loops import outside_tube

    path, cert = pdlf_file
    assert cert.status == "certified" and cert.coverage == 1.0
    again = certify.load(path)
    assert again.status == "certified" and again.coverage == 1.0
    rec = again.record(0)
    assert set(rec["Pk"]) == set(rec["Mk"]) and rec["P0"].shape == (8, 8)
    assert outside_tube(rec, X_PD, seed=11, n=2) == 0                  # scipy Radau at random theta of the box
    box, _ = _box()
    th = {k: 0.5 * (a + b) for k, (a, b) in box.items()}
    term = again.terminal(th, X_PD)
    assert term["c"] == rec["c"] and not np.array_equal(term["P"], rec["P0"]) and set(term["Pk"]) == set(rec["Pk"])
    assert "parameter-dependent P(theta)" in again.scope()["claim"]


def _scale(index, factor):
    def edit(f):
        a = f["rec_P"][...]
        a[index] *= factor
        f["rec_P"][...] = a
    return edit


@pytest.mark.parametrize("edit, why", [
    (_scale((0, 2), 1.001), "terminal P(phi)"),                        # Pk[beta]: the Lyapunov LMI fails
    (_scale((0, 0), 1.001), "terminal P(phi)"),                        # P0
    (_scale((0, 8), 0.0), "terminal P(phi)"),                          # Mk[beta] zeroed: a slack of the proof
    (lambda f: f["rec_head"].__setitem__((0, 4), f["rec_head"][0, 4] * 1.5), "level c"),
    (options_edit(terminal="common"), "rec_P"),                 # relabelled: the matrices do not fit
])
def test_tampered_pdlf_files_do_not_verify(pdlf_file, edit, why, tampered):
    cert = tampered(pdlf_file[0], edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason
    assert cert.coverage == 0.0


def test_a_nan_in_the_p_of_theta_never_certifies(pdlf_file, tampered):
    def nan_at(f):
        a = f["rec_P"][...]
        a[0, 3, 1, 2] = np.nan
        f["rec_P"][...] = a
    assert tampered(pdlf_file[0], nan_at).status != "certified"


def test_a_shaped_p_of_theta_certifies_where_the_first_one_is_missed():
    """Table 4's centre, sides 1/2, 40 mm (measured): the tube never enters the P(phi) of the feasibility LMI (best
    max V / c 1.43, it leaves the domain at 0.31 s); a P(phi) shaped for the error at 0.22 s holds it, and the record
    re-verifies. Both sides: without shaping the box fails."""
    from certify.steps.solve import certify_box, check_record

    box = centre_box(ranges("table4"), 0.5)
    base = nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})
    plain = certify_box(box, X_PD, base=base, controller=CTRL, opts=_opts(t_max=0.35, shaped=False))
    assert plain["status"] == "failed" and plain["ratio"] > 1.0
    rec = certify_box(box, X_PD, base=base, controller=CTRL, opts=_opts(t_max=0.35))
    assert rec["status"] == "certified" and rec["terminal"] == "pdlf-shaped" and 0.15 < rec["T"] < 0.3
    assert rec["ratio"] <= 1.0 and any(r["included"] for r in rec["shaped_tries"])
    assert check_record(rec, base=base, controller=CTRL, opts=_opts(t_max=0.35)) == ""
