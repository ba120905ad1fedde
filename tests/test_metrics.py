"""Step metrics (python-control step_info definitions) against analytic responses."""
import math

import numpy as np
import pytest

from hsim.metrics import step_info

T = np.linspace(0, 10, 200001)  # dt = 5e-5 s: sample-time quantization below 1e-4 s


def test_first_order_response():
    tau, yf = 0.5, 0.04
    y = yf * (1 - np.exp(-T / tau))
    m = step_info(T, y, yf)
    # 10 % at tau ln(10/9), 90 % at tau ln 10: rise time tau ln 9; 2 % band entered at tau ln 50
    assert m["rise_time"] == pytest.approx(tau * math.log(9), abs=1e-4)
    assert m["settling_time"] == pytest.approx(tau * math.log(50), abs=1e-4)
    assert m["overshoot"] == 0.0
    assert m["steady_state_error"] == pytest.approx(yf * math.exp(-10 / tau), abs=1e-15)


def test_second_order_overshoot():
    zeta, wn, yf = 0.3, 10.0, 0.02
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    y = yf * (1 - np.exp(-zeta * wn * T) * np.sin(wd * T + phi) / math.sqrt(1 - zeta**2))
    m = step_info(T, y, yf)
    # peak overshoot exp(-zeta pi / sqrt(1 - zeta^2)), in percent
    assert m["overshoot"] == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=1e-6)
    # settling: last exit from the 2 % band lies on the envelope side, below 4/(zeta wn) + one period
    assert 0 < m["settling_time"] < 4.0 / (zeta * wn) + 2 * math.pi / wd


def test_negative_step_and_unsettled():
    y = -0.03 * (1 - np.exp(-T / 0.5))
    m = step_info(T, y, -0.03)
    assert m["rise_time"] == pytest.approx(0.5 * math.log(9), abs=1e-4)
    m = step_info(T, 0.5 * 0.03 * np.ones_like(T), 0.03)
    assert math.isnan(m["settling_time"]) and math.isnan(m["rise_time"])


def test_thresholds_are_arguments_with_python_control_names_and_defaults():
    tau, yf = 0.5, 0.04
    y = yf * (1 - np.exp(-T / tau))
    assert step_info(T, y, yf) == step_info(T, y, yf, SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))
    m = step_info(T, y, yf, SettlingTimeThreshold=0.05, RiseTimeLimits=(0.05, 0.95))
    assert m["rise_time"] == pytest.approx(tau * math.log(19), abs=1e-4)
    assert m["settling_time"] == pytest.approx(tau * math.log(20), abs=1e-4)
    with pytest.raises(ValueError, match=r"`SettlingTimeThreshold` must lie in \(0, 1\) \[-\], got 0"):
        step_info(T, y, yf, SettlingTimeThreshold=0)
    with pytest.raises(ValueError, match=r"`RiseTimeLimits` must satisfy 0 <= lo < hi <= 1 \[-\], got \(0.9, 0.1\)"):
        step_info(T, y, yf, RiseTimeLimits=(0.9, 0.1))
    with pytest.raises(ValueError, match=r"`RiseTimeLimits` must be a pair \(lo, hi\) \[-\], got 0.1"):
        step_info(T, y, yf, RiseTimeLimits=0.1)
