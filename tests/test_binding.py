""""Certified" is binding (issue 10): a certificate is about the physics it names, or it is not certified.

Every test here failed on the code before the change: edited, forged, partial or untrusted files
loaded as "certified" (or were read), and the stored float vertices were trusted although they
are rounded. The certificate under attack is the paper-preset Table 4 common P (certified,
decay rate ~2.7 1/s); each edit must turn it into "unverified" with a reason, `certify verify`
must exit 1 and the Monte Carlo cross-check must refuse it.
"""
import json
import math
import subprocess
import sys
from decimal import Decimal, getcontext
from fractions import Fraction

import h5py
import numpy as np
import pytest

from certify import pdlf

from certify.exact import rigorous
from certify.kinds import load, save
from certify.exact.checks import verify_cqlf
from certify.lmi import certify_cqlf
from certify.model.rebuild import vertex_radius
from certify.model.enclosure import sector_enclosure
from certify.model.sector import sector_bounds
from certify.model.tsmodel import qft_vertices
from hsim.model import params as hp


@pytest.fixture(scope="module")
def table4(tmp_path_factory):
    cert = certify_cqlf(qft_vertices("table4", preset="paper"), decay_rate=2.0, backend="clarabel")
    assert cert.status == "certified", cert.reason
    path = save(cert, tmp_path_factory.mktemp("bind") / "t4.h5")
    assert load(path).status == "certified"
    return path


def _edited(src, tmp_path, fn, name="edited.h5"):
    dst = tmp_path / name
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as f:
        fn(f)
    return dst


def _set_json(f, name, fn):
    d = json.loads(f.attrs[name])
    fn(d)
    f.attrs[name] = json.dumps(d)


def _table3(d):
    d.update({k: list(v) for k, v in hp.RANGE_SETS["table3"].items()})


EDITS = {
    "ranges widened to Table 3": lambda f: _set_json(f, "ranges", _table3),
    "ranges and recipe widened to Table 3": lambda f: (_set_json(f, "ranges", _table3),
                                                       _set_json(f, "recipe", lambda r: _table3(r["ranges"]))),
    "region widened": lambda f: _set_json(f, "sector", lambda s: s["region"].update(xp=[-0.1, 0.1])),
    "recipe region widened": lambda f: _set_json(f, "recipe", lambda r: r["region"].update(xp=[-0.1, 0.1])),
    "sector widened": lambda f: _set_json(f, "sector", lambda s: s.update(h1=s["h1"] * 2)),
    "preset changed": lambda f: f.attrs.__setitem__("preset", "physical"),
    "recipe preset changed": lambda f: _set_json(f, "recipe", lambda r: r.update(preset="physical")),
    "controller changed": lambda f: _set_json(f, "recipe", lambda r: r["controller"].update(C=[0.0, 1.0, 1.0])),
    "base changed": lambda f: _set_json(f, "recipe", lambda r: r["base"].update(A=700e-6)),
    "recipe deleted": lambda f: f.attrs.__delitem__("recipe"),
    # a claim's rate and margin are what every writer stores: finite, the rate >= 0 and the margin > 0 (a NaN or
    # negative rate would weaken what the Monte Carlo's V check holds trajectories to)
    "decay rate NaN": lambda f: f.attrs.__setitem__("decay_rate", float("nan")),
    "decay rate negative": lambda f: f.attrs.__setitem__("decay_rate", -3.0),
    "margin NaN": lambda f: f.attrs.__setitem__("eps", float("nan")),
    "margin negative": lambda f: f.attrs.__setitem__("eps", -1e-6),
}


@pytest.mark.parametrize("edit", sorted(EDITS))
def test_edited_attributes_load_as_unverified(table4, tmp_path, edit):
    p = _edited(table4, tmp_path, EDITS[edit])
    c = load(p)
    assert c.status == "unverified" and not c.certified, edit
    assert c.reason.startswith("file claims 'certified' but exact re-verification failed: "), c.reason


def test_the_other_side_of_the_rate_and_margin_rules(table4, tmp_path):
    """A rate of 0 is a claim (V decreases, no rate) and still certified; a positive margin other than the solver's
    is provenance, not a claim (the exact margins are recomputed): still certified, with the recomputed margins."""
    zero = load(_edited(table4, tmp_path, lambda f: f.attrs.__setitem__("decay_rate", 0.0), "zero.h5"))
    assert zero.status == "certified" and zero.decay_rate == 0.0
    eps = load(_edited(table4, tmp_path, lambda f: f.attrs.__setitem__("eps", 1e-3), "eps.h5"))
    orig = load(table4)
    assert eps.status == "certified" and eps.min_eig_P == orig.min_eig_P and eps.max_vertex_eig == orig.max_vertex_eig


