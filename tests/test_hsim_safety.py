"""Safety of hsim (issue 10, sections 4-6): the cross-check checks the loop it was given; no data lost,
no silent mixing; quiet, cleanly closed Dask clusters.

Every test here fails on the code before the fix. Runs are kept small: a box over k (and m) only,
short step responses (0.2 s, 201 output points), chunks of 10 trajectories. SIGINT tests send a real
SIGINT to the process group of a child that blocks, after its first finished chunk (or coverage write),
until the signal arrives, so they never depend on timing.
"""
import hashlib
import json
import operator
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

import hsim
from certify.lookup import CertificateSet
from hsim import ensemble as mc
from hsim_certify.cli.hsim import main
from hsim.model.controller import QFT_DEN, QFT_NUM, Controller, qft
from hsim.io import atomic_h5, read_trajectory
from hsim.model.params import UNCERTAIN, nominal
from loops import FOURTH_ORDER

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
NOM = nominal()
SMALL_BOX = {k: (getattr(NOM, k) * 0.995, getattr(NOM, k) * 1.005) for k in UNCERTAIN}
COVER_SMALL = {"beta": (689e6 * 0.98, 689e6 * 1.02), "m": (12.3 * 0.98, 12.3 * 1.02)}


# ---- fixtures and helpers ------------------------------------------------------------------

def _save_cert(tmp_path_factory, name, vertices):
    import certify
    from certify.lmi import certify_cqlf
    cert = certify_cqlf(vertices, decay_rate=2.0)
    assert cert.status == "certified"
    path = tmp_path_factory.mktemp("cert") / f"{name}.h5"
    certify.save(cert, path)
    return path, certify.load(path)


@pytest.fixture(scope="module")
def small_cert(tmp_path_factory):
    """Common-P certificate of the QFT loop (Eq. 53, nominal fixed parameters) on the +-0.5 % box."""
    from certify.model.tsmodel import qft_vertices
    return _save_cert(tmp_path_factory, "small", qft_vertices(SMALL_BOX))


@pytest.fixture(scope="module")
def slow_cert(tmp_path_factory):
    """Certificate of another loop: Eq. 53 with 0.3 times its gain (same poles, 3 states)."""
    from certify.model.tsmodel import qft_vertices
    slow = Controller.from_tf(np.array(QFT_NUM) * 0.3, QFT_DEN, name="qft-x0.3")
    return _save_cert(tmp_path_factory, "slow", qft_vertices(SMALL_BOX, controller=slow))


def _toml(tmp_path, name="k.toml", ranges=None):
    f = tmp_path / name
    ranges = {"k": (25e3, 35e3)} if ranges is None else ranges
    f.write_text("[ranges]\n" + "".join(f"{k} = [{lo!r}, {hi!r}]\n" for k, (lo, hi) in ranges.items()))
    return f


def _mc_args(toml, out, *extra, n=20, seed=1):
    """hsim mc on a small configuration: (corners + n) x 3 steps, 0.2 s, chunks of 10 trajectories."""
    return ["mc", "--ranges", str(toml), "--n", str(n), "--seed", str(seed), "--chunk", "10", "--n-eval", "201",
            "--t-end", "0.2", "--store", "2", "--out", str(out), "--no-progress", *[str(e) for e in extra]]


def _arrays(path):
    with h5py.File(path, "r") as fh:
        out = {k: fh[k][()] for k in ("verdict", "metrics", "status", "stats", "traj", "x_pd", "traj_index")}
        out.update({f"samples/{k}": fh["samples"][k][()] for k in fh["samples"]})
    return out


def _assert_same_results(a, b):
    a, b = _arrays(a), _arrays(b)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def _sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _fingerprint(path):
    with h5py.File(path, "r") as fh:
        return str(fh.attrs["fingerprint"])


# ---- section 4: the cross-check checks the loop it was given ----------------------------------

