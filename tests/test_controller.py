"""hsim.model.controller: Eq. 53 realized in controllable canonical form; Eq. 55c as printed differs."""
import numpy as np
import pytest

from hsim.model.controller import Controller, qft, qft_printed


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
