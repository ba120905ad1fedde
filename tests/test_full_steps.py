"""The full model (Eq. 52) in ``certify steps``: a steps file of ``model = "full"``, its re-verification on load,
its tube API in the model's state order, and tampering.

Both sides of every boundary: the +-0.25 % box certifies the 20 mm step and the file re-verifies from itself;
independent scipy Radau trajectories of Eq. 52 lie in the stored boxes (P_1, P_2); an edited tube, center, metric,
terminal P, decay rate, level or entry time, a recipe switched to the reduced model, and a start off the rest state
load as ``unverified``; a tube stopped before the terminal set is not certified, and its box is split.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from loops import add_edit, full_radau_outside, head_edit, options_edit

from certify.roa.design import relative_box
from certify.steps import StepOptions, run_steps
from certify.steps import terminal as term
from certify.steps.full import check_full_record
from certify.tube.full import model_order_boxes
from certify.tube import engine as E
from hsim.model import closed_loop as cl
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, nominal

X_PD = 0.02
BASE, CTRL = nominal(), qft()
OPTS = StepOptions(model="full")


@pytest.fixture(scope="module")
def full_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("full_steps") / "full.h5"
    cert = run_steps(relative_box(0.0025), [X_PD], path, opts=OPTS, progress=False)
    return path, cert



_head, _add = head_edit, add_edit


def test_the_full_model_certifies_the_step_and_the_file_reverifies(full_file):
    _, cert = full_file
    assert cert.status == "certified" and cert.coverage == 1.0 and cert.model_name == "full"
    (row,) = cert.step_summary()
    assert row["certified"] and row["boxes"] == 1 and 0.0 < row["T"][1] <= OPTS.t_max
    # run_steps returns the file loaded, i.e. re-verified from the file alone (check_full_record)
    assert cert.state_names == list(cl.state_names("full", 3)) and "full-model (Eq. 52)" in cert.scope()["claim"]
    # the stored tube is the re-run one exactly: the chunks of the solve and the one run of the check agree
    rec = cert.record(0)
    box = rec["theta"]
    p = cl.pack(BASE.replace(**dict(zip(E.MODELS["full"].theta, rec["thc"]))), CTRL, X_PD)
    st, _, lo, hi, *_ = E.run_kernel("full", rec["t"], rec["X"], rec["F"], rec["S"], rec["Sd"], rec["thc"], box, p,
                                     rec["d"], rec["L"], r_init=np.zeros(2))
    flo, fhi = model_order_boxes(lo, hi, p, box, BASE.Pr)
    assert st == 0 and np.array_equal(flo, rec["lo"]) and np.array_equal(fhi, rec["hi"])
    # the same record with its tube one segment short is refused (the check re-derives, it does not trust)
    short = dict(rec, t=rec["t"][:-1], X=rec["X"][:-1], F=rec["F"][:-1], S=rec["S"][:-1], Sd=rec["Sd"][:-1],
                 lo=rec["lo"][:-1], hi=rec["hi"][:-1])
    assert "entry time T" in check_full_record(short, base=BASE, controller=CTRL, opts=OPTS)


def test_the_terminal_set_is_rederived_from_the_record(full_file):
    _, cert = full_file
    rec = cert.record(0)
    got = cert.terminal({"k": 30e3}, X_PD)
    ft = term.full_terminal(rec["theta"], X_PD, base=BASE, controller=CTRL, half_width=OPTS.half_width,
                            pl_frac=OPTS.pl_frac, level=rec["c"], P=rec["P"], decay_rate=rec["decay"])
    assert ft.ok and got["P"].shape == (8, 8) and got["alpha"] == rec["decay"] > 0.0
    assert 0.0 < got["sigma_T"] <= float(ft.sigma_T) < got["sigma_T"] * (1 + 1e-15)
    # the level is the one the solve chose: a float, at most the reduced set's exact level
    assert 0.0 < got["c"] == float(ft.c) <= float(ft.c_reduced)
    with pytest.raises(ValueError, match="`P` and `decay_rate` must be given together"):
        term.full_terminal(rec["theta"], X_PD, base=BASE, controller=CTRL, P=rec["P"])


def test_tube_api_in_the_model_state_order(full_file):
    _, cert = full_file
    t, lo, hi = cert.tube({"k": 30e3}, X_PD)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0) and lo.shape == hi.shape == (t.size - 1, 9) and np.all(lo <= hi)
    box = cert.record(0)["theta"]
    # the first segment holds the rest state of every P_s of the box: P_1 = P_2 = (P_s + P_r) / 2
    assert lo[0, 2] <= 0.5 * (box["Ps"][0] + BASE.Pr) and hi[0, 2] >= 0.5 * (box["Ps"][1] + BASE.Pr)
    assert lo[0, 3] <= 0.5 * (box["Ps"][0] + BASE.Pr) and hi[0, 3] >= 0.5 * (box["Ps"][1] + BASE.Pr)
    X = OPTS.half_width
    assert X_PD - X < lo[-1, 0] <= hi[-1, 0] < X_PD + X
    with pytest.raises(ValueError, match="outside"):
        cert.tube({"k": 40e3}, X_PD)


def test_independent_radau_trajectories_lie_in_the_stored_tube(full_file):
    """scipy Radau on Eq. 52 (tight tolerance) at random theta of the box and at a corner: inside the stored boxes
    (the model's state order, P_1 and P_2) at every output time; a P_s 2 % above the box leaves them."""
    _, cert = full_file
    rec = cert.record(0)
    lo, hi, box = rec["lo"], rec["hi"], rec["theta"]
    rng = np.random.default_rng(20261224)
    thetas = [{n: float(rng.uniform(*box[n])) for n in UNCERTAIN} for _ in range(3)]
    thetas.append({n: box[n][0] for n in UNCERTAIN})
    thetas.append(dict({n: 0.5 * sum(box[n]) for n in UNCERTAIN}, Ps=box["Ps"][1] * 1.02))
    outside = full_radau_outside(rec, X_PD, thetas, n_out=951)
    for theta, out in zip(thetas[:4], outside[:4]):
        assert not np.any(out), theta
    assert np.any(outside[4])
    assert np.max(hi[-1, 0] - lo[-1, 0]) < 1e-3       # not trivially loose: x_p within 1 mm at T


@pytest.mark.parametrize("edit, why", [
    (_add("seg_hi", (5, 3), -1e3), "contain the re-verified"),                      # P_2 of a segment
    (_add("seg_lo", (-1, 0), 1e-6), "contain the re-verified"),
    (_add("node_X", (40, 8), 1e3), "contain the re-verified"),                      # psi of the center
    (_add("node_X", (0, 2), 1.0), "rest state"),
    (_add("rec_P", (0, 0, 0), 1e-3 * 1.0), "terminal set"),
    (_add("rec_L", (0, 8, 0), 1e-3), "block diagonal"),
    (_head(12, lambda v: 1.5 * v), "decay rate"),
    (_head(12, lambda v: np.nan), "decay rate must be finite"),
    (_head(4, lambda v: 1e3 * v), "`level` must satisfy"),
    (_head(3, lambda v: v - 0.02), "entry time T"),
    (_head(15, lambda v: np.nan), "names no terminal fraction"),                 # the pl_frac column
    (_head(15, lambda v: 0.5), "is not one of the recipe's"),
])
def test_tampered_full_files_do_not_verify(full_file, edit, why, tampered):
    cert = tampered(full_file[0], edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason
    assert cert.coverage == 0.0
    with pytest.raises(ValueError):
        cert.tube({"k": 30e3}, X_PD)


def test_a_full_file_relabelled_as_the_reduced_model_does_not_verify(full_file, tampered):
    cert = tampered(full_file[0], options_edit(model="reduced"))
    assert cert.status == "unverified" and "not the reduced model's" in cert.reason


def test_the_cli_reports_and_plots_a_full_file(full_file, tmp_path):
    path, _ = full_file
    r = subprocess.run([sys.executable, "-m", "certify", "steps", str(path), "--json", "--plot", str(tmp_path),
                        "--n-traj", "2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["certified"] is True and out["options"]["model"] == "full" and out["samples_outside"] == 0
    assert (tmp_path / "full_step_20mm.png").stat().st_size > 1000


def test_a_full_step_stopped_before_the_terminal_set_is_split_not_certified(tmp_path):
    """t_max = 0.2 s: the tube cannot reach S_f (the steps enter at 0.38 s): the root is not certified and the
    partition halves the side with the largest defect score of the full model's family (the same box solved
    directly gives those scores: finite and positive on every side); under a count budget of one box the
    children stay pending and nothing is certified."""
    from certify.steps.full import certify_full_box
    from certify.steps.tree import _split_dim

    box, opts = relative_box(0.0025), StepOptions(model="full", t_max=0.2)
    rec = certify_full_box(box, X_PD, base=BASE, controller=CTRL, opts=opts)
    scores = rec["split_scores"]
    assert rec["status"] == "failed" and all(np.isfinite(v) and v > 0.0 for v in scores.values()), scores
    assert np.isnan(rec["T"]) and rec["ratio"] > 1.0 and "did not enter the full terminal set" in rec["reason"]
    assert rec["lo"].shape == (1000, 9) and np.all(rec["lo"] <= rec["hi"]) and "X" not in rec   # no proof data
    path = tmp_path / "short.h5"
    cert = run_steps(box, [X_PD], path, opts=opts, progress=False, max_boxes=1)
    assert cert.status != "certified" and cert.coverage == 0.0
    root = next(cert.record(i) for i in range(len(cert.rec_head)) if cert.record(i)["level"] == 0)
    assert root["status"] == "split" and root["split_dim"] == _split_dim(box, box, 1.0 / 8.0, scores)
    (fail,) = [f for f in cert.extra["failures"] if f["node"] == [0, 0]]
    assert "did not enter the full terminal set by t_max = 0.2 s" in fail["reason"]


def test_the_full_model_needs_the_double_rod_turbulent_actuator(tmp_path):
    with pytest.raises(ValueError, match="alpha = 1"):
        run_steps(relative_box(0.0025), [X_PD], tmp_path / "x.h5", base=BASE.replace(alpha=0.8), opts=OPTS,
                  progress=False)
    with pytest.raises(ValueError, match="`model` must be one of"):
        StepOptions(model="linear")