def test_certificate_of_another_loop_is_refused(small_cert, tmp_path, capsys):
    path, _ = small_cert
    certs = CertificateSet.from_paths([path])
    other = Controller.from_tf(np.array(QFT_NUM) * 0.3, QFT_DEN, name="qft-x0.3")
    s = {"k": [30e3, 30.1e3]}
    # before: every trajectory was a 'violation' of a certificate about another loop
    with pytest.raises(ValueError, match=r"do not describe the simulated loop.*controller `C`"):
        mc.simulate_checked(s, 0.04, certificates=certs, controller=other, n_eval=101, t_end=0.1)
    with pytest.raises(ValueError, match=r"fixed parameter `V01`: certificate 0\.000234, loop 0\.00025"):
        mc.simulate_checked(s, 0.04, certificates=certs, base=NOM.replace(V01=250e-6), n_eval=101, t_end=0.1)
    with pytest.raises(ValueError, match=r"controller must have 3 states, got 2"):
        mc.simulate_checked(s, 0.04, certificates=certs, controller=Controller.from_tf([1.0, 2.0], [1.0, 3.0, 2.0]))
    # run() refuses before any side effect, and so does `hsim mc` (exit code 2, the message names the field)
    cfg = mc.MCConfig(ranges=SMALL_BOX, n=2, seed=1, controller=other, n_eval=101, t_end=0.1)
    with pytest.raises(ValueError, match=r"controller `C`"):
        mc.run(cfg, tmp_path / "api.h5", certificates=certs, progress=False)
    assert not (tmp_path / "api.parts").exists()
    out = tmp_path / "cli.h5"
    rc = main(_mc_args(_toml(tmp_path, "small.toml", SMALL_BOX), out, "--cert", path, "--param", "V01=250e-6", n=2))
    err = capsys.readouterr().err
    assert rc == 2 and "do not describe the simulated loop" in err and "`V01`" in err and str(path) in err
    assert not (tmp_path / "cli.parts").exists() and not out.exists()


def test_certificate_is_checked_on_its_own_loop(slow_cert):
    path, cert = slow_cert
    loop = cert.controller
    assert loop.name == "qft-x0.3" and np.array_equal(loop.C, qft().C * 0.3)
    certs = CertificateSet.from_paths([path])
    s = mc.sample(SMALL_BOX, 4, seed=5)
    out = mc.simulate_checked({k: np.repeat(v, 3) for k, v in s.items()}, np.tile(mc.STEPS, 4), certificates=certs,
                              controller=loop, n_eval=401)
    assert np.all(out["verdict"] == mc.V_DECREASING) and np.all(out["cert_id"] == 0)
    # falsify() checks the loop it is given against the certificates (with qft() and nominal() 51 of these
    # 300 points were "violations" of a certificate about another loop)
    f = mc.falsify(certs, cert.ranges, 300, seed=11, controller=loop)
    assert f["n_checked"] == 300 and f["n_violations"] == 0 and f["max_vdot_over_v"] < 0
    with pytest.raises(ValueError, match=r"do not describe the simulated loop.*controller `C`"):
        mc.falsify(certs, cert.ranges, 10, seed=1)
    with pytest.raises(ValueError, match=r"fixed parameter `V01`"):
        mc.falsify(certs, cert.ranges, 10, seed=1, controller=loop, base=NOM.replace(V01=250e-6))


CONTROLLERS = {   # (num, den) [V/m]: the ends of the range of orders (0 and 4; the QFT loop has 3; tests/loops.py)
    "static gain": ([50.0], [1.0]),
    "fourth order": FOURTH_ORDER,
}


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_any_proper_controller_runs_without_certificates(name, tmp_path):
    c = Controller.from_tf(*CONTROLLERS[name], name=name)
    s = {"k": np.array([30e3, 50e3]), "m": np.array([12.0, 13.0])}
    t = np.linspace(0.0, 0.2, 201)
    out = mc.simulate_checked(s, [0.02, 0.04], controller=c, n_eval=201, t_end=0.2, decimate=1)
    ref = hsim.simulate_batch(s, [0.02, 0.04], t_end=0.2, t_eval=t, controller=c)
    assert np.all(out["status"] == 0) and np.all(out["verdict"] == mc.V_UNCERT)
    np.testing.assert_array_equal(out["dec"][:, :, 0], ref.x[:, :, 0])    # the same trajectories, bit for bit
    np.testing.assert_allclose(out["dec"][:, :, 1], ref.u, rtol=1e-14, atol=1e-14)   # u: summation order
    # and through a resumable run: the controller is part of the configuration
    cfg = mc.MCConfig(ranges=mc_box(k=(25e3, 35e3)), n=4, seed=1, controller=c, n_eval=201, t_end=0.2, chunk=10)
    summary = mc.run(cfg, tmp_path / "c.h5", progress=False)
    assert summary["verdicts"]["uncertified"] == summary["n_trajectories"] == 18 and summary["n_failed"] == 0
    rec = json.loads((tmp_path / "c.parts" / "run.json").read_text())["config"]["controller"]
    assert rec["D"] == float(c.D[0, 0]) and np.array(rec["A"]).size == c.order ** 2


