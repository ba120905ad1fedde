"""Region-of-attraction-targeted coverage (``CoverConfig(roa_step=...)``, docs/roa.md Sec. 8).

Both sides of the boundary: a box certified for a step S proves S exactly
(``certify.roa.analyze``), a file whose recorded step is raised past what its P proves
fails re-verification, and a step beyond the frozen-point bound of the box (16.85 mm at
the nominal point, docs/roa.md Sec. 5) is not certified.
"""
import json
import shutil

import h5py
import numpy as np
import pytest

import certify
from certify import cover, pdlf
from hsim_certify.cli.certify import main as cli_main
from hsim_certify.reproduce.coverage import reproduce_roa_coverage
from certify.cover.target import _roa_bound
from certify.roa import analyze

SMALL = {"beta": (689e6 * 0.98, 689e6 * 1.02), "m": (12.3 * 0.98, 12.3 * 1.02)}
STEP = 0.008


@pytest.fixture(scope="module")
def roa_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cover_roa") / "small_roa.h5"
    cfg = cover.CoverConfig.make(SMALL, roa_step=STEP, min_width=1 / 8)
    res = cover.run_cover(cfg, out, workers=0, progress=False)
    return out, res, cfg


def test_roa_defaults_and_validation():
    cfg = cover.CoverConfig.make(SMALL, roa_step=STEP)
    assert cfg.rule == "roa" and cfg.decay_steps == 0 and cfg.p_coords == cover.ROA_P_COORDS["physical"]
    assert "roa_step" not in cover.CoverConfig.make(SMALL).to_dict()   # old configuration keys unchanged
    with pytest.raises(ValueError, match=r"`roa_step` = 0.06 \[m\] puts the equilibrium"):
        cover.CoverConfig.make(SMALL, roa_step=0.06)                  # x_p = 0.06 outside |x_p| <= 0.05
    with pytest.raises(ValueError, match="`roa_step` must be a finite step > 0"):
        cover.CoverConfig.make(SMALL, roa_step=float("nan"))
    with pytest.raises(ValueError, match="needs `roa_step`"):
        cover.CoverConfig.make(SMALL, rule="roa")
    n = 8
    with pytest.raises(ValueError, match="face offset must be finite and > 0"):
        pdlf.RoaTarget(faces=((np.eye(n)[0], -1.0),), e0=(np.ones(n),)).check(n)
    with pytest.raises(ValueError, match="initial error must be a finite"):
        pdlf.RoaTarget(faces=((np.eye(n)[0], 1.0),), e0=(np.full(n, np.nan),)).check(n)
    face = ((np.eye(n)[0], 1.0),)
    with pytest.raises(ValueError, match="`ps_slopes` must give one finite slope >= 0 per face"):
        pdlf.RoaTarget(faces=face, e0=(np.ones(n),), ps_slopes=(-1.0,), ps_ref=1e7).check(n)
    with pytest.raises(ValueError, match="`ps_ref` must be finite and > 0"):
        pdlf.RoaTarget(faces=face, e0=(np.ones(n),), ps_slopes=(0.5,)).check(n)
    with pytest.raises(ValueError, match="`kappa_slopes` must give one finite slope <= 0 per face"):
        pdlf.RoaTarget(faces=face, e0=(np.ones(n),), kappa_slopes=(0.1, 0.0), kappa_ref=1.0, area=1.0).check(n)
    with pytest.raises(ValueError, match="`area` finite and > 0"):
        pdlf.RoaTarget(faces=face, e0=(np.ones(n),), kappa_slopes=(-0.1,), kappa_ref=1.0).check(n)


def test_roa_cover_proves_its_step_exactly(roa_run):
    out, res, cfg = roa_run
    cert = certify.load(out)                 # exact PDLF + ROA re-verification of every box
    assert cert.status == "certified" and cert.coverage == 1.0
    an = analyze(cert)
    assert an.proof and an.ok(STEP)
    # the ROA-designed P certifies far more than the stability-only P of the same box (2.7 mm at
    # the nominal point, docs/roa.md Sec. 5) and less than the frozen-point bound 16.85 mm
    assert STEP <= an.max_step(1) < 0.01685
    assert not an.ok(1.01 * an.max_step(1) + 1e-6)


