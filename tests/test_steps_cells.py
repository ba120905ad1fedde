"""Step certificates with a piecewise family (``StepOptions.cells``): one center per cell of the box.

Both sides of the boundary: the +-0.5 % box certifies the 20 mm step with two cells along k_sp, its file
re-verifies from the file alone and its tube contains hsim and scipy Radau trajectories at random theta (two
integrators independent of the tube's arithmetic); an edited cell center, a shrunk tube, a moved cell
expansion point or a recipe whose cells do not match the stored centers load as ``unverified``. The full model
(Eq. 52): the +-0.25 % box with two cells certifies, re-verifies, contains scipy Radau trajectories of Eq. 52, and
an edited cell center of its psi state loads as ``unverified``.
"""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from loops import DROP, options_edit

import certify
from certify.roa.design import relative_box
from certify.steps import StepOptions, run_steps
from hsim.model import closed_loop as cl
from hsim.model.controller import qft
from hsim.model.params import nominal

X_PD = 0.02
CELLS = (1, 1, 1, 1, 2, 1)      # two cells along k_sp


@pytest.fixture(scope="module")
def cells_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cells") / "nominal_cells.h5"
    cert = run_steps(relative_box(0.005), [X_PD], path, opts=StepOptions(cells=CELLS), progress=False)
    return path, cert


def test_a_piecewise_family_certifies_and_reverifies_from_the_file(cells_file):
    path, cert = cells_file
    assert cert.status == "certified" and cert.coverage == 1.0
    again = certify.load(path)
    assert again.status == "certified" and again.options.cells == CELLS
    rec = again.record(0)
    k = rec["t"].size
    assert rec["X"].shape == (2, k, 8) and rec["S"].shape == (2, k, 8, 6) and rec["thc"].shape == (2, 6)
    # each cell's expansion point is its own midpoint: the two halves of the k_sp side
    lo, hi = rec["theta"]["ksp"]
    assert rec["thc"][0, 4] < 0.5 * (lo + hi) < rec["thc"][1, 4]
    with h5py.File(path, "r") as f:
        assert f["node_X"].shape == (k, 2, 8)
        assert json.loads(f["node_X"].attrs["axes"]) == ["node", "cell", "state (columns)"]
        assert int(f["node_S"].attrs["columns_axis"]) == 3
    t, tlo, thi = again.tube({"ksp": 0.5 * (lo + hi) * 1.002}, X_PD)
    assert tlo.shape == (t.size - 1, 8) and np.all(tlo <= thi)


def test_the_cells_tube_contains_independent_trajectories(cells_file):
    """hsim (Rodas5P) and scipy Radau at random theta of both cells lie inside the stored tube."""
    from loops import outside_tube

    assert outside_tube(certify.load(cells_file[0]).record(0), X_PD, seed=11) == 0


def _thc(f):
    v = f["rec_thc"][...]
    v[0, 1, 4] = v[0, 0, 4]         # cell 1 expanded around cell 0's point
    f["rec_thc"][...] = v


