"""The full model (Eq. 52) with the zonotope engine: ``StepOptions(engine="zonotope", model="full")``.

The tube runs in the coordinates of :mod:`certify.tube.full` (psi for the chamber-pressure sum) and ends in the
full terminal set ``S_f`` of docs/steps.md Sec. 6. Both sides of every boundary: the +-0.5 % box certifies the
40 mm step and its file re-verifies from itself; independent scipy Radau trajectories of Eq. 52 (rtol 1e-10) lie
in the stored boxes (P_1, P_2) and a P_s 2 % above the box leaves them; the end zonotope is inside ``S_f`` at the
record's level and not at a quarter of it; an edited tube, centre, terminal P, decay rate, level, entry time or
terminal fraction, and the recipe relabelled as the reduced model, load as ``unverified``.
"""
from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest
from loops import DROP, add_edit, full_radau_outside, head_edit, options_edit

from certify.roa.design import relative_box
from certify.steps import StepOptions, run_steps
from certify.steps import terminal as term
from certify.steps.zono import _loop_data, _tube, full_inclusion
from hsim.model import closed_loop as cl
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, nominal

X_PD = 0.04
BASE, CTRL = nominal(), qft()
OPTS = StepOptions(engine="zonotope", model="full", pl_frac=(0.9, 0.6))


@pytest.fixture(scope="module")
def zfull_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("zfull") / "full.h5"
    cert = run_steps(relative_box(0.005), [X_PD], path, opts=OPTS, progress=False)
    return path, cert


_head, _add = head_edit, add_edit


def test_the_full_model_certifies_with_the_zonotope_engine_and_reloads(zfull_file):
    path, cert = zfull_file
    assert cert.status == "certified" and cert.coverage == 1.0 and cert.model_name == "full"
    assert cert.options.engine == "zonotope" and cert.options.shaped is False
    (row,) = cert.step_summary()
    assert row["certified"] and row["boxes"] == 1
    rec = cert.record(0)
    # measured: T = 0.36 s at f = 0.9 (the contraction engine needs the 2x defect grid and enters at 0.68 s)
    assert rec["pl_frac"] == 0.9 and 0.2 < rec["T"] < 0.5
    t, lo, hi = cert.tube({"k": 30e3}, X_PD)
    assert lo.shape == (t.size - 1, 9) and np.all(lo <= hi)
    assert cert.state_names == list(cl.state_names("full", 3))
    tset = cert.terminal({"k": 30e3}, X_PD)
    assert tset["alpha"] > 0.0 and tset["band"] == "psi" and tset["psi_T"] > 0.0 and tset["P"].shape == (8, 8)
    # the end of the tube in the model's order: x_p within 1 mm of the target, P_1 + P_2 near P_s + P_r
    assert abs(0.5 * (lo[-1, 0] + hi[-1, 0]) - X_PD) < 1e-3 and hi[-1, 0] - lo[-1, 0] < 1e-3


def test_the_end_is_inside_the_full_terminal_set_at_its_level_and_not_at_a_quarter(zfull_file):
    """The inclusion is decided exactly at the record's level; at a quarter of it (V / c_f grows 4x: the ratio
    0.65 becomes 2.6) the same zonotope is refused, and so is a sigma band narrowed below the tube's sigma."""
    _, cert = zfull_file
    rec = cert.record(0)
    box = rec["theta"]
    K = rec["t"].size - 1
    tube, _ = _tube(box, X_PD, BASE, CTRL, OPTS, lambda k, tt, Z: k == K, 1)
    p, _ = _loop_data(box, X_PD, BASE, CTRL, "full")
    kw = dict(base=BASE, controller=CTRL, half_width=OPTS.half_width, pl_frac=rec["pl_frac"], P=rec["P"],
              decay_rate=rec["decay"], band="psi")
    at = term.full_terminal(box, X_PD, level=rec["c"], **kw)
    ok, ratio = full_inclusion(at, tube.final, 9, X_PD, BASE.A, p)
    assert ok and ratio < 1.0
    quarter = term.full_terminal(box, X_PD, level=rec["c"] / 4, **kw)
    assert quarter.ok
    ok, ratio = full_inclusion(quarter, tube.final, 9, X_PD, BASE.A, p)
    assert not ok and ratio > 1.0
    # the band test alone: a psi band below the tube's |psi| refuses (the error part unchanged)
    import dataclasses

    assert at.band == "psi"
    zl, zh = tube.final.hull()
    narrow = dataclasses.replace(at, sigma_T=Fraction(0.5 * max(-zl[8], zh[8])))
    assert not full_inclusion(narrow, tube.final, 9, X_PD, BASE.A, p)[0]
    assert full_inclusion(dataclasses.replace(at, sigma_T=Fraction(1.01 * max(-zl[8], zh[8]))), tube.final, 9, X_PD,
                          BASE.A, p)[0]