def test_raised_step_in_file_fails_verification(roa_run, tmp_path):
    out, _, _ = roa_run
    big = analyze(certify.load(out)).max_step(1) * 1.05
    p = tmp_path / "raised.h5"
    shutil.copy(out, p)
    with h5py.File(p, "r+") as f:
        recipe = json.loads(f.attrs["recipe"])
        recipe["config"]["roa_step"] = big
        f.attrs["recipe"] = json.dumps(recipe)
    c = certify.load(p)
    assert c.status == "unverified" and c.coverage < 1.0
    assert any("not certified by the exact ROA box bound" in (b.reason or "") for b in c.nodes)


def test_step_beyond_frozen_bound_is_not_certified(tmp_path):
    # 20 mm exceeds the best frozen-point step at the nominal point (16.85 mm): never certified
    cfg = cover.CoverConfig.make(SMALL, roa_step=0.02, max_level=0)
    out = tmp_path / "too_big.h5"
    cover.run_cover(cfg, out, workers=0, progress=False)
    c = certify.load(out)
    assert c.coverage == 0.0 and c.counts["certified"] == 0 and c.counts["undecided"] == 1
    assert c.status != "certified"


def test_per_corner_faces_relax_the_box_lmi_and_pass_the_exact_test():
    # The box LMI with each P corner's own P_L offset (f P_s - kappa S at that corner) is a relaxation of the
    # worst-case one (every offset only grows), so its optimum gamma is not larger (to solver accuracy), and
    # its P passes the exact per-corner test of certify.bounds.pdlf_box_bound at the design step whenever
    # gamma < 1 (docs/roa.md Sec. 3, 8). Box: P_s and k over +-5 %, beta and m +-2 %.
    import dataclasses

    from certify.cover.config import _model_of
    from certify.cover.target import roa_target
    from certify.model import coords as _coords

    box = dict(SMALL, Ps=(16.2e6 * 0.95, 16.2e6 * 1.05), k=(30e3 * 0.95, 30e3 * 1.05))
    cfg = cover.CoverConfig.make(box, roa_step=0.012)
    model = _model_of(cfg)
    phi = _coords.phi_box(cfg.ranges, model.base.Pr, model.coords)
    tg = roa_target(cfg.ranges, cfg, model)
    worst = dataclasses.replace(tg, ps_slopes=None, kappa_slopes=None)
    res = {}
    for name, t in (("per", tg), ("worst", worst)):
        res[name] = pdlf.solve_pdlf(model, phi, p_coords=cfg.p_coords, solver_opts=cfg.solver_opts(1), roa=t)
    assert res["per"].gamma <= res["worst"].gamma * (1 + 1e-6)
    assert res["per"].gamma < res["worst"].gamma * 0.999                       # and here strictly
    r = res["per"]
    assert r.certified and r.gamma < 1.0 and _roa_bound(r.P0, r.Pk, cfg.ranges, cfg, model).ok(0.012)


