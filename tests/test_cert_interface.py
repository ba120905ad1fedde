"""One interface for every certificate kind (certify.claims.ClaimInterface) and `certify eval` on any file.

Files: the paper-preset Table 4 common-P certificate (certified with decay rate 1 1/s checked; README
"Paper's Table 4 certificate ... feasible"), the paper-preset Table 3 one (infeasible, as the paper
says), and a coverage of Ps 16.8-17.6 MPa, beta +-8 %, m +-2 % (others nominal) with P affine in
sqrt(Ps - Pr) and 1/m: two midpoint splits give 4 certified boxes of volume 1/4 each.
Table 4 excludes the nominal beta = 689 MPa (README "Named range sets are not forced to contain
the nominal point"), so a query without beta is outside that certificate's box.
"""
import copy
import dataclasses
import json
import math
import pickle
import re
import shutil

import h5py
import numpy as np
import pytest

import certify
from certify import cover
from certify.certificate import _COMMON_ATTRS, Certificate
from certify.claims import CommonP
from certify.describe import CONTROLLER_STATE_UNIT
from certify.lmi import certify_cqlf
from certify.model.tsmodel import qft_vertices
from hsim.model.closed_loop import state_names
from hsim.model.controller import Controller, qft
from hsim.model.params import UNCERTAIN, ranges
from hsim_certify.cli.certify import main as cli_main

BOX = {"Ps": (16.8e6, 17.6e6), "beta": (689e6 * 0.92, 689e6 * 1.08), "m": (12.3 * 0.98, 12.3 * 1.02)}
#: The names and units every "unknown parameter" message lists (hsim.model.params.UNITS).
VALID = "valid names: Ps [Pa], beta [Pa], m [kg], d [N*s/m], ksp [m/V], k [N/m]"
#: Attributes of files written before the self-description existed.
OLD_ROOT = set(_COMMON_ATTRS) | {"recipe", "coverage", "complete", "config_key"}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("iface")
    cfg = cover.CoverConfig.make(BOX, p_coords=("sqrtPs", "minv"), min_width=1 / 8, decay_steps=0)
    cover.run_cover(cfg, d / "cover.h5", workers=0, progress=False, plot=None)
    part = d / "partial.h5"
    shutil.copy(d / "cover.h5", part)
    with h5py.File(part, "r+") as f:
        st = f["box_status"][()]
        st[np.flatnonzero(st == cover.STATUS_CODES["certified"])[0]] = cover.STATUS_CODES["pending"]
        f["box_status"][...] = st
    c4 = certify_cqlf(qft_vertices(ranges("table4"), preset="paper"), decay_rate=1.0)
    c3 = certify_cqlf(qft_vertices(ranges("table3"), preset="paper"), decay_rate=1.0)
    assert c4.status == "certified" and c3.status == "infeasible"
    return {"cover": d / "cover.h5", "partial": part, "cqlf": certify.save(c4, d / "cqlf.h5"),
            "infeasible": certify.save(c3, d / "infeasible.h5"), "dir": d}


def _mid(cert):
    return {n: 0.5 * (lo + hi) for n, (lo, hi) in cert.box.items()}


# ---------------------------------------------------------------------------
# cert.P of a common-P certificate: the matrix, and the function
# ---------------------------------------------------------------------------
def test_common_P_is_still_the_matrix(files):
    cert = certify.load(files["cqlf"])
    P = cert.P
    with h5py.File(files["cqlf"], "r") as f:
        stored = f["P"][()]
    assert isinstance(P, CommonP) and isinstance(P, np.ndarray) and P.shape == (8, 8) and P.dtype == np.float64
    assert type(np.asarray(P)) is np.ndarray and np.asarray(P).tobytes() == stored.tobytes()
    for derived in (P + 0.0, -P, P @ np.ones(8), P[0], P[:, 1], np.linalg.eigh(P)[1], np.isnan(P), P * P):
        assert type(derived) is np.ndarray
    assert type(P[0, 0]) is np.float64 and float(P.sum()) == float(stored.sum())
    with pytest.raises(ValueError, match="read-only"):
        P[0, 0] = 1.0
    with pytest.raises(TypeError, match="not callable"):
        P.T(_mid(cert))
    for other in (pickle.loads(pickle.dumps(cert)), copy.deepcopy(cert)):
        assert other.P._cert is other and other.P(_mid(other)).tobytes() == stored.tobytes()
    neg = dataclasses.replace(cert, P=-P)          # a new certificate, its own (unverified) matrix
    assert isinstance(neg.P, CommonP) and neg.P._cert is neg and np.array_equal(neg.P, -stored)


