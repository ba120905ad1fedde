"""hsim.model.closed_loop / hsim.model.valve: the equations of the paper and analytic Jacobians against finite differences."""
import math

import numpy as np
import pytest

from hsim.model import closed_loop as hm
from hsim.model.controller import qft
from hsim.model.params import nominal
from hsim.model.valve import flows, orifice_sqrt, z1, z2


#: a single-rod actuator (A2 = 0.6 A1, smaller rod-side volume): alpha enters z1 (Eq. 13a), z2 (Eq. 13b)
#: and the full model's rod-side chamber (Eqs. 2-4)
SINGLE_ROD = dict(alpha=0.6, V02=200e-6)


@pytest.mark.parametrize("model", ["full", "reduced"])
@pytest.mark.parametrize("rod", ["double", "single"])
@pytest.mark.parametrize("xv_sign", [1.0, -1.0])
@pytest.mark.parametrize("p_lam", [0.0, 2e5])
def test_jacobian_matches_central_differences(model, rod, xv_sign, p_lam, rng, fd_jac):
    par = nominal().replace(p_lam=p_lam, **(SINGLE_ROD if rod == "single" else {}))
    assert (par.alpha != 1.0) == (rod == "single")
    p = hm.pack(par, qft(), 0.03)
    assert p[hm.IALPHA] == par.alpha          # the kernels see the area ratio
    rhs, jac, _ = hm.MODELS[model]
    for _ in range(5):
        y = hm.initial_state(model, par, 3)
        y[0] = rng.uniform(-0.1, 0.1)
        y[1] = rng.uniform(-0.3, 0.3)
        if model == "full":
            y[2] = rng.uniform(3e6, 14e6)
            y[3] = rng.uniform(3e6, 14e6)
        else:
            y[2] = rng.uniform(-8e6, 8e6)       # z1's pressure drop stays > 0 here for alpha = 1 and 0.6
        ixv = 4 if model == "full" else 3
        y[ixv] = xv_sign * rng.uniform(1e-5, 2e-4)
        y[ixv + 1] = rng.uniform(-0.01, 0.01)
        y[ixv + 2:] = rng.uniform(-1e-4, 1e-4, 3) * np.array([1, 1e-2, 1e-4])
        J = np.empty((y.size, y.size))
        jac(0.0, y, p, J)
        Jfd = fd_jac(rhs, y, p)
        scale = np.abs(J).max(axis=1, keepdims=True) + 1e-300
        np.testing.assert_allclose(J / scale, Jfd / scale, atol=2e-6)