def test_cli_roa_step(roa_run, tmp_path, capsys):
    out, _, _ = roa_run
    dst = tmp_path / "cli.h5"
    shutil.copy(out, dst)
    toml = tmp_path / "s.toml"
    toml.write_text("[ranges]\n" + "".join(f"{k} = [{v[0]!r}, {v[1]!r}]\n" for k, v in SMALL.items())
                    + "[run]\nmin_width = 0.125\n")
    rc = cli_main(["cover", "--config", str(toml), "--roa-step", str(STEP), "--out", str(dst), "--workers", "0",
                   "--no-plot", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["roa"]["certified"] and d["resumed_boxes"] == d["counts"]["nodes"]
    assert cli_main(["roa", str(dst), "--x-pd", str(STEP), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["certified"] is True


def test_monte_carlo_inside_roa_cover_stays_inside_and_V_decreases(roa_run):
    """Reduced-model trajectories of certified steps stay in {V_theta <= c*} and in the region."""
    from certify.roa import check_trajectory
    from hsim.simulation import simulate_batch

    out, _, cfg = roa_run
    cert = certify.load(out)
    an = analyze(cert)
    rtol = 1e-8
    seed = 20261215
    rng = np.random.default_rng(seed)
    N = 8
    samples = {n: rng.uniform(lo, hi, N) for n, (lo, hi) in SMALL.items()}
    s_max = an.max_step(1)
    steps = s_max * rng.uniform(0.3, 1.0, N)
    steps[0] = s_max                                      # the boundary step itself
    res = simulate_batch(samples, steps, t_end=1.0, model="reduced", rtol=rtol)
    base = cfg.params()
    for i in range(N):
        th = {n: float(samples[n][i]) for n in samples}
        assert an.ok(steps[i])
        full = {n: getattr(base, n) for n in cert.ranges} | th
        tr = res.trajectory(i)
        assert tr.status == "success"
        chk = check_trajectory(cert.P(full), tr, x_pd=steps[i], k=full["k"], A=base.A, region=cfg.region(),
                               Ps=full["Ps"], c_star=an.c_star(steps[i]))
        assert chk["inside_region"], (i, th)
        assert chk["max_V_over_c"] <= 1.0 + 10 * rtol       # V(e0) <= v0 bound <= c* (exact), then V decreases
        assert chk["max_rel_increase"] <= 10 * rtol, (i, chk["max_rel_increase"])
        assert chk["V"][-1] < 1e-3 * chk["V"][0]


def test_box_budget_stops_the_roa_stage_and_says_so(tmp_path):
    # Table 3 at 6 mm needs 6 boxes (docs/roa.md Sec. 8): a budget of 1 box proves nothing and says why
    info = reproduce_roa_coverage(tmp_path / "t3.h5", "table3", 0.006, workers=0, max_boxes=1)
    assert not info["certified"] and info["stopped_by"] == "boxes"
    assert info["incomplete"].startswith("incomplete: stopped by its box budget")
    assert info["status"] in ("partial", "unverified")


# -- split rule `resolve` and the solver tolerance (docs/roa.md Sec. 8) ---------------------------------
# Ps, d, k_sp over their Table 4 ranges, the rest nominal, step 12 mm. Measured (scripts in the report of
# the change, Clarabel defaults): the whole box has solver gamma 1.364 (exact step of its P 10.37 mm); the
# halves have gamma Ps 1.273 / 0.966, d 1.364 / 1.041, k_sp 1.240 / 1.364; the upper P_s half proves
# 12.197 mm exactly. The resolve scores (cheap SDP) rank the better halves Ps 1.02 < d 1.30 < k_sp 1.53.
PDK = {"Ps": (13.8e6, 18.6e6), "d": (200.0, 300.0), "ksp": (2.51e-05, 3.07e-05)}


def test_resolve_rule_certifies_the_better_half_and_not_the_other(tmp_path):
    cfg = cover.CoverConfig.make(PDK, roa_step=0.012, rule="resolve", max_level=1)
    out = tmp_path / "resolve.h5"
    cover.run_cover(cfg, out, workers=0, progress=False)
    c = certify.load(out)                                    # exact re-verification
    by_id = {nd.id: nd for nd in c.nodes}
    assert by_id[(0, 0)].status == "split" and int(by_id[(0, 0)].info["split_dim"]) == 0      # P_s
    assert by_id[(1, 1)].status == "certified" and by_id[(1, 1)].bounds["Ps"] == (16.2e6, 18.6e6)
    assert by_id[(1, 0)].status == "undecided"              # gamma 1.27 > 1: no P of this form exists
    assert c.coverage == 0.5 and c.status == "partial"
    an = analyze(c)
    assert not an.proof                                      # half the box is not covered
    bb = _roa_bound(by_id[(1, 1)].P0, by_id[(1, 1)].Pk, by_id[(1, 1)].bounds, cfg, cfg.model())
    assert bb.ok(0.012) and 0.012 <= bb.max_step(1) < 0.01685  # below the frozen nominal bound 16.85 mm


def test_resolve_rule_never_certifies_beyond_the_frozen_bound(tmp_path):
    # 20 mm exceeds the best frozen-point step at the nominal point (16.85 mm): splitting cannot help
    cfg = cover.CoverConfig.make(SMALL, roa_step=0.02, rule="resolve", max_level=1)
    out = tmp_path / "resolve_big.h5"
    cover.run_cover(cfg, out, workers=0, progress=False)
    c = certify.load(out)
    assert c.counts["certified"] == 0 and c.coverage == 0.0 and c.counts["undecided"] == 2
    assert c.nodes[0].status == "split"


def test_resolve_needs_roa_step_and_solver_tol_is_validated():
    with pytest.raises(ValueError, match=r"`rule` = 'resolve' needs `roa_step`"):
        cover.CoverConfig.make(SMALL, rule="resolve")
    for bad in (0.0, 1.0, float("nan"), True):
        with pytest.raises(ValueError, match=r"`solver_tol` must be a tolerance in \(0, 1\)"):
            cover.CoverConfig.make(SMALL, roa_step=STEP, solver_tol=bad)
    cfg = cover.CoverConfig.make(SMALL, roa_step=STEP, solver_tol=1e-5)
    assert cfg.solver_opts(1) == {"max_threads": 1, "tol_gap_abs": 1e-5, "tol_gap_rel": 1e-5,
                                    "tol_feas": 1e-5 / 10.0}    # feasibility tolerance = solver_tol / 10
    assert cover.CoverConfig.make(SMALL, roa_step=STEP).solver_opts(2) == {"max_threads": 2}
    # the default keeps the keys of existing files (resume), a tolerance is part of the key
    assert "solver_tol" not in cover.CoverConfig.make(SMALL, roa_step=STEP).to_dict()
    assert cfg.key() != cover.CoverConfig.make(SMALL, roa_step=STEP).key()


def test_resolve_scores_every_dimension_and_takes_the_smallest_better_half(monkeypatch):
    """The selection logic of ``resolve`` on given scores (the scoring SDP replaced by a table: its own behaviour
    is what the two tests above exercise): both halves of every splittable dimension are scored, and the smallest
    better half wins, here ``d`` (0.89) over ``Ps`` (0.98), the first to meet the target; then the worse half
    breaks a tie."""
    from certify.cover import split
    from hsim.model.params import UNCERTAIN

    root = dict(PDK)
    calls = []

    def table(gammas):
        def fake(tb, cfg, model):
            (name,) = [n for n in tb if tb[n] != root[n]]
            half = 0 if tb[name][0] == root[name][0] else 1
            calls.append((name, half))
            return gammas[name][half]
        return fake

    cfg = cover.CoverConfig.make(PDK, roa_step=0.012, rule="resolve")
    model = cfg.model()
    sol = {"P0": np.eye(8), "Pk": {}}
    for gammas, dim in (({"Ps": (0.98, 1.2), "d": (1.4, 0.89), "ksp": (1.3, 1.5)}, "d"),
                        ({"Ps": (1.2, 0.89), "d": (1.4, 0.89), "ksp": (1.3, 1.5)}, "Ps")):
        calls.clear()
        monkeypatch.setattr(split, "_score_half", table(gammas))
        assert UNCERTAIN[split.choose_split(root, cfg, model, sol)] == dim
        assert sorted(calls) == sorted((n, h) for n in gammas for h in (0, 1))


def test_resolve_half_scores_the_predicted_half_and_both_on_a_tie(monkeypatch):
    """``resolve-half``: per dimension only the half on which the box's own P certifies the larger float step is
    re-solved (both where the estimate does not tell them apart, as for ``d``, on which P does not depend), and
    the smallest score wins. The scoring SDP and the float estimate are replaced by tables."""
    from certify.cover import split
    from hsim.model.params import UNCERTAIN

    root = dict(PDK)
    calls = []

    def which(tb):
        (name,) = [n for n in tb if tb[n] != root[n]]
        return name, 0 if tb[name][0] == root[name][0] else 1

    def tables(gammas, steps):
        def score(tb, cfg, model):
            calls.append(which(tb))
            return gammas[which(tb)[0]][which(tb)[1]]

        def step(P0, Pk, tb, cfg, model):
            return steps[which(tb)[0]][which(tb)[1]]
        return score, step

    cfg = cover.CoverConfig.make(PDK, roa_step=0.012, rule="resolve-half")
    model = cfg.model()
    sol = {"P0": np.eye(8), "Pk": {}}
    steps = {"Ps": (0.010, 0.011), "d": (0.0105, 0.0105), "ksp": (0.0102, 0.0101)}
    for gammas, dim in (({"Ps": (0.80, 1.2), "d": (1.4, 0.89), "ksp": (1.3, 1.5)}, "d"),    # Ps's 0.80 is not scored
                        ({"Ps": (1.2, 0.85), "d": (1.4, 0.89), "ksp": (1.3, 1.5)}, "Ps")):
        calls.clear()
        score, step = tables(gammas, steps)
        monkeypatch.setattr(split, "_score_half", score)
        monkeypatch.setattr(split, "_roa_step_float", step)
        assert UNCERTAIN[split.choose_split(root, cfg, model, sol)] == dim
        assert sorted(calls) == [("Ps", 1), ("d", 0), ("d", 1), ("ksp", 0)]
    with pytest.raises(ValueError, match=r"`rule` = 'resolve-half' needs `roa_step`"):
        cover.CoverConfig.make(SMALL, rule="resolve-half")


def test_the_cli_offers_every_split_rule():
    from hsim_certify.cli.commands import cover as cli_cover

    assert cli_cover.RULES == cover.RULES


# -- the validity region decides what a quadratic certificate can prove (docs/roa.md Sec. 5) ---------------------
# Table 4's worst frozen corner (runs/roa/frozen_bound.md, `python -m scripts.reproduce.roa_frozen_bound`): in the
# paper's region (|x_p| <= 0.05 m, |P_L| <= 2/3 P_s) the optimum of its ROA SDP for 12 mm is gamma = 1.165 > 1 (no
# centred quadratic V proves 12 mm there; numerical) and its ROA-designed P proves 11.17 mm exactly; in the region
# |x_p| <= 0.03 m, |P_L| <= 0.5 P_s the same SDP has gamma < 1 and the design proves 12.5 mm exactly.
T4_WORST = {"Ps": 13.8e6, "beta": 710e6, "m": 11.4, "d": 200.0, "ksp": 3.07e-5, "k": 36e3}


@pytest.mark.parametrize("xp, pl_frac, proves_12mm", [((-0.05, 0.05), 2.0 / 3.0, False), ((-0.03, 0.03), 0.5, True)])
def test_the_region_decides_whether_12mm_is_provable_at_table4s_worst_corner(xp, pl_frac, proves_12mm):
    import dataclasses

    from certify.cover.config import _model_of
    from certify.cover.target import roa_target
    from certify.model import coords
    from certify.roa import design_roa

    box = {n: (v, v) for n, v in T4_WORST.items()}
    cfg = cover.CoverConfig.make(box, roa_step=0.012, xp=xp, pl_frac=pl_frac)
    model = _model_of(cfg)
    tg = dataclasses.replace(roa_target(box, cfg, model), reg=0.0)
    r = pdlf.solve_pdlf(model, coords.phi_box(box, model.base.Pr, model.coords), p_coords=(), verify=False, roa=tg,
                        eps=1e-7, solver_opts=cfg.solver_opts(1))
    # Clarabel ends this thin-box SDP "optimal_inaccurate" (its gamma agrees with the 1e-5-margin solve to 0.5 %):
    # this side is numerical evidence, the exact design below is the proof
    assert r.solver_status in ("optimal", "optimal_inaccurate")
    assert (r.gamma < 0.95) if proves_12mm else (r.gamma > 1.1), r.gamma
    d = design_roa(box, region=cfg.region())
    assert d.certified and (d.max_step >= 0.012) == proves_12mm, d.max_step
    assert 0.0111 < d.max_step < 0.0126


@pytest.mark.parametrize("name, step, region", [("table4_roa12", 0.012, ((-0.03, 0.03), 0.5)),
                                                ("table3_roa7", 0.007, ((-0.03, 0.03), 0.5))])
def test_checked_in_roa_run_configurations_name_the_smaller_region(name, step, region):
    from pathlib import Path

    from certify.cover.config import config_from_toml
    from certify.model.sector import Region

    kw = config_from_toml(Path(__file__).parent.parent / "runs" / "cover" / f"{name}.toml")
    run = {k: kw.pop(k) for k in ("out", "workers", "max_boxes")}
    cfg = cover.CoverConfig.make(kw.pop("ranges"), **kw)
    assert cfg.roa_step == step and cfg.region() == Region(*region) and cfg.rule == "roa"
    assert run == {"out": f"runs/cover/{name}.h5", "workers": 2, "max_boxes": 64}
    # the same step in the paper's region is refused by nothing but proves nothing (the worst corner's bound is
    # below it, docs/roa.md Sec. 5): the file must name its own region
    assert cover.CoverConfig.make(cfg.ranges, roa_step=step).region() == Region()


def _cover_tomls():
    from pathlib import Path

    return sorted((Path(__file__).parent.parent / "runs" / "cover").glob("*.toml"))


@pytest.mark.parametrize("path", _cover_tomls(), ids=lambda p: p.name)
def test_every_checked_in_cover_configuration_loads(path):
    # table4_common.toml did not (the nominal beta and m lie outside Table 4's ranges) until its [params] moved
    # the base point into the box
    from certify.cover.config import config_from_toml

    kw = config_from_toml(path)
    for k in ("out", "workers", "time_budget", "max_boxes", "plot"):
        kw.pop(k, None)
    cfg = cover.CoverConfig.make(kw.pop("ranges"), **kw)
    assert set(cfg.ranges) == {"Ps", "beta", "m", "d", "ksp", "k"}


@pytest.fixture(scope="module")
def small_region_file(tmp_path_factory):
    """Table 3 at 5 mm in |x_p| <= 0.03 m, |P_L| <= 0.5 P_s: one box (the main job's form, RANGES=STEP:X:F)."""
    out = tmp_path_factory.mktemp("roa_region") / "t3.h5"
    info = reproduce_roa_coverage(out, "table3", 0.005, workers=0, xp=(-0.03, 0.03), pl_frac=0.5)
    assert info["certified"] and info["boxes"] == 1
    return out


@pytest.mark.parametrize("field, value, why", [
    ("pl_frac", 0.9, "sector interval"),                 # a wider region: the stored sectors no longer bound it
    ("xp", [-0.006, 0.006], "is not certified by the exact ROA box bound"),   # a narrower one: the step leaves it
])
def test_an_edited_region_does_not_verify(small_region_file, tampered, field, value, why):
    def edit(f):
        r = json.loads(f.attrs["recipe"])
        r["config"][field] = value
        f.attrs["recipe"] = json.dumps(r)
        s = json.loads(f.attrs["sector"])            # its copy in `sector` edited alike, as a careful forger would
        s[field] = s["region"][field] = value
        f.attrs["sector"] = json.dumps(s)

    assert certify.load(small_region_file).status == "certified"
    cert = tampered(small_region_file, edit)
    assert cert.status == "unverified" and why in cert.reason, cert.reason
