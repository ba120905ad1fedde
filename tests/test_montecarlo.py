"""Monte Carlo ensembles: design, Lyapunov verdicts (both sides), the full-model region, the certificate lookup,
resumability, Dask."""
import dataclasses
import json
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from certify.lookup import CertificateSet
from hsim import ensemble as mc
from hsim import lyapunov as hl
from hsim.model import closed_loop as hm
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, nominal, ranges

NOM = nominal()
SMALL_BOX = {k: (getattr(NOM, k) * 0.995, getattr(NOM, k) * 1.005) for k in UNCERTAIN}


@pytest.fixture(scope="module")
def small_cert(tmp_path_factory):
    """A certified common-P certificate of the +-0.5 % box (physical sectors), saved and re-loaded."""
    import certify
    from certify.lmi import certify_cqlf
    from certify.model.tsmodel import qft_vertices
    cert = certify_cqlf(qft_vertices(SMALL_BOX), decay_rate=2.0)
    assert cert.status == "certified"
    path = tmp_path_factory.mktemp("cert") / "small.h5"
    certify.save(cert, path)
    return path, certify.load(path)


def test_design_order_and_seed():
    cfg = mc.MCConfig(ranges=ranges("table3"), n=10, seed=3)
    d = mc.design(cfg)
    assert len(d) == (64 + 10) * 3
    assert np.all(d.kind[:192] == 0) and np.all(d.kind[192:] == 1)
    np.testing.assert_array_equal(d.x_pd[:6], [0.02, 0.03, 0.04] * 2)
    # corners: every uncertain parameter at one of its bounds
    for k, (lo, hi) in ranges("table3").items():
        assert set(np.unique(d.samples[k][:192])) == {lo, hi}
    d2 = mc.design(cfg)
    for k in UNCERTAIN:
        np.testing.assert_array_equal(d.samples[k], d2.samples[k])
    d3 = mc.design(dataclasses.replace(cfg, seed=4))
    assert not np.array_equal(d.samples["beta"][192:], d3.samples["beta"][192:])
    for method in ("sobol", "lhs", "uniform"):
        s = mc.sample(ranges("table3"), 64, method=method, seed=1)
        for k, (lo, hi) in ranges("table3").items():
            assert np.all((s[k] >= lo) & (s[k] <= hi))
    with pytest.raises(ValueError, match=r"`seed` must be a non-negative integer, got None"):
        mc.sample(ranges("table3"), 4, seed=None)
    with pytest.raises(ValueError, match=r"`method` must be one of"):
        mc.sample(ranges("table3"), 4, seed=1, method="halton")


def test_certified_box_trajectories_all_decrease(small_cert):
    path, cert = small_cert
    certs = CertificateSet.from_paths([path])
    s = mc.sample(SMALL_BOX, 20, seed=5)
    out = mc.simulate_checked({k: np.repeat(v, 3) for k, v in s.items()}, np.tile(mc.STEPS, 20), certificates=certs)
    assert np.all(out["verdict"] == mc.V_DECREASING)
    m = out["metrics"]
    i = mc.METRIC_INDEX.__getitem__
    # the certificate's verified decay rate holds along every trajectory (Vdot <= -2 alpha V)
    assert np.all(m[:, i("min_decay_observed")] >= cert.decay_rate)
    assert np.all(m[:, i("V_end")] < 1e-8 * m[:, i("V0")])
    assert np.all(m[:, i("n_region_points")] == 1001)


def test_wrong_certificate_gives_violation(small_cert):
    _, cert = small_cert
    fake = dataclasses.replace(cert, P=np.eye(8))  # the identity is not a Lyapunov matrix of this loop
    certs = CertificateSet([fake])
    out = mc.simulate_checked({"k": [30e3]}, 0.04, certificates=certs)
    assert out["verdict"][0] == mc.V_VIOLATION
    assert out["metrics"][0, mc.METRIC_INDEX["n_vdot_violations"]] > 0
    # and independently of the integrator
    f = mc.falsify(certs, fake.ranges, 200, seed=1)
    assert f["n_violations"] > 0


def test_uncertified_outside_every_certificate(small_cert):
    certs = CertificateSet.from_paths([small_cert[0]])
    out = mc.simulate_checked({"k": [60e3, 30e3]}, 0.02, certificates=certs)
    assert out["verdict"][0] == mc.V_UNCERT and out["cert_id"][0] == -1
    assert out["verdict"][1] == mc.V_DECREASING and out["cert_id"][1] == 0


