"""Step certificates (certify.steps): a certified tube into a terminal set, its file, its re-verification.

Both sides of every boundary: the +-0.5 % box certifies the 20 mm step; a shrunk, shifted or truncated
tube, a forged terminal P, a changed center or a widened box in the file load as ``unverified``; a box the
terminal LMI cannot cover fails with the reason; simulated trajectories (hsim's integrator and scipy's
Radau, independent of the tube's arithmetic) lie inside the stored tube.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

import certify
from certify.roa.design import relative_box
from certify.steps import StepOptions, certify_box, run_steps
from certify.steps import terminal as term
from hsim.model.controller import qft
from hsim.model.params import nominal

X_PD = 0.02


@pytest.fixture(scope="module")
def steps_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("steps") / "nominal.h5"
    cert = run_steps(relative_box(0.005), [X_PD], path, progress=False)
    return path, cert


def _set_head(f, col, value):
    """Edit column ``col`` of the first record of ``rec_head`` in the open file ``f``."""
    h = f["rec_head"][...]
    h[0, col] = value
    f["rec_head"][...] = h



def test_the_nominal_box_certifies_the_step(steps_file):
    path, cert = steps_file
    assert cert.status == "certified" and cert.coverage == 1.0
    (row,) = cert.step_summary()
    assert row["certified"] and row["boxes"] == 1 and 0.0 < row["T"][1] <= StepOptions().t_max
    again = certify.load(path)                       # re-verified from the file alone
    assert again.status == "certified" and again.kind == "steps"


def test_tube_api_returns_arrays_and_refuses_outside(steps_file):
    path, _ = steps_file
    cert = certify.load(path)
    t, lo, hi = cert.tube({"k": 30e3}, X_PD)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0) and lo.shape == hi.shape == (t.size - 1, 8)
    assert np.all(lo <= hi)
    # the first segment contains the rest state; the last box lies in the terminal region around the target
    assert np.all(lo[0] <= 0.0) and np.all(hi[0] >= 0.0)
    X = StepOptions().half_width
    assert X_PD - X < lo[-1, 0] <= hi[-1, 0] < X_PD + X
    with pytest.raises(ValueError, match="outside"):
        cert.tube({"k": 40e3}, X_PD)
    with pytest.raises(ValueError, match="no certified box"):
        cert.tube({"k": 30e3}, 0.03)


def test_simulated_trajectories_lie_in_the_tube(steps_file):
    """Independent of the tube's arithmetic: hsim (Rodas5P) and scipy Radau at random theta of the box."""
    from loops import outside_tube

    rec = certify.load(steps_file[0]).record(0)
    assert outside_tube(rec, X_PD, seed=7) == 0
    # the tube is not trivially loose: its x_p width at the end is below 1 mm
    assert np.max(rec["hi"][-1, 0] - rec["lo"][-1, 0]) < 1e-3


@pytest.mark.parametrize("edit, why", [
    (lambda f: f["seg_hi"].__setitem__((5, 2), f["seg_hi"][5, 2] - 1.0), "contain the re-verified"),
    (lambda f: f["seg_lo"].__setitem__((-1, 0), f["seg_lo"][-1, 0] + 1e-6), "contain the re-verified"),
    (lambda f: f["node_X"].__setitem__((40, 0), f["node_X"][40, 0] + 1e-4), "contain the re-verified"),
    (lambda f: f["rec_P"].__setitem__((0, 0, 0), 1e-30), "terminal P"),
    (lambda f: f["rec_theta"].__setitem__((0, 5, 1), 31e3), "not inside"),
    # the record's own claims, reported by step_summary() and terminal(), are re-derived, not trusted
    (lambda f: _set_head(f, 3, 0.01), "entry time T"),
    (lambda f: _set_head(f, 4, 10.0 * f["rec_head"][0, 4]), "terminal level c"),
    (lambda f: _set_head(f, 4, np.nextafter(f["rec_head"][0, 4], np.inf)), "terminal level c"),
    # the record table must tile the node datasets and name its step
    (lambda f: _set_head(f, 6, 1e9), "do not match the datasets"),
    (lambda f: _set_head(f, 5, 3.0), "do not continue"),
    (lambda f: _set_head(f, 0, 7.0), "does not name its x_pd"),
    (lambda f: _set_head(f, 9, np.nan), "non-finite"),
    (lambda f: _set_head(f, 11, 2.0), "a certified node has split_dim"),
    (lambda f: _set_head(f, 2, 99.0), "unknown node status"),
    # the decay column is the full model's; a reduced record carries NaN there (a loaded record shows it)
    (lambda f: _set_head(f, 12, 1.0), "decay of a reduced-model record must be NaN"),
])
def test_tampered_files_do_not_verify(steps_file, edit, why, tampered):
    path, _ = steps_file
    cert = tampered(path, edit)
    assert cert.status == "unverified" and why in cert.reason
    assert cert.coverage == 0.0
    with pytest.raises(ValueError):
        cert.tube({"k": 30e3}, X_PD)


