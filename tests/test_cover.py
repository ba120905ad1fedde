"""Box coverage on Dask (certify.cover): determinism, API, refutation, tampering, time budget, kill -9 + resume.

Small configurations keep this fast: a common P (p_coords = ()) on beta, m +-2 % or on
beta +-16 % around the nominal point (the other parameters fixed) needs a few splits; an over-wide
k_sp range contains frozen unstable points (refuted boxes with exact witnesses).
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import certify
from certify import cover, pdlf
from certify.exact.linalg import hurwitz_exact
from certify.model import coords
from hsim_certify.cli.certify import main as cli_main
from hsim.model import params as hp

# the scheduler's HTTP server falls back to a random port when another cluster holds 8787
pytestmark = pytest.mark.filterwarnings("ignore:Port .* is already in use")

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"beta": (689e6 * 0.98, 689e6 * 1.02), "m": (12.3 * 0.98, 12.3 * 1.02)}
MEDIUM = {"beta": (689e6 * 0.84, 689e6 * 1.16)}
UNSTABLE = {"ksp": (25e-6, 300e-6)}


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    cl = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None)
    c = Client(cl)
    yield c
    c.close()
    cl.close()


def _small_cfg(**kw):
    return cover.CoverConfig.make(SMALL, p_coords=(), min_width=1 / 8, decay_steps=0, **kw)


@pytest.fixture(scope="module")
def small_run(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("cover") / "small.h5"
    res = cover.run_cover(_small_cfg(), out, client=client, progress=False, plot=out.with_suffix(".png"))
    return out, res


def _tree(cert):
    return [(nd.id, nd.status, None if nd.P0 is None else nd.P0.tobytes()) for nd in cert.nodes]


def test_small_cover_is_certified_and_loadable(small_run):
    out, res = small_run
    assert res.complete and res.coverage == 1.0
    assert res.counts["certified"] >= 2 and res.lmi_solves == res.counts["nodes"]
    cert = certify.load(out)
    assert cert.kind == "pdlf-cover" and cert.status == "certified" and cert.coverage == 1.0
    assert cert.preset == "physical" and cert.ranges["beta"] == SMALL["beta"]
    assert set(cert.sector) >= {"xp", "pl_frac", "s1", "s2"}
    with h5py.File(out, "r") as f:
        assert f.attrs["coverage"] == 1.0 and bool(f.attrs["complete"])
    assert out.with_suffix(".png").stat().st_size > 1000
    for b in cert.boxes:
        assert set(b.bounds) == set(hp.UNCERTAIN) and b.status == "certified"
        assert b.P0.shape == (8, 8) and set(b.Pk) == set(coords.PHYSICAL_COORDS) and b.witness is None


def test_api_P_sector_vertices(small_run):
    out, _ = small_run
    cert = certify.load(out)
    model = pdlf.qft_poly_model()
    th = {"beta": 689e6 * 1.01, "m": 12.25}       # others nominal
    b = cert.box_of(th)
    assert b is not None and b.status == "certified" and b.contains(dict(hp.nominal().to_dict(), **th))
    P = cert.P(th)
    assert P.shape == (8, 8) and np.array_equal(P, P.T)
    full = {n: th.get(n, getattr(hp.nominal(), n)) for n in hp.UNCERTAIN}
    V = cert.vertices(th)
    np.testing.assert_array_equal(V, pdlf.frozen_vertices(full, model))
    s = np.ldexp(1.0, np.round(-0.5 * np.log2(np.diag(P))).astype(int))
    assert np.linalg.eigvalsh(P * s[:, None] * s[None, :])[0] > 0
    for A in V:
        L = A.T @ P + P @ A
        assert np.linalg.eigvalsh(L * s[:, None] * s[None, :])[-1] < 0
    sb = cert.sector_bounds(th)
    ref = certify.sector_bounds({"Ps": (17.2e6, 17.2e6), "beta": (th["beta"],) * 2})
    for k in ("g1", "g2", "h1", "h2"):
        assert sb[k] == pytest.approx(getattr(ref, k), rel=1e-11)
    assert sb["g1"] >= ref.g1 and sb["g2"] <= ref.g2 and sb["h1"] >= ref.h1 and sb["h2"] <= ref.h2
    # outside the covered box: the message names the parameter and its range
    with pytest.raises(ValueError, match=r"theta\[`m`\].*outside the covered range"):
        cert.P({"m": 13.0})
    with pytest.raises(ValueError, match="Ps"):
        cert.P({"Ps": 18e6})
    assert cert.box_of({"m": 13.0}) is None
    with pytest.raises(ValueError, match="unknown parameter"):
        cert.P({"mass": 12.0})


def test_batch_lookups_equal_the_scalar_api_bit_for_bit(small_run):
    """P_batch / sector_batch (the vectorized lookups of the Monte Carlo) give exactly P / sector_bounds,
    the box of box_of, and -1 / NaN where no certified box applies."""
    cert = certify.load(small_run[0])
    rng = np.random.default_rng(20260101)
    n = 64
    theta = {k: rng.uniform(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo), n) for k, (lo, hi) in SMALL.items()}
    theta["m"][0] = SMALL["m"][0]                                      # a face of the covered box
    theta["beta"][1], theta["m"][1] = 0.5 * sum(SMALL["beta"]), 12.3   # the face shared by the two boxes
    P, box = cert.P_batch(theta)
    sb = cert.sector_batch(theta)
    assert P.shape == (n, 8, 8) and box.shape == (n,) and (box >= 0).any() and (box < 0).any()
    for i in range(n):
        th = {k: float(v[i]) for k, v in theta.items()}
        b = cert.box_of(th)
        if box[i] < 0:
            assert (b is None or b.status != "certified") and np.all(np.isnan(P[i]))
        else:
            assert cert.boxes[box[i]] is b and P[i].tobytes() == cert.P(th).tobytes()
        s = cert.sector_bounds(th)
        assert all(float(sb[k][i]).hex() == float(s[k]).hex() for k in s)
    with pytest.raises(ValueError, match="unknown parameter"):
        cert.P_batch({"mass": np.ones(2)})
    with pytest.raises(ValueError, match="1-D arrays of one length"):
        cert.P_batch({"m": np.ones(2), "beta": np.ones(3)})


def test_in_process_and_scheduler_runs_are_identical(small_run, client, tmp_path):
    """Workers = 0 (no Dask) and an existing scheduler (--scheduler ADDRESS) give the same tree and
    bit-identical matrices as the 2-worker run."""
    out, _ = small_run
    out0 = tmp_path / "small0.h5"
    cover.run_cover(_small_cfg(), out0, workers=0, progress=False)
    assert _tree(certify.load(out0)) == _tree(certify.load(out))
    out1 = tmp_path / "small1.h5"
    r = cover.run_cover(_small_cfg(), out1, scheduler=client.scheduler.address, progress=False)
    assert r.workers == client.scheduler.address
    assert _tree(certify.load(out1)) == _tree(certify.load(out))


def test_tampered_file_fails_load(small_run, tmp_path):
    out, _ = small_run
    cert = certify.load(out)
    k = next(i for i, nd in enumerate(cert.nodes) if nd.status == "certified")

    def tampered(fn):
        p = tmp_path / f"t{time.time_ns()}.h5"
        shutil.copy(out, p)
        with h5py.File(p, "r+") as f:
            fn(f)
        return certify.load(p)

    def bump_P0(f):
        a = f["box_P0"][k]
        a[0, 0] = -a[0, 0]
        f["box_P0"][k] = a

    c = tampered(bump_P0)
    assert c.status == "unverified" and "re-verification failed" in c.reason
    assert c.nodes[k].status == "unverified" and c.coverage < 1.0
    with pytest.raises(ValueError, match="not in a certified box"):
        c.P({n: 0.5 * sum(c.nodes[k].bounds[n]) for n in hp.UNCERTAIN})
    with pytest.raises(ValueError, match=r"no P\(theta\) is proven"):
        c.P_batch({n: np.array([0.5 * sum(c.nodes[k].bounds[n])]) for n in hp.UNCERTAIN})

    def widen(f):
        a = f["box_theta"][k]
        a[1] = SMALL["beta"]           # claim the whole beta range for this box
        f["box_theta"][k] = a

    c = tampered(widen)
    assert c.status == "unverified"

    def model_terms(f):
        a = f["model_terms"][...]
        a[0, 4, 3] *= 0.5               # a different valve natural frequency
        f["model_terms"][...] = a

    c = tampered(model_terms)
    assert c.status == "unverified" and "model" in c.reason

    def sector(f):
        s = json.loads(f.attrs["sector"])
        s["s1"][1] *= 0.9               # a sector that does not contain z1
        f.attrs["sector"] = json.dumps(s)

    assert tampered(sector).status == "unverified"

    # NaN where an integer code or a box bound belongs: a clear error naming the dataset (not a crash in int())
    for name, idx in (("box_status", (k,)), ("box_id", (k, 1)), ("box_merged", (k, 0)), ("box_theta", (k, 2, 0))):
        def nan_at(f, name=name, idx=idx):
            a = f[name][...]
            a[idx] = np.nan
            f[name][...] = a
        with pytest.raises(ValueError, match=rf"`{name}` must (hold integers|be finite)"):
            tampered(nan_at)

    # a certified box whose stored decay rate is NaN is decided (and reported) at rate 0: Vdot < 0 only; the
    # file's own decay rate (the smallest box rate it claims) then no longer holds, so the file does not verify
    def nan_decay(f):
        a = f["box_decay"][...]
        a[k] = np.nan
        f["box_decay"][...] = a

    c = tampered(nan_decay)
    assert c.nodes[k].status == "certified" and c.nodes[k].decay_rate == 0.0
    assert c.status == "unverified" and "is not the smallest verified box rate 0.0" in c.reason
    assert cert.nodes[k].decay_rate > 0.0 and cert.decay_rate > 0.0      # the untouched file keeps its verified rate

    # the root attributes a loaded object carries but no box decides are what the writer derives (issue 10:
    # a forged decay rate, preset or region must not come back from a certified load); the prose is not echoed
    def attr(name, value):
        return lambda f: f.attrs.__setitem__(name, value)

    def sector_field(key, value):
        def edit(f):
            s = json.loads(f.attrs["sector"])
            s[key] = value
            f.attrs["sector"] = json.dumps(s)
        return edit

    for edit, why in ((attr("decay_rate", 5.0), "decay_rate"), (attr("eps", 0.5), "`eps`"),
                      (attr("preset", "paper"), "`preset`"), (attr("model", "qft"), "`model`"),
                      (sector_field("region", {"xp": [-0.2, 0.2], "pl_frac": 0.9}), "sector field `region`"),
                      (sector_field("pl_frac", 0.9), "sector field `pl_frac`")):
        c = tampered(edit)
        assert c.status == "unverified" and why in c.reason, c.reason
    c = tampered(attr("reason", "P replaced by hand"))
    assert c.status == cert.status == "certified" and c.reason == ""
    assert c.decay_rate == cert.decay_rate == min(nd.decay_rate for nd in cert.nodes if nd.status == "certified")


def test_a_nan_in_a_claim_never_certifies(small_run, tmp_path):
    """Every float dataset of a coverage file, NaN in the first element of a certified box (and of model_terms):
    the file never loads `certified`, or it is refused, except in what no claim rests on (solver statistics
    and timings, the refutation witness of a box that is not refuted). A NaN box decay rate is decided at 0,
    which the file's own decay rate then contradicts."""
    out, _ = small_run
    cert = certify.load(out)
    k = next(i for i, nd in enumerate(cert.nodes) if nd.status == "certified")
    allowed = {"box_info", "box_witness"}
    with h5py.File(out) as f:
        names = [n for n in f if isinstance(f[n], h5py.Dataset) and np.issubdtype(f[n].dtype, np.floating)]
    assert {"box_P0", "box_Pk", "box_Mk", "box_phi", "box_theta", "model_terms"} <= set(names)
    for name in names:
        p = tmp_path / f"nan_{name}.h5"
        shutil.copy(out, p)
        with h5py.File(p, "r+") as f:
            a = f[name][...]
            a[(0,) * a.ndim if name == "model_terms" else (k,) + (0,) * (a.ndim - 1)] = np.nan
            f[name][...] = a
        try:
            c = certify.load(p)
        except ValueError:
            continue
        if name in allowed:
            assert c.status == cert.status and c.nodes[k].status == "certified", name
        elif name == "box_decay":
            assert c.status != "certified" and c.nodes[k].decay_rate == 0.0
        else:
            assert c.status != "certified" and c.nodes[k].status != "certified", name


