"""Audit of the paper (certify.audit.run_audit): one run, its files and the key findings.

The audit is run once (module fixture) into a temporary directory; every LMI
finding in it is an actual certify.lmi solve with exact verification (no mocks).
"""
import json
import math
import re

import numpy as np
import pytest

from certify.audit import SECTIONS, run_audit
from certify.model.cases import PRINTED_P

REQUIRED_ITEMS = ("Eq. 21a", "Eq. 21b", "Eq. 21c", "Eq. 22b", "Table 1", "Eq. 36", "Eq. 38", "Eq. 39",
                  "Eq. 43", "Eq. 44f", "Eq. 45", "Eq. 48", "Eq. 49", "Eq. 50", "Eq. 51", "Eq. 55", "Eq. 61",
                  "Eq. 67", "Table 4", "Eq. 32")


@pytest.fixture(scope="module")
def audit(tmp_path_factory):
    out = tmp_path_factory.mktemp("audit")
    findings = run_audit(out)
    return out, findings


def find(findings, item, pattern):
    """The single finding of `item` whose check matches the regex `pattern`."""
    hits = [f for f in findings if f["item"] == item and re.search(pattern, f["check"])]
    assert len(hits) == 1, (item, pattern, [f["check"] for f in findings if f["item"] == item])
    return hits[0]


def test_files_and_format(audit):
    out, findings = audit
    # audit.json is exactly the returned list, strict JSON (no NaN tokens)
    def no_nan(tok):
        raise AssertionError(f"non-strict JSON token {tok}")
    on_disk = json.loads((out / "audit.json").read_text(), parse_constant=no_nan)
    assert on_disk == findings
    assert sorted(p.name for p in out.iterdir()) == ["audit.json", "audit.md"]     # no temp files left
    for f in findings:
        assert set(f) >= {"item", "check", "holds", "detail"}
        assert set(f) <= {"item", "check", "holds", "detail", "paper_value", "recomputed", "rel_diff"}
        assert isinstance(f["holds"], bool) and isinstance(f["detail"], str) and f["detail"]
        assert re.fullmatch(r"(Eq\. \d+[a-f]?|Table \d)", f["item"]), f["item"]
        for k in ("paper_value", "recomputed", "rel_diff"):
            if k in f:
                assert isinstance(f[k], (int, float)) and math.isfinite(f[k])
    items = {f["item"] for f in findings}
    assert set(REQUIRED_ITEMS) <= items
    md = (out / "audit.md").read_text()
    assert "| # | item | check | holds | detail |" in md
    assert md.count("\n| ") >= len(findings) + 1              # header + one row per finding
    for title in SECTIONS.values():
        assert f"## {title}" in md


def test_every_finding_names_its_check(audit):
    _, findings = audit
    # each detail says which function / module produced it
    producers = ("certify.", "hsim.", "exact entrywise comparison", "a 3.26e4", "The sector representation")
    for f in findings:
        assert any(p in f["detail"] for p in producers), f


def test_printed_lyapunov_matrices(audit):
    _, findings = audit
    assert find(findings, "Eq. 39", "^positive definite$")["holds"] is True
    assert find(findings, "Eq. 39", "^symmetric$")["holds"] is True
    assert find(findings, "Eq. 39", r"hold.*\(printed t_i, k1\)")["holds"] is True
    assert find(findings, "Eq. 39", r"hold.*recomputed")["holds"] is True
    pd67 = find(findings, "Eq. 67", "^positive definite$")
    assert pd67["holds"] is False and "pivot 3" in pd67["detail"]
    assert "float eigenvalues -942.6" in pd67["detail"]
    lmi67 = find(findings, "Eq. 67", "vertex LMIs")
    assert lmi67["holds"] is False and "cannot hold" in lmi67["detail"]
    for item in ("Eq. 50", "Eq. 51"):
        assert find(findings, item, "^positive definite$")["holds"] is True
        assert find(findings, item, "derived vertices")["holds"] is False
        assert find(findings, item, "printed Eq. 49 vertices")["holds"] is False
        own = find(findings, item, "our own LMI")
        assert own["holds"] is True and "certified (exact)" in own["detail"]
        rate = float(re.search(r"decay rate ([0-9.e+-]+) 1/s", own["detail"]).group(1))
        assert 1.0 < rate < 1.9


