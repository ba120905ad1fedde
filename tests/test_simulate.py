"""Closed-loop step responses: accuracy against scipy Radau, Eq. 11 vs Eq. 52, guards, batches, bad input."""
import json

import numba
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import hsim
from hsim.model import closed_loop as hm
from hsim.model.controller import QFT_DEN, QFT_NUM, Controller
from hsim.model.params import nominal, ranges
from hsim.simulation import default_atol

T3 = ranges("table3")
# six parameter sets from Table 3: the all-low and all-high corners, two mixed corners, nominal, one interior point
_lo = {k: v[0] for k, v in T3.items()}
_hi = {k: v[1] for k, v in T3.items()}
PARAM_SETS = [
    _lo, _hi,
    dict(_lo, beta=T3["beta"][1], k=T3["k"][1]),          # stiff fluid, stiff load, light
    dict(_hi, beta=T3["beta"][0], k=T3["k"][0]),          # soft fluid, free load, heavy
    {},                                                   # nominal
    dict(Ps=16e6, beta=500e6, m=12.0, d=220.0, ksp=27e-6, k=45e3),
]


def _radau(params, x_pd, t_eval):
    c = hsim.qft()
    p = hm.pack(params, c, x_pd)
    y0 = hm.initial_state("full", params, 3)

    def f(t, y):
        out = np.empty(9)
        hm.full_rhs(t, np.ascontiguousarray(y), p, out)
        return out

    def jac(t, y):
        out = np.empty((9, 9))
        hm.full_jac(t, np.ascontiguousarray(y), p, out)
        return out

    r = solve_ivp(f, (0, t_eval[-1]), y0, method="Radau", t_eval=t_eval, rtol=1e-10,
                  atol=default_atol("full", c, 1e-10) * 1e-2, jac=jac)
    assert r.status == 0
    return r.y.T


# every parameter set once and every Fig. 2 step twice (a Latin pairing: the full 6 x 3 product passed with
# the same margins and cost 45 s, the Radau reference at rtol 1e-10 being the expensive part)
@pytest.mark.parametrize("which, x_pd", [(i, (0.02, 0.03, 0.04)[i % 3]) for i in range(len(PARAM_SETS))])
def test_qft_loop_against_radau(which, x_pd):
    params = nominal().replace(**PARAM_SETS[which])
    te = np.linspace(0, 1, 501)
    ref = _radau(params, x_pd, te)
    tr = hsim.simulate(params, x_pd, 1.0, t_eval=te, rtol=1e-8)
    assert tr.success
    assert np.abs(tr.x[:, 0] - ref[:, 0]).max() <= 1e-6 * x_pd
    np.testing.assert_allclose(tr.x[:, 2:4], ref[:, 2:4], rtol=1e-6, atol=0)


def test_reduced_model_against_full_on_nominal_steps():
    """Eq. 11 assumes P_1 + P_2 = P_s. Documented bound on the nominal steps (measured with rtol 1e-9:
    max |dx_p| = 1.6e-5 x_pd and max |P_1 + P_2 - P_s| = 0.19 % P_s at x_pd = 0.04 m): 1e-4 x_pd and 0.5 % P_s."""
    par = nominal()
    for x_pd in (0.02, 0.03, 0.04):
        full = hsim.simulate(par, x_pd, 1.0, rtol=1e-9)
        red = hsim.simulate(par, x_pd, 1.0, rtol=1e-9, model="reduced")
        assert np.abs(full.x[:, 0] - red.x[:, 0]).max() <= 1e-4 * x_pd
        drift = np.abs(full.x[:, 2] + full.x[:, 3] - par.Ps).max()
        assert drift <= 5e-3 * par.Ps
        assert drift > 0  # the full model does depart from the reduced one's assumption
        # steady state of both: x_p = x_pd, P_L = k x_pd / A (Eq. 64)
        assert red.x[-1, 0] == pytest.approx(x_pd, rel=1e-4)
        assert red.x[-1, 2] == pytest.approx(par.k * x_pd / par.A, rel=2e-3)


