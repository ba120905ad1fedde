"""docs/file-format.md taken literally: its MATLAB / Julia recipe, run step by step in Python on real files.

The recipe side uses h5py, json and math only, and only the attribute and dataset names the document
gives; arrays are read the way MATLAB `h5read` and Julia `read` return them (axes reversed,
``np.transpose``), so the document's statements about transposed reads are tested too. The result
is compared with ``cert.P(theta)`` of ``certify.load`` bit for bit, and V = e^T P e with
``hsim.lyapunov.lyapunov_point`` (the Monte Carlo's V) to the dot-product rounding bound
``|fl(V) - V| <= gamma_2n |e|^T |P| |e|``, ``gamma_m = m u / (1 - m u)``, u = 2^-53 (Higham,
*Accuracy and Stability of Numerical Algorithms*, 2nd ed., Sec. 3.1, applied twice: P e, then e^T).

Files: a coverage of Ps 16.8-17.6 MPa, beta +-8 %, m +-2 % (others nominal) with P affine in
sqrt(Ps - Pr) and 1/m (4 certified boxes, 3 split nodes, about 6 s in-process), the same file with
one certified box marked pending (a real partial file), and the paper-preset Table 4 common-P
certificate (decay rate 1 1/s checked, certified: README "Paper's Table 4 certificate").
"""
import json
import math
import shutil

import h5py
import numpy as np
import pytest

import certify
from certify import cover
from certify.lmi import certify_cqlf
from certify.model.tsmodel import qft_vertices
from hsim.lyapunov import MODEL_REDUCED, lyapunov_point
from hsim.model.closed_loop import pack
from hsim.model.controller import qft
from hsim.model.params import nominal, ranges

BOX = {"Ps": (16.8e6, 17.6e6), "beta": (689e6 * 0.92, 689e6 * 1.08), "m": (12.3 * 0.98, 12.3 * 1.02)}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("format")
    cov = d / "cover.h5"
    cfg = cover.CoverConfig.make(BOX, p_coords=("sqrtPs", "minv"), min_width=1 / 8, decay_steps=0)
    cover.run_cover(cfg, cov, workers=0, progress=False, plot=None)
    part = d / "partial.h5"
    shutil.copy(cov, part)
    with h5py.File(part, "r+") as f:       # one certified box marked pending, by the code's name
        names = {v: int(k) for k, v in json.loads(f["box_status"].attrs["names"]).items()}
        st = f["box_status"][()]
        st[np.flatnonzero(st == names["certified"])[1]] = names["pending"]
        f["box_status"][...] = st
    cq = certify.save(certify_cqlf(qft_vertices(ranges("table4"), preset="paper"), decay_rate=1.0), d / "cqlf.h5")
    return {"cover": cov, "partial": part, "cqlf": cq}


# ---------------------------------------------------------------------------
# the recipe of docs/file-format.md, as MATLAB / Julia run it
# ---------------------------------------------------------------------------
def _att(obj, name):
    return json.loads(obj.attrs[name])


def _h5read(f, name):
    """What MATLAB h5read / Julia read return: the dataset with its axes reversed."""
    return np.transpose(f[name][()])


def recipe_P(path, point):
    """docs/file-format.md "MATLAB": P(theta) of a coverage file, or None where nothing is proven."""
    with h5py.File(path, "r") as f:
        theta = _att(f, "theta_base")
        theta.update(point)
        Pr = f.attrs["Pr"]
        phi = _att(f, "phi_coordinates")
        cols = _att(f["box_theta"], "columns")
        certified = int(next(k for k, v in _att(f["box_status"], "names").items() if v == "certified"))
        status = _h5read(f, "box_status")
        T = _h5read(f, "box_theta")            # 2 x 6 x nb
        P0 = _h5read(f, "box_P0")              # n x n x nb
        Pk = _h5read(f, "box_Pk")              # n x n x nc x nb
    box = next((b for b in range(status.shape[0]) if status[b] == certified and
                all(T[0, k, b] <= theta[c] <= T[1, k, b] for k, c in enumerate(cols))), None)
    if box is None:
        return None, theta
    P = P0[:, :, box]
    for c, p in enumerate(phi):
        g = eval(f"lambda {p['theta']}, Pr: {p['formula']}", {"sqrt": math.sqrt, "__builtins__": {}})
        P = P + g(theta[p["theta"]], Pr) * Pk[:, :, c, box]
    return 0.5 * (P + P.T), theta