def test_refuted_boxes_have_exact_witnesses(client, tmp_path):
    cfg = cover.CoverConfig.make(UNSTABLE, min_width=1 / 4, decay_steps=0)
    out = tmp_path / "unstable.h5"
    res = cover.run_cover(cfg, out, client=client, progress=False)
    cert = certify.load(out)
    # refuted boxes: the claim covers the certified boxes only, so the file is partial, not certified
    assert cert.status == "partial" and not cert.certified and 0.0 < cert.coverage < 1.0
    assert cert.reason.startswith("partial: exactly verified boxes cover a volume fraction")
    ref = [b for b in cert.boxes if b.status == "refuted"]
    assert ref and res.counts["refuted"] == len(ref)
    for b in ref:
        w = b.witness
        assert w["exact"] and w["eig"][0] >= 0 and b.contains(w["theta"])
        A = cert.vertices(w["theta"])[w["vertex"]]
        assert not hurwitz_exact(A)
    with pytest.raises(ValueError, match="refuted"):
        cert.P(ref[0].witness["theta"])
    # a witness moved out of its box does not re-verify
    k = next(i for i, nd in enumerate(cert.nodes) if nd.status == "refuted")
    p = tmp_path / "unstable_t.h5"
    shutil.copy(out, p)
    with h5py.File(p, "r+") as f:
        w = f["box_witness"][k]
        w[4] = 28e-6                       # nominal k_sp: outside every refuted box, and stable
        f["box_witness"][k] = w
    c = certify.load(p)
    assert c.status == "unverified" and c.nodes[k].status == "unverified"
    assert "witness" in c.reason