def test_leaving_the_stroke_stops_cleanly():
    # a 20x controller gain destabilizes the loop: the oscillation grows until the end stop
    ctrl = Controller.from_tf(np.array(QFT_NUM) * 20, QFT_DEN)
    tr = hsim.simulate(None, 0.02, 2.0, controller=ctrl)
    assert tr.status == "left-stroke"
    assert "left the stroke [-0.305, 0.305] m" in tr.message and f"t = {tr.t_last:.6g} s" in tr.message
    assert abs(tr.x_last[0]) > 0.305 and np.all(np.isfinite(tr.x)) and np.all(np.isfinite(tr.u))
    assert tr.t[-1] <= tr.t_last < 2.0
    assert tr.stats["clamped_steps"] > 0  # cavitation on the way is counted


def test_batch_equals_simulate_and_is_thread_independent():
    rng = np.random.default_rng(7)
    N = 12
    samples = {k: rng.uniform(lo, hi, N) for k, (lo, hi) in T3.items()}
    x_pd = rng.choice([0.02, 0.03, 0.04], N)
    te = np.linspace(0, 1, 101)
    nthreads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        b1 = hsim.simulate_batch(samples, x_pd, 1.0, t_eval=te)
        numba.set_num_threads(nthreads)
        b2 = hsim.simulate_batch(samples, x_pd, 1.0, t_eval=te)
    finally:
        numba.set_num_threads(nthreads)
    np.testing.assert_array_equal(b1.x, b2.x)
    np.testing.assert_array_equal(b1.stats, b2.stats)
    for i in (0, 5, 11):
        tr = hsim.simulate(b1.params(i), x_pd[i], 1.0, t_eval=te)
        np.testing.assert_array_equal(tr.x, b1.x[i])
        np.testing.assert_array_equal(tr.u, b1.u[i])
        assert b1.trajectory(i).status == tr.status == "success"


def test_trajectory_file_round_trip(tmp_path):
    from hsim.io import read_trajectory
    tr = hsim.simulate(nominal().replace(k=60e3), 0.04, 0.5)
    tr.to_hdf5(tmp_path / "a" / "step.h5")
    d = read_trajectory(tmp_path / "a" / "step.h5")
    np.testing.assert_array_equal(d["x"], tr.x)
    assert d["state_names"][2] == "P_1" and d["params"]["k"] == 60e3 and d["rtol"] == 1e-6
    assert d["status"] == "success"