def recipe_P_cqlf(path, point):
    """docs/file-format.md, a cqlf file: P inside `ranges`, else None."""
    with h5py.File(path, "r") as f:
        theta = _att(f, "theta_base")
        theta.update(point)
        box = _att(f, "ranges")
        P = _h5read(f, "P")
    inside = all(lo <= theta[n] <= hi for n, (lo, hi) in box.items())
    return (P if inside else None), theta


def recipe_V(path, P, theta, x, x_pd):
    with h5py.File(path, "r") as f:
        A = f.attrs["A"]
        x_eq = np.zeros(P.shape[0])
        x_eq[0] = x_pd
        x_eq[2] = theta["k"] * x_pd / A
    e = x - x_eq
    return e @ P @ e, e


def _points(cert):
    """Box centres, shared faces and corners of every box, and the base point."""
    pts = [{}]
    for b in cert.boxes:
        lo = {n: v[0] for n, v in b.bounds.items() if n in BOX}
        hi = {n: v[1] for n, v in b.bounds.items() if n in BOX}
        pts += [{n: 0.5 * (lo[n] + hi[n]) for n in lo}, lo, hi, dict(lo, beta=hi["beta"])]
    return pts


def test_recipe_rebuilds_P_of_a_coverage_file_bit_for_bit(files):
    cert = certify.load(files["cover"])
    assert cert.status == "certified" and cert.counts["certified"] == 4 and len(cert.coords) == 6
    n_checked = 0
    for pt in _points(cert):
        P, theta = recipe_P(files["cover"], pt)
        assert P is not None and theta == cert.point(pt)
        assert P.tobytes() == cert.P(pt).tobytes(), pt
        n_checked += 1
    assert n_checked == 17


def test_recipe_on_a_partial_file_finds_the_same_boxes(files):
    cert = certify.load(files["partial"])
    assert cert.status == "partial" and 0.0 < cert.coverage < 1.0
    seen = {True: 0, False: 0}
    for pt in _points(cert):
        P, _ = recipe_P(files["partial"], pt)
        proven = cert.contains(pt)
        assert (P is not None) == proven, pt
        seen[proven] += 1
        if proven:
            assert P.tobytes() == cert.P(pt).tobytes()
        else:
            with pytest.raises(ValueError, match="not in a certified box"):
                cert.P(pt)
    assert seen[True] > 0 and seen[False] > 0


def test_recipe_on_a_cqlf_file(files):
    cert = certify.load(files["cqlf"])
    mid = {n: 0.5 * (lo + hi) for n, (lo, hi) in cert.box.items()}
    P, _ = recipe_P_cqlf(files["cqlf"], mid)
    assert P.tobytes() == cert.P(mid).tobytes() == np.asarray(cert.P).tobytes()
    lo = {n: v[0] for n, v in cert.box.items()}
    assert recipe_P_cqlf(files["cqlf"], lo)[0] is not None and cert.contains(lo)
    below = dict(lo, k=math.nextafter(lo["k"], -math.inf))
    assert recipe_P_cqlf(files["cqlf"], below)[0] is None and not cert.contains(below)