def test_time_budget_leaves_pending_and_resume_completes(small_run, client, tmp_path):
    out_ref, _ = small_run
    out = tmp_path / "budget.h5"
    r1 = cover.run_cover(_small_cfg(), out, client=client, progress=False, time_budget=1e-6)
    assert not r1.complete and r1.counts["pending"] >= 1
    c1 = certify.load(out)
    assert not c1.extra["complete"]
    with pytest.raises(ValueError, match="different configuration"):
        cover.run_cover(_small_cfg(rule="widest"), out, client=client, progress=False)
    # the config_key attribute is a label: a file whose stored recipe is another configuration's is not resumed
    # into this run even when the label names this run
    other = tmp_path / "relabelled.h5"
    shutil.copy(out, other)
    with h5py.File(other, "r+") as f:
        r = json.loads(f.attrs["recipe"])
        r["config"]["rule"] = "widest"
        f.attrs["recipe"] = json.dumps(r)
    with pytest.raises(ValueError, match="its stored configuration"):
        cover.run_cover(_small_cfg(), other, client=client, progress=False)
    r2 = cover.run_cover(_small_cfg(), out, client=client, progress=False)
    assert r2.complete and r2.coverage == 1.0
    assert _tree(certify.load(out)) == _tree(certify.load(out_ref))