def test_independent_radau_trajectories_lie_in_the_stored_tube(zfull_file):
    """scipy Radau on Eq. 52 (rtol 1e-10) at random theta of the box and at two corners: inside the stored boxes
    (the model's state order) at every output time; P_s 2 % above the box leaves them."""
    _, cert = zfull_file
    rec = cert.record(0)
    box = rec["theta"]
    rng = np.random.default_rng(20261225)
    thetas = [{n: float(rng.uniform(*box[n])) for n in UNCERTAIN} for _ in range(2)]
    thetas += [{n: box[n][0] for n in UNCERTAIN}, {n: box[n][1] for n in UNCERTAIN}]
    thetas.append(dict({n: 0.5 * sum(box[n]) for n in UNCERTAIN}, Ps=box["Ps"][1] * 1.02))
    outside = full_radau_outside(rec, X_PD, thetas)
    for theta, out in zip(thetas[:4], outside[:4]):
        assert not np.any(out), theta
    assert np.any(outside[4])


@pytest.mark.parametrize("edit, why", [
    (_add("seg_hi", (5, 3), -1e3), "contain the re-verified"),                      # P_2 of a segment
    (_add("seg_lo", (-1, 0), 1e-6), "contain the re-verified"),
    (_add("node_X", (40, 8), 1e3), "centres"),                                      # psi of the centre
    (_add("rec_P", (0, 0, 0), 1e-3), "terminal set"),
    (_head(12, lambda v: 1.5 * v), "decay rate"),
    (_head(12, lambda v: np.nan), "decay rate must be finite"),
    (_head(4, lambda v: 1e3 * v), "`level` must satisfy"),
    (_head(3, lambda v: v - 0.02), "entry time T"),
    (_head(15, lambda v: np.nan), "names no terminal fraction"),
    (_head(15, lambda v: 0.5), "is not one of the recipe's"),
    (options_edit(model="reduced"), "not the reduced model's"),
    # the engine switched to contraction: the records are then decided by the two-block tube's check
    (options_edit(engine="contraction", max_gens=DROP, shaped=DROP, pl_frac=0.9), "re-verification failed"),
])
def test_tampered_full_zonotope_files_do_not_verify(zfull_file, edit, why, tampered):
    cert = tampered(zfull_file[0], edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason
    assert cert.coverage == 0.0
    with pytest.raises(ValueError):
        cert.tube({"k": 30e3}, X_PD)


def test_full_zonotope_options_are_checked_by_name():
    with pytest.raises(ValueError, match="`shaped` applies to the zonotope engine with the reduced model only"):
        StepOptions(engine="zonotope", model="full", shaped=True)
    with pytest.raises(ValueError, match="several candidates .* need the reduced model or the zonotope engine"):
        StepOptions(model="full", pl_frac=(0.9, 0.6))
    assert StepOptions(engine="zonotope", model="full").to_dict()["shaped"] is False


def test_the_cli_certifies_a_full_step_with_the_zonotope_engine(tmp_path):
    """``certify steps --model full --engine zonotope`` (no --no-shaped needed: the default follows the model)."""
    import subprocess
    import sys

    out = tmp_path / "cli.h5"
    r = subprocess.run([sys.executable, "-m", "certify", "steps", "--ranges", "nominal", "--rel-width", "0.0025",
                        "--steps", "0.02", "--model", "full", "--engine", "zonotope", "--terminal-pl-frac", "0.9",
                        "0.6", "--out", str(out), "--json", "--no-progress"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["certified"] is True and res["options"]["model"] == "full" and res["options"]["engine"] == "zonotope"
    assert res["options"]["shaped"] is False
    r = subprocess.run([sys.executable, "-m", "certify", "steps", "--ranges", "nominal", "--rel-width", "0.0025",
                        "--steps", "0.02", "--model", "full", "--engine", "contraction", "--terminal-pl-frac", "0.9",
                        "0.6", "--out", str(tmp_path / "bad.h5")], capture_output=True, text=True)
    assert r.returncode != 0 and "`--terminal-pl-frac`: several candidates" in r.stderr