def test_P_of_theta_is_a_copy_of_the_matrix_inside_the_box(files):
    cert = certify.load(files["cqlf"])
    mid = _mid(cert)
    Q = cert.P(mid)
    assert type(Q) is np.ndarray and Q.tobytes() == np.asarray(cert.P).tobytes()
    Q[0, 0] = 0.0                                  # a copy: the certificate's matrix is untouched
    assert cert.P[0, 0] != 0.0
    assert cert.P(**mid).tobytes() == cert.P(mid).tobytes()


# ---------------------------------------------------------------------------
# the same names and meanings on both kinds
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["cqlf", "cover"])
def test_box_boundaries_both_sides(files, which):
    cert = certify.load(files[which])
    assert list(cert.box) == list(UNCERTAIN) and cert.box["m"][0] < cert.box["m"][1]
    at = dict(_mid(cert), m=cert.box["m"][0])
    below = dict(at, m=math.nextafter(cert.box["m"][0], -math.inf))
    assert cert.contains(at) and cert.contains(**at) and cert.point(at)["m"] == cert.box["m"][0]
    assert cert.P(at).shape == (8, 8)
    assert not cert.contains(below)
    msg = (rf"theta\[`m`\] = {re.escape(repr(below['m']))} \[kg\] is outside the covered range "
           rf"\[{re.escape(repr(cert.box['m'][0]))}, .*the certificate's box: Ps in \[")
    for call in (cert.P, cert.point):
        with pytest.raises(ValueError, match=msg):
            call(below)
    with pytest.raises(ValueError, match=re.escape(VALID)):
        cert.P(mass=12.0)
    with pytest.raises(ValueError, match=re.escape(VALID)):
        cert.contains({"mass": 12.0})
    with pytest.raises(ValueError, match="not both"):
        cert.P(at, m=12.0)
    with pytest.raises(ValueError, match=r"theta\[`m`\] must be a finite real number \[kg\], got nan"):
        cert.P(m=float("nan"))


def test_missing_names_take_the_base_value(files):
    cov = certify.load(files["cover"])
    base = {n: float(getattr(cov.base, n)) for n in UNCERTAIN}
    assert cov.point() == base and cov.P().tobytes() == cov.P(base).tobytes()
    assert cov.P(beta=700e6).tobytes() == cov.P(dict(base, beta=700e6)).tobytes()
    cq = certify.load(files["cqlf"])
    assert cq.point(_mid(cq)) == _mid(cq)
    with pytest.raises(ValueError, match=r"theta\[`beta`\] = 689000000.0 \[Pa\] is outside"):
        cq.P()                                      # base beta is not in Table 4


def test_status_and_coverage(files, tmp_path):
    cq = certify.load(files["cqlf"])
    assert cq.status == "certified" and cq.coverage == 1.0
    inf = certify.load(files["infeasible"])
    assert inf.status == "infeasible" and inf.coverage == 0.0 and not inf.contains(_mid(inf))
    with pytest.raises(ValueError, match="'infeasible'.*no P is proven"):
        inf.P(_mid(inf))
    # "certified" set by hand, never exactly verified: proves nothing
    forged = dataclasses.replace(cq, verification=None)
    assert forged.status == "certified" and forged.coverage == 0.0 and not forged.contains(_mid(cq))
    cov = certify.load(files["cover"])
    assert cov.status == "certified" and cov.coverage == 1.0 and cov.contains(_mid(cov))
    part = certify.load(files["partial"])
    assert part.status == "partial" and part.coverage == 0.75     # 3 of 4 boxes of volume 1/4
    pending = next(b for b in part.boxes if b.status == "pending")
    centre = {n: 0.5 * sum(v) for n, v in pending.bounds.items()}
    assert not part.contains(centre) and part.point(centre) == centre
    with pytest.raises(ValueError, match="pending"):
        part.P(centre)
    # a coverage file with no certified box: nothing proven, coverage 0
    none = tmp_path / "none.h5"
    shutil.copy(files["cover"], none)
    with h5py.File(none, "r+") as f:
        f["box_status"][...] = np.where(f["box_status"][()] == 1, 0.0, f["box_status"][()])
    c0 = certify.load(none)
    assert c0.status == "unverified" and c0.coverage == 0.0 and not c0.contains(centre)


