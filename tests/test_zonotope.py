"""The zonotope tube engine (certify.tube.zonotope) where the answer is known, and its step certificates.

References: the exact flow of a linear system (closed form of a rotation, ``scipy.linalg.expm`` for the
damped oscillator at tight tolerance), the closed form of the logistic equation, scipy Radau at rtol 1e-11
for the actuator. Both sides: the enclosures contain the references, and enclosures shrunk by a fraction of
their width do not.
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from loops import DROP, head_edit, options_edit

from certify.tube import testmodels as tmod
from certify.tube.zonotope import Zonotope, expm_enclosure, mr_mul, reach_zonotope


def _inside_step_boxes(tube, t, x, slack=0.0):
    """Is x(t) in the step box of the step containing t (both neighbours at a boundary)?"""
    k = int(np.searchsorted(tube.t, t, side="right")) - 1
    ks = {min(max(k, 0), len(tube.lo) - 1)}
    if k > 0 and t == tube.t[k]:
        ks.add(k - 1)
    w = slack * (tube.hi - tube.lo)
    return any(np.all(x >= tube.lo[j] + w[j]) and np.all(x <= tube.hi[j] - w[j]) for j in ks)


def test_mr_mul_contains_exact_products_of_members():
    rng = np.random.default_rng(3)
    Am, Bm = rng.normal(size=(5, 4)), rng.normal(size=(4, 3))
    Ar, Br = 1e-3 * np.abs(rng.normal(size=(5, 4))), 1e-3 * np.abs(rng.normal(size=(4, 3)))
    Cm, Cr = mr_mul(Am, Ar, Bm, Br)
    for _ in range(20):
        A = Am + Ar * rng.uniform(-1, 1, size=Am.shape)
        B = Bm + Br * rng.uniform(-1, 1, size=Bm.shape)
        for i in range(5):
            for j in range(3):
                exact = sum(Fraction(A[i, k]) * Fraction(B[k, j]) for k in range(4))
                assert abs(exact - Fraction(Cm[i, j])) <= Fraction(Cr[i, j])
    # the radius is not a blanket: a product at a corner reaches most of it
    A, B = Am + Ar * np.sign(Am), Bm + Br * np.sign(Bm)
    assert np.abs(A @ B - Cm).max() > 0.5 * Cr.max()


@pytest.mark.parametrize("h", [1e-3, 0.01, 0.05])
def test_expm_enclosure_contains_the_rotation(h):
    w = 7.0
    A = np.array([[0.0, w], [-w, 0.0]])
    (Em, Er), (Pm, Pr), Pabs = expm_enclosure(A, h, np.ones(2))
    cs, sn = math.cos(w * h), math.sin(w * h)
    E = np.array([[cs, sn], [-sn, cs]])
    omc = 2.0 * math.sin(0.5 * w * h) ** 2                          # 1 - cos without cancellation
    Phi = np.array([[sn, omc], [-omc, sn]]) / w
    ulp = np.spacing(np.abs(E)) + np.spacing(np.abs(Phi))           # math.cos / sin err below one ulp
    assert np.all(np.abs(E - Em) <= Er + ulp)
    assert np.all(np.abs(Phi - Pm) <= Pr + ulp)
    assert np.all(Er < 1e-13) and np.all(Pr < 1e-13 * h)
    # int_0^h exp(|A| s) ds = [[sinh, cosh - 1], [cosh - 1, sinh]] / w bounds int |exp(A s)| ds
    ch, sh = math.cosh(w * h), math.sinh(w * h)
    assert np.all(Pabs >= np.array([[sh, ch - 1.0], [ch - 1.0, sh]]) / w - 1e-15)
    assert expm_enclosure(A, 1.0, np.ones(2)) is None           # scaled step too large: the caller halves


def test_linear_flow_inside_the_tube_and_a_shrunk_tube_misses_it():
    A0 = tmod.damped_oscillator(omega=6.0, zeta=0.2)
    p = tmod.linear_pack(A0)
    x0 = np.array([1.0, 0.0])
    tube = reach_zonotope(tmod.LINEAR, p, x0, [0.95], [1.05], 2.0, 0.01, max_gens=40)
    assert tube.status == "ok" and tube.t[-1] == pytest.approx(2.0)
    lo_end, hi_end = tube.final.hull()
    for th in np.linspace(0.95, 1.05, 11):
        for t in np.linspace(0.0, 2.0, 57):
            x = scipy.linalg.expm(th * A0 * t) @ x0
            assert _inside_step_boxes(tube, t, x)
        assert lo_end[2] <= th <= hi_end[2]       # the parameter row of the zonotope holds the box
    X = np.array([scipy.linalg.expm(th * A0 * 2.0) @ x0 for th in np.linspace(0.95, 1.05, 401)])
    assert np.all(X >= lo_end[:2]) and np.all(X <= hi_end[:2])
    # not a blanket: within 2.5x the true hull's width (measured 1.9x: the theta x bilinear remainder) ...
    assert np.all(hi_end[:2] - lo_end[:2] < 2.5 * (X.max(axis=0) - X.min(axis=0)))
    # ... so the hull shrunk to half its radius about its centre misses some true final state
    c, r = 0.5 * (lo_end + hi_end), 0.5 * (hi_end - lo_end)
    assert np.any(np.abs(X - c[:2]) > 0.5 * r[:2])


def test_logistic_closed_form_inside_and_the_width_is_tight():
    x0 = 0.1
    tube = reach_zonotope(tmod.LOGISTIC, np.array([np.inf]), np.array([x0]), [0.9], [1.1], 4.0, 0.02, max_gens=30)
    assert tube.status == "ok"
    for th in np.linspace(0.9, 1.1, 9):
        for t in np.linspace(0.0, 4.0, 41):
            assert _inside_step_boxes(tube, t, np.array([tmod.logistic_exact(t, th, x0)]))
    lo, hi = tube.final.hull()
    true_lo, true_hi = tmod.logistic_exact(4.0, 0.9, x0), tmod.logistic_exact(4.0, 1.1, x0)
    assert lo[0] <= true_lo and hi[0] >= true_hi
    assert (hi[0] - lo[0]) < 2.0 * (true_hi - true_lo)              # not a blanket (measured 1.51x)
    c, r = 0.5 * (lo[0] + hi[0]), 0.5 * (hi[0] - lo[0])
    assert max(abs(true_lo - c), abs(true_hi - c)) > 0.6 * r        # a hull shrunk to 0.6 of its radius misses


def test_logistic_leaving_its_domain_fails_there():
    tube = reach_zonotope(tmod.LOGISTIC, np.array([0.5]), np.array([0.1]), [0.9], [1.1], 4.0, 0.02)
    assert tube.status == "domain"
    assert 1.5 < tube.failed_at < 3.0          # x reaches 0.5 at t = ln 9 / theta ~ 2.0-2.4 s


def test_invalid_input_is_refused_by_name():
    p = tmod.linear_pack(np.eye(1))
    with pytest.raises(ValueError, match="theta box"):
        reach_zonotope(tmod.LINEAR, p, np.array([1.0]), [1.1], [0.9], 1.0, 0.01)
    with pytest.raises(ValueError, match="theta box"):
        reach_zonotope(tmod.LINEAR, p, np.array([1.0]), [np.nan], [1.0], 1.0, 0.01)
    with pytest.raises(ValueError, match="`h`"):
        reach_zonotope(tmod.LINEAR, p, np.array([1.0]), [1.0], [1.0], 1.0, -0.01)
    with pytest.raises(ValueError, match="x0"):
        reach_zonotope(tmod.LINEAR, p, np.array([np.nan]), [1.0], [1.0], 1.0, 0.01)
    with pytest.raises(ValueError, match="`stop_every` must be an integer >= 1, got 0"):
        reach_zonotope(tmod.LINEAR, p, np.array([1.0]), [1.0], [1.0], 1.0, 0.01, stop_every=0)
    with pytest.raises(ValueError, match="`min_h`"):
        reach_zonotope(tmod.LINEAR, p, np.array([1.0]), [1.0], [1.0], 1.0, 0.01, min_h=0.1)
    with pytest.raises(ValueError, match="`S0` must have shape"):
        reach_zonotope(tmod.LINEAR, p, np.array([1.0]), [1.0], [1.0], 1.0, 0.01, S0=np.eye(2))


def test_centre_box_refuses_bad_input_by_name():
    from hsim.model.params import centre_box

    assert centre_box({"k": (20e3, 36e3)}, 0.25) == {"k": (26e3, 30e3)}
    with pytest.raises(ValueError, match="`frac`"):
        centre_box({"k": (20e3, 36e3)}, 0.0)
    with pytest.raises(ValueError, match="box\\['k'\\]"):
        centre_box({"k": (36e3, 20e3)}, 0.5)


def test_zonotope_hull_is_outward():
    Z = Zonotope(np.array([0.1, 0.3]), np.array([[0.2, 0.1], [0.0, 0.7]]))
    lo, hi = Z.hull()
    assert lo[0] < 0.1 - 0.3 and hi[1] > 0.3 + 0.7


# ---- the actuator (reduced model, Eq. 11): a step certificate and its both sides ----------------------------

def _box(rel):
    from hsim.model.params import nominal

    b = nominal()
    return {k: (getattr(b, k) * (1 - rel), getattr(b, k) * (1 + rel)) for k in ("Ps", "beta", "m", "d", "ksp", "k")}


def _opts(**kw):
    from certify.steps.solve import StepOptions

    return StepOptions(engine="zonotope", **kw)


@pytest.fixture(scope="module")
def nominal_40mm():
    from certify.steps.solve import certify_box
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    return certify_box(_box(0.005), 0.04, base=nominal(), controller=qft(), opts=_opts())


def test_zonotope_step_certificate_holds_scipy_radau_and_a_shrunk_tube_does_not(nominal_40mm):
    from loops import outside_tube

    rec = nominal_40mm
    assert rec["status"] == "certified", rec["reason"]
    assert 0.15 < rec["T"] < 0.5 and rec["ratio"] <= 1.0
    assert outside_tube(rec, 0.04, seed=11) == 0
    w = rec["hi"] - rec["lo"]
    shrunk = dict(rec, lo=rec["lo"] + 0.3 * w, hi=rec["hi"] - 0.3 * w)
    assert outside_tube(shrunk, 0.04, seed=11, n=1) > 0


def test_zonotope_terminal_inclusion_is_decided_exactly_at_the_level(nominal_40mm):
    from certify.steps.terminal import error_box_inclusion
    from certify.steps.zono import error_hull
    from hsim.model.params import nominal

    rec = nominal_40mm
    elo, ehi = error_hull(rec["final"], 8, 0.04, nominal().A)
    ok, ratio = error_box_inclusion(rec["P"], rec["c_exact"], elo, ehi)
    assert ok and ratio >= rec["ratio"] * (1 - 1e-9)      # the record's: the smaller of this and the parallelotope's
    lower = rec["c_exact"] * Fraction(ratio) * Fraction(999, 1000)
    assert error_box_inclusion(rec["P"], lower, elo, ehi) [0] is False
    # the error hull keeps the P_L - k correlation: narrower in P_L than the box test's [lo - max x_eq, hi - min x_eq]
    lo, hi = rec["final"].hull()
    k_span = (0.04 / nominal().A) * (_box(0.005)["k"][1] - _box(0.005)["k"][0])
    assert ehi[2] - elo[2] < (hi[2] - lo[2]) + k_span


def test_zonotope_step_on_a_wide_box_fails_with_the_reason_and_split_scores():
    from certify.steps.solve import certify_box
    from hsim.model.controller import qft
    from hsim.model.params import nominal

    # the common terminal P only: with a shaped one (the default) this box certifies (tests/test_terminal_shapes.py)
    rec = certify_box(_box(0.02), 0.04, base=nominal(), controller=qft(), opts=_opts(t_max=0.6, shaped=False))
    assert rec["status"] == "failed"
    assert "leaves the model's domain" in rec["reason"] and 0.3 < rec["fail_time"] < 0.6
    assert set(rec["split_scores"]) == {"Ps", "beta", "m", "d", "ksp", "k"}
    scores = rec["split_scores"]        # the remainder each side's range caused along the tube
    assert all(np.isfinite(v) and v >= 0.0 for v in scores.values()) and scores["ksp"] > 0.0
    # the measured order of harm (one side at a time, docs/steps.md Sec. 8): k_sp and P_s above d
    assert min(scores["ksp"], scores["Ps"]) > scores["d"]


def test_zonotope_options_are_checked_by_name():
    with pytest.raises(ValueError, match="`engine`"):
        _opts().__class__(engine="taylor")
    with pytest.raises(ValueError, match="`max_gens`"):
        _opts(max_gens=5)
    with pytest.raises(ValueError, match="`cells` applies to the contraction engine"):
        _opts(cells=(1, 1, 1, 1, 2, 1))
    with pytest.raises(ValueError, match="`defect_split` applies"):
        _opts(defect_split=2)
    with pytest.raises(ValueError, match="`shaped` applies to the zonotope engine with the reduced model only"):
        _opts(model="full", shaped=True)
    assert _opts(model="full").shaped is False and _opts().shaped is True     # the default follows the model
    assert "engine" not in _opts().__class__().to_dict()          # contraction recipes are unchanged
    assert _opts(max_gens=400).to_dict()["max_gens"] == 400


# ---- the file: `certify steps --engine zonotope` records, re-verified on load --------------------------------

@pytest.fixture(scope="module")
def zono_file(tmp_path_factory):
    from certify.roa.design import relative_box
    from certify.steps import run_steps

    path = tmp_path_factory.mktemp("zsteps") / "nominal.h5"
    cert = run_steps(relative_box(0.005), [0.04], path, opts=_opts(), progress=False)
    return path, cert


def test_zonotope_steps_file_certifies_and_reloads(zono_file):
    import certify
    from loops import outside_tube

    path, cert = zono_file
    assert cert.status == "certified" and cert.coverage == 1.0
    (row,) = cert.step_summary()
    assert row["certified"] and row["boxes"] == 1
    again = certify.load(path)
    assert again.status == "certified" and again.options.engine == "zonotope"
    t, lo, hi = again.tube({"k": 30e3}, 0.04)
    assert lo.shape == (t.size - 1, 8) and np.all(lo <= hi)
    assert outside_tube(again.record(0), 0.04, seed=3, n=2) == 0


@pytest.mark.parametrize("edit, why", [
    (lambda f: f["seg_hi"].__setitem__((5, 2), f["seg_hi"][5, 2] - 1.0), "contain the re-verified"),
    (lambda f: f["seg_lo"].__setitem__((-1, 0), f["seg_lo"][-1, 0] + 1e-6), "contain the re-verified"),
    (lambda f: f["node_t"].__setitem__(40, f["node_t"][40] + 1e-9), "step times"),
    (lambda f: f["node_X"].__setitem__((40, 0), f["node_X"][40, 0] + 1e-4), "centres"),
    (lambda f: f["rec_P"].__setitem__((0, 0, 0), 1e-30), "terminal P"),
    (lambda f: f["rec_theta"].__setitem__((0, 5, 1), 31e3), "not inside"),
    (options_edit(max_gens=40), "does not re-verify"),      # 40 generators: the tube fails early
    (options_edit(engine="contraction", max_gens=DROP), ""),                # relabelled: decided as a contraction record
])
def test_tampered_zonotope_files_do_not_verify(zono_file, edit, why, tampered):
    cert = tampered(zono_file[0], edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason
    assert cert.coverage == 0.0



def _set_attr(name, value):
    return lambda f: f.attrs.__setitem__(name, value)


def _json_attr(name, fn):
    def edit(f):
        import json
        d = json.loads(f.attrs[name])
        fn(d)
        f.attrs[name] = json.dumps(d)
    return edit


#: rec_head columns (certify.steps.file._HEAD)
_CORNERS, _LEVEL, _SECONDS, _DECAY, _METRIC_RATE, _METRIC_INH = 8, 9, 7, 12, 13, 14


@pytest.mark.parametrize("edit, why", [
    # root attributes a loaded object carries that no record decides: what pack writes for the recipe
    (_set_attr("model", "qft"), "model / preset"),
    (_set_attr("preset", "paper"), "model / preset"),
    (_set_attr("decay_rate", 5.0), "`decay_rate` of a steps file must be NaN"),
    (_set_attr("eps", 0.1), "`eps` of a steps file must be NaN"),
    (_json_attr("sector", lambda d: d["terminal"].__setitem__("pl_frac", 0.9)), "not the recipe's terminal region"),
    (_json_attr("sector", lambda d: d["terminal"].__setitem__("half_width", 0.01)), "not the recipe's terminal"),
    (_json_attr("extra", lambda d: d.__setitem__("steps", [0.04, 0.05])), "`extra` names the steps"),
    (_json_attr("recipe", lambda d: d.__setitem__("builder", "cover")), "builder"),
    # rec_head columns this engine does not use (the contraction metric's, the full model's decay rate)
    (head_edit(_CORNERS, lambda v: 3.0), "corner_mask of a zonotope record"),
    (head_edit(_METRIC_RATE, lambda v: -5.0), "metric_rate of a zonotope record"),
    (head_edit(_METRIC_INH, lambda v: 1.0), "metric_inherited of a zonotope record"),
    (head_edit(_DECAY, lambda v: 1.0), "decay of a zonotope record"),
])
def test_attributes_no_record_decides_are_bound_too(zono_file, edit, why, tampered):
    cert = tampered(zono_file[0], edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason


def test_bookkeeping_edits_keep_the_claim_and_the_prose_is_not_echoed(zono_file, tampered):
    """The other side: the box time and the tree position are bookkeeping (the coverage is the certified boxes'
    exact volume, overlaps refused), and a certified load has no reason, whatever the file's says."""
    for edit in (head_edit(_SECONDS, lambda v: v + 100.0), head_edit(_LEVEL, lambda v: 3.0)):
        assert tampered(zono_file[0], edit).status == "certified"
    cert = tampered(zono_file[0], _set_attr("reason", "the tube was edited by hand"))
    assert cert.status == "certified" and cert.reason == ""

