"""Certificate files (certify.certificate): round trip, tampering, atomic writes, kind registry.

The certified example is analytic: A1 = diag(-1, -3), A2 = [[-2, 1], [0, -2]] and P = I give
-(A^T P + P A) = diag(2, 6) and [[4, -1], [-1, 4]] (eigenvalues 3 and 5), both > 0, and with
alpha = 1/2 the matrices diag(1, 5) and [[3, -1], [-1, 3]] are still > 0.
"""
import json
import math
import os
from importlib import metadata

import h5py
import numpy as np
import pytest

import certify.certificate as certificate
from certify.certificate import Certificate, Kind, package_version, read_file, write_file
from certify.kinds import load, save
from certify.exact.checks import verify_cqlf

V = np.array([[[-1.0, 0.0], [0.0, -3.0]], [[-2.0, 1.0], [0.0, -2.0]]])


def _cert(**over):
    ver = verify_cqlf(np.eye(2), V, decay_rate=0.5)
    kw = dict(P=np.eye(2), vertices=V, kind="cqlf", status="certified", state_names=["x1", "x2"],
              model="analytic-2x2", ranges={"a": [1.0, 2.0]}, sector={"g1": 1.5}, preset="physical",
              decay_rate=0.5, eps=1e-6, min_eig_P=ver.min_eig_P, max_vertex_eig=ver.max_vertex_eig,
              reason="", extra={"note": "test", "levels": [1, 2]}, verification=ver)
    kw.update(over)
    return Certificate(**kw)


def _alleyne(**opts):
    """A real (rebuildable) certificate: case study 1 (Alleyne & Liu, Eq. 36), 2 vertices of size 2."""
    from certify.model.cases import alleyne_vertices
    from certify.lmi import certify_cqlf

    cert = certify_cqlf(alleyne_vertices(), **opts)
    assert cert.status == "certified", cert.reason
    return cert


def test_round_trip(tmp_path):
    cert = _alleyne(decay_rate=100.0)
    path = save(cert, tmp_path / "deep" / "dir" / "c.h5")     # parents are created
    assert path.exists()
    back = load(path)
    assert back.status == "certified" and back.reason == "" and back.certified
    np.testing.assert_array_equal(back.P, cert.P)
    np.testing.assert_array_equal(back.vertices, cert.vertices)
    for name in ("kind", "state_names", "model", "ranges", "sector", "preset", "decay_rate", "eps",
                 "version", "extra", "recipe"):
        assert getattr(back, name) == getattr(cert, name), name
    assert back.verification.ok and back.verification.decay_rate_verified
    assert back.verification.rounding_margin            # the recomputed t1, t2, k1 are not exact floats
    assert back.min_eig_P == pytest.approx(cert.min_eig_P, rel=1e-9)
    with h5py.File(path, "r") as f:
        assert json.loads(f.attrs["state_names"]) == ["e1", "e2"]
        assert f["P"].shape == (2, 2) and f["vertices"].shape == (2, 2, 2)
        assert json.loads(f.attrs["recipe"])["builder"] == "alleyne"


def test_analytic_claim_without_recipe_is_not_certified(tmp_path):
    # the data verify exactly (module docstring), but nothing says what physics the matrices are
    back = load(save(_cert(), tmp_path / "c.h5"))
    assert back.status == "unverified" and "records no recipe" in back.reason


def _tamper(path, fn):
    with h5py.File(path, "r+") as f:
        fn(f)


def test_tampered_P_does_not_load_as_certified(tmp_path):
    path = save(_alleyne(), tmp_path / "c.h5")
    # P[1, 1] = -1: a PD matrix has a positive diagonal
    _tamper(path, lambda f: f["P"].__setitem__((1, 1), -1.0))
    back = load(path)
    assert back.status == "unverified" and not back.certified
    assert back.reason.startswith("file claims 'certified' but exact re-verification failed: "
                                  "P is not positive definite (pivot 2 = -")


def test_tampered_lower_triangle_is_caught(tmp_path):
    # only P[1, 0] changed: mirroring would hide it, so the stored P must be exactly symmetric
    path = save(_alleyne(), tmp_path / "c.h5")
    _tamper(path, lambda f: f["P"].__setitem__((1, 0), f["P"][1, 0] * (1 + 1e-3) + 1e-3))
    back = load(path)
    assert back.status == "unverified" and "P is not exactly symmetric" in back.reason