def test_tampered_certificate_fails_to_load(small_cert, tmp_path):
    import shutil
    path = tmp_path / "t.h5"
    shutil.copy(small_cert[0], path)
    with h5py.File(path, "r+") as fh:
        P = fh["P"][()]
        P[2, 2] *= -1
        fh["P"][...] = P
    with pytest.raises(ValueError, match=r"status 'unverified'"):
        CertificateSet.from_paths([path])


@pytest.mark.parametrize("model", ["reduced", "full"])
def test_falsification_without_integrator(small_cert, model):
    f = mc.falsify(CertificateSet([small_cert[1]]), SMALL_BOX, 300, seed=11, model=model)
    assert f["n_checked"] == 300 and f["n_violations"] == 0 and f["max_vdot_over_v"] < 0


def test_falsification_refuses_what_it_cannot_check(small_cert, monkeypatch):
    certs = CertificateSet([small_cert[1]])
    for x_pd, msg in ((np.nan, r"`x_pd` must be finite"), (0.4, r"`x_pd` must lie inside the stroke")):
        with pytest.raises(ValueError, match=msg):
            mc.falsify(certs, SMALL_BOX, 10, seed=1, x_pd=x_pd)

    class Scaled:   # a certificate set whose P is scaled (by NaN)
        check_loop, describe = certs.check_loop, certs.describe

        def __init__(self, factor):
            self.factor = factor

        def lookup(self, theta):
            found = certs.lookup(theta)
            found.P[:] = found.P * self.factor
            return found

    # every point would have "passed" (NaN > tau is False): a NaN P is refused before the loop, and a V or Vdot
    # that is not finite where it arises (here the evaluation is replaced by one that overflows)
    with pytest.raises(ValueError, match=r"`P` is not finite at sample 0"):
        mc.falsify(Scaled(np.nan), SMALL_BOX, 10, seed=1)
    import importlib
    fz = importlib.import_module("hsim.ensemble.falsify")     # (the package exports the function of that name)
    monkeypatch.setattr(fz, "lyapunov_point", lambda *a: (np.inf, -np.inf))
    with pytest.raises(RuntimeError, match=r"falsify: V = inf, Vdot = -inf at sample 0 .*not finite"):
        mc.falsify(certs, SMALL_BOX, 10, seed=1)
    monkeypatch.undo()
    f = mc.falsify(certs, SMALL_BOX, 10, seed=1, x_pd=0.3)       # the other side: a step inside the stroke runs
    assert f["n_checked"] == 10 and f["n_violations"] == 0 and f["max_vdot_over_v"] < 0


def test_certificate_paths_are_refused(small_cert):
    # hsim reads no certificate file: the caller builds the set (certify.lookup) and passes it
    for given in (small_cert[0], [str(small_cert[0])]):
        with pytest.raises(ValueError, match=r"`certificates` must be a certificate set, got the path"):
            mc.simulate_checked({"k": [30e3]}, 0.02, certificates=given, n_eval=11, t_end=0.01)
    with pytest.raises(ValueError, match=r"`certificates` must provide check_loop, describe, lookup"):
        mc.run(_cfg(), "unused.h5", certificates=small_cert[1], progress=False)


def test_run_arguments_are_validated():
    """Every argument of simulate_checked is checked before the kernel, with the argument named (a NaN or
    out-of-stroke step would otherwise run and come back as `failed` / a guard stop)."""
    s = {"m": np.array([12.0, 12.3])}
    bad = [({"t_end": -1.0}, r"`t_end` must be a positive finite time"), ({"n_eval": 1}, r"`n_eval` must be an integer >= 2"),
           ({"n_eval": 11.5}, r"`n_eval` must be an integer"), ({"decimate": 0}, r"`decimate` must be an integer >= 1"),
           ({"max_steps": 0}, r"`max_steps` must be a positive integer"), ({"model": "half"}, r"`model` must be one of")]
    for kw, msg in bad:
        with pytest.raises(ValueError, match=msg):
            mc.simulate_checked(s, 0.02, **kw)
    for x_pd, msg in ((np.nan, r"`x_pd\[0\]` = nan \[m\]: every step must be finite"),
                      ([0.02, 0.31], r"`x_pd\[1\]` = 0.31 \[m\]: .*inside the stroke"),
                      ([0.02, 0.03, 0.04], r"`x_pd` must be a scalar or one step per sample \(2,\)")):
        with pytest.raises(ValueError, match=msg):
            mc.simulate_checked(s, x_pd)
    # the other side of each bound runs: n_eval 2, decimate 1, a step just inside the stroke, one step per sample
    out = mc.simulate_checked(s, [0.02, 0.3], t_end=0.01, n_eval=2, decimate=1, max_steps=1000)
    assert out["dec"].shape == (2, 2, 3) and out["n_out"].tolist() == [2, 2]
    np.testing.assert_array_equal(out["x_pd"], [0.02, 0.3])