def test_box_budget_is_deterministic_partial_and_resumable(small_run, client, tmp_path):
    # a count budget stops the run at the same boxes on any machine; the file is partial, never certified
    out_ref, ref = small_run
    budget = ref.counts["nodes"] - 1                # one box short of the complete tree
    runs = []
    for name, cl in (("a.h5", client), ("b.h5", None)):
        out = tmp_path / name
        r = cover.run_cover(_small_cfg(), out, client=cl, workers=0, progress=False, max_boxes=budget)
        assert r.stopped_by == "boxes" and not r.complete and r.counts["pending"] >= 1
        runs.append(out)
    assert _tree(certify.load(runs[0])) == _tree(certify.load(runs[1]))        # same boxes, bit for bit
    c = certify.load(runs[0])
    assert c.counts["certified"] >= 1
    assert c.status == "partial" and not c.certified and 0.0 < c.coverage < 1.0
    assert c.scope()["set"] == "certified boxes" and c.scope()["parameters"] == "constant"
    rc = cli_main(["verify", str(runs[0]), "--json"])
    assert rc == 1
    with pytest.raises(ValueError, match=r"`max_boxes` must be an integer >= 1"):
        cover.run_cover(_small_cfg(), tmp_path / "x.h5", client=client, progress=False, max_boxes=0)
    r2 = cover.run_cover(_small_cfg(), runs[0], client=client, progress=False)
    assert r2.complete and r2.stopped_by == "" and certify.load(runs[0]).status == "certified"
    assert _tree(certify.load(runs[0])) == _tree(certify.load(out_ref))


def test_partial_file_in_every_command(small_run, tmp_path, capsys):
    # a complete file with one certified box marked pending: 50 % or so of the volume is proven
    out_ref, _ = small_run
    p = tmp_path / "partial.h5"
    shutil.copy(out_ref, p)
    with h5py.File(p, "r+") as f:
        st = np.array(f["box_status"])
        i = int(np.flatnonzero(st == cover.STATUS_CODES["certified"])[0])
        st[i] = cover.STATUS_CODES["pending"]
        f["box_status"][...] = st
    c = certify.load(p)
    assert c.status == "partial" and not c.certified and 0.0 < c.coverage < 1.0
    assert c.reason.startswith("partial: exactly verified boxes cover a volume fraction")
    capsys.readouterr()
    assert cli_main(["verify", str(p), "--json"]) == 1
    res = json.loads(capsys.readouterr().out)
    assert res["status"] == "partial" and not res["certified"] and res["coverage"] == c.coverage
    assert cli_main(["verify", str(p)]) == 1
    text = capsys.readouterr().out
    assert "partial" in text and "exact re-verification passed" not in text
    assert cli_main(["roa", str(p)]) == 1
    text = capsys.readouterr().out
    assert "over the certified boxes only" in text and "largest certified step:" not in text
    # the Monte Carlo cross-check uses the proven boxes of a partial file, and only those
    from certify.lookup import CertificateSet
    from hsim import ensemble as mc

    certs = CertificateSet.from_paths([p])
    pending = next(b for b in c.boxes if b.status == "pending")
    proven = next(b for b in c.boxes if b.status == "certified")
    theta = {n: [0.5 * sum(pending.bounds[n]), 0.5 * sum(proven.bounds[n])] for n in hp.UNCERTAIN}
    out = mc.simulate_checked(theta, 0.01, certificates=certs, t_end=0.2, n_eval=201)
    assert list(out["verdict"]) == [mc.V_UNCERT, mc.V_DECREASING]
    assert list(out["cert_id"]) == [-1, 0]