def test_tampered_vertex_does_not_load_as_certified(tmp_path):
    path = save(_alleyne(), tmp_path / "c.h5")
    # vertex 1 -> -A2 (Hurwitz -> anti-Hurwitz): the stored matrices are no longer the model's
    _tamper(path, lambda f: f["vertices"].__setitem__(1, -f["vertices"][1]))
    back = load(path)
    assert back.status == "unverified"
    assert back.reason.startswith("file claims 'certified' but exact re-verification failed: stored vertex 1 "
                                  "(rho = 2) differs")


def test_tampered_decay_rate_does_not_load_as_certified(tmp_path):
    # alpha = k2 = 1000 1/s is the spectral abscissa of both vertices: impossible for any P
    path = save(_alleyne(), tmp_path / "c.h5")
    _tamper(path, lambda f: f.attrs.__setitem__("decay_rate", 1000.0))
    back = load(path)
    assert back.status == "unverified" and "decay rate not verified" in back.reason


def test_infeasible_file_loads_as_infeasible(tmp_path):
    cert = _cert(P=np.full((2, 2), np.nan), status="infeasible", decay_rate=float("nan"),
                 reason="solver returned infeasible at alpha=0", verification=None,
                 min_eig_P=float("nan"), max_vertex_eig=float("nan"))
    back = load(save(cert, tmp_path / "i.h5"))
    assert back.status == "infeasible" and back.reason == "solver returned infeasible at alpha=0"
    assert np.isnan(back.P).all() and math.isnan(back.decay_rate) and back.verification is None