def mc_box(**ranges):
    box = {k: (getattr(NOM, k),) * 2 for k in UNCERTAIN}
    box.update(ranges)
    return box


def test_static_gain_controller():
    c = Controller.from_tf([50.0], [2.0])
    assert c.order == 0 and c.D[0, 0] == 25.0 and c.dc_gain() == 25.0 and c.zeros().size == 0
    num, den = c.tf()
    assert num.tolist() == [25.0] and den.tolist() == [1.0]
    d = c.to_dict()
    c2 = Controller.from_ss(d["A"], d["B"], d["C"], d["D"])            # [] round-trips as the 0 x 0 realization
    assert c2.order == 0 and np.array_equal(c2.packed(), c.packed())
    tr = hsim.simulate(x_pd=0.02, t_end=0.2, controller=c)
    assert tr.success and tr.x.shape[1] == 6


# ---- section 5: no data lost, no silent mixing ------------------------------------------------

def test_mc_output_that_is_an_input_is_refused(small_cert, tmp_path, capsys):
    cert = tmp_path / "cov.h5"
    shutil.copy(small_cert[0], cert)
    digest = _sha(cert)
    toml = _toml(tmp_path, "small.toml", SMALL_BOX)
    for force in ((), ("--force",)):
        rc = main(_mc_args(toml, cert, "--cert", cert, *force, n=2))
        err = capsys.readouterr().err
        assert rc == 2 and f"is the input file {str(cert)!r}" in err
    assert _sha(cert) == digest and not (tmp_path / "cov.parts").exists()
    # the directory form: --out D writes D/mc.h5
    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(cert, d / "mc.h5")
    rc = main(_mc_args(toml, d, "--cert", d / "mc.h5", n=2))
    assert rc == 2 and "is the input file" in capsys.readouterr().err
    assert _sha(d / "mc.h5") == digest and not (d / "run.json").exists()
    # the range file is an input too (a run configuration may have any name)
    e = tmp_path / "e"
    e.mkdir()
    conf = e / "mc.h5"
    conf.write_text(toml.read_text())
    rc = main(_mc_args(conf, e, n=2))
    assert rc == 2 and f"is the input file {str(conf)!r}" in capsys.readouterr().err
    assert conf.read_text() == toml.read_text() and not (e / "run.json").exists()
    # --out naming an existing file that is not an .h5 result is not taken as a work directory
    rc = main(_mc_args(toml, toml, n=2))
    assert rc == 2 and "exists and is not a directory" in capsys.readouterr().err
    assert conf.read_text() == toml.read_text()