@pytest.mark.parametrize("edit, why", [
    (lambda f: f["node_X"].__setitem__((40, 1, 0), f["node_X"][40, 1, 0] + 1e-4), "contain the re-verified"),
    (lambda f: f["seg_hi"].__setitem__((5, 2), f["seg_hi"][5, 2] - 1.0), "contain the re-verified"),
    (_thc, "re-verif"),
    (options_edit(cells=DROP), "has shape"),                  # the recipe says one center, the file stores two
    (options_edit(cells=[1, 1, 1, 1, 4, 1]), "has shape"),
    (options_edit(cells=[1, 1, 1, 2, 1, 1]), "re-verif"),    # two cells, but along d: not the stored centers
])
def test_tampered_cells_files_do_not_verify(cells_file, edit, why, tampered):
    cert = tampered(cells_file[0], edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason
    assert cert.coverage == 0.0


def test_cells_are_validated():
    for bad in ((1,) * 5, (0, 1, 1, 1, 1, 1), (1, 1, 1, 1, 17, 1), (1, 1, 1, 1, 2.0, 1), (True,) * 6, "ksp"):
        with pytest.raises(ValueError, match="`cells` must be 6 integers in 1..16"):
            StepOptions(cells=bad)
    with pytest.raises(ValueError, match="at most 256 cells"):
        StepOptions(cells=(4, 4, 4, 4, 2, 1))
    # recorded only when not the default (files without cells keep their recipe)
    assert "cells" not in StepOptions().to_dict() and StepOptions(cells=CELLS).to_dict()["cells"] == list(CELLS)
    box = dict(relative_box(0.005), d=(250.0, 250.0))
    assert StepOptions(cells=(2, 1, 1, 3, 2, 1)).cells_of(box) == (2, 1, 1, 1, 2, 1)


def test_the_split_rule_scores_a_side_by_its_cells(monkeypatch):
    """With cells the defect score of a side is that of a cell's family (1 / m^2 of the side's): k_sp's 10 with two
    cells (2.5) loses to P_s's 4, which wins without cells."""
    import certify.steps.tree as tree

    scores = {"Ps": 4.0, "beta": 0.1, "m": 0.1, "d": 0.1, "ksp": 10.0, "k": 0.1}
    monkeypatch.setattr(tree, "certify_box", lambda *a, **k: {"status": "failed", "reason": "x",
                                                              "split_scores": dict(scores)})
    box = relative_box(0.005)
    payload = {"x_pd": X_PD, "ranges": box, "base": nominal().to_dict(), "controller": qft().to_dict(),
               "min_width": 0.125}
    for cells, name in ((CELLS, "Ps"), ((1,) * 6, "ksp")):
        rec = tree.step_box(dict(payload, options=StepOptions(cells=cells).to_dict()), 0, 0, box)
        assert rec["status"] == "split" and tree._NAMES[rec["split_dim"]] == name
    # scores of the metric (a box whose metric does not contract) are rates, not a family's error: not rescaled
    monkeypatch.setattr(tree, "certify_box", lambda *a, **k: {"status": "failed", "reason": "x", "split_basis": "metric",
                                                              "split_scores": dict(scores)})
    rec = tree.step_box(dict(payload, options=StepOptions(cells=CELLS).to_dict()), 0, 0, box)
    assert tree._NAMES[rec["split_dim"]] == "ksp" and "split_basis" not in rec


@pytest.mark.parametrize("arg, msg", [
    ("ksp", "`--cells`: 'ksp' must be NAME=N"),
    ("foo=2", "`--cells`: 'foo=2' must be NAME=N"),
    ("ksp=x", "N must be an integer in 1..16"),
    ("ksp=0", "`--cells` must be 6 integers in 1..16"),
])
def test_cli_refuses_bad_cells_naming_the_option(arg, msg, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "x.h5"
    r = subprocess.run([sys.executable, "-m", "certify", "steps", "--cells", arg, "--out", str(out), "--no-progress"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and msg in r.stderr and not out.exists(), r.stderr


@pytest.fixture(scope="module")
def full_cells_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cells_full") / "full_cells.h5"
    cert = run_steps(relative_box(0.0025), [X_PD], path, opts=StepOptions(model="full", cells=CELLS), progress=False)
    return path, cert


def test_the_full_model_takes_cells_too(full_cells_file, tampered):
    """Eq. 52 with two cells along k_sp: certified, re-verified from the file, each cell's center in the tube's
    coordinates (9 states with psi), independent scipy Radau trajectories of Eq. 52 (rtol 1e-10) at random theta
    inside the stored boxes (the model's state order); an edited psi of cell 1's center fails closed."""
    from scipy.integrate import solve_ivp

    path, cert = full_cells_file
    assert cert.status == "certified" and cert.coverage == 1.0
    again = certify.load(path)
    assert again.status == "certified" and again.model_name == "full"
    rec = again.record(0)
    t, lo, hi, box = rec["t"], rec["lo"], rec["hi"], rec["theta"]
    assert rec["X"].shape == (2, t.size, 9) and rec["thc"].shape == (2, 6)
    te = np.linspace(0.0, float(t[-1]), 951)
    k = np.clip(np.searchsorted(t, te, side="right") - 1, 0, len(lo) - 1)
    rng = np.random.default_rng(24)
    for _ in range(3):
        par = nominal().replace(**{n: float(rng.uniform(*box[n])) for n in box})
        p = cl.pack(par, qft(), X_PD)

        def fun(_t, y, p=p):
            dy = np.empty(9)
            cl.full_rhs(_t, y, p, dy)
            return dy

        sol = solve_ivp(fun, (0.0, float(t[-1])), cl.initial_state("full", par, 3), method="Radau", rtol=1e-10,
                        atol=[1e-12, 1e-11, 1e-4, 1e-4, 1e-15, 1e-12, 1e-12, 1e-14, 1e-16], t_eval=te)
        assert sol.success, sol.message
        assert not np.any((sol.y.T < lo[k]) | (sol.y.T > hi[k]))
    bad = tampered(path, lambda f: f["node_X"].__setitem__((40, 1, 8), f["node_X"][40, 1, 8] + 1e3))
    assert bad.status == "unverified" and "re-verif" in bad.reason, bad.reason
