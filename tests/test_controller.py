"""hsim.model.controller: Eq. 53 realized in controllable canonical form; Eq. 55c as printed differs; every
accepted controller description (python-control and scipy.signal objects, tuples, gains, specs, TOML)."""
import control             # python-control, from the `test` extra (the library itself never imports it)
import numpy as np
import pytest
import scipy.signal

from hsim.model.controller import (QFT_DEN, QFT_NUM, Controller, as_controller, load_controller, parse_controller,
                                   qft, qft_printed)


def test_qft_realization_matches_eq55_structure():
    c = qft()
    # Eq. 55a/55b: denominator (s+16)(s^2+108 s+14400) = s^3 + 124 s^2 + 16128 s + 230400
    np.testing.assert_array_equal(c.A, [[-124, -16128, -230400], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(c.B.ravel(), [1, 0, 0])
    # derived from Eq. 53: numerator 2.76e6 s + 2.76e6*25 = 2.76e6 s + 6.9e7
    np.testing.assert_allclose(c.C.ravel(), [0, 2.76e6, 6.9e7], rtol=1e-15)
    assert c.D[0, 0] == 0.0
    np.testing.assert_allclose(c.zeros(), [-25.0], rtol=1e-10)
    np.testing.assert_allclose(sorted(c.poles().real), [-54, -54, -16], rtol=1e-12)
    # G(0) = 2.76e6 * 25 / (16 * 14400)
    assert c.dc_gain() == pytest.approx(2.76e6 * 25 / (16 * 14400), rel=1e-12)


def test_printed_eq55c_is_not_eq53():
    printed = qft_printed()
    np.testing.assert_allclose(printed.zeros(), [-250.0], rtol=1e-10)
    assert not np.allclose(printed.C, qft().C)
    # its DC gain is 10x that of Eq. 53
    assert printed.dc_gain() == pytest.approx(10 * qft().dc_gain(), rel=1e-12)
    # frequency responses differ
    s = 10j
    g = lambda c: (c.C @ np.linalg.solve(s * np.eye(3) - c.A, c.B))[0, 0]
    g53 = 2.76e6 * (s + 25) / ((s + 16) * (s**2 + 108 * s + 120**2))
    assert g(qft()) == pytest.approx(g53, rel=1e-12)
    assert abs(g(printed) / g53 - 1) > 0.5


def test_pluggable_controllers_and_errors():
    c = Controller.from_tf([2.0, 1.0], [1.0, 3.0, 2.0])
    assert c.order == 2
    np.testing.assert_allclose(c.zeros(), [-0.5])
    c2 = Controller.from_ss(c.A, c.B, c.C, c.D)
    np.testing.assert_array_equal(c2.packed(), c.packed())
    with pytest.raises(ValueError, match=r"transfer function must be proper: numerator degree 2 exceeds denominator degree 1"):
        Controller.from_tf([1.0, 2.0, 3.0], [1.0, 1.0])
    with pytest.raises(ValueError, match=r"leading denominator coefficient must be non-zero"):
        Controller.from_tf([1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match=r"must be finite"):
        Controller.from_tf([np.nan], [1.0, 1.0])
    with pytest.raises(ValueError, match=r"controller `B` must have shape \(2, 1\), got \(3, 1\)"):
        Controller.from_ss(np.eye(2), [1.0, 0.0, 0.0], [1.0, 0.0])
    with pytest.raises(ValueError, match=r"controller `A` must be square"):
        Controller.from_ss(np.ones((2, 3)), [1.0, 0.0], [1.0, 0.0])


# ---- any controller description: hsim.model.controller.as_controller ---------------------------------------

EQ53 = (list(QFT_NUM), list(QFT_DEN))        # Eq. 53 [V/m], descending powers of s
_W = np.sqrt(120.0**2 - 54.0**2)             # s^2 + 108 s + 120^2 = (s + 54)^2 + _W^2


@pytest.mark.parametrize("make", [
    lambda: control.tf(*EQ53),
    lambda: scipy.signal.lti(*EQ53),
    lambda: scipy.signal.TransferFunction(*EQ53),
    lambda: tuple(EQ53),
    lambda: list(EQ53),
    lambda: {"num": EQ53[0], "den": EQ53[1]},
    lambda: "tf:num=2.76e6,6.9e7;den=1,124,16128,230400",
    lambda: "tf:num=[2.76e6, 6.9e7];den=[1, 124, 16128, 230400]",
    lambda: "qft",
], ids=["control.tf", "scipy.lti", "scipy.TransferFunction", "tuple", "list", "mapping", "spec", "spec[]", "qft"])
def test_transfer_functions_give_the_qft_realization(make):
    """Every transfer-function form of Eq. 53 is realized by tf2ss exactly as hsim.qft()."""
    c = as_controller(make())
    np.testing.assert_array_equal(c.packed(), qft().packed())


@pytest.mark.parametrize("make", [
    lambda: control.ss(control.tf(*EQ53)),
    lambda: scipy.signal.StateSpace(qft().A, qft().B, qft().C, qft().D),
    lambda: (qft().A, qft().B, qft().C, qft().D),
    lambda: qft().to_dict(),
    lambda: "ss:A=[[-124,-16128,-230400],[1,0,0],[0,1,0]];B=[1,0,0];C=[0,2.76e6,6.9e7];D=0",
], ids=["control.ss", "scipy.StateSpace", "tuple", "to_dict", "spec"])
def test_state_space_forms_keep_their_realization(make):
    c = as_controller(make())
    np.testing.assert_array_equal(c.packed(), qft().packed())


def test_zeros_poles_gain_and_static_gains():
    zpk = ([-25.0], [-16.0, -54.0 + 1j * _W, -54.0 - 1j * _W], 2.76e6)      # Eq. 53 factored
    for c in (as_controller(zpk), as_controller(scipy.signal.ZerosPolesGain(*zpk))):
        assert c.order == 3
        np.testing.assert_allclose(c.tf()[0][-2:], QFT_NUM, rtol=1e-12)
        np.testing.assert_allclose(sorted(c.poles().real), [-54, -54, -16], rtol=1e-12)
    for k in (50.0, 50, np.float64(50.0), np.array(50.0), control.tf(50.0, 1.0), control.ss([], [], [], 50.0),
              (50.0, 1.0), ([100.0], [2.0]), "gain:50", {"gain": 50.0}):
        c = as_controller(k)
        assert c.order == 0 and c.D[0, 0] == 50.0, k


def test_controller_passes_through_and_names():
    c = Controller.from_tf(*EQ53, name="mine")
    assert as_controller(c) is c and as_controller(c, name="other") is c
    assert as_controller(control.tf(*EQ53), name="pc").name == "pc"
    assert as_controller(control.tf(*EQ53)).name == "controller"        # python-control's counter names are not used
    assert parse_controller("tf:num=1;den=1,1;name=lag").name == "lag"
    assert as_controller("tf:num=1;den=1,1;name=lag", name="x").name == "x"


@pytest.mark.parametrize("obj, message", [
    (control.tf([[[1.0]], [[1.0]]], [[[1.0, 1.0]], [[1.0, 2.0]]]), r"SISO .* got 1 inputs and 2 outputs"),
    (control.ss(-np.eye(2), np.eye(2), [[1.0, 0.0]], [[0.0, 0.0]]), r"SISO .* got 2 inputs and 1 outputs"),
    (scipy.signal.StateSpace(-np.eye(2), np.eye(2), [[1.0, 0.0]], [[0.0, 0.0]]), r"SISO .* B of shape \(2, 2\)"),
    (control.tf([1.0], [1.0, 0.5], 0.1), r"continuous-time, got a discrete-time system \(dt = 0.1 s\)"),
    (control.tf([1.0], [1.0, 0.5], True), r"continuous-time, got a discrete-time system \(dt = True\)"),
    (scipy.signal.dlti([1.0], [1.0, 0.5]), r"continuous-time"),
    (control.tf([1.0, 1.0, 1.0], [1.0, 0.0]), r"must be proper: numerator degree 2 exceeds denominator degree 1"),
    (([1.0], [1.0, 1.0], [1.0], [1.0], [1.0]), r"must be \(num, den\), \(zeros, poles, gain\) or \(A, B, C, D\)"),
    (([1j], [1.0, 1.0]), r"controller `num` must be real, got complex values"),
    (True, r"got the bool True"),
    (1 + 2j, r"got a complex"),
    (object(), r"`controller` must be a hsim Controller, a number .* got a object"),
    ({"num": [1.0]}, r"must have the keys num, den .* got \['num'\]"),
    ({"num": [1.0], "den": [1.0, 1.0], "D": 0.0}, r"must have the keys"),
    ({"gain": "5"}, r"`gain` must be a real number \[V/m\], got '5'"),
    ({"gain": 5.0, "name": 3}, r"`name` must be a string, got 3"),
])
def test_refused_controllers(obj, message):
    with pytest.raises(ValueError, match=message):
        as_controller(obj)


def test_boundaries_of_the_rules():
    # proper: deg num == deg den is accepted (D != 0), one more is refused (above); dt = 0 / None is continuous
    assert as_controller(control.tf([2.0, 1.0], [1.0, 3.0])).D[0, 0] == 2.0
    assert as_controller(control.tf([1.0], [1.0, 1.0], 0)).order == 1
    # a complex array with zero imaginary parts is real
    assert as_controller((np.array([1.0 + 0j]), np.array([1.0, 1.0 + 0j]))).order == 1


@pytest.mark.parametrize("spec, message", [
    ("xyz", r"controller spec must be 'qft'"),
    ("tf:num=1,2", r"must have the keys num, den"),
    ("tf:num=1;den=1;A=1", r"'tf:' takes num, den and name, got \['A'\]"),
    ("tf:num=a;den=1", r"controller spec `num` must be numbers"),
    ("tf:num=1;num=2;den=1", r"gives `num` twice"),
    ("tf:num", r"field 'num' must be KEY=VALUE"),
    ("gain:x", r"'gain:K' needs a real number K \[V/m\], got 'x'"),
    ("ss:A=[[1,2]];B=[1];C=[1]", r"controller `A` must be square, got shape \(1, 2\)"),
    ("missing.toml", r"configuration file 'missing.toml' does not exist"),
    (5, r"controller spec must be a string"),
])
def test_parse_controller_errors(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_controller(spec)


def test_parse_controller_matrices_and_files(tmp_path):
    c = parse_controller("ss:A=[[-1,0],[0,-2]];B=[1,1];C=[3,4];D=.5;name=diag")
    np.testing.assert_array_equal(c.A, [[-1, 0], [0, -2]])
    assert c.B.ravel().tolist() == [1, 1] and c.C.ravel().tolist() == [3, 4] and c.D[0, 0] == 0.5 and c.name == "diag"
    f = tmp_path / "c.toml"
    f.write_text('[controller]\nname = "eq53"\nnum = [2.76e6, 6.9e7]\nden = [1, 124, 16128, 230400]\n')
    assert parse_controller(str(f)) == load_controller(f) == Controller.from_tf(*EQ53, name="eq53")
    empty = tmp_path / "none.toml"
    empty.write_text("[params]\nk = 1e3\n")
    assert load_controller(empty) is None
    with pytest.raises(ValueError, match=r"none.toml: no \[controller\] table"):
        parse_controller(str(empty))
    bad = tmp_path / "bad.toml"
    bad.write_text("controller = 5\n")
    with pytest.raises(ValueError, match=r"bad.toml: \[controller\] must be a table"):
        load_controller(bad)


def test_load_config_refuses_a_controller_it_would_ignore(tmp_path):
    from hsim.model.params import load_config, ranges
    f = tmp_path / "run.toml"
    f.write_text("[ranges]\nk = [20e3, 40e3]\n[controller]\ngain = 50.0\n")
    with pytest.raises(ValueError, match=r"this command does not read the \[controller\] table"):
        load_config(f)
    base, box = load_config(f, allow_controller=True)
    assert box["k"] == (20e3, 40e3) and ranges(f)["k"] == (20e3, 40e3)


def test_qft_is_cached_and_immutable():
    assert qft() is qft() and qft_printed() is qft_printed()
    c = qft()
    for m in (c.A, c.B, c.C, c.D):
        assert not m.flags.writeable
        with pytest.raises(ValueError, match=r"cannot set WRITEABLE flag"):
            m.setflags(write=True)
    with pytest.raises(ValueError, match=r"read-only"):
        c.A[0, 0] = 0.0
    with pytest.raises(AttributeError):
        c.name = "other"
    # value equality: the same realization and name
    again = Controller.from_tf(QFT_NUM, QFT_DEN, name="qft-eq53")
    assert again == c and hash(again) == hash(c) and again != Controller.from_tf(QFT_NUM, QFT_DEN)
    # the input arrays are copied: changing them later changes nothing
    A = np.array([[-1.0]])
    d = Controller.from_ss(A, [1.0], [1.0])
    A[0, 0] = 5.0
    assert d.A[0, 0] == -1.0


def test_python_control_loop_equals_the_default_loop():
    """Before: simulate(controller=control.tf(...)) raised AttributeError ('A'); now the same trajectory."""
    import hsim
    ref = hsim.simulate(x_pd=0.03, t_end=0.5)
    for c in (control.tf(*EQ53), scipy.signal.lti(*EQ53)):
        tr = hsim.simulate(x_pd=0.03, t_end=0.5, controller=c)
        np.testing.assert_array_equal(tr.x, ref.x)
    b = hsim.simulate_batch({"k": [20e3, 40e3]}, 0.03, 0.5, controller=control.tf(*EQ53))
    np.testing.assert_array_equal(b.x, hsim.simulate_batch({"k": [20e3, 40e3]}, 0.03, 0.5).x)
    # a static gain: no controller state, u_v = K (x_pd - x_p)
    tr = hsim.simulate(x_pd=0.02, t_end=0.2, controller=50.0)
    assert tr.success and tr.x.shape[1] == 6 and tr.state_names[-1] == "v_v"
    np.testing.assert_allclose(tr.u, 50.0 * (0.02 - tr.x[:, 0]), rtol=0, atol=0)
    b = hsim.simulate_batch({"k": [20e3, 40e3]}, 0.02, 0.2, controller=50.0)
    assert b.x.shape == (2, 1001, 6) and b.success.all()


def test_the_library_never_imports_python_control():
    import subprocess
    import sys
    code = ("import sys, hsim, hsim.ensemble; hsim.as_controller(50.0); hsim.as_controller('tf:num=1;den=1,1'); "
            "sys.exit(1 if 'control' in sys.modules else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("num, den", [
    ((2.76e6, 2.76e6 * 25.0), tuple(np.polymul([1.0, 16.0], [1.0, 108.0, 120.0**2]))),   # Eq. 53
    ([1.0, 2.0, 3.0], [1.0, 4.0, 5.0, 6.0]), ([2.0], [1.0, 0.0]), ([3.0, 1.0], [1.0, 2.0]),
    ([1e-3, 0.0, 5.0], [1.0, 0.1, 0.2]), ([-1.0, 1e5], [1.0, 1e3, 1e6]),
    ([1.0, 2.0], [2.0, 3.0, 4.0]),          # not monic: scipy's path
    ([1e-15, 1.0, 2.0], [1.0, 3.0, 4.0]),   # a leading coefficient scipy strips: scipy's path
])
def test_tf2ss_equals_scipy_bit_for_bit(num, den):
    """Controller.from_tf realizes without importing scipy.signal where it can (start-up time): the
    realization must be scipy.signal.tf2ss's, bit for bit."""
    import warnings
    import scipy.signal
    from hsim.model.controller import _tf2ss
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f")
    den = np.asarray(den, float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
        ref = scipy.signal.tf2ss(num, den)
        got = _tf2ss(num, den)
    for a, b in zip(got, ref):
        assert a.shape == b.shape and a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
        assert np.array_equal(np.signbit(a), np.signbit(b))