def test_simulate_does_not_overwrite_without_force(small_cert, tmp_path, capsys):
    target = tmp_path / "cert.h5"
    shutil.copy(small_cert[0], target)
    digest = _sha(target)
    args = ["simulate", "--t-end", "0.05", "--n-eval", "51", "--out", str(target)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"`--out` {str(target)!r} already exists; use --force" in err and _sha(target) == digest
    assert main(args + ["--force"]) == 0
    assert read_trajectory(target)["status"] == "success"
    # an input is never overwritten, not even with --force
    cfg = tmp_path / "p.toml"
    cfg.write_text("[params]\nk = 40e3\n")
    assert main(["simulate", "--config", str(cfg), "--t-end", "0.05", "--out", str(cfg), "--force"]) == 2
    assert "is the input file" in capsys.readouterr().err and cfg.read_text() == "[params]\nk = 40e3\n"
    same = tmp_path / "same.h5"
    assert main(["simulate", "--t-end", "0.05", "--out", str(same), "--plot", str(same)]) == 2
    assert "the same file" in capsys.readouterr().err and not same.exists()


def test_mc_result_of_another_configuration_needs_force(tmp_path, capsys):
    toml = _toml(tmp_path)
    out = tmp_path / "r.h5"
    assert main(_mc_args(toml, out, seed=1)) == 0
    before = _sha(out)
    capsys.readouterr()
    assert main(_mc_args(toml, out, seed=2)) == 2
    err = capsys.readouterr().err
    assert "holds a run with a different configuration" in err and "--force" in err and _sha(out) == before
    # the same configuration resumes: nothing is recomputed
    assert main(_mc_args(toml, out, "--json", seed=1)) == 0
    assert json.loads(capsys.readouterr().out)["trajectories_per_s"] is None
    # --force discards the other run; the result is exactly that of a fresh run
    assert main(_mc_args(toml, out, "--force", "--json", seed=2)) == 0
    assert json.loads(capsys.readouterr().out)["seed"] == 2
    assert main(_mc_args(toml, tmp_path / "fresh.h5", seed=2)) == 0
    _assert_same_results(out, tmp_path / "fresh.h5")
    fp = json.loads((tmp_path / "r.parts" / "run.json").read_text())["fingerprint"]
    assert _fingerprint(out) == fp
    assert all(_fingerprint(f) == fp for f in (tmp_path / "r.parts" / "chunks").glob("chunk_*.h5"))
    # a file that is not a result of this configuration is not overwritten
    notes = tmp_path / "notes.h5"
    notes.write_text("my notes")
    capsys.readouterr()
    assert main(_mc_args(toml, notes)) == 2
    err = capsys.readouterr().err
    assert f"{notes} already exists and is not an hsim mc result" in err and "--force" in err
    assert notes.read_text() == "my notes"


_HOLD_LOCK = ("import sys, time\nfrom hsim.io import work_lock\nwith work_lock(sys.argv[1]):\n"
              "    print('locked', flush=True)\n    time.sleep(600)\n")


def test_work_directory_lock(tmp_path, capsys):
    from hsim.io import work_lock
    toml = _toml(tmp_path)
    out = tmp_path / "l.h5"
    parts = tmp_path / "l.parts"
    parts.mkdir()
    # held by this process (another run in it)
    with work_lock(parts) as lock:
        assert lock == parts / "lock" and lock.read_text().strip() == str(os.getpid())
        assert main(_mc_args(toml, out)) == 2
        err = capsys.readouterr().err
        assert f"is in use by process {os.getpid()} (lock file {lock})" in err
        assert not (parts / "run.json").exists()
    assert not lock.exists()
    # held by another live process
    child = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(parts)], stdout=subprocess.PIPE, text=True,
                             env=ENV)
    try:
        assert child.stdout.readline().strip() == "locked"
        assert main(_mc_args(toml, out)) == 2
        assert f"is in use by process {child.pid}" in capsys.readouterr().err
    finally:
        child.kill()          # kill -9: the lock file stays behind with the dead owner's PID
        child.wait()
        child.stdout.close()
    assert lock.read_text().strip() == str(child.pid)
    # a lock file naming a live process is respected even without an flock (e.g. another host's tool)
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    try:
        saved = lock.read_text()
        lock.write_text(f"{sleeper.pid}\n")
        assert main(_mc_args(toml, out)) == 2
        assert f"is in use by process {sleeper.pid}" in capsys.readouterr().err
        lock.write_text(saved)
    finally:
        sleeper.kill()
        sleeper.wait()
    # the stale lock of the killed process is taken over
    assert main(_mc_args(toml, out)) == 0
    assert out.exists() and not lock.exists()


def test_chunks_of_another_run_are_never_mixed(tmp_path):
    def cfg(seed):
        return mc.MCConfig(ranges=mc_box(k=(25e3, 35e3)), n=20, seed=seed, chunk=10, n_eval=201, t_end=0.2,
                           store=2, range_spec="k box")

    def stop_after(n):
        def f(i):
            if i == n - 1:
                raise KeyboardInterrupt
        return f

    with pytest.raises(KeyboardInterrupt):
        mc.run(cfg(3), tmp_path / "a.h5", progress=False, on_chunk=stop_after(2))
    with pytest.raises(KeyboardInterrupt):
        mc.run(cfg(4), tmp_path / "b.h5", progress=False, on_chunk=stop_after(1))
    # what two runs with different seeds on one --out did: a seed-3 chunk among the seed-4 ones
    foreign = tmp_path / "b.parts" / "chunks" / "chunk_000001.h5"
    shutil.copy(tmp_path / "a.parts" / "chunks" / "chunk_000001.h5", foreign)
    with pytest.raises(ValueError, match=rf"chunk file {foreign} belongs to another run .*never mixed"):
        mc.run(cfg(4), tmp_path / "b.h5", progress=False)
    assert not (tmp_path / "b.h5").exists()
    mc.run(cfg(4), tmp_path / "b.h5", progress=False, force=True)         # recomputes the foreign chunk
    mc.run(cfg(4), tmp_path / "ref.h5", progress=False)
    _assert_same_results(tmp_path / "b.h5", tmp_path / "ref.h5")
    with pytest.raises(ValueError, match="chunk file .*records no run fingerprint"):
        with h5py.File(foreign, "r+") as fh:
            del fh.attrs["fingerprint"]
        mc.run(cfg(4), tmp_path / "b.h5", progress=False)