# ---------------------------------------------------------------------------
# units: V = e^T P e is dimensionless
# ---------------------------------------------------------------------------
def _exponents(text):
    """'m*s^2' -> {'m': 1, 's': 2}; 'm/s' -> {'m': 1, 's': -1}; 'm^-2*Pa^-1' -> {...}; '-' -> {}."""
    out = {}
    num, _, den = text.partition("/")
    for sign, part in ((1, num), (-1, den)):
        for f in filter(None, part.split("*")):
            base, _, e = f.partition("^")
            if base not in ("-", "1"):
                out[base] = out.get(base, 0) + sign * int(e or 1)
    return {k: v for k, v in out.items() if v}


@pytest.mark.parametrize("which", ["cqlf", "cover"])
def test_units_make_V_dimensionless(files, which):
    cert = certify.load(files[which])
    # plant states: hsim.model.closed_loop.STATE_UNITS; x_ci of the tf2ss realization of Eq. 53: m s^i
    assert cert.state_units == ["m", "m/s", "Pa", "m", "m/s", "m*s", "m*s^2", "m*s^3"]
    U = [_exponents(u) for u in cert.state_units]
    for i in range(8):
        for j in range(8):
            e = _exponents(cert.P_units[i][j])
            for k in set(e) | set(U[i]) | set(U[j]):
                assert e.get(k, 0) + U[i].get(k, 0) + U[j].get(k, 0) == 0, (i, j, cert.P_units[i][j])
    assert cert.P_units[0][0] == "m^-2" and cert.P_units[2][2] == "Pa^-2" and cert.P_units[0][5] == "m^-2*s^-1"


def test_units_of_other_realizations_and_models():
    names = list(state_names("reduced", 3))
    diag = Controller.from_ss(np.diag([-1.0, -2.0, -3.0]), [[1.0], [1.0], [1.0]], [[1.0, 1.0, 1.0]], 0.0)
    for ctrl, last in ((qft(), "m*s^3"), (diag, CONTROLLER_STATE_UNIT)):
        rec = {"builder": "qft", "controller": {k: getattr(ctrl, k).tolist() for k in "ABCD"}}
        c = Certificate(P=np.eye(8), vertices=np.zeros((1, 8, 8)), model="qft", state_names=names, recipe=rec)
        assert c.state_units[:5] == ["m", "m/s", "Pa", "m", "m/s"] and c.state_units[7] == last
    other = Certificate(P=np.eye(2), vertices=-np.ones((1, 2, 2)), model="alleyne", state_names=["e1", "e2"])
    assert other.state_units is None and other.P_units is None


# ---------------------------------------------------------------------------
# the self-description is checked on load; old files load unchanged
# ---------------------------------------------------------------------------
def _strip(path):
    """Remove every attribute a file of the older format did not have."""
    with h5py.File(path, "r+") as f:
        for k in [k for k in f.attrs if k not in OLD_ROOT]:
            del f.attrs[k]
        for ds in f.values():
            for k in list(ds.attrs):
                del ds.attrs[k]


@pytest.mark.parametrize("which", ["cqlf", "cover", "partial"])
def test_old_files_load_with_the_same_result(files, which, tmp_path):
    new = certify.load(files[which])
    old_path = tmp_path / "old.h5"
    shutil.copy(files[which], old_path)
    _strip(old_path)
    old = certify.load(old_path)
    assert (old.status, old.coverage, old.reason) == (new.status, new.coverage, new.reason)
    with h5py.File(files[which], "r") as a, h5py.File(old_path, "r") as b:
        assert sorted(a) == sorted(b) and all(a[k][()].tobytes() == b[k][()].tobytes() for k in a)
    mid = _mid(new)
    assert old.P(mid).tobytes() == new.P(mid).tobytes()