def test_cli_simulate(tmp_path, capsys):
    import json
    from hsim_certify.cli.hsim import main
    out = tmp_path / "s.h5"
    rc = main(["simulate", "--param", "k=60e3", "--x-pd", "0.04", "--t-end", "1", "--out", str(out),
               "--plot", str(tmp_path / "s.png"), "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and res["status"] == "success" and res["params"]["k"] == 60e3
    assert out.exists() and (tmp_path / "s.png").stat().st_size > 1000
    rc = main(["simulate", "--param", "m=-1", "--json"])
    assert rc == 2 and "`m` must be positive [kg], got -1.0" in json.loads(capsys.readouterr().out)["error"]


@pytest.mark.parametrize("call, message", [
    (lambda: hsim.simulate(None, 0.4), r"`x_pd` must lie inside the stroke \(-0.305, 0.305\) \[m\], got 0.4"),
    (lambda: hsim.simulate(None, float("nan")), r"`x_pd` must be finite \[m\], got nan"),
    (lambda: hsim.simulate(None, 0.02, -1.0), r"`t_end` must be a positive finite time \[s\], got -1.0"),
    (lambda: hsim.simulate(None, 0.02, model="linear"), r"`model` must be one of \['full', 'reduced'\]"),
    (lambda: hsim.simulate_batch({"m": [12.0, -1.0]}, 0.02), r"`samples\['m'\]\[1\]` must be positive \[kg\], got -1.0"),
    (lambda: hsim.simulate_batch({"beta": [np.nan]}, 0.02), r"`samples\['beta'\]\[0\]` must be finite \[Pa\], got nan"),
    (lambda: hsim.simulate_batch({"L": [0.5]}, 0.02), r"unknown sample name `L`"),
    (lambda: hsim.simulate_batch({"m": [12.0, 13.0], "k": [1.0]}, 0.02), r"`samples\['k'\]` has length 1, expected 2"),
    (lambda: hsim.simulate_batch({"m": [12.0, 13.0]}, [0.02, 0.03, 0.04]),
     r"`x_pd` must be a scalar or have shape \(2,\), got shape \(3,\)"),
])
def test_bad_input(call, message):
    with pytest.raises(ValueError, match=message):
        call()


# ---- step_info against python-control ---------------------------------------------------------------------

import control  # noqa: E402  (python-control, from the `test` extra)

EPS = np.finfo(float).eps
_TIMES_AND_VALUES = ("RiseTime", "SettlingTime", "SettlingMin", "SettlingMax", "Undershoot", "Peak", "PeakTime",
                     "SteadyStateValue")


@pytest.mark.parametrize("case", [
    dict(x_pd=0.04), dict(x_pd=0.02, model="reduced"), dict(x_pd=-0.03),
    dict(x_pd=0.03, params=dict(k=0.0, m=13.7, beta=345e6)),                # Table 3 corner: softest, heaviest
    dict(x_pd=0.02, num=np.array(QFT_NUM) * 3, t_end=0.5),                  # 3x the QFT gain: oscillatory
    dict(x_pd=0.02, num=[-1.38e6, 6.9e7]),                                  # zero at s = +50: undershoot
    dict(x_pd=0.04, thresholds=dict(SettlingTimeThreshold=0.05, RiseTimeLimits=(0.05, 0.95))),
], ids=["nominal", "reduced", "negative", "corner", "oscillatory", "non-minimum-phase", "thresholds"])
def test_step_info_equals_python_control(case):
    """Same samples, same definitions: python-control's step_info of (t, x_p) with final value x_pd.

    Times, extrema, undershoot and the final value are the same floating-point numbers (same sample indices,
    comparisons that are exact in IEEE arithmetic: sign(y - c) equals the sign of the comparison y >= c).
    The overshoot is 100 (peak - y_f) / y_f computed in another order (100 (d / y_f) here, (100 d) / y_f
    there): at most 2 roundings apart, so it agrees to 2 eps relative.
    """
    ctrl = Controller.from_tf(case.get("num", QFT_NUM), QFT_DEN)
    tr = hsim.simulate(nominal().replace(**case.get("params", {})), case["x_pd"], case.get("t_end", 1.0),
                       model=case.get("model", "full"), controller=ctrl)
    assert tr.success
    kw = case.get("thresholds", {})
    ours = tr.step_info(**kw)
    ref = control.step_info(tr.x[:, 0], tr.t, None, tr.x_pd, **kw)
    assert list(ours) == list(ref)
    for k in _TIMES_AND_VALUES:
        assert ours[k] == ref[k], k
    assert ours["Overshoot"] == pytest.approx(ref["Overshoot"], rel=2 * EPS, abs=0)
    assert ours["SteadyStateValue"] == case["x_pd"] and np.isfinite(ours["SettlingTime"])
    if "num" in case:                          # the cases exercise overshoot and undershoot (measured: 7.4 %;
        assert ours["Overshoot"] > 5.0         # 39 % and 4.4 %)
        assert (ours["Undershoot"] > 1.0) == (case["num"][0] < 0)


def test_step_info_where_python_control_cannot():
    # a step the response never reaches (the run stops at t = 0.05 s, before 90 %): NaN, not IndexError
    tr = hsim.simulate(None, 0.04, 0.05)
    info = tr.step_info()
    assert np.isnan(info["RiseTime"]) and np.isnan(info["SettlingMin"]) and info["Overshoot"] == 0.0
    with pytest.raises(IndexError):
        control.step_info(tr.x[:, 0], tr.t, None, tr.x_pd)
    # a run that stopped early was not seen to settle; the other characteristics are those of its samples
    bad = hsim.simulate(None, 0.02, 2.0, controller=Controller.from_tf(np.array(QFT_NUM) * 20, QFT_DEN))
    assert bad.status == "left-stroke"
    assert np.isnan(bad.step_info()["SettlingTime"]) and bad.step_info()["Peak"] == np.abs(bad.x[:, 0]).max()
    with pytest.raises(ValueError, match=r"`SettlingTimeThreshold` must lie in \(0, 1\) \[-\], got 1.0"):
        tr.step_info(SettlingTimeThreshold=1.0)


# ---- the conventions: time-major arrays, Status -----------------------------------------------------------

def test_arrays_are_time_major_like_hsim_solve():
    te = np.linspace(0.0, 0.5, 51)
    tr = hsim.simulate(None, 0.02, 0.5, t_eval=te)
    assert tr.x.shape == (51, 9) and tr.u.shape == tr.t.shape == (51,)
    sol = hsim.solve(*hm.MODELS["full"][:2], hm.initial_state("full", nominal(), 3), (0.0, 0.5), t_eval=te,
                     p=hm.pack(nominal(), hsim.qft(), 0.02), rtol=1e-6, atol=default_atol("full", hsim.qft(), 1e-6),
                     guard=hm.MODELS["full"][2], autonomous=True, max_steps=200_000)
    np.testing.assert_array_equal(sol.y, tr.x)             # (n_t, n): the same layout and the same numbers
    b = hsim.simulate_batch({"k": [30e3, 40e3]}, 0.02, 0.5, t_eval=te)
    assert b.x.shape == (2, 51, 9) and b.u.shape == (2, 51)
    np.testing.assert_array_equal(b.x[0], tr.x)


def test_status_is_one_type():
    from hsim.ode.common import GUARD_STOP, MAX_STEPS, NONFINITE, NOT_RUN, STEP_UNDERFLOW, SUCCESS
    S = hsim.Status
    names = {SUCCESS: "success", STEP_UNDERFLOW: "step-underflow", MAX_STEPS: "max-steps", GUARD_STOP: "left-stroke",
             NONFINITE: "nonfinite", NOT_RUN: "not-run"}      # today's strings, unchanged
    for code, name in names.items():
        s = S.from_code(code)
        assert s == name and str(s) == name and f"{s}" == name and s.code == code and S(name) is s
        assert json.dumps({s: s}) == json.dumps({name: name}) and s != code
    with pytest.raises(ValueError, match=r"unknown status code 7"):
        S.from_code(7)
    tr = hsim.simulate(None, 0.02, 0.2)
    assert isinstance(tr.status, S) and tr.status == "success" and tr.success
    short = hsim.simulate(None, 0.02, 1.0, max_steps=5)
    assert short.status is S.MAX_STEPS and short.status == "max-steps" and not short.success
    b = hsim.simulate_batch({"k": [30e3, 40e3]}, 0.02, 0.2)
    assert b.status.dtype.kind == "i" and b.status.tolist() == [S.SUCCESS.code] * 2
    assert b.statuses.tolist() == [S.SUCCESS] * 2 and (b.statuses == "success").all() and b.success.all()
    assert b.trajectory(0).status is S.SUCCESS


def test_default_atol_controller_scales_equal_scipy_signal_step():
    """The controller scales of default_atol are computed without scipy.signal (start-up time); they
    must equal the peak |x_c| of scipy.signal.step's response to a 1 mm step bit for bit."""
    import scipy.signal
    from hsim.simulation import _controller_scales
    from hsim.model.controller import qft
    for c in (qft(), Controller.from_tf([1.0, 2.0, 3.0], [1.0, 4.0, 5.0, 6.0]), Controller.from_tf([2.0], [1.0, 0.0])):
        t = np.linspace(0.0, 1.0, 2001)
        _, y = scipy.signal.step((c.A, c.B, np.eye(c.order), np.zeros((c.order, 1))), T=t)
        ref = 1e-3 * np.max(np.abs(np.reshape(y, (t.size, c.order))), axis=0)
        np.testing.assert_array_equal(_controller_scales(c.A.tobytes(), c.B.tobytes(), c.order), ref)