def test_override_of_a_box_parameter_is_an_error(tmp_path, capsys):
    ok = _toml(tmp_path, "ok.toml", {"m": (11.0, 13.7), "k": (25e3, 35e3)})
    out = tmp_path / "o.h5"
    assert main(_mc_args(ok, out, "--param", "m=13", n=2)) == 2
    err = capsys.readouterr().err
    assert "--param m=13.0 [kg] overrides a parameter the box" in err and "[11.0, 13.7]" in err
    assert not (tmp_path / "o.parts").exists()
    assert main(["mc", "--ranges", "table3", "--param", "k=1", "--seed", "1", "--out", str(out)]) == 2
    assert "--param k=1.0 [N/m] overrides" in capsys.readouterr().err
    # a parameter the box does not vary is set by --param: simulated and recorded with that value
    assert main(_mc_args(ok, out, "--param", "beta=7e8", n=2)) == 0
    res = mc.load_results(out)
    assert np.all(res["samples"]["beta"] == 7e8) and res["run"]["config"]["base"]["beta"] == 7e8
    assert res["run"]["config"]["ranges"]["beta"] == [7e8, 7e8]
    # the configuration itself refuses a fixed side that is not the base value
    with pytest.raises(ValueError, match=r"range of `m` is the single value 12\.3 \[kg\] but the base value is 13\.0"):
        mc.MCConfig(ranges=mc_box(), base=NOM.replace(m=13.0), seed=1)


@pytest.mark.parametrize("bad, field", [
    (["--n", "-5"], "`n` must be an integer >= 0, got -5"),
    (["--seed", "-1"], "`seed` must be an integer >= 0, got -1"),
    (["--store", "-1"], "`store` must be an integer >= 0, got -1"),
    (["--max-steps", "0"], "`max_steps` must be an integer >= 1, got 0"),
    (["--rtol", "0"], "`rtol` must be a positive finite number, got 0.0"),
    (["--rtol", "1e-300"], "`rtol` must be >= 2.22e-14"),
    (["--rtol", "0.5"], "`rtol` must be < 0.1 [-]"),
])
def test_mc_bad_input_leaves_nothing_behind(bad, field, tmp_path, capsys):
    toml = _toml(tmp_path)
    out = tmp_path / "v.h5"
    assert main(_mc_args(toml, out, *bad, n=2)) == 2
    assert not (tmp_path / "v.parts").exists() and not out.exists()
    assert field in capsys.readouterr().err
    assert main(_mc_args(toml, out, n=2)) == 0          # the corrected command is not blocked


@pytest.mark.parametrize("rtol", ["0.1", "0.5", "2"])
def test_simulate_has_the_same_upper_tolerance_bound(rtol, capsys):
    assert main(["simulate", "--t-end", "0.05", "--rtol", rtol]) == 2
    assert f"`rtol` must be < 0.1 [-] (a relative error of 10 % or more is not a tolerance), got {float(rtol)!r}" \
        in capsys.readouterr().err
    assert main(["simulate", "--t-end", "0.05", "--rtol", "0.09"]) == 0


@pytest.mark.parametrize("bad, field", [
    (["--n", "-5"], "`--n` must be an integer >= 0"),
    (["--seed", "-1"], "`--seed` must be an integer >= 0"),
    (["--workers", "-1"], "`--workers` must be an integer >= 0"),
    (["--time-budget", "nan"], "`--time-budget` must be a positive finite time [s], or none (no budget), got 'nan'"),
    (["--time-budget", "-1"], "`--time-budget` must be a positive finite time [s], or none (no budget), got '-1'"),
    (["--cover-budget", "nan"], "use --time-budget"),                # the old name: a note, then the same rule
    (["--roa-cover", "table5=0.01"], "--roa-cover takes RANGES=STEP"),
    (["--roa-cover", "table4=0.012:0.01:0.5"], "X > STEP [m] and 0 < F < 1 [-]; or 'none'; got 'table4=0.012:0.01:0.5'"),
    (["--roa-cover", "table4=0.012:0.03:1.5"], "got 'table4=0.012:0.03:1.5'"),
    (["--roa-cover", "table4=0.012:0.03"], "got 'table4=0.012:0.03'"),
    (["--roa-cover", "table4=0.012:0.03:nan"], "got 'table4=0.012:0.03:nan'"),
    (["--roa-cover", "table4=0.011", "--roa-cover", "table4=0.0105"], "are the same box in the same region"),
    (["--full-tube-rel", "0"], "--full-tube-rel must be a relative half-width with 0 < R < 1 [-], got 0.0"),
    (["--full-tube-rel", "nan"], "--full-tube-rel must be a relative half-width with 0 < R < 1 [-], got nan"),
    (["--full-tube-defect-split", "5"], "--full-tube-defect-split must be an integer in 1..4"),
    (["--tube-steps", "nan"], "--tube-steps must be finite positive positions x_pd [m], got nan"),
    (["--tube-steps", "0.4"], "--tube-steps: x_pd = 0.4 m must lie inside the stroke"),
])
def test_reproduce_validates_its_arguments_first(bad, field, tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["reproduce", "--out-dir", str(out), "--no-progress", *bad]) == 2
    assert not out.exists()             # nothing ran (the audit would have created the directory)
    assert field in capsys.readouterr().err