def test_metric_table():
    from hsim.metrics import METRIC_NAMES
    assert tuple(m.name for m in mc.METRICS[:4]) == METRIC_NAMES       # written by hsim.metrics.step_metrics
    assert [mc.METRIC_INDEX[m.name] for m in mc.METRICS] == list(range(len(mc.METRICS)))
    assert all(m.unit and m.description for m in mc.METRICS)


@pytest.fixture(scope="module")
def covers(tmp_path_factory):
    """Coverage certificates: 8 boxes (P affine in k), one box with P affine in sqrt(Ps - Pr), beta and 1/m,
    one of the paper preset, and the 8-box file with one certified box made pending (partial)."""
    import shutil

    import certify
    from certify import cover
    d = tmp_path_factory.mktemp("covers")
    nom = {"Ps": 17.2e6, "beta": 689e6, "m": 12.3}
    specs = {"boxes": ({"beta": (nom["beta"] * 0.84, nom["beta"] * 1.16), "k": (25e3, 35e3)}, "physical", ("k",)),
             "phi": ({n: (v * 0.97, v * 1.03) for n, v in nom.items()}, "physical", ("sqrtPs", "beta", "minv")),
             "paper": ({"k": (25e3, 35e3), "m": (nom["m"] * 0.95, nom["m"] * 1.05)}, "paper", ("k", "minv"))}
    out = {}
    for name, (box, preset, pc) in specs.items():
        out[name] = d / f"{name}.h5"
        cfg = cover.CoverConfig.make(box, preset=preset, p_coords=pc, min_width=1 / 8, decay_steps=0)
        cover.run_cover(cfg, out[name], workers=0, progress=False)
    out["partial"] = d / "partial.h5"
    shutil.copy(out["boxes"], out["partial"])
    with h5py.File(out["partial"], "r+") as f:
        st = np.array(f["box_status"])
        st[int(np.flatnonzero(st == cover.STATUS_CODES["certified"])[2])] = cover.STATUS_CODES["pending"]
        f["box_status"][...] = st
    certs = {k: certify.load(p) for k, p in out.items()}
    assert len([b for b in certs["boxes"].boxes if b.status == "certified"]) == 8
    assert certs["partial"].status == "partial"
    return certs


@pytest.mark.parametrize("name", ["boxes", "phi", "paper", "partial"])
def test_coverage_lookup_is_the_scalar_api(covers, name):
    """certify.lookup's vectorized P(theta) and sector bounds equal CoverCertificate.P / sector_bounds bit for
    bit, on random points and on the corners of every box (shared faces: the first certified box)."""
    c = covers[name]
    parts = [mc.sample(c.ranges, 300, method="uniform", seed=3)] + [mc.box_corners(b.bounds) for b in c.boxes]
    theta = {k: np.concatenate([p[k] for p in parts]) for k in UNCERTAIN}
    found = CertificateSet([c]).lookup(theta)
    reg = c.sector["region"]
    n_hit = 0
    for i in range(theta["k"].size):
        t = {k: float(theta[k][i]) for k in UNCERTAIN}
        try:
            P = c.P(t)
        except ValueError:                       # in no certified box (the partial file)
            assert found.index[i] == -1 and not found.P[i].any()
            continue
        n_hit += 1
        assert found.index[i] == 0
        np.testing.assert_array_equal(found.P[i], P)
        sb = c.sector_bounds(t)
        assert [found.g1[i], found.g2[i], found.h1[i], found.h2[i]] == [sb["g1"], sb["g2"], sb["h1"], sb["h2"]]
        assert (found.x_lo[i], found.x_hi[i], found.pl_frac[i]) == (reg["xp"][0], reg["xp"][1], reg["pl_frac"])
        assert found.decay_rate[i] == c.box_of(t).decay_rate
    assert n_hit > 250 and (name != "partial" or n_hit < theta["k"].size)