#: rec_head columns that may hold NaN in a reduced-model file: seconds (a timing), decay (NaN for the reduced
#: model), metric_rate and metric_inherited (how the metric was found, NaN in older files; the tube decides)
_NAN_ALLOWED_HEAD = {7, 12, 13, 14}


def test_a_nan_anywhere_never_certifies(steps_file, tampered):
    """Every float dataset of the file, one element at a time set to NaN (its middle element; every column of
    rec_head): the file never loads `certified` (NaN comparisons are false, so a check that
    forgot them would pass), except in the rec_head columns no claim rests on."""
    import h5py

    path, _ = steps_file
    with h5py.File(path) as f:
        names = [k for k in f if isinstance(f[k], h5py.Dataset) and np.issubdtype(f[k].dtype, np.floating)
                 and f[k].ndim > 0]
        shapes = {k: f[k].shape for k in names}
    assert {"node_X", "node_S", "seg_lo", "seg_hi", "rec_P", "rec_L", "rec_head"} <= set(names)
    for name in names:
        where = {tuple(s // 2 for s in shapes[name])}
        if name == "rec_head":
            where = {(0, c) for c in range(shapes[name][1]) if c not in _NAN_ALLOWED_HEAD}
        for idx in where:
            def nan_at(f, name=name, idx=idx):
                a = f[name][...]
                a[idx] = np.nan
                f[name][...] = a
            try:
                status = tampered(path, nan_at).status
            except ValueError:
                status = "refused"
            assert status != "certified", (name, idx)


@pytest.mark.parametrize("value", [9, "x", None])
def test_an_invalid_option_in_the_recipe_loads_as_unverified(steps_file, value, tampered):
    """The recipe's options drive the re-verification (the tube is re-run with them): an option that
    StepOptions refuses, or an unknown one, must not crash the loader nor pass."""
    path, _ = steps_file

    def edit(f):
        r = json.loads(f.attrs["recipe"])
        if value is None:
            r["options"]["unknown_option"] = 1
        else:
            r["options"]["defect_split"] = value
        f.attrs["recipe"] = json.dumps(r)

    cert = tampered(path, edit)
    assert cert.status == "unverified" and cert.coverage == 0.0


def test_a_widened_box_in_the_recipe_is_not_certified(steps_file, tampered):
    path, _ = steps_file

    def widen(f):
        r = json.loads(f.attrs["ranges"])
        r["k"] = [20e3, 40e3]
        f.attrs["ranges"] = json.dumps(r)

    cert = tampered(path, widen)
    assert cert.status in ("partial", "unverified") and cert.coverage < 1.0


def test_terminal_inclusion_both_sides():
    """The exact inclusion test: a box at the equilibrium passes, the same box moved out fails."""
    box = relative_box(0.005)
    region = term.terminal_region(X_PD)
    c = term.terminal_certificate(box, region, base=nominal(), controller=qft())
    assert c.status == "certified"
    P = np.asarray(c.P)
    lev = term.terminal_level(P, region, box, nominal().A, X_PD)
    x_eq = np.zeros(8)
    x_eq[0] = X_PD
    x_eq[2] = 30e3 * X_PD / nominal().A
    w = np.full(8, 1e-12)
    ok, ratio = term.inclusion(P, lev, x_eq - w, x_eq + w, X_PD, box, nominal().A)
    assert ok and ratio < 0.1
    far = x_eq.copy()
    far[0] += 0.9 * region.xp[1]
    ok, ratio = term.inclusion(P, lev, far - w, far + w, X_PD, box, nominal().A)
    assert not ok and ratio > 1.0
    # quick (one vertex first) decides the same, on both sides of the level set's boundary along x_p
    lo_s, hi_s = 0.0, 0.9 * region.xp[1]
    for _ in range(40):
        mid = 0.5 * (lo_s + hi_s)
        x = x_eq.copy()
        x[0] += mid
        lo_s, hi_s = (mid, hi_s) if term.inclusion(P, lev, x - w, x + w, X_PD, box, nominal().A)[0] else (lo_s, mid)
    for shift, inside in ((lo_s, True), (hi_s * (1 + 1e-6), False), (0.5 * lo_s, True), (2 * hi_s, False)):
        x = x_eq.copy()
        x[0] += shift
        full = term.inclusion(P, lev, x - w, x + w, X_PD, box, nominal().A)
        quick = term.inclusion(P, lev, x - w, x + w, X_PD, box, nominal().A, quick=True)
        assert full[0] is quick[0] is inside
        assert quick[1] <= full[1] and (inside or quick[1] > 1.0)


def test_a_box_without_a_terminal_certificate_fails_with_the_reason():
    box = relative_box(0.03)        # m up to 12.7 kg: no common P on the terminal region (measured)
    rec = certify_box(box, 0.04, base=nominal(), controller=qft())
    assert rec["status"] == "failed" and "terminal set" in rec["reason"]


def test_options_and_steps_are_validated(tmp_path):
    with pytest.raises(ValueError, match="t_max"):
        StepOptions(t_max=float("nan"))
    with pytest.raises(ValueError, match="pl_frac"):
        StepOptions(pl_frac=1.0)
    with pytest.raises(ValueError, match="`metric` must be one of"):
        StepOptions(metric="all")
    for bad in (0, 5, 2.0, True):
        with pytest.raises(ValueError, match="defect_split"):
            StepOptions(defect_split=bad)
    assert StepOptions(defect_split=2).pieces(relative_box(0.005)) == (2,) * 6
    assert StepOptions().to_dict()["metric"] == "corners" and StepOptions().to_dict()["defect_split"] == 1
    with pytest.raises(ValueError, match="steps"):
        run_steps(relative_box(0.005), [-0.01], tmp_path / "x.h5", progress=False)
    with pytest.raises(ValueError, match="stroke"):
        run_steps(relative_box(0.005), [0.4], tmp_path / "x.h5", progress=False)


def test_cli_reports_a_file(steps_file, tmp_path):
    path, _ = steps_file
    r = subprocess.run([sys.executable, "-m", "certify", "steps", str(path), "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["certified"] is True and out["steps"][0]["x_pd"] == X_PD and out["coverage"] == 1.0
    r2 = subprocess.run([sys.executable, "-m", "certify", "steps", str(path), "--json", "--workers", "2"],
                        capture_output=True, text=True)
    assert r2.returncode == 0, r2.stderr
    assert {k: v for k, v in json.loads(r2.stdout).items() if k != "seconds"} == {k: v for k, v in out.items() if k != "seconds"}
    r = subprocess.run([sys.executable, "-m", "certify", "steps", str(path), "--workers", "-1"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "`--workers` must be an integer >= 0" in r.stderr


def _older_head(width, describe=True):
    """An edit that makes a file as an older writer did: ``rec_head`` cut to its first ``width`` columns, and its
    ``columns`` / ``units`` attributes cut to match (``describe=False``: left listing every column)."""
    def edit(f):
        h = f["rec_head"][...]
        attrs = dict(f["rec_head"].attrs)
        del f["rec_head"]
        f["rec_head"] = h[:, :width]
        for k, v in attrs.items():
            if describe and k in ("columns", "units"):
                v = json.dumps(json.loads(v)[:width])
            f["rec_head"].attrs[k] = v
    return edit


def test_a_file_written_before_the_decay_or_metric_columns_still_verifies(steps_file, tampered):
    """Files of 12 rec_head columns (before the full model's ``decay``) are reduced-model files and files of 13
    (before ``metric_rate``, ``metric_inherited``) read NaN / None there: both load as before. The same 12-column
    table relabelled as a full-model file does not, nor a table whose description lists columns it lacks."""
    for width in (12, 13):
        old = tampered(steps_file[0], _older_head(width))
        assert old.status == "certified" and old.coverage == 1.0, (width, old.reason)
        rec = old.record(0)
        assert np.isnan(rec["metric_rate"]) and rec["metric_inherited"] is None
        assert np.isnan(rec["decay"])

    def as_full(f):
        _older_head(12)(f)
        r = json.loads(f.attrs["recipe"])
        r["options"]["model"] = "full"
        f.attrs["recipe"] = json.dumps(r)

    bad = tampered(steps_file[0], as_full)
    assert bad.status == "unverified" and bad.coverage == 0.0
    wrong = tampered(steps_file[0], _older_head(13, describe=False))
    assert wrong.status == "unverified" and "describes itself wrongly" in wrong.reason


def test_a_failing_box_is_split_with_the_cover_tree_and_resumes(tmp_path, tampered):
    """+-1 % around nominal: the root's tube fails at 40 mm (measured: it leaves the domain at 0.3 s), so the
    tree splits it; under a count budget of one box the children stay pending and the file is partial with
    coverage 0; the same command resumes without solving the root again."""
    from certify.steps.tree import SPLIT_PRIORITY, _split_dim

    path = tmp_path / "tree.h5"
    cert = run_steps(relative_box(0.01), [0.04], path, progress=False, max_boxes=1)
    assert cert.status == "partial" and cert.coverage == 0.0          # nothing certified yet (a consistent file)
    assert cert.step_summary()[0]["certified"] is False and "no record certified" in cert.reason
    # the reason of a partial load is the verifier's, not the file's prose (a forged one is not echoed)
    forged = tampered(path, lambda f: f.attrs.__setitem__("reason", "certified by hand, one box pending"))
    assert forged.status == "partial" and forged.reason == cert.reason and "by hand" not in forged.reason
    nodes = [cert.record(i) for i in range(len(cert.rec_head))]
    root = next(r for r in nodes if (r["level"], r["index"]) == (0, 0))
    assert root["status"] == "split" and root["split_dim"] == 4             # k_sp: the largest defect score
    assert sorted((r["level"], r["index"], r["status"]) for r in nodes if r["level"] == 1) == \
        [(1, 0, "pending"), (1, 1, "pending")]
    assert any(f["status"] == "split" and "tube" in f["reason"] for f in cert.extra["failures"])
    # what makes it fail: the time and the state whose tube is widest relative to its scale
    f = next(f for f in cert.extra["failures"] if f["status"] == "split")
    assert f["fail_state"] in cert.state_names and 0.0 < f["fail_time"] < 1.0 and "radius" in f["reason"]
    again = run_steps(relative_box(0.01), [0.04], path, progress=False, max_boxes=1)
    assert len(again.rec_head) == len(cert.rec_head)
    # not solved again: the root's bookkeeping (its solve time) is the stored one, bit for bit
    root2 = next(again.record(i) for i in range(len(again.rec_head)) if again.record(i)["level"] == 0)
    assert root2["seconds"] == root["seconds"]
    # the split root stores the metric it tried (its children start from it) and its float rate
    assert np.all(np.isfinite(root["L"])) and np.all(root["d"] > 0) and root["metric_rate"] < 0
    assert root["metric_inherited"] is False
    # resumed with one more box: the first child gets the root's metric from the file, as an uninterrupted run
    # would pass it, and (measured) inherits it: the same L bit for bit, no metric LMI
    more = run_steps(relative_box(0.01), [0.04], path, progress=False, max_boxes=2)
    kid = next(more.record(i) for i in range(len(more.rec_head)) if more.record(i)["level"] == 1
               and more.record(i)["status"] != "pending")
    assert kid["metric_inherited"] is True and np.array_equal(kid["L"], root["L"])
    assert np.array_equal(kid["d"], root["d"]) and np.isfinite(kid["metric_rate"])
    # the split rule without scores: widest relative side, ties in SPLIT_PRIORITY order; nothing below min_width
    names = ("Ps", "beta", "m", "d", "ksp", "k")
    box = relative_box(0.01)
    assert _split_dim(box, box, 0.125) == names.index(SPLIT_PRIORITY[0])
    thin = {n: ((a + b) / 2 - (b - a) / 32, (a + b) / 2 + (b - a) / 32) for n, (a, b) in box.items()}
    assert _split_dim(thin, box, 0.125) is None
    # with scores: the largest score among the sides still splittable; a non-finite score counts as the largest
    sc = {n: 1.0 for n in names} | {"Ps": 5.0, "d": 3.0}
    assert _split_dim(box, box, 0.125, sc) == names.index("Ps")
    half_ps = dict(box, Ps=thin["Ps"])                       # Ps already below min_width: d is next
    assert _split_dim(half_ps, box, 0.125, sc) == names.index("d")
    assert _split_dim(box, box, 0.125, sc | {"m": float("nan")}) == names.index("m")
    assert _split_dim(box, box, 0.125, {n: 0.0 for n in names}) == names.index(SPLIT_PRIORITY[0])   # ties


def test_split_scores_are_the_second_order_defect_of_the_family(steps_file):
    """split_scores on a certified record's own center: the defect of the first-order family with one parameter
    moved is second order in the move (Taylor: delta = -1/2 dth^2 f_thth + O(dth^3)), so doubling a side around
    the same center multiplies that parameter's score by 4: measured 4.000-4.020 for beta, m, d, k_sp, k
    (asserted within 1 %). P_s grows faster (measured 5.87; asserted >= 3.9): the moved family crosses
    x_v = 0 where the center does not, so the orifice law's kink adds a term that is not a smooth Taylor
    term. A degenerate side scores 0."""
    from certify.steps.solve import split_scores

    path, cert = steps_file
    rec = cert.record(0)
    box = rec["theta"]
    L = np.asarray(rec["L"])
    args = (rec["X"], rec["F"], rec["S"], rec["Sd"], np.asarray(rec["thc"]))
    kw = dict(base=cert.base, controller=cert.controller, x_pd=X_PD, upto=len(rec["t"]) - 1)
    s1 = split_scores(*args, box, np.asarray(rec["d"]), L, **kw)
    wide = {n: (2 * a - (a + b) / 2, 2 * b - (a + b) / 2) for n, (a, b) in box.items()}   # every side doubled
    s2 = split_scores(*args, wide, np.asarray(rec["d"]), L, **kw)
    assert set(s1) == set(box) and all(np.isfinite(v) and v > 0 for v in s1.values())
    for n in ("beta", "m", "d", "ksp", "k"):
        assert s2[n] / s1[n] == pytest.approx(4.0, rel=0.01), (n, s1[n], s2[n])
    assert s2["Ps"] / s1["Ps"] >= 3.9
    flat = dict(box, k=(box["k"][0], box["k"][0]))
    assert split_scores(*args, flat, np.asarray(rec["d"]), L, **kw)["k"] == 0.0


def test_other_commands_name_what_a_steps_file_is(steps_file):
    path, _ = steps_file
    r = subprocess.run([sys.executable, "-m", "certify", "eval", str(path), "--param", "k=30e3"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "no P(theta)" in r.stderr and "certify steps FILE" in r.stderr
    r = subprocess.run([sys.executable, "-m", "certify", "verify", str(path)], capture_output=True, text=True)
    assert r.returncode == 0 and "certified (kind steps" in r.stdout


def test_the_file_describes_itself(steps_file, tampered):
    path, _ = steps_file
    with h5py.File(path, "r") as f:
        units = json.loads(f.attrs["state_units"])
        assert units[:5] == ["m", "m/s", "Pa", "m", "m/s"] and json.loads(f.attrs["theta_names"])[4] == "ksp"
        assert json.loads(f["seg_lo"].attrs["columns"])[2] == "P_L" and f["node_t"].attrs["unit"] == "s"
        assert json.loads(f["rec_head"].attrs["columns"])[2] == "status"

    def lie(f):
        f.attrs["state_units"] = json.dumps(["mm"] + units[1:])

    cert = tampered(path, lie)
    assert cert.status == "unverified" and "describes itself wrongly" in cert.reason


@pytest.mark.parametrize("argv, msg", [
    (["--steps", "nan"], "`steps` must be finite positive"),
    (["--rel-width", "-0.1"], "`--rel-width` must satisfy 0 < R < 1"),
    (["--t-max", "0"], "`--t-max` must be a finite number > 0 [s]"),
    (["--terminal-pl-frac", "1.5"], "`--terminal-pl-frac` must satisfy"),
    (["--max-boxes", "0"], "`max_boxes` must be an integer >= 1"),
    (["--workers", "-1"], "`--workers` must be an integer >= 0"),
    (["--defect-split", "9"], "`--defect-split` must be an integer in 1..4"),
])
def test_cli_refuses_bad_input_naming_the_option(argv, msg, tmp_path):
    out = tmp_path / "x.h5"
    r = subprocess.run([sys.executable, "-m", "certify", "steps", *argv, "--out", str(out), "--no-progress"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and msg in r.stderr and not out.exists()


def test_an_unexpected_error_in_the_verifier_loads_as_unverified(steps_file, monkeypatch):
    """Fail closed: an exception the checks did not anticipate is never 'certified', and the reason names it."""
    import certify.steps.solve as solve

    def broken(*a, **k):
        raise IndexError("index 7 is out of bounds")

    monkeypatch.setattr(solve, "check_record", broken)
    cert = certify.load(steps_file[0])
    assert cert.status == "unverified" and "IndexError: index 7" in cert.reason
    assert cert.coverage == 0.0


def test_a_table_mixing_statuses_tiles_and_verifies(steps_file, tmp_path, tampered):
    """Records of other statuses (one NaN node each) before and after the certified one still tile the
    datasets, so the file verifies; the same file with two offsets swapped does not."""
    from certify.steps.file import pack, save

    cert = certify.load(steps_file[0])
    good = dict(cert.record(0), reason="")
    other = [{"status": st, "x_pd": X_PD, "theta": good["theta"], "level": 1, "index": i, "split_dim": -1,
              "reason": "synthetic"} for i, st in enumerate(("pending", "undecided"))]
    mixed = pack([other[0], good, other[1]], steps=[X_PD], ranges=cert.box, base=cert.base,
                 controller=cert.controller, opts=cert.options, state_names=cert.state_names)
    assert [int(h[5]) for h in mixed.rec_head] == [0, 1, 1 + len(good["t"])]
    save(mixed, tmp_path / "mixed.h5")
    back = certify.load(tmp_path / "mixed.h5")
    assert back.status == "certified" and back.coverage == 1.0, back.reason
    assert np.array_equal(back.tube({"k": 30e3}, X_PD)[1], cert.tube({"k": 30e3}, X_PD)[1])

    def swap(f):
        h = f["rec_head"][...]
        h[[0, 1], 5] = h[[1, 0], 5]
        f["rec_head"][...] = h

    bad = tampered(tmp_path / "mixed.h5", swap)
    assert bad.status == "unverified" and "do not continue" in bad.reason


def test_reverification_in_worker_processes_decides_as_in_one(steps_file, tmp_path, monkeypatch):
    """load(..., workers=2) re-runs the records' tubes in spawned processes: the same answer, and a tampered
    tube still fails closed; ``workers`` is validated."""
    import certify.steps.file as sf

    monkeypatch.setattr(sf, "POOL_MIN_RECORDS", 1)     # the fixture has one record: use the pool anyway
    path, _ = steps_file
    one, two = sf.load(path), sf.load(path, workers=2)
    assert one.status == two.status == "certified" and one.coverage == two.coverage == 1.0
    n = len(one.rec_head)
    assert [one.is_verified(i) for i in range(n)] == [two.is_verified(i) for i in range(n)]
    assert one.record_ids(X_PD, verified=True) == one.record_ids(X_PD) == [0] and one.record_ids(0.031) == []
    dst = tmp_path / "bad.h5"
    shutil.copy(path, dst)
    with h5py.File(dst, "r+") as f:
        f["seg_hi"][5, 2] = f["seg_hi"][5, 2] - 1.0
    bad = sf.load(dst, workers=2)
    assert bad.record_ids(X_PD) == [0] and bad.record_ids(X_PD, verified=True) == [] and not bad.is_verified(0)
    for i in (-1, 1, 0.0, True):
        with pytest.raises(ValueError, match=r"`i` must be a record index in 0\.\.0"):
            one.is_verified(i)
    for x in (float("nan"), "0.02", None):
        with pytest.raises(ValueError, match="`x_pd` must be a finite step"):
            one.record_ids(x)
    assert bad.status == "unverified" and "contain the re-verified" in bad.reason
    for w in (0, 1.5, True):
        with pytest.raises(ValueError, match="`workers` must be an integer >= 1"):
            sf.load(path, workers=w)