def test_a_parameter_the_model_does_not_use_changes_the_named_loop_not_the_proof(table4, tmp_path):
    # the stroke L does not enter the T-S matrices (only the region check): the file then names a loop
    # with L = 2 m and the proof is valid for it - but it no longer describes the nominal loop
    from certify.certificate import loop_mismatch
    from hsim.model.controller import qft

    c = load(_edited(table4, tmp_path, lambda f: _set_json(f, "recipe", lambda r: r["base"].update(L=2.0))))
    assert c.status == "certified" and c.base.L == 2.0
    assert loop_mismatch(c, hp.nominal(), qft()) == ["fixed parameter `L`: certificate 2.0, loop 0.61"]
    assert loop_mismatch(load(table4), hp.nominal(), qft()) == []


def test_deleted_vertices_and_forged_identity(table4, tmp_path):
    def keep_one(f):
        v = np.array(f["vertices"][:1])
        del f["vertices"]
        f["vertices"] = v

    c = load(_edited(table4, tmp_path, keep_one, "one.h5"))
    assert c.status == "unverified" and "shape (1, 8, 8)" in c.reason

    def forge(f):                      # P = I, every vertex -I: a perfectly valid Lyapunov pair ...
        f["P"][...] = np.eye(8)
        f["vertices"][...] = np.broadcast_to(-np.eye(8), f["vertices"].shape)
        f.attrs["decay_rate"] = 0.5

    assert verify_cqlf(np.eye(8), -np.eye(8)[None], decay_rate=0.5).decay_rate_verified
    c = load(_edited(table4, tmp_path, forge, "forged.h5"))
    assert c.status == "unverified" and "stored vertex 0 (rho = 1) differs" in c.reason   # ... of no physics


def test_verify_command_and_monte_carlo_refuse_an_edited_file(table4, tmp_path):
    from certify.lookup import CertificateSet

    p = _edited(table4, tmp_path, EDITS["ranges widened to Table 3"])
    r = subprocess.run([sys.executable, "-m", "hsim_certify.cli.certify", "verify", str(p), "--json"], capture_output=True,
                       text=True)
    assert r.returncode == 1 and json.loads(r.stdout)["status"] == "unverified"
    with pytest.raises(ValueError, match="has status 'unverified'"):
        CertificateSet.from_paths([p])


# ---------------------------------------------------------------------------
# the rounding gap: the stored floats are not the exact vertices, and the proof covers the difference
# ---------------------------------------------------------------------------
def _decimal_g1(ranges="table3"):
    """g1 = max z1 by an independent 60-digit decimal evaluation of Eq. 13a at the polygon vertices."""
    getcontext().prec = 60
    b = hp.nominal()
    D = lambda x: Decimal(repr(x))  # noqa: E731  (the decimal parameter values)
    c = D(b.Kv) * D(b.w) / (1 + D(b.alpha) ** 3).sqrt()
    f = D(2.0 / 3.0)
    best = None
    for Ps in hp.RANGE_SETS[ranges]["Ps"]:
        for s in (-1, 1):
            for sg in (1, -1):
                ps = D(Ps) - D(b.Pr)
                arg = (1 + D(b.alpha)) / 2 * ps + sg * ((1 - D(b.alpha)) / 2 * ps - s * f * D(Ps))
                v = c * arg.sqrt()
                best = v if best is None or v > best else best
    return best


def test_sector_enclosure_holds_the_exact_bound_and_the_float_is_rounded():
    with rigorous.precision():
        enc = sector_enclosure("table3")["g1"]
        exact = _decimal_g1()
        lo, hi = rigorous.lower_fraction(enc), rigorous.upper_fraction(enc)
    assert lo <= Fraction(exact) <= hi                       # the independent evaluation is inside the ball
    g1 = sector_bounds("table3").g1
    assert Fraction(g1) != Fraction(exact)                   # the float used by the vertices is not exact
    assert abs(Fraction(g1) - Fraction(exact)) < Fraction(1, 10 ** 14)