def test_controller_realization(audit):
    _, findings = audit
    zero = find(findings, "Eq. 55", "zero")
    assert zero["holds"] is False and zero["paper_value"] == pytest.approx(-250.0)
    assert zero["recomputed"] == pytest.approx(-25.0)
    dc = find(findings, "Eq. 55", "DC gain")
    assert dc["holds"] is False and dc["paper_value"] / dc["recomputed"] == pytest.approx(10.0, rel=1e-9)
    assert find(findings, "Eq. 55", "poles")["holds"] is True
    assert find(findings, "Eq. 55", "Hurwitz")["holds"] is False


def test_table4_conclusion_both_presets(audit):
    _, findings = audit
    paper4 = find(findings, "Table 4", r"paper preset .*feasible for the Table 4")
    assert paper4["holds"] is True and "certified (exact)" in paper4["detail"]
    rate = float(re.search(r"decay rate ([0-9.e+-]+) 1/s", paper4["detail"]).group(1))
    assert 0.5 < rate < 9.0
    paper3 = find(findings, "Table 4", r"paper preset: .*infeasible for the Table 3")
    assert paper3["holds"] is True and "solver returned infeasible" in paper3["detail"]
    phys4 = find(findings, "Table 4", r"physical preset .*feasible for the Table 4")
    assert phys4["holds"] is False and "infeasible" in phys4["detail"]
    assert find(findings, "Table 4", "nominal plant of Table 3")["holds"] is False
    frac = find(findings, "Table 4", "inside the Table 3 box")
    assert frac["holds"] is True and frac["recomputed"] == pytest.approx(0.0010765672, rel=1e-6)
    assert find(findings, "Table 4", "physical preset: the nominal plant")["holds"] is True


def test_case2_matrices(audit):
    _, findings = audit
    entries = [f for f in findings if f["item"] in ("Eq. 49", "Eq. 44f") and f["check"].startswith("entry")]
    rows = {(f["item"], re.search(r"row (\d), col (\d)", f["check"]).groups()) for f in entries}
    assert {r for it, (r, _c) in rows if it == "Eq. 49"} == {"4", "6"}
    assert {r for it, (r, _c) in rows if it == "Eq. 44f"} == {"6"}
    assert len(entries) == 10 and not any(f["holds"] for f in entries)
    for label in ("nominal P_s", r"P_s in \[13.8, 22.6\] MPa"):
        assert find(findings, "Eq. 49", rf"Hurwitz \({label}")["holds"] is False
        assert find(findings, "Eq. 49", rf"LMIs feasible for the printed Eq. 49 vertices \({label}")["holds"] is False
        assert find(findings, "Eq. 49", rf"derived vertex matrices .*\({label}")["holds"] is True
    assert find(findings, "Eq. 43", "labels")["holds"] is False
    assert not find(findings, "Eq. 48", r"5310")["holds"]
    assert not find(findings, "Eq. 48", r"2490")["holds"]


def test_extrema_and_model(audit):
    _, findings = audit
    assert find(findings, "Eq. 21a", "vanishes")["holds"] is False
    assert find(findings, "Eq. 22b", "stroke")["holds"] is False
    assert find(findings, "Table 1", "piston area")["holds"] is False
    t1 = find(findings, "Eq. 38", "^t1")
    assert t1["holds"] is False and t1["paper_value"] == 3.4e12
    assert t1["rel_diff"] == pytest.approx(3.4e12 / t1["recomputed"] - 1.0, rel=1e-12)
    assert find(findings, "Eq. 38", "^k1")["holds"] is False
    g1 = find(findings, "Eq. 61", "^printed g1 =")
    assert g1["paper_value"] == 2.287 and g1["recomputed"] == pytest.approx(1.51748, rel=1e-5)
    assert "1.507" in find(findings, "Eq. 61", "printed formula")["detail"]
    ps = find(findings, "Eq. 61", "13.8 MPa")
    assert ps["holds"] is False and "13.6 MPa" in ps["detail"]
    z2 = find(findings, "Eq. 61", r"contains the range of z2")
    assert z2["holds"] is False and "disjoint" in z2["detail"]


def test_global_claim(audit):
    _, findings = audit
    claim = find(findings, "Eq. 32", "globally asymptotically stable")
    assert claim["holds"] is False
    assert "validity region" in claim["detail"] and "region of attraction" in claim["detail"]


def test_printed_matrices_untouched():
    # the audit must not modify the shared printed data
    assert not PRINTED_P["Eq. 67"].flags.writeable
    assert np.array_equal(PRINTED_P["Eq. 39"], [[1.17, -0.72], [-0.72, 9.72e8]])