def _finished(path):
    try:
        with h5py.File(path, "r") as f:
            st = np.array(f["box_status"])
            return int(np.sum(st != cover.STATUS_CODES["pending"])), bool(f.attrs["complete"])
    except (OSError, KeyError):
        return 0, False


def test_kill9_mid_run_then_resume(client, tmp_path):
    """SIGKILL a running `certify cover` (in-process solver, to keep the test short) after a few
    finished boxes: the file loads and verifies, and resuming on 2 Dask workers gives exactly
    the tree of an uninterrupted run."""
    cfg_kw = dict(p_coords=(), min_width=1 / 16, decay_steps=0)
    ref = tmp_path / "ref.h5"
    cover.run_cover(cover.CoverConfig.make(MEDIUM, **cfg_kw), ref, client=client, progress=False)
    toml = tmp_path / "medium.toml"
    toml.write_text(
        "[ranges]\n"
        f"beta = [{MEDIUM['beta'][0]!r}, {MEDIUM['beta'][1]!r}]\n"
        "[run]\np_coords = []\nmin_width = 0.0625\ndecay_steps = 0\n")
    out = tmp_path / "killed.h5"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "hsim_certify.cli.certify", "cover", "--config", str(toml), "--out", str(out),
                             "--workers", "0", "--no-plot", "--no-progress", "--time-budget", "0"],
                            cwd=tmp_path, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        while time.time() - t0 < 120:
            n, done = _finished(out)
            if n >= 3 or done or proc.poll() is not None:
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)      # the process group started above (CLI + its Dask workers)
    finally:
        proc.wait(timeout=30)
    n, done = _finished(out)
    assert out.exists() and n >= 3 and not done        # killed mid-run (15 boxes in 4 levels)
    part = certify.load(out)                           # the interrupted file is complete and verifies
    assert part.status in ("certified", "unverified") and part.counts["pending"] >= 1
    assert all(b.status in ("certified", "pending") for b in part.boxes)
    res = cover.run_cover(cover.CoverConfig.make(MEDIUM, **cfg_kw), out, client=client, progress=False)
    assert res.complete and res.resumed >= 3
    assert _tree(certify.load(out)) == _tree(certify.load(ref))


def test_cli_eval_and_cover_json(small_run, tmp_path, capsys):
    out, _ = small_run
    assert cli_main(["eval", str(out), "--param", "beta=6.95e8", "--param", "m=12.2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert np.array(d["P"]).shape == (8, 8) and d["box"]["status"] == "certified"
    assert d["theta"]["Ps"] == hp.nominal().Ps
    assert cli_main(["eval", str(out), "--param", "m=20", "--json"]) == 2
    assert "outside the covered range" in json.loads(capsys.readouterr().out)["error"]
    assert cli_main(["eval", str(out), "--param", "bogus=1", "--json"]) == 2
    capsys.readouterr()
    # cover on an already complete file resumes it without any new solve
    dst = tmp_path / "again.h5"
    shutil.copy(out, dst)
    toml = tmp_path / "s.toml"
    toml.write_text("[ranges]\n" + "".join(f"{k} = [{v[0]!r}, {v[1]!r}]\n" for k, v in SMALL.items())
                    + "[run]\np_coords = []\nmin_width = 0.125\ndecay_steps = 0\n")
    rc = cli_main(["cover", "--config", str(toml), "--out", str(dst), "--workers", "0", "--no-plot", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["coverage"] == 1.0 and d["resumed_boxes"] == d["counts"]["nodes"]
    assert cli_main(["cover", "--config", str(toml), "--out", str(dst), "--min-width", "2", "--json"]) == 2