def test_reproduce_out_dir_must_be_a_directory(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["reproduce", "--out-dir", str(f)]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err and f.read_text() == "x"


def test_failed_trajectories_exit_1_and_say_why(tmp_path, capsys):
    toml = _toml(tmp_path)
    out = tmp_path / "f.h5"
    assert main(_mc_args(toml, out, "--max-steps", "20", "--json", n=2)) == 1
    cap = capsys.readouterr()
    res = json.loads(cap.out)
    m = res["n_trajectories"]
    assert m == 12 and res["n_failed"] == m and res["failed"] == {"max-steps": m}
    assert res["verdicts"]["failed"] == m and res["verdicts"]["uncertified"] == 0
    assert f"FAILED: {m} of {m} trajectories did not reach t_end = 0.2 s because the integration failed " \
           f"(max-steps {m})" in cap.err
    # the verdict of a trajectory no certificate covers is 'failed' when its integration failed
    r = mc.simulate_checked({"k": [30e3, 30e3]}, 0.02, max_steps=20, n_eval=101, t_end=0.1)
    assert np.all(r["verdict"] == mc.V_FAILED)
    r = mc.simulate_checked({"k": [30e3]}, 0.02, n_eval=101, t_end=0.1)
    assert r["verdict"][0] == mc.V_UNCERT


def test_file_errors_exit_2_with_the_path(tmp_path, capsys, monkeypatch):
    toml = _toml(tmp_path)
    out = tmp_path / "e.h5"
    missing = tmp_path / "nope.h5"
    broken = tmp_path / "broken.h5"
    broken.write_bytes(b"this is not an HDF5 file")
    adir = tmp_path / "adir"
    adir.mkdir()
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where a directory is needed")
    cases = [
        _mc_args(toml, out, "--cert", missing),
        _mc_args(toml, out, "--cert", broken),
        _mc_args(toml, out, "--cert", adir),
        ["simulate", "--config", str(adir), "--t-end", "0.05"],
        _mc_args(toml, blocker / "sub" / "x.h5", n=2),
        ["simulate", "--t-end", "0.05", "--out", str(blocker / "t.h5")],
        ["mc", "--ranges", str(adir / "r.toml"), "--seed", "1", "--out", str(out)],
    ]
    for args, path in zip(cases, [missing, broken, adir, adir, blocker, blocker, adir]):
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert "error: " in err and str(path) in err and "Traceback" not in err
        assert main(args + ["--json"]) == 2
        assert str(path) in json.loads(capsys.readouterr().out)["error"]
    assert not (tmp_path / "e.parts").exists()

    def no_memory(*a, **k):
        raise MemoryError()

    monkeypatch.setattr(mc, "run", no_memory)
    assert main(_mc_args(toml, out, n=2)) == 2
    assert "not enough memory for this run" in capsys.readouterr().err


def test_written_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        for mask, mode in ((0o022, 0o644), (0o077, 0o600), (0o002, 0o664)):
            os.umask(mask)
            p = tmp_path / f"u{mask:03o}.h5"
            with atomic_h5(p) as fh:
                fh["x"] = [1.0]
            assert stat.S_IMODE(p.stat().st_mode) == mode
        os.umask(0o022)
        assert main(["simulate", "--t-end", "0.05", "--n-eval", "51", "--out", str(tmp_path / "s.h5")]) == 0
        assert stat.S_IMODE((tmp_path / "s.h5").stat().st_mode) == 0o644
    finally:
        os.umask(old)


def test_stale_temporary_files_are_removed(tmp_path):
    from hsim.io import remove_stale_temps
    dead = _dead_pid()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    try:
        stale = tmp_path / f".x.h5.{dead}.abc123.tmp"            # a writer killed before its rename
        nested = tmp_path / f"..x.h5.{dead}.def456.tmp"           # the same for a temporary of a temporary
        alive = tmp_path / f".x.h5.{live.pid}.ghi789.tmp"         # a writer still at work
        mine = tmp_path / f".x.h5.{os.getpid()}.jkl000.tmp"       # this process (another thread may write it)
        other = tmp_path / f".y.h5.{dead}.mno111.tmp"             # another target
        junk = tmp_path / ".x.h5.notapid.tmp"
        for f in (stale, nested, alive, mine, other, junk):
            f.write_bytes(b"partial")
        with atomic_h5(tmp_path / "x.h5") as fh:
            fh["x"] = [1.0]
        assert not stale.exists() and not nested.exists()
        assert alive.exists() and mine.exists() and other.exists() and junk.exists()
        assert remove_stale_temps(tmp_path / "y.h5") == [other] and not other.exists()
    finally:
        live.kill()
        live.wait()
    # the next hsim mc run removes what a killed final write left next to its result
    toml = _toml(tmp_path)
    leftover = tmp_path / f".m.h5.{dead}.zzz999.tmp"
    leftover.write_bytes(b"half a result")
    assert main(_mc_args(toml, tmp_path / "m.h5", n=2)) == 0
    assert not leftover.exists()


# ---- SIGINT: resume message, JSON, exit 130, identical resumed results ------------------------

_BLOCK_AFTER = r'''
import importlib, runpy, signal, sys, time
# a background job of a non-interactive shell starts with SIGINT ignored: restore Python's handler
signal.signal(signal.SIGINT, signal.default_int_handler)
cli, module, func, cond, marker = sys.argv[1:6]
mod = importlib.import_module(module)
orig = getattr(mod, func)
def blocking(*a, **k):
    r = orig(*a, **k)
    if eval(cond, {"a": a, "mod": mod}):
        open(marker, "w").close()
        # until the test's SIGINT, in short sleeps: a SIGINT that lands after the interpreter's last signal
        # check but before one long sleep's system call starts would not interrupt it (600 s)
        for _ in range(6000):
            time.sleep(0.1)
    return r
setattr(mod, func, blocking)
sys.argv = [cli] + sys.argv[6:]
runpy.run_module(cli, run_name="__main__")
'''


def _interrupt_after(tmp_path, cli, module, func, cond, args):
    """Run ``python -m cli args`` in a child (its own session) that blocks after ``module.func`` wrote something
    satisfying ``cond``; then send SIGINT to its process group, as Ctrl-C in a terminal does (Dask worker
    processes included). Returns (returncode, stdout, stderr)."""
    marker = tmp_path / "written.marker"
    proc = subprocess.Popen([sys.executable, "-c", _BLOCK_AFTER, cli, module, func, cond, str(marker), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=tmp_path,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while not marker.exists():
            if proc.poll() is not None:
                out, err = proc.communicate()
                pytest.fail(f"the child ended before writing (rc {proc.returncode}): {err[-2000:]}")
            if time.monotonic() > deadline:
                pytest.fail("the child wrote nothing within 300 s")
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


@pytest.mark.parametrize("workers", [0, 2])
def test_sigint_hsim_mc_json_then_resume(workers, tmp_path, capsys):
    toml = _toml(tmp_path)
    out = tmp_path / "i.h5"
    args = _mc_args(toml, out, "--json", *(["--workers", workers] if workers else []))
    rc, stdout, stderr = _interrupt_after(tmp_path, "hsim_certify.cli.hsim", "hsim.ensemble.files", "write_chunk", "True", args)
    assert rc == 130, stderr
    res = json.loads(stdout)
    assert res["status"] == "interrupted" and res["command"] == "mc" and res["out"] == str(out)
    assert f"interrupted: finished chunks are kept; run the same command again to resume ({out})" in stderr
    for noise in ("Traceback", "still alive", "killing", "already in use"):
        assert noise not in stderr
    parts = tmp_path / "i.parts"
    assert len(list((parts / "chunks").glob("chunk_*.h5"))) >= 1 and not out.exists()
    assert not (parts / "lock").exists()
    # the same command resumes; the result equals an uninterrupted run
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["n_trajectories"] == 66
    assert main(_mc_args(toml, tmp_path / "ref.h5")) == 0
    _assert_same_results(out, tmp_path / "ref.h5")


def test_sigint_certify_cover_json_then_resume(tmp_path):
    import certify
    from certify import cover
    from hsim_certify.cli.certify import main as certify_main
    toml = tmp_path / "s.toml"
    toml.write_text("[ranges]\n" + "".join(f"{k} = [{v[0]!r}, {v[1]!r}]\n" for k, v in COVER_SMALL.items())
                    + "[run]\np_coords = []\nmin_width = 0.125\ndecay_steps = 0\n")
    out = tmp_path / "cov.h5"
    args = ["cover", "--config", str(toml), "--out", str(out), "--workers", "0", "--no-plot", "--no-progress",
            "--time-budget", "0", "--json"]
    finished = "any(int(s) != mod.STATUS_CODES['pending'] for s in a[0].box_status)"
    rc, stdout, stderr = _interrupt_after(tmp_path, "hsim_certify.cli.certify", "certify.cover.store", "write_cover",
                                          finished, args)
    assert rc == 130, stderr
    res = json.loads(stdout)
    assert res["status"] == "interrupted" and res["command"] == "cover" and res["out"] == str(out)
    assert "run the same command again to resume" in stderr and "Traceback" not in stderr
    part = certify.load(out)
    assert part.counts["pending"] >= 1 and not part.extra["complete"]
    assert certify_main(args) == 0
    ref = tmp_path / "ref.h5"
    cover.run_cover(cover.CoverConfig.make(COVER_SMALL, p_coords=(), min_width=1 / 8, decay_steps=0), ref,
                    workers=0, progress=False)

    def tree(path):
        return [(nd.id, nd.status, None if nd.P0 is None else nd.P0.tobytes()) for nd in certify.load(path).nodes]

    assert tree(out) == tree(ref)


# ---- Dask hygiene ---------------------------------------------------------------------------

def test_local_client_is_quiet_single_threaded_and_closes():
    import socket
    from hsim.parallel import local_client
    sock = socket.socket()
    try:
        sock.bind(("127.0.0.1", 8787))        # a "cluster already running": its port is taken
    except OSError:
        pass                                  # already taken by someone else: the same situation
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with local_client(2) as client:
                assert list(client.nthreads().values()) == [1, 1]
                assert client.scheduler_info()["services"].get("dashboard") != 8787
                assert client.submit(operator.add, 1, 2).result() == 3
                cluster = client.cluster
                with local_client(scheduler=client.scheduler.address) as other:
                    assert other.submit(operator.mul, 2, 3).result() == 6
                assert other.status == "closed"
                assert client.submit(operator.add, 2, 2).result() == 4     # our cluster is still up
        assert client.status == "closed" and cluster.status.name == "closed"
        assert not [w for w in caught if "already in use" in str(w.message)]
    finally:
        sock.close()
    with pytest.raises(ValueError, match=r"`workers` must be an integer >= 1 \[worker processes\], got 0"):
        with local_client(0):
            pass


_BUSY_AT_EXIT = r'''
import logging, sys, time
from pathlib import Path
from hsim.parallel import local_client

def task(path):
    import time
    time.sleep(5.0)                      # longer than the nanny's 4 s before it kills a worker
    Path(path).write_text("finished")

def busy(dask_worker):
    return len(dask_worker.state.all_running_tasks)

if __name__ == "__main__":
    try:
        with local_client(1, silence_logs=logging.WARNING) as client:
            fut = client.submit(task, sys.argv[1], pure=False)
            while not any(client.run(busy).values()):
                time.sleep(0.02)
            raise KeyboardInterrupt       # Ctrl-C while the worker runs the task
    except KeyboardInterrupt:
        print("closed", flush=True)
'''


def test_local_client_lets_a_busy_worker_finish_instead_of_killing_it(tmp_path):
    script = tmp_path / "busy.py"
    script.write_text(_BUSY_AT_EXIT)
    done = tmp_path / "task.done"
    r = subprocess.run([sys.executable, str(script), str(done)], capture_output=True, text=True, env=ENV,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "closed", r.stderr
    assert done.read_text() == "finished"            # the worker was not killed mid-task
    assert "still alive" not in r.stderr and "killing" not in r.stderr and "already in use" not in r.stderr