def test_vertex_radius_covers_rounding_and_the_margin_decides(table4):
    c = load(table4)
    model = qft_vertices("table4", preset="paper")
    R = vertex_radius(model)
    nz = model.vertices != 0
    assert np.all(R[~nz] == 0.0)                              # structural zeros are exact
    assert np.any(R[nz] > 0.0) and np.all(R[nz] <= 1e-15 * np.abs(model.vertices[nz]))
    ok = verify_cqlf(c.P, model.vertices, decay_rate=c.decay_rate, symmetrize=False, radius=R)
    assert ok.decay_rate_verified and ok.rounding_margin
    # the same check with a radius far beyond rounding must fail: the margin is really applied
    bad = verify_cqlf(c.P, model.vertices, decay_rate=c.decay_rate, symmetrize=False, radius=R * 1e13)
    assert bad.ok and not bad.decay_rate_verified


def test_coverage_model_rigour_both_sides():
    model = pdlf.qft_poly_model()
    assert pdlf.check_sector_box(model.sector) == ""
    rad = pdlf.term_radius(model)
    assert rad[()].max() > 0.0 and rad[("ksp",)].max() > 0.0        # omega_v^2 and omega_v^2 C_c are rounded
    assert rad[("k", "minv")].max() == 0.0                          # -1 is exact
    # a sector interval that misses the exact range by 1e-12 (relative) is refused
    sb = model.sector
    shrunk = pdlf.SectorBox(sb.names, sb.lo, (sb.hi[0] / (1 + pdlf.SECTOR_PAD) * (1 - 1e-12), sb.hi[1]), sb.preset,
                            sb.region, sb.u_max)
    assert "does not contain the exact range" in pdlf.check_sector_box(shrunk)


# ---------------------------------------------------------------------------
# untrusted HDF5: a certificate file must not make the reader open other files
# ---------------------------------------------------------------------------
def _passwd_dataset(f):
    del f["P"]
    f.create_dataset("P", shape=(8, 8), dtype="f8", external=[("/etc/passwd", 0, 512)])


def _soft(f):
    f.create_group("g")
    f["g/link"] = h5py.SoftLink("/P")


def _external_link(f):
    f["ext"] = h5py.ExternalLink("/etc/passwd", "/x")


def _virtual(f):
    layout = h5py.VirtualLayout(shape=(8, 8), dtype="f8")
    layout[:] = h5py.VirtualSource("other.h5", "P", shape=(8, 8))
    del f["P"]
    f.create_virtual_dataset("P", layout)


@pytest.mark.parametrize("edit,what", [(_passwd_dataset, "external file"), (_soft, "SoftLink"),
                                       (_external_link, "ExternalLink"), (_virtual, "virtual dataset")])
def test_untrusted_file_content_is_refused(table4, tmp_path, edit, what):
    p = _edited(table4, tmp_path, edit)
    with pytest.raises(ValueError, match=what):
        load(p)
    r = subprocess.run([sys.executable, "-m", "hsim_certify.cli.certify", "show", str(p), "--json"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "root:" not in r.stdout and what in json.loads(r.stdout)["error"]


# ---------------------------------------------------------------------------
# fail closed
# ---------------------------------------------------------------------------
def test_roa_of_an_object_without_status_fails_closed(table4):
    from certify.roa import analyze

    class NoStatus:                      # a coverage-like object that does not say it is certified
        kind, preset, reason, coverage, boxes, ranges = "pdlf-cover", "physical", "", 1.0, [], {}
        base = hp.nominal()
        sector = {"region": {"xp": [-0.05, 0.05], "pl_frac": 2 / 3}}

    with pytest.raises(AttributeError):
        analyze(NoStatus())


def test_scope_names_the_set_and_the_parameter_kind(table4):
    s = load(table4).scope()
    assert s["parameters"] == "constant or time-varying" and s["set"]["k"] == [20e3, 36e3]
    assert "validity region" in s["claim"] and "not about the actuator" in s["claim"]
    assert math.isfinite(load(table4).decay_rate)


def test_a_hand_made_certified_object_is_never_taken_on_its_word(table4):
    # status "certified" set by hand, not by the exact check: the Monte Carlo refuses it and the ROA
    # analysis re-verifies P exactly (a P edited after loading is caught)
    import dataclasses

    from certify.lookup import CertificateSet
    from certify.roa import analyze

    good = load(table4)
    forged = dataclasses.replace(good, verification=None)
    with pytest.raises(ValueError, match="was not exactly verified"):
        CertificateSet([forged])
    assert CertificateSet([good]).certs == [good]
    bad_P = dataclasses.replace(good, P=-good.P)
    an = analyze(bad_P)
    assert not an.proof and any("fails the exact check" in r for r in an.reasons)
    assert "P re-verified exactly" in " ".join(analyze(good).notes)