def test_a_nan_in_a_zonotope_record_never_certifies(zono_file, tampered):
    """The middle element of every per-record float dataset set to NaN, the unused ones included (node_F,
    node_Sd, rec_L, rec_d, rec_thc: the zonotope engine writes zero, I, 1 and the midpoint there)."""
    path = zono_file[0]
    for name in ("node_t", "node_X", "node_F", "node_S", "node_Sd", "seg_lo", "seg_hi", "rec_L", "rec_d", "rec_P",
                 "rec_thc", "rec_theta"):
        def nan_at(f, name=name):
            a = f[name][...]
            a[tuple(s // 2 for s in a.shape)] = np.nan
            f[name][...] = a
        try:
            status = tampered(path, nan_at).status
        except ValueError:
            status = "refused"
        assert status != "certified", name
    cert = tampered(path, lambda f: f["node_F"].__setitem__((3, 0), 1.0))
    assert cert.status == "unverified" and "node_F" in cert.reason


# ---- terminal candidates (StepOptions.pl_frac), stored per record; more in tests/test_terminal_shapes.py ----

@pytest.fixture(scope="module")
def zono_file_f9(tmp_path_factory):
    from certify.roa.design import relative_box
    from certify.steps import run_steps

    path = tmp_path_factory.mktemp("zsteps9") / "nominal_f9.h5"
    cert = run_steps(relative_box(0.005), [0.04], path, opts=_opts(pl_frac=(0.9, 0.4)), progress=False)
    return path, cert


def test_a_larger_terminal_set_is_entered_earlier_and_reloads(zono_file, zono_file_f9):
    import certify
    from loops import outside_tube

    path, cert = zono_file_f9
    assert cert.status == "certified"
    again = certify.load(path)
    assert again.status == "certified" and again.options.pl_fracs == (0.9, 0.4)
    rec = again.record(0)
    assert rec["pl_frac"] == 0.9
    assert rec["T"] < zono_file[1].record(0)["T"]           # f = 0.9 is entered before f = 0.4 (0.32 s)
    assert outside_tube(rec, 0.04, seed=5, n=2) == 0
    assert zono_file[1].record(0)["pl_frac"] == 0.4           # one candidate: recorded too


def _set_pl(f, value):
    h = f["rec_head"][...]
    h[0, 15] = value
    f["rec_head"][...] = h


def test_a_file_written_before_the_pl_frac_column_loads_with_the_recipes_f(zono_file, tampered):
    def drop(f):
        h = f["rec_head"][...]
        del f["rec_head"]
        f["rec_head"] = h[:, :15]
    cert = tampered(zono_file[0], drop)
    assert cert.status == "certified" and cert.record(0)["pl_frac"] == 0.4
    cert = tampered(zono_file[0], lambda f: _set_pl(f, float("nan")))     # a NaN in a file with the column
    assert cert.status == "unverified" and "names no terminal fraction" in cert.reason


@pytest.mark.parametrize("edit, why", [
    (lambda f: _set_pl(f, 0.4), "terminal"),                         # the other candidate: P or c do not match
    (lambda f: _set_pl(f, 0.5), "is not one of the recipe's"),
    (lambda f: _set_pl(f, float("nan")), "names no terminal fraction"),
    (options_edit(pl_frac=[0.8, 0.4]), "is not one of the recipe's"),
    (options_edit(pl_frac=0.4), "is not one of the recipe's"),
])
def test_an_edited_terminal_fraction_does_not_verify(zono_file_f9, edit, why, tampered):
    cert = tampered(zono_file_f9[0], edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason


def test_the_error_parallelotope_holds_the_zonotope_and_decides_at_the_level(nominal_40mm):
    from certify.steps.zono import error_parallelotope, error_zonotope, terminal_inclusion
    from hsim.model.params import nominal

    rec = nominal_40mm
    Z, A = rec["final"], nominal().A
    c, G, _ = error_zonotope(Z, 8, 0.04, A)
    T = np.triu(np.linalg.cholesky(rec["P"]).T)
    ylo, yhi = error_parallelotope(Z, 8, 0.04, A, T)
    rng = np.random.default_rng(2)
    S = rng.choice([-1.0, 1.0], size=(500, G.shape[1]))          # vertices of the zonotope's generator cube
    Y = (c + S @ G.T) @ T.T
    assert np.all(Y >= ylo) and np.all(Y <= yhi)
    ok, ratio = terminal_inclusion(rec["P"], rec["c_exact"], Z, 8, 0.04, A)
    assert ok and ratio == pytest.approx(rec["ratio"])
    lower = rec["c_exact"] * Fraction(ratio) * Fraction(999, 1000)
    assert terminal_inclusion(rec["P"], lower, Z, 8, 0.04, A)[0] is False




def test_a_common_p_file_relabelled_to_a_p_of_theta_does_not_verify(zono_file, tampered):
    """The recipe's terminal set changed to 'pdlf': the stored 8 x 8 common P is not a P(phi) (rec_P's shape)."""
    cert = tampered(zono_file[0], options_edit(terminal="pdlf"))
    assert cert.status == "unverified" and "rec_P" in cert.reason, cert.reason
