"""The main job end to end (small Monte Carlo): every stage runs and the report states the verdicts."""
import json

from hsim_certify.cli.hsim import main


def test_reproduce_end_to_end(tmp_path, capsys):
    out = tmp_path / "paper"
    rc = main(["reproduce", "--out-dir", str(out), "--n", "30", "--seed", "1", "--no-progress", "--json",
               "--roa-cover", "table3=0.005"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["mc_table3"]["n_trajectories"] == (64 + 30) * 3
    assert summary["mc_table3"]["verdicts"]["violation"] == 0
    # the Table 3 coverage certificate exists and covers every trajectory
    assert summary["coverage"]["status"] == "certified" and summary["coverage"]["coverage"] == 1.0
    # budgets are counts (the answer does not depend on the machine's speed) and nothing was cut short
    assert summary["max_boxes"] == 64 and summary["cover_budget_s"] is None
    assert summary["coverage"]["stopped_by"] == "" and summary["coverage"]["scope"]["parameters"] == "constant"
    assert all(r["incomplete"] == "" for r in summary["roa"])
    assert summary["mc_table3"]["verdicts"]["uncertified"] == 0
    assert summary["certificates"]["qft_table4_paper"]["status"] == "certified"
    assert summary["certificates"]["qft_table4_physical"]["status"] != "certified"
    # the paper-preset certificate covers no physical state
    assert summary["mc_table4_paper_cert"]["verdicts"]["left-region"] == summary["mc_table4_paper_cert"]["n_trajectories"]
    # the ROA-targeted Table 3 coverage proves its design step exactly; the Fig. 2 steps are not proven
    row = next(r for r in summary["roa"] if r["certificate"].startswith("Table 3 coverage, P(theta) designed"))
    assert row["proof"] and row["max_step_m"] >= 0.005 and not any(row["fig2_steps"].values())
    report = (out / "report.md").read_text()
    assert "CONSTANT parameters only" in report and "also hold for time-varying ones" in report
    assert "incomplete:" not in report
    # the Monte Carlo description is taken from the run (configuration and counts)
    mcc = summary["mc_config"]
    assert mcc == {"rtol": 1e-6, "t_end": 1.0, "n_eval": 1001, "steps": [0.02, 0.03, 0.04], "method": "sobol"}
    assert ("(30 sobol samples + 64 box corners) x steps [0.02, 0.03, 0.04] m, seed 1, full model (Eq. 52), rtol "
            "1e-06, 1 s, 1001 output points;") in report
    assert "Fig. 2 steps (20, 30, 40 mm) proven to converge" in report
    for heading in ("## Verdict", "## Audit of the paper", "## Certificates", "## Coverage of Table 3",
                    "## Monte Carlo over Table 3", "## Region of attraction", "## Figures"):
        assert heading in report
    for f in ("fig2.png", "fig2.pdf", "lyapunov.png", "metrics.png", "samples.png"):
        assert (out / "figures" / f).stat().st_size > 1000
    assert json.loads((out / "audit" / "audit.json").read_text())