def test_unverified_is_never_upgraded(tmp_path):
    # the data would verify, but a stored "unverified" claim stays unverified
    back = load(save(_cert(status="unverified", reason="solver returned optimal_inaccurate"), tmp_path / "u.h5"))
    assert back.status == "unverified" and back.reason == "solver returned optimal_inaccurate"


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    target = tmp_path / "c.h5"

    def boom(f, cert, spec, attrs):
        f.create_dataset("P", data=cert.P)           # part of the file is written ...
        raise RuntimeError("disk full")              # ... then the write fails

    monkeypatch.setattr(certificate, "_write", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        save(_cert(), target)
    assert not target.exists()
    assert os.listdir(tmp_path) == []                # no temporary file left behind


def test_interrupted_overwrite_keeps_the_old_file(tmp_path, monkeypatch):
    target = save(_cert(), tmp_path / "c.h5")
    before = target.read_bytes()
    monkeypatch.setattr(certificate, "_write", lambda *a: (_ for _ in ()).throw(OSError("interrupted")))
    with pytest.raises(OSError, match="interrupted"):
        save(_cert(decay_rate=0.25), target)
    assert target.read_bytes() == before and load(target).decay_rate == 0.5
    assert sorted(os.listdir(tmp_path)) == ["c.h5"]


def test_missing_dataset_and_attribute_are_named(tmp_path):
    path = save(_cert(), tmp_path / "c.h5")
    _tamper(path, lambda f: f.__delitem__("vertices"))
    with pytest.raises(ValueError, match=r"is missing dataset\(s\) \['vertices'\]"):
        load(path)
    path = save(_cert(), tmp_path / "d.h5")
    _tamper(path, lambda f: (f.attrs.__delitem__("eps"), f.attrs.__delitem__("preset")))
    with pytest.raises(ValueError, match=r"is missing attribute\(s\) \['preset', 'eps'\]"):
        load(path)
    path = save(_cert(), tmp_path / "e.h5")
    _tamper(path, lambda f: f.attrs.__delitem__("kind"))
    with pytest.raises(ValueError, match=r"is missing attribute\(s\) \['kind'\]"):
        load(path)


def test_unknown_kind_and_status_are_rejected(tmp_path):
    with pytest.raises(ValueError, match=r"unknown certificate kind 'no-such-kind'"):
        save(_cert(kind="no-such-kind"), tmp_path / "k.h5")
    with pytest.raises(ValueError, match=r"`status` must be one of \('certified', 'partial', 'infeasible', 'unverified'\)"):
        save(_cert(status="proven"), tmp_path / "s.h5")
    path = save(_cert(), tmp_path / "c.h5")
    _tamper(path, lambda f: f.attrs.__setitem__("status", "proven"))
    with pytest.raises(ValueError, match=r"`status` must be one of"):
        load(path)
    assert not (tmp_path / "k.h5").exists() and not (tmp_path / "s.h5").exists()


def test_non_json_extra_is_rejected(tmp_path):
    with pytest.raises(ValueError, match=r"`extra` must be JSON-serializable"):
        save(_cert(extra={"f": object()}), tmp_path / "x.h5")


def test_read_file_dispatches_on_kind(tmp_path):
    # a kind is a value (datasets, verifier, class) given to read_file / write_file: no registration
    calls = []

    def verify_always_failing(cert):
        calls.append(cert.kind)
        v = verify_cqlf(cert.P, cert.vertices)
        v.ok, v.reason = False, "custom verifier says no"
        return v

    table = {"test-kind": Kind("test-kind", ("P", "vertices"), verify_always_failing)}
    path = write_file(_cert(kind="test-kind"), tmp_path / "t.h5", table)
    back = read_file(path, table)
    assert calls == ["test-kind"]
    assert back.status == "unverified" and back.reason.endswith("custom verifier says no")
    # the project's table does not know it: refused, naming the kind (no silent fallback)
    with pytest.raises(ValueError, match="unknown certificate kind 'test-kind'"):
        load(path)
    with pytest.raises(ValueError, match="unknown certificate kind 'test-kind'"):
        save(_cert(kind="test-kind"), tmp_path / "u.h5")


def test_file_records_the_installed_version_and_load_reports_the_files(tmp_path):
    installed = metadata.version("hsim-certify")            # read independently of certify
    assert package_version() == installed and _cert().version == installed
    path = save(_alleyne(), tmp_path / "c.h5")
    with h5py.File(path, "r") as f:
        assert f.attrs["version"] == installed
    # a file written by another version says so on load; the version is provenance, not part of the proof
    _tamper(path, lambda f: f.attrs.__setitem__("version", "0.0.1+other"))
    back = load(path)
    assert back.version == "0.0.1+other" != installed and back.status == "certified"


def test_realistic_certificate_round_trip_and_tamper(tmp_path):
    from certify.lmi import certify_cqlf
    from certify.model.tsmodel import qft_vertices
    from hsim.model.params import UNCERTAIN, nominal

    nom = nominal()
    box = {k: (getattr(nom, k) * 0.995, getattr(nom, k) * 1.005) for k in UNCERTAIN}
    cert = certify_cqlf(qft_vertices(box), decay_rate=5.0, backend="clarabel")
    assert cert.status == "certified", cert.reason
    back = load(save(cert, tmp_path / "qft.h5"))
    assert back.status == "certified" and back.decay_rate == 5.0 and back.verification.rounding_margin
    np.testing.assert_array_equal(back.P, cert.P)                 # bit-identical graded SI matrix
    assert back.extra["scaling"]["time_exponent"] == 11
    _tamper(tmp_path / "qft.h5", lambda f: f["vertices"].__setitem__(0, -f["vertices"][0]))
    bad = load(tmp_path / "qft.h5")
    assert bad.status == "unverified" and "stored vertex 0 (rho = 1) differs" in bad.reason


def test_case_study_files_describe_only_what_is_known(tmp_path):
    # case study 1 (Alleyne, Eq. 36): states e1, e2 of another model, a degenerate Ps range (the
    # supply pressure of the case study): no QFT-loop coordinates are claimed, P(theta) needs no theta
    cert = _alleyne()
    path = save(cert, tmp_path / "a.h5")
    with h5py.File(path, "r") as f:
        assert {"state_units", "P_units", "x_eq", "A"}.isdisjoint(f.attrs)
        assert json.loads(f.attrs["ranges_units"]) == {"Ps": "Pa"} and f.attrs["decay_rate_unit"] == "1/s"
        assert len(json.loads(f["vertices"].attrs["axes"])) == 3
    back = load(path)
    assert back.state_units is None and back.P_units is None and back.coverage == 1.0
    ps = back.box["Ps"][0]
    assert back.box == {"Ps": (ps, ps)} and back.point() == {"Ps": ps}
    assert back.P().tobytes() == np.asarray(back.P).tobytes() == np.asarray(cert.P).tobytes()
    with pytest.raises(ValueError, match=r"theta\[`Ps`\] = .* \[Pa\] is outside the covered range"):
        back.P(Ps=math.nextafter(ps, math.inf))
    # a non-degenerate range and no recorded base: the name must be given
    toy = _cert()
    assert toy.P(a=1.0).tobytes() == np.eye(2).tobytes() and toy.contains(a=2.0) and not toy.contains(a=2.5)
    with pytest.raises(ValueError, match=r"theta\[`a`\] \[-\] must be given: the certificate records no base value"):
        toy.P()
