"""The main job end to end (small Monte Carlo): every stage runs and the report states the verdicts; and the
pieces of the report that need no run (cut cells, the rows of stages that did not complete)."""
import json

import certify
from hsim_certify.cli.hsim import main
from hsim_certify.reproduce import report, stages


def test_reproduce_end_to_end(tmp_path, capsys):
    out = tmp_path / "paper"
    rc = main(["reproduce", "--out-dir", str(out), "--n", "30", "--seed", "1", "--no-progress", "--json",
               "--roa-cover", "table3=0.005:0.03:0.5", "--tube-boxes", "nominal_0p5pct", "--tube-steps", "0.04",
               "--full-tube-rel", "0.0025", "--full-tube-defect-split", "1"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["mc_table3"]["n_trajectories"] == (64 + 30) * 3
    assert summary["mc_table3"]["verdicts"]["violation"] == 0
    # the Table 3 coverage certificate exists and covers every trajectory
    assert summary["coverage"]["status"] == "certified" and summary["coverage"]["coverage"] == 1.0
    # budgets are counts (the answer does not depend on the machine's speed) and nothing was cut short
    assert summary["max_boxes"] == 64 and summary["time_budget_s"] is None
    assert summary["coverage"]["stopped_by"] == "" and summary["coverage"]["scope"]["parameters"] == "constant"
    assert all(r["incomplete"] == "" for r in summary["roa"])
    assert summary["mc_table3"]["verdicts"]["uncertified"] == 0
    assert summary["certificates"]["qft_table4_paper"]["status"] == "certified"
    assert summary["certificates"]["qft_table4_physical"]["status"] != "certified"
    # the paper-preset certificate covers no physical state
    assert summary["mc_table4_paper_cert"]["verdicts"]["left-region"] == summary["mc_table4_paper_cert"]["n_trajectories"]
    # the ROA-targeted Table 3 coverage proves its design step exactly; the Fig. 2 steps are not proven
    # (in the region of its own that --roa-cover's :X:F names, recorded in the file it re-verifies)
    row = next(r for r in summary["roa"] if r["certificate"].startswith("Table 3 coverage, P(theta) designed"))
    assert row["proof"] and row["max_step_m"] >= 0.005 and not any(row["fig2_steps"].values())
    assert "region |x_p| <= 0.03 m, |P_L| <= 0.5 P_s" in row["certificate"]
    assert row["file"].endswith("table3_roa_x30_f50.h5") and row["bound_m"] == 0.015       # X/2 of that region
    rcert = certify.load(row["file"])
    assert rcert.status == "certified" and rcert.config.region() == certify.Region((-0.03, 0.03), 0.5)
    # the 40 mm step (--tube-steps: the suite's time; `make run` proves all three) is proven by reachable tubes on
    # the +-0.5 % box (and only that box was run)
    (tubes,) = summary["steps_tubes"]
    assert tubes["status"] == "certified" and [(s["x_pd"], s["certified"]) for s in tubes["steps"]] == [(0.04, True)]
    assert all(0.0 < s["T"][1] <= 1.0 for s in tubes["steps"]) and len(tubes["plots"]) == 1 and tubes["outside"] == 0
    # the full model's terminal set is proven for each step, and every simulated full-model step enters it and
    # then obeys its theorem (docs/steps.md Sec. 6)
    ft = tubes["full_terminal"]
    assert [f["x_pd"] for f in ft] == [0.04] and all(f["ok"] for f in ft)
    assert all(f["never_entered"] == 0 and f["contradictions"] == 0 and 0.0 < f["t_in"][0] <= f["t_in"][1] < 1.0
               and f["max_abs_sigma"] < f["sigma_T"] for f in ft)
    # the full model's steps are proven by two-block tubes into that set (the main job's +-0.5 % box is checked by
    # `make run`; here the +-0.25 % box, which needs no defect grid: docs/steps.md Sec. 7)
    ftb = tubes["full_tubes"]
    assert ftb["rel"] == 0.0025 and ftb["defect_split"] == 1 and [x["x_pd"] for x in ftb["rows"]] == [0.04]
    assert all(x["certified"] and x["boxes"] == 1 and 0.0 < x["T"] <= 1.0 and x["reason"] == "" for x in ftb["rows"])
    assert all(x["band"] == "sigma" and 0.0 < x["band_T"] and 0.0 < x["c"] and 0.0 < x["alpha"] for x in ftb["rows"])
    assert ftb["outside"] == 0 and len(ftb["plots"]) == 1                 # full-model trajectories inside the tubes
    # the stage's file is a full-model steps certificate that re-verifies from the file alone
    fcert = certify.load(ftb["path"])
    assert ftb["status"] == fcert.status == "certified" and fcert.model_name == "full" and fcert.coverage == 1.0
    assert (out / "figures" / "steps" / "full" / "full_step_40mm.png").stat().st_size > 1000
    # ... and with the zonotope engine on the 1/4 box of Table 4 into the psi-banded set (docs/steps.md Sec. 9)
    ztb = tubes["full_tubes_zonotope"]
    assert ztb["engine"] == "zonotope" and [x["x_pd"] for x in ztb["rows"]] == [0.04]
    assert all(x["certified"] and x["boxes"] == 1 and 0.0 < x["T"] <= 1.0 and x["band"] == "psi" and x["band_T"] > 0
               for x in ztb["rows"])
    assert ztb["outside"] == 0 and len(ztb["plots"]) == 1
    zcert = certify.load(ztb["path"])
    assert zcert.status == "certified" and zcert.options.engine == "zonotope" and zcert.model_name == "full"
    # every stage is recorded, and every one completed
    assert len(summary["stages"]) == 5 + len(summary["roa"])
    assert all(s["status"] == "complete" and s["why"] == "" for s in summary["stages"])
    report_md = (out / "report.md").read_text()
    assert "CONSTANT parameters only" in report_md and "also hold for time-varying ones" in report_md
    assert "incomplete:" not in report_md and f"All {len(summary['stages'])} stages completed." in report_md
    # the Monte Carlo description is taken from the run (configuration and counts)
    mcc = summary["mc_config"]
    assert mcc == {"rtol": 1e-6, "t_end": 1.0, "n_eval": 1001, "steps": [0.02, 0.03, 0.04], "method": "sobol"}
    assert ("(30 sobol samples + 64 box corners) x steps [0.02, 0.03, 0.04] m, seed 1, full model (Eq. 52), rtol "
            "1e-06, 1 s, 1001 output points;") in report_md
    assert "Fig. 2 steps (20, 30, 40 mm) proven to converge" in report_md
    assert "Full model (Eq. 52): a terminal set around each Fig. 2 step proven" in report_md
    assert "Fig. 2 steps (40 mm) proven by reachable tubes into a terminal set" in report_md
    assert "Fig. 2 steps (40 mm) of the **full model** (Eq. 52) proven by rigorous tubes into its terminal set" in report_md
    for heading in ("## How to read this report", "## Verdict", "## Audit of the paper", "## Certificates",
                    "## Coverage of Table 3", "## Monte Carlo over Table 3", "## Region of attraction",
                    "## The Fig. 2 steps proven by reachable tubes", "### The full model's terminal set",
                    "### The full model's steps proven by tubes (+-0.25 % box around nominal, contraction engine)",
                    "### The full model's steps proven by tubes (the box around Table 4's centre with sides 0.25 of "
                    "Table 4's, zonotope engine)",
                    "## Figures"):
        assert heading in report_md
    for f in ("fig2.png", "fig2.pdf", "lyapunov.png", "metrics.png", "samples.png", "roa_nominal.png"):
        assert (out / "figures" / f).stat().st_size > 1000
    assert json.loads((out / "audit" / "audit.json").read_text())
    # the glossary explains every term the brief names, once, before the verdict
    glossary = report_md[report_md.index("## How to read this report"):report_md.index("## Verdict")]
    for term in ("preset physical / paper", "sector bounds", "c*", "PDLF", "coverage", "partial",
                 "decreasing (vs certified)"):
        assert glossary.count(f"* **{term}**: ") == 1, term
    # the coverage is a table of the run's numbers, not a JSON dump
    cov = summary["coverage"]
    assert "```" not in report_md and '"lmi_solves"' not in report_md
    assert "| coverage of Table 3 | value |" in report_md
    assert f"| LMI solves | {cov['lmi_solves']} |" in report_md and "| certified volume fraction | 1 |" in report_md
    assert (f"| boxes: certified / refuted / undecided / pending | {cov['counts']['certified']} / 0 / 0 / 0 |"
            in report_md)
    # audit cells: a long detail ends at a word with an ellipsis and a link to the full audit
    findings = json.loads((out / "audit" / "audit.json").read_text())
    findings = findings["findings"] if isinstance(findings, dict) else findings
    long_one = next(i for i, f in enumerate(findings, 1) if len(" ".join(f["detail"].split())) > report.CELL_CHARS)
    cut = report.shorten(findings[long_one - 1]["detail"],
                         more=f"([full text](audit/audit.md), finding {long_one})")
    assert f"| {long_one} | " in report_md and cut.replace("|", "\\|") in report_md
    # the ROA figure of the nominal ROA-designed P is in the report, with the numbers of that row
    fig = summary["roa_figure"]
    nominal = next(r for r in summary["roa"] if r["certificate"].startswith("nominal point, P designed"))
    assert fig["path"] == str(out / "figures" / "roa_nominal.png") and fig["x_pd"] == nominal["max_step_m"]
    assert "![certified sublevel sets at the nominal point](figures/roa_nominal.png)" in report_md
    assert fig["n_contradicting"] == 0 and fig["n_certified"] >= 1 and fig["seed"] == 1
    assert f"largest certified step, {1e3 * nominal['max_step_m']:.2f} mm" in report_md


def test_shorten_cuts_at_a_word_boundary():
    n = report.CELL_CHARS
    exact = "abcd " * ((n - 5) // 5) + "abcde"           # n characters, the last word "abcde"
    assert len(exact) == n and report.shorten(exact, more="(link)") == exact          # at the limit: unchanged
    longer = exact + "f"                                  # one character more: the last word is dropped whole
    assert report.shorten(longer, more="(link)") == exact[:-len(" abcde")] + " … (link)"
    assert report.shorten("x" * (n + 1)) == "x" * n + " …"                            # one word: cut inside it
    assert report.shorten("a  b\n c") == "a b c"                                     # whitespace collapsed


def test_verdict_table_names_the_stages_that_did_not_complete():
    cover = {"incomplete": "incomplete: stopped by its time budget; rerun to resume"}
    mc = {"n_failed": 2, "n_trajectories": 9, "failed": {"max-steps": 2}}
    roa = [{"certificate": "Table 4 coverage", "incomplete": ""}]
    rows = stages.stage_record(cover, mc, None, roa, {})
    by = {r["stage"]: r for r in rows}
    assert by["coverage of Table 3"] == {"stage": "coverage of Table 3", "status": "incomplete",
                                         "why": cover["incomplete"]}
    assert by["Monte Carlo over Table 3"]["why"] == "2 of 9 trajectories failed to integrate (max-steps 2)"
    assert by["Monte Carlo over Table 4 against the paper's certificate"]["status"] == "not run"
    assert by["ROA-targeted coverages"]["status"] == "not run"
    assert by["region of attraction: Table 4 coverage"]["status"] == "complete"
    table = report._not_complete({"stages": rows})
    assert [r[0] for r in table] == ["stage: coverage of Table 3", "stage: Monte Carlo over Table 3",
                                     "stage: Monte Carlo over Table 4 against the paper's certificate",
                                     "stage: ROA-targeted coverages"]
    assert table[0][1:] == ["**incomplete**", cover["incomplete"]]
    ok = stages.stage_record({"incomplete": ""}, dict(mc, n_failed=0), dict(mc, n_failed=0), roa, {"table4": 0.01})
    assert all(r["status"] == "complete" for r in ok) and report._not_complete({"stages": ok}) == []


def test_tube_failures_are_counted_for_a_certified_step_and_listed_for_one_that_is_not():
    fail = lambda x, i: {"x_pd": x, "reason": f"tube: leaves the model's domain at t = 0.{i} s"}   # noqa: E731
    row = {"box": "Table 4", "steps": [{"x_pd": 0.02, "certified": True, "boxes": 17},
                                       {"x_pd": 0.04, "certified": False, "boxes": 0}],
           "failures": [fail(0.02, i) for i in range(16)] + [fail(0.04, i) for i in range(7)]}
    lines = report._tube_failures(row)
    assert lines[0] == ("- Table 4, 20 mm: certified with 17 boxes; 16 larger boxes failed and were split on the way "
                        "(each reason: the file's `failures`)")
    listed = [ln for ln in lines if ln.startswith("- Table 4, 40 mm: tube:")]
    assert len(listed) == report.TUBE_FAILURES_LISTED and lines[-1].endswith("and 2 more failed boxes (the file's `failures`)")
    assert report._tube_failures({"box": "b", "steps": [{"x_pd": 0.04, "certified": True, "boxes": 1}], "failures": []}) == []