def test_full_model_region_is_exact(small_cert):
    """Where g_eff is in [g2, g1] and x_p in the region, the full model's error dynamics are sum q A e."""
    from certify.model.tsmodel import qft_vertices
    vm = qft_vertices(SMALL_BOX)
    rng = np.random.default_rng(3)
    g1, g2 = vm.sector["g1"], vm.sector["g2"]
    checked = 0
    for _ in range(400):
        theta = {k: rng.uniform(*SMALL_BOX[k]) for k in UNCERTAIN}
        par = NOM.replace(**theta)
        x_pd = rng.uniform(-0.04, 0.04)
        p = hm.pack(par, qft(), x_pd)
        # chamber pressures chosen independently: P1 + P2 != Ps in general
        x = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.3, 0.3), rng.uniform(2e6, 15e6),
                      rng.uniform(2e6, 15e6), rng.uniform(-3e-4, 3e-4), rng.uniform(-0.05, 0.05),
                      *rng.uniform(-1, 1, 3) * [2e-4, 3e-6, 2e-7]])
        geff = hl.g_eff(x, p)
        inside = hl.region_exit(x, p, hl.MODEL_FULL, -0.05, 0.05, 2 / 3, g1, g2, vm.sector["h1"],
                                vm.sector["h2"]) == 0
        var = {"g": geff, "h": hm.z2(x[0], par.beta, par.V01, par.V02, par.A, par.A)[0], **theta}
        q = np.ones(1)
        for sym, prem in vm.premises:
            q = np.kron(q, np.array(prem.weights(var[sym])))
        e, xa = np.empty(8), np.empty(8)
        hl.error_state(x, p, hl.MODEL_FULL, e, xa)
        dx = np.empty(9)
        hm.full_rhs(0.0, x, p, dx)
        edot = np.concatenate([dx[:2], [dx[2] - dx[3]], dx[4:]])
        ts = vm.combine(q) @ e
        if inside:
            checked += 1
            assert np.all((q >= -1e-12) & (q <= 1 + 1e-12))
            assert np.linalg.norm(ts - edot) <= 1e-11 * np.linalg.norm(edot)
        else:
            assert np.any((q < -1e-12) | (q > 1 + 1e-12))
    assert checked > 50


def _h5(path):
    with h5py.File(path, "r") as fh:
        return {k: fh[k][()] for k in ("verdict", "metrics", "status", "stats", "traj")}


def _cfg(**kw):
    kw = dict(ranges=SMALL_BOX, n=40, seed=2, chunk=50, store=5, n_eval=401, range_spec="small") | kw
    return mc.MCConfig(**kw)


def test_resume_after_interrupt_gives_identical_results(small_cert, tmp_path):
    certs = CertificateSet.from_paths([small_cert[0]])
    ref = mc.run(_cfg(), tmp_path / "ref.h5", certificates=certs, progress=False)

    def stop(i):
        if i == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        mc.run(_cfg(), tmp_path / "int.h5", certificates=certs, progress=False, on_chunk=stop)
    assert len(list((tmp_path / "int.parts" / "chunks").glob("chunk_*.h5"))) == 2
    assert not (tmp_path / "int.h5").exists()
    res = mc.run(_cfg(), tmp_path / "int.h5", certificates=certs, progress=False)
    assert res["verdicts"] == ref["verdicts"] and res["verdicts"]["decreasing"] == len(mc.design(_cfg()))
    a, b = _h5(tmp_path / "ref.h5"), _h5(tmp_path / "int.h5")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(ValueError, match=r"holds a run with a different configuration"):
        mc.run(_cfg(seed=3), tmp_path / "int.h5", certificates=certs, progress=False)