@pytest.mark.parametrize("which, where, key, value", [
    ("cqlf", "", "x_eq", '["x_pd", "0", "0", "0", "0", "0", "0", "0"]'),
    ("cqlf", "", "P_units", "[]"),
    ("cqlf", "", "A", 6.0e-4),
    ("cover", "box_status", "names", '{"0": "pending", "1": "refuted", "2": "certified", "3": "split", '
                                     '"4": "undecided", "5": "unverified"}'),
    ("cover", "", "Pr", 1.0e5),
    ("cover", "box_theta", "columns", '["beta", "Ps", "m", "d", "ksp", "k"]'),
    ("cover", "", "phi_coordinates", "[]"),
])
def test_a_file_that_describes_itself_wrongly_is_unverified(files, tmp_path, which, where, key, value):
    p = tmp_path / "t.h5"
    shutil.copy(files[which], p)
    with h5py.File(p, "r+") as f:
        (f[where] if where else f).attrs[key] = value
    c = certify.load(p)
    assert c.status == "unverified" and f"attribute `{key}`" in c.reason and c.coverage == 0.0
    assert not c.contains(_mid(c))


def test_prose_attributes_are_not_part_of_the_claim(files, tmp_path):
    p = tmp_path / "prose.h5"
    shutil.copy(files["cover"], p)
    with h5py.File(p, "r+") as f:
        f.attrs["conventions"] = "reworded"
        f["box_theta"].attrs["axes"] = '["a", "b", "c"]'
    assert certify.load(p).status == "certified"


# ---------------------------------------------------------------------------
# certify eval FILE --param ...: every kind
# ---------------------------------------------------------------------------
def _eval(capsys, path, *params):
    capsys.readouterr()
    rc = cli_main(["eval", str(path), *(a for p in params for a in ("--param", p)), "--json"])
    return rc, json.loads(capsys.readouterr().out)


def test_eval_every_kind(files, capsys):
    cq = certify.load(files["cqlf"])
    mid = _mid(cq)
    rc, d = _eval(capsys, files["cqlf"], *(f"{n}={v!r}" for n, v in mid.items()))
    assert rc == 0 and d["kind"] == "cqlf" and np.array(d["P"]).tobytes() == np.asarray(cq.P).tobytes()
    assert d["box"]["bounds"] == {n: list(v) for n, v in cq.box.items()} and "claim" in d["scope"]
    assert d["state_units"] == cq.state_units and d["theta"] == mid
    rc, d = _eval(capsys, files["cqlf"], f"beta={cq.box['beta'][1] * 1.01!r}")
    assert rc == 2 and "outside the covered range" in d["error"] and "[Pa]" in d["error"]
    inf = certify.load(files["infeasible"])
    rc, d = _eval(capsys, files["infeasible"], *(f"{n}={v!r}" for n, v in _mid(inf).items()))
    assert rc == 1 and "nothing is proven" in d["error"] and "P" not in d
    part = certify.load(files["partial"])
    pending = next(b for b in part.boxes if b.status == "pending")
    rc, d = _eval(capsys, files["partial"], *(f"{n}={0.5 * sum(v)!r}" for n, v in pending.bounds.items()))
    assert rc == 1 and d["box"]["status"] == "pending" and "not in a certified box" in d["error"]
    proven = next(b for b in part.boxes if b.status == "certified")
    th = {n: 0.5 * sum(v) for n, v in proven.bounds.items()}
    rc, d = _eval(capsys, files["partial"], *(f"{n}={v!r}" for n, v in th.items()))
    assert rc == 0 and np.array(d["P"]).tobytes() == part.P(th).tobytes()
    rc, d = _eval(capsys, files["cover"], "bogus=1")
    assert rc == 2 and VALID in d["error"]
    assert cli_main(["eval", str(files["dir"] / "missing.h5")]) == 2