def test_equations_against_hand_formulas():
    par = nominal()
    Kvw = par.Kv * par.w
    # Eq. 2 for x_v > 0: Q1 = Kv w xv sqrt(Ps - P1), Q2 = Kv w xv sqrt(P2 - Pr)
    Q1, Q2, *_ = flows(1e-4, 9e6, 7e6, par.Ps, par.Pr, par.Kv, par.w, 0.0)
    assert Q1 == pytest.approx(Kvw * 1e-4 * math.sqrt(17.2e6 - 9e6), rel=1e-15)
    assert Q2 == pytest.approx(Kvw * 1e-4 * math.sqrt(7e6), rel=1e-15)
    # x_v < 0: Q1 = Kv w xv sqrt(P1 - Pr), Q2 = Kv w xv sqrt(Ps - P2)
    Q1, Q2, *_ = flows(-1e-4, 9e6, 7e6, par.Ps, par.Pr, par.Kv, par.w, 0.0)
    assert Q1 == pytest.approx(-Kvw * 1e-4 * math.sqrt(9e6), rel=1e-15)
    assert Q2 == pytest.approx(-Kvw * 1e-4 * math.sqrt(17.2e6 - 7e6), rel=1e-15)
    # Eq. 13a with alpha = 1: Kv w / sqrt(2) * sqrt(Ps - sgn(xv) PL)
    assert z1(2e6, 1e-5, par.Ps, 0.0, par.Kv, par.w, 1.0, 0.0)[0] == pytest.approx(
        Kvw / math.sqrt(2) * math.sqrt(15.2e6), rel=1e-15)
    assert z1(2e6, -1e-5, par.Ps, 0.0, par.Kv, par.w, 1.0, 0.0)[0] == pytest.approx(
        Kvw / math.sqrt(2) * math.sqrt(19.2e6), rel=1e-15)
    # single rod, alpha = 0.6: Kv w / sqrt(1 + alpha^3) * sqrt((1 + alpha) Ps/2 + sgn(xv) ((1 - alpha) Ps/2 - PL))
    assert z1(2e6, 1e-5, par.Ps, 0.0, par.Kv, par.w, 0.6, 0.0)[0] == pytest.approx(
        Kvw / math.sqrt(1.216) * math.sqrt(13.76e6 + 3.44e6 - 2e6), rel=1e-14)
    assert z1(2e6, -1e-5, par.Ps, 0.0, par.Kv, par.w, 0.6, 0.0)[0] == pytest.approx(
        Kvw / math.sqrt(1.216) * math.sqrt(13.76e6 - 3.44e6 + 2e6), rel=1e-14)
    # Eq. 13b: beta/(V01 + A xp) + beta/(V02 - A xp); its derivative vanishes at mid-stroke
    val, der = z2(0.0, par.beta, par.V01, par.V02, par.A, par.A)
    assert val == pytest.approx(2 * par.beta / par.V01, rel=1e-15) and abs(der) < 1e-3 * val
    # single rod: beta/(V01 + A1 xp) + alpha^2 beta/(V02 - A2 xp) with A2 = alpha A1
    assert z2(0.01, par.beta, par.V01, 200e-6, par.A, 0.6 * par.A)[0] == pytest.approx(
        par.beta / (par.V01 + par.A * 0.01) + 0.36 * par.beta / (200e-6 - 0.6 * par.A * 0.01), rel=1e-14)
    # with P1 + P2 = Ps the full model's P_L rate equals the reduced one (Eq. 9-10)
    PL, xv = 3e6, 1e-4
    P1, P2 = (par.Ps + PL) / 2, (par.Ps - PL) / 2
    yf = np.array([0.01, 0.05, P1, P2, xv, 0.0, 0.0, 0.0, 0.0])
    yr = np.array([0.01, 0.05, PL, xv, 0.0, 0.0, 0.0, 0.0])
    p = hm.pack(par, qft(), 0.02)
    df, dr = np.empty(9), np.empty(8)
    hm.full_rhs(0.0, yf, p, df)
    hm.reduced_rhs(0.0, yr, p, dr)
    assert df[2] - df[3] == pytest.approx(dr[2], rel=1e-12)
    assert df[1] == pytest.approx(dr[1], rel=1e-14)


def test_orifice_clamp_and_regularization():
    assert orifice_sqrt(-1.0, 0.0) == (0.0, 0.0)
    s, ds = orifice_sqrt(4.0, 0.0)
    assert (s, ds) == (2.0, 0.25)
    # laminar regularization: linear near 0 with slope 1/sqrt(p_lam), sqrt(dp) for dp >> p_lam
    s, ds = orifice_sqrt(0.0, 1e4)
    assert s == 0.0 and ds == pytest.approx(1 / math.sqrt(1e4))
    assert orifice_sqrt(1e10, 1e4)[0] == pytest.approx(1e5, rel=1e-8)
    assert orifice_sqrt(-1e10, 1e4)[0] == pytest.approx(-1e5, rel=1e-8)


def test_pack_layout_and_initial_state():
    par = nominal()
    c = qft()
    p = hm.pack(par, c, 0.03)
    assert p[hm.IPS] == par.Ps and p[hm.IXPD] == 0.03 and p[hm.INC] == 3
    np.testing.assert_array_equal(p[hm.ICTRL:hm.ICTRL + 9], c.A.ravel())
    y0 = hm.initial_state("full", par, 3)
    np.testing.assert_array_equal(y0, [0, 0, 8.6e6, 8.6e6, 0, 0, 0, 0, 0])
    assert hm.state_names("reduced") == ("x_p", "v_p", "P_L", "x_v", "v_v", "x_c1", "x_c2", "x_c3")
    assert hm.state_names("full")[:4] == ("x_p", "v_p", "P_1", "P_2")