def test_kill_9_leaves_readable_chunks_and_resumes(small_cert, tmp_path):
    out = tmp_path / "k.h5"
    args = [sys.executable, "-m", "hsim_certify.cli.hsim", "mc", "--ranges", str(_toml(tmp_path)), "--n", "200", "--seed", "2",
            "--chunk", "60", "--n-eval", "401", "--cert", str(small_cert[0]), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    chunks = tmp_path / "k.parts" / "chunks"
    t0 = time.time()
    while time.time() - t0 < 120 and len(list(chunks.glob("chunk_*.h5"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted(chunks.glob("chunk_*.h5"))
    assert done, "no chunk finished before the kill"
    for f in done:  # every file present is complete and readable
        with h5py.File(f, "r") as fh:
            assert fh["verdict"].shape[0] == fh.attrs["stop"] - fh.attrs["start"]
    r = subprocess.run(args + ["--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["n_trajectories"] == (64 + 200) * 3 and summary["verdicts"]["violation"] == 0


def _toml(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text("[ranges]\n" + "".join(f"{k} = [{lo!r}, {hi!r}]\n" for k, (lo, hi) in SMALL_BOX.items()))
    return f


def test_dask_local_cluster_same_results(small_cert, tmp_path):
    """workers=2 (a LocalCluster of hsim.parallel.local_client) and an existing scheduler give the results of
    the in-process run, bit for bit."""
    from hsim.parallel import local_client
    certs = CertificateSet.from_paths([small_cert[0]])
    ref = mc.run(_cfg(), tmp_path / "local.h5", certificates=certs, progress=False)
    res = mc.run(_cfg(), tmp_path / "dask.h5", certificates=certs, workers=2, progress=False)
    with local_client(2) as client:
        res2 = mc.run(_cfg(), tmp_path / "sched.h5", certificates=certs, scheduler=client.scheduler.address,
                      progress=False)
    assert res["verdicts"] == ref["verdicts"] == res2["verdicts"]
    a = _h5(tmp_path / "local.h5")
    for other in ("dask.h5", "sched.h5"):
        b = _h5(tmp_path / other)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])


def test_cli_mc_json(small_cert, tmp_path, capsys):
    from hsim_certify.cli.hsim import main
    rc = main(["mc", "--ranges", str(_toml(tmp_path)), "--n", "8", "--seed", "1", "--cert", str(small_cert[0]),
               "--out", str(tmp_path / "m.h5"), "--n-eval", "301", "--json", "--no-progress"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert res["n"] == 8 and res["seed"] == 1 and res["trajectories_per_s"] > 0
    assert set(res["verdicts"]) >= {"decreasing", "left-region", "uncertified", "violation"}
    assert res["verdicts"]["decreasing"] == (64 + 8) * 3


def test_vdot_is_the_derivative_of_v_along_the_vector_field(small_cert):
    """lyapunov_point's Vdot = 2 edot^T (P e) against an independent central difference of V along the flow,
    (V(x + h f) - V(x - h f)) / 2h: its truncation error is O(h^2) (f and V are smooth away from x_v = 0) and its
    rounding ~eps V / (h |Vdot|) ~ 1e-9 relative here (measured agreement ~1e-10), both models."""
    _, cert = small_cert
    P = np.ascontiguousarray(cert.P(), dtype=np.float64)
    rng = np.random.default_rng(5)
    for model, mid in (("reduced", hl.MODEL_REDUCED), ("full", hl.MODEL_FULL)):
        p = hm.pack(NOM, qft(), 0.01)
        rhs = hm.MODELS[model][0]
        n = 8 if model == "reduced" else 9
        s = (8, 8, 8, 8)
        for _ in range(5):
            x = np.zeros(n)
            x[0], x[1] = rng.uniform(-0.02, 0.02), rng.uniform(-0.05, 0.05)
            if model == "reduced":
                x[2], off = rng.uniform(-2e6, 2e6), 3
            else:
                pl = rng.uniform(-2e6, 2e6)
                x[2], x[3], off = 0.5 * (NOM.Ps + NOM.Pr + pl), 0.5 * (NOM.Ps + NOM.Pr - pl), 4
            x[off], x[off + 1] = rng.uniform(1e-5, 1e-4), rng.uniform(-1e-3, 1e-3)   # x_v > 0: smooth side
            x[off + 2:] = rng.uniform(-1e-4, 1e-4, 3)
            V, Vd = hl.lyapunov_point(x, p, mid, P, *(np.empty(k) for k in s), np.empty(n))
            f = np.empty(n)
            rhs(0.0, x, p, f)
            h = 1e-7
            Vp = hl.lyapunov_point(x + h * f, p, mid, P, *(np.empty(k) for k in s), np.empty(n))[0]
            Vm = hl.lyapunov_point(x - h * f, p, mid, P, *(np.empty(k) for k in s), np.empty(n))[0]
            ref = (Vp - Vm) / (2 * h)
            assert abs(Vd - ref) <= 1e-7 * max(abs(ref), V), (model, Vd, ref)


def test_an_asymmetric_p_from_a_lookup_is_replaced_by_its_symmetric_part():
    """V = e^T P e depends on the symmetric part only, and dV/dt = e^T (P + P^T) edot: the kernel's one-product
    Vdot needs P symmetric, so kernel_arrays symmetrizes a lookup's P (an exactly symmetric one is kept as is)."""
    from types import SimpleNamespace

    from hsim.ensemble.certificates import SECT_FIELDS, kernel_arrays

    rng = np.random.default_rng(2)
    S = rng.standard_normal((2, 8, 8))
    sym = S + np.swapaxes(S, 1, 2)
    for P, expect in ((sym + np.triu(np.ones((8, 8)), 1), sym + 0.5 * (np.ones((8, 8)) - np.eye(8))), (sym, sym)):
        found = SimpleNamespace(P=P, index=np.zeros(2, dtype=int), **{f: np.zeros(2) for f in SECT_FIELDS})
        certs = SimpleNamespace(lookup=lambda theta, found=found: found)
        Pk, _, _ = kernel_arrays(certs, {}, 2, NOM)
        assert np.array_equal(Pk, np.swapaxes(Pk, 1, 2)) and np.allclose(Pk, expect, rtol=0, atol=1e-15)
        if P is sym:
            assert np.array_equal(Pk, sym)


def test_a_nan_from_a_lookup_never_passes():
    """A NaN in P or in the region of a certificate that applies is refused by kernel_arrays (the kernel would
    read NaN > tau as no violation); rows no certificate covers are not read. And the kernel fails closed: a
    point inside the region whose V or Vdot is not finite counts as a violation, never as decreasing."""
    from types import SimpleNamespace

    from hsim.ensemble.certificates import SECT_FIELDS, kernel_arrays
    from hsim.ensemble.kernel import simulate_resolved

    def lookup(P, sect, index):
        found = SimpleNamespace(P=P, index=np.asarray(index), **{f: sect[:, j] for j, f in enumerate(SECT_FIELDS)})
        return SimpleNamespace(lookup=lambda theta: found)

    P = np.tile(np.eye(8), (2, 1, 1))
    sect = np.zeros((2, len(SECT_FIELDS)))
    bad_P = P.copy()
    bad_P[1, 2, 3] = bad_P[1, 3, 2] = np.nan
    with pytest.raises(ValueError, match=r"`P` is not finite at sample 1 \(certificate 0\)"):
        kernel_arrays(lookup(bad_P, sect, [0, 0]), {}, 2, NOM)
    bad_sect = sect.copy()
    bad_sect[0, SECT_FIELDS.index("h1")] = np.nan
    with pytest.raises(ValueError, match=r"`h1` is not finite at sample 0"):
        kernel_arrays(lookup(P, bad_sect, [0, -1]), {}, 2, NOM)
    # the other side: the same NaN in a row no certificate covers is not read
    Pk, sk, idx = kernel_arrays(lookup(bad_P, bad_sect[::-1].copy(), [0, -1]), {}, 2, NOM)
    assert idx.tolist() == [0, -1] and np.isnan(Pk[1]).any() and np.isnan(sk[1]).any()
    # the kernel itself (past kernel_arrays, as a Dask worker receives the arrays): NaN P -> violation
    samples = {"m": np.array([12.3, 12.3])}
    region = np.array([-0.3, 0.3, 1.0, 1e3, -1e3, 1e30, -1e30, 0.0])     # wide: every point is inside
    nanP = np.full((2, 8, 8), np.nan)
    nanP[1] = np.eye(8)
    out = simulate_resolved(samples, 2, np.array([0.02, 0.02]), (nanP, np.tile(region, (2, 1)), np.array([0, 0])),
                            t_end=0.05, n_eval=51, rtol=1e-6, model="reduced", base=NOM, controller=qft(),
                            envelope=None, decimate=5, max_steps=100_000)
    viol = out["metrics"][:, mc.METRIC_INDEX["n_vdot_violations"]]
    assert out["verdict"][0] == mc.V_VIOLATION and viol[0] == 51
    assert viol[1] < 51 and out["metrics"][1, mc.METRIC_INDEX["n_region_points"]] == 51    # finite P: evaluated
