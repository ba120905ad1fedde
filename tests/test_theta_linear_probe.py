"""The floating-point measurement of docs/steps.md Sec. 10.2 (scripts.reproduce.tube_theta_linear, not a proof):
its step boxes hold the true step responses at the theta corners on a small box, so its widths measure an
enclosure and not a guess; the same boxes shrunk about their centres by 20 % miss some of them (the check can fail).
"""
import itertools

import numpy as np
import pytest

from hsim import simulate
from hsim.model.controller import qft
from hsim.model.params import centre_box, nominal, ranges
from scripts.reproduce.tube_theta_linear import MODELS, _loop_data, reach_theta_linear


@pytest.mark.parametrize("order", [1, 2])
def test_step_boxes_hold_the_corner_responses(order):
    box = centre_box(ranges("table4"), 0.125)
    base = nominal().replace(**{k: 0.5 * (a + b) for k, (a, b) in box.items()})
    tm = MODELS["reduced"]
    tl = np.array([box[k][0] for k in tm.theta])
    th = np.array([box[k][1] for k in tm.theta])
    p, x0 = _loop_data(box, 0.04, base, qft(), "reduced")
    res = reach_theta_linear(tm, p, x0, tl, th, 0.03, 1.0 / 5000, order=order)
    assert res["status"] == "ok" and res["t"][-1] == pytest.approx(0.03)
    ks = np.arange(2, len(res["lo"]), 7)
    t_mid = 0.5 * (res["t"][ks] + res["t"][ks + 1])
    X = np.array([simulate(base.replace(**{k: box[k][b] for k, b in zip(tm.theta, bits)}), 0.04, t_end=0.03,
                           t_eval=t_mid, model="reduced", rtol=1e-10).x
                  for bits in itertools.product((0, 1), repeat=6)])          # (64, len(ks), n)
    lo, hi = res["lo"][ks], res["hi"][ks]
    n = lo.shape[1]
    # the tube's boxes hold every corner at every checked time (a float tolerance of 1e-9 of the box width)
    pad = 1e-9 * (hi - lo)
    assert np.all(X[:, :, :n] >= lo - pad) and np.all(X[:, :, :n] <= hi + pad)
    # and they are not loose: shrunk by 20 % about their centres, some corner falls outside
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    assert np.any((X[:, :, :n] < mid - 0.8 * half) | (X[:, :, :n] > mid + 0.8 * half))