@pytest.mark.parametrize("which", ["cover", "cqlf"])
def test_recipe_V_is_the_monte_carlo_V(files, which):
    """V = e^T P e with x_eq = [x_pd, 0, k x_pd / A, 0, ...] (attributes x_eq, A) is hsim.lyapunov's V."""
    cert = certify.load(files[which])
    with h5py.File(files[which], "r") as f:
        assert _att(f, "x_eq") == ["x_pd", "0", "k*x_pd/A"] + ["0"] * 5
    pt = {n: 0.5 * (lo + hi) for n, (lo, hi) in cert.box.items()}
    P, theta = (recipe_P if which == "cover" else recipe_P_cqlf)(files[which], pt)
    params = nominal().replace(**theta)
    rng = np.random.default_rng(7)
    u = 2.0 ** -53
    gamma = 16 * u / (1 - 16 * u)                  # gamma_2n, n = 8
    for x_pd in (0.01, 0.02):
        # states within the validity region (|x_p| <= 5 cm, |P_L| <= 2/3 Ps), velocities and controller states small
        x = np.array([x_pd * rng.uniform(0.5, 1.5), rng.normal(0, 0.01), rng.uniform(-1, 1) * 1e6,
                      rng.normal(0, 1e-5), rng.normal(0, 1e-3), *rng.normal(0, 1e-6, 3)])
        V, e = recipe_V(files[which], P, theta, x, x_pd)
        scratch = [np.zeros(8) for _ in range(4)]
        V_mc, _ = lyapunov_point(x, pack(params, qft(), x_pd), MODEL_REDUCED, np.asarray(cert.P(pt)), *scratch,
                                 np.zeros(8))
        np.testing.assert_array_equal(scratch[0], e)           # the same error state e
        bound = 2 * gamma * float(np.abs(e) @ np.abs(P) @ np.abs(e))
        assert abs(V - V_mc) <= bound and V > 0


def test_every_dataset_describes_itself_by_name(files):
    """axes on every dataset; columns / units along columns_axis (default last) on tables; names on codes,
    naming every code that occurs; JSON root attributes decode and have one unit per entry."""
    for which in ("cover", "cqlf"):
        with h5py.File(files[which], "r") as f:
            n = len(_att(f, "state_names"))
            assert len(_att(f, "state_units")) == n
            assert np.shape(_att(f, "P_units")) == (n, n)
            assert set(_att(f, "ranges_units")) == set(_att(f, "ranges"))
            assert set(_att(f, "theta_base_units")) == set(_att(f, "theta_base"))
            assert f.attrs["A_unit"] == "m^2" and f.attrs["decay_rate_unit"] == "1/s"
            for name, ds in f.items():
                assert len(_att(ds, "axes")) == ds.ndim, name
                if "columns" in ds.attrs:
                    axis = int(ds.attrs.get("columns_axis", ds.ndim - 1))
                    assert len(_att(ds, "columns")) == len(_att(ds, "units")) == ds.shape[axis], name
                if "names" in ds.attrs:
                    names = _att(ds, "names")
                    assert all(str(int(k)) == k for k in names), name
                    assert {str(int(v)) for v in np.unique(ds[()])} <= set(names), name
            if which == "cover":
                assert _att(f["box_status"], "names") == {"0": "pending", "1": "certified", "2": "refuted",
                                                         "3": "split", "4": "undecided", "5": "unverified"}
                assert _att(f["box_theta"], "columns") == ["Ps", "beta", "m", "d", "ksp", "k"]
                assert _att(f["box_theta"], "units") == ["Pa", "Pa", "kg", "N*s/m", "m/V", "N/m"]
                phi = _att(f, "phi_coordinates")
                assert [p["name"] for p in phi] == _att(f["box_Pk"], "columns") == _att(f["box_phi"], "columns")
                assert phi[0] == {"name": "sqrtPs", "theta": "Ps", "formula": "sqrt(Ps - Pr)", "unit": "Pa^(1/2)"}
                assert f.attrs["Pr_unit"] == "Pa" and f.attrs["Pr"] == nominal().Pr
                for name in ("box_id", "box_witness", "box_info", "box_merged"):
                    assert "columns" in f[name].attrs and "units" in f[name].attrs, name
