"""The figures: each one is written from small real data and carries the elements it promises.

Figures are captured when saved (``Figure.savefig`` is wrapped) and inspected through their
artists: legend texts, titles, tick labels (their rendered boxes must not overlap), text
annotations. Every expected number is recomputed here from the same input data
(``hsim.metrics.step_info``, the result file, the certificate's boxes, ``RoaAnalysis``).
"""
import dataclasses
import itertools

import matplotlib
import matplotlib.pyplot
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from certify import cover
from certify.cover.plot import MAX_TICKS, plot_coverage
from certify.roa import design_roa, relative_box
from hsim import ensemble as mc
from hsim import plots
from hsim.metrics import step_info
from hsim.model import params as hp
from hsim.simulation import simulate
from hsim_certify.roa_plot import plot_roa

matplotlib.use("Agg")

# small boxes around the nominal point, as in tests/test_cover.py: beta, m +-2 % needs one split
# with a common P; k_sp in [25, 300] um/V contains frozen unstable points (refuted boxes)
SMALL = {"beta": (689e6 * 0.98, 689e6 * 1.02), "m": (12.3 * 0.98, 12.3 * 1.02)}
TINY = {"beta": (689e6 * 0.995, 689e6 * 1.005), "m": (12.3 * 0.995, 12.3 * 1.005)}    # one box
KSP_WIDE = {"ksp": (25e-6, 300e-6)}


@pytest.fixture
def figs(monkeypatch):
    """Every Figure saved during the test, with the file name, in order."""
    saved = []
    orig = Figure.savefig

    def spy(self, fname, *a, **kw):
        saved.append((self, str(fname)))
        return orig(self, fname, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", spy)
    return saved


def _legend_texts(fig):
    out = []
    for lg in [a.get_legend() for a in fig.axes] + list(fig.legends):
        if lg is not None:
            out += [t.get_text() for t in lg.get_texts()] + [lg.get_title().get_text()]
    return out


def _all_texts(fig):
    return [t.get_text() for t in fig.findobj(matplotlib.text.Text)]


def _assert_ticks_readable(fig):
    """At most MAX_TICKS ticks per axis, and no two tick labels of the figure overlap once drawn."""
    canvas = FigureCanvasAgg(fig)              # the figure was closed after saving: a fresh canvas
    canvas.draw()
    r = canvas.get_renderer()
    boxes = []
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            locs = [v for v in axis.get_majorticklocs() if min(lim) <= v <= max(lim)]
            assert len(locs) <= MAX_TICKS
            assert len(locs) >= 2 or not any(t.get_visible() and t.get_text() for t in axis.get_ticklabels())
            boxes += [t.get_window_extent(r) for t in axis.get_ticklabels()
                      if t.get_visible() and t.get_text() and min(lim) <= t.get_position()[axis is ax.yaxis] <= max(lim)]
            assert axis.get_offset_text().get_text() == ""          # no "+6.89e8" offset labels
    for a, b in itertools.combinations(boxes, 2):
        assert not a.overlaps(b), "tick labels overlap"


def test_tick_check_detects_crowded_labels():
    fig, ax = matplotlib.pyplot.subplots(figsize=(1.5, 1.5))
    ax.set_yticks([])
    ax.set_xlim(681.2e6, 696.8e6)                           # beta in Pa: long labels
    ax.set_xticks(np.linspace(681.2e6, 696.8e6, 4))         # within the tick budget, but overlapping
    ax.ticklabel_format(axis="x", useOffset=False, style="plain")
    with pytest.raises(AssertionError, match="tick labels overlap"):
        _assert_ticks_readable(fig)
    ax.set_xticks(np.linspace(681.2e6, 696.8e6, MAX_TICKS + 1))
    with pytest.raises(AssertionError, match=f"assert {MAX_TICKS + 1} <= {MAX_TICKS}"):
        _assert_ticks_readable(fig)                          # one tick too many
    matplotlib.pyplot.close(fig)


# ---------------------------------------------------------------------------
# plot_step (hsim simulate --plot)
# ---------------------------------------------------------------------------
def test_plot_step_annotates_step_info(figs, tmp_path):
    tr = simulate(x_pd=0.04, t_end=0.6, t_eval=np.linspace(0, 0.6, 301))
    out = tmp_path / "step.png"
    plots.plot_step(tr, out)
    assert out.stat().st_size > 10_000
    fig = figs[-1][0]
    info = step_info(tr.t, tr.x[:, 0], tr.x_pd)
    assert np.isfinite(info["settling_time"]) and info["overshoot"] > 0     # settles inside 0.6 s, overshoots
    legend = _legend_texts(fig)
    assert f"overshoot {info['overshoot']:.3g} %" in legend
    assert f"settling time {info['settling_time']:.3g} s" in legend
    assert any(t.startswith("settling band \u00b12 %") for t in legend)
    assert "spool x_v [\u00b5m]" in [a.get_ylabel() for a in fig.axes]
    assert not any("[um]" in t for t in _all_texts(fig))


def test_plot_step_without_settling_says_na(figs, tmp_path):
    # 50 ms: the response has not reached the 2 % band yet (settling time NaN in step_info)
    tr = simulate(x_pd=0.04, t_end=0.05, t_eval=np.linspace(0, 0.05, 51))
    assert not np.isfinite(step_info(tr.t, tr.x[:, 0], tr.x_pd)["settling_time"])
    plots.plot_step(tr, tmp_path / "short.png")
    fig = figs[-1][0]
    legend = _legend_texts(fig)
    assert not any(t.startswith(("settling time", "overshoot")) for t in legend)     # nothing to mark
    assert "overshoot 0 %, settling time (2 %) n/a" in fig.axes[0].get_title()


# ---------------------------------------------------------------------------
# Fig. 2 (hsim mc --plots)
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mc_result(tmp_path_factory):
    """14 trajectories: the 4 corners of (m, k) and 3 Sobol points, 2 steps, 0.5 s; envelope tol 0.05."""
    nom = hp.nominal()
    rg = {n: (getattr(nom, n), getattr(nom, n)) for n in hp.UNCERTAIN} | {"k": (20e3, 40e3), "m": (11.0, 13.0)}
    cfg = mc.MCConfig(ranges=rg, n=3, seed=1, steps=(0.02, 0.04), t_end=0.5, n_eval=201, store=3,
                      range_spec="tiny", envelope=mc.Envelope(tol=0.05))
    out = tmp_path_factory.mktemp("mc") / "mc.h5"
    mc.run(cfg, out, progress=False)
    return mc.load_results(out)


def test_fig2_band_envelope_and_order(mc_result, figs, tmp_path):
    res = mc_result
    files = plots.plot_fig2(res, tmp_path / "fig2")
    assert [f[-4:] for f in files] == [".png", ".pdf"] and all((tmp_path / f).stat().st_size > 10_000 for f in files)
    fig = figs[0][0]
    legend = _legend_texts(fig)
    assert any("envelope (assumed" in t for t in legend)
    assert any(t.startswith("ensemble band: min / max") for t in legend)
    t = res["traj_t"]
    lo, hi = mc.Envelope(tol=0.05).bounds(t)          # the recorded envelope, not the default one (tol 0.02)
    axes = np.array(fig.axes).reshape(2, 2)
    for c, s in enumerate((0.02, 0.04)):
        sel = np.isclose(res["x_pd"][res["traj_index"]], s)
        y = res["traj"][sel, :, 0] / s
        ax = axes[0, c]
        grey = next(p for p in ax.collections if isinstance(p, PolyCollection))
        v = grey.get_paths()[0].vertices
        assert np.max(v[:, 1]) == pytest.approx(np.max(hi)) and np.min(v[:, 1]) == pytest.approx(np.min(lo))
        band = [ln for ln in ax.lines if ln.get_color() == "k"]
        np.testing.assert_allclose(band[0].get_ydata(), np.nanmin(y, axis=0))
        np.testing.assert_allclose(band[1].get_ydata(), np.nanmax(y, axis=0))
        corners = [ln for ln in ax.lines if ln.get_color() == "tab:blue"]
        randoms = [ln for ln in ax.lines if ln.get_color() == "tab:purple"]
        kinds = res["kind"][res["traj_index"][sel]]
        assert len(corners) == np.sum(kinds == 0) == 4 and len(randoms) == np.sum(kinds == 1) == 3
        assert min(ln.get_zorder() for ln in corners) > max(ln.get_zorder() for ln in randoms)
        of = np.isclose(res["x_pd"], s)
        n_in = int(np.sum(res["metrics"][of, res["metric_names"].index("in_envelope")] == 1))
        assert f"inside the envelope: {n_in} of {int(of.sum())}" in ax.get_title()


def test_fig2_explicit_envelope_overrides_the_recorded_one(mc_result, figs, tmp_path):
    plots.plot_fig2(mc_result, tmp_path / "fig2", envelope=mc.Envelope(tol=0.3))
    ax = figs[0][0].axes[0]
    grey = next(p for p in ax.collections if isinstance(p, PolyCollection))
    _, hi = mc.Envelope(tol=0.3).bounds(mc_result["traj_t"])
    assert np.max(grey.get_paths()[0].vertices[:, 1]) == pytest.approx(np.max(hi))


def test_samples_plot_writes_micrometres(mc_result, figs, tmp_path):
    plots.plot_samples(mc_result, tmp_path / "samples")
    labels = [a.get_xlabel() for a in figs[0][0].axes] + [a.get_ylabel() for a in figs[0][0].axes]
    assert "k_sp [\u00b5m/V]" in labels and not any("um/V" in t for t in labels)


# ---------------------------------------------------------------------------
# coverage map (certify cover --plot)
# ---------------------------------------------------------------------------
def _cover(tmp_path, name, ranges, **kw):
    run_kw = {"max_boxes": kw.pop("max_boxes")} if "max_boxes" in kw else {}
    cfg = cover.CoverConfig.make(ranges, **({"p_coords": (), "decay_steps": 0} | kw), min_width=1 / 8)
    out = tmp_path / f"{name}.h5"
    cover.run_cover(cfg, out, workers=0, progress=False, **run_kw)
    return cover.load_cover(out)


def test_coverage_one_box_is_a_message(figs, tmp_path):
    cert = _cover(tmp_path, "one", TINY)
    assert len(cert.boxes) == 1 and cert.boxes[0].status == "certified"
    out = plot_coverage(cert, tmp_path / "one.png")
    assert out.stat().st_size > 5_000
    fig = figs[-1][0]
    texts = _all_texts(fig)
    assert "1 box: the whole range is certified" in texts
    assert not any(a.images for a in fig.axes)                                   # no panels
    assert "ROA" not in fig.axes[0].get_title()                                  # no ROA target
    lo, hi = TINY["beta"]
    assert any(f"beta in [{lo * 1e-6:.4g}, {hi * 1e-6:.4g}] MPa" in t for t in texts)


def test_coverage_title_names_the_roa_step(figs, tmp_path):
    # 20 mm exceeds what any box of this size proves (tests/test_cover_roa.py): one undecided box
    cert = _cover(tmp_path, "roa", SMALL, roa_step=0.02, max_level=0, p_coords=None, decay_steps=None)
    assert cert.config.roa_step == 0.02 and [b.status for b in cert.boxes] == ["undecided"]
    plot_coverage(cert, tmp_path / "roa.png")
    fig = figs[-1][0]
    assert "x_pd = 20 mm" in fig.axes[0].get_title() and "ROA-targeted" in fig.axes[0].get_title()
    assert "1 box: the whole range is undecided" in _all_texts(fig)


def test_coverage_strip_legend_counts_and_volumes(figs, tmp_path):
    cert = _cover(tmp_path, "ksp", KSP_WIDE, max_boxes=8)
    c = cert.counts
    assert c["certified"] >= 1 and c["refuted"] >= 1 and c["pending"] >= 1      # three statuses in the legend
    plot_coverage(cert, tmp_path / "ksp.png")
    fig = figs[-1][0]
    assert len(fig.axes) == 1 and fig.axes[0].get_xlabel() == "k_sp [\u00b5m/V]"    # one split parameter: a strip
    legend = _legend_texts(fig)
    for st in ("certified", "refuted", "pending"):
        n = c[st]
        vol = sum(b.volume_fraction for b in cert.boxes if b.status == st)
        assert any(t.startswith(st) and t.endswith(f": {n} box{'es' if n != 1 else ''}, {100 * vol:.4g} % of volume")
                   for t in legend), (st, legend)
    assert not any(t.startswith("undecided") for t in legend)                   # absent statuses are not listed
    assert any(f"{100 * cert.coverage:.4g} % of the volume certified" in t for t in _all_texts(fig))
    _assert_ticks_readable(fig)


def test_coverage_corner_plot_only_split_parameters(figs, tmp_path):
    cert = _cover(tmp_path, "mksp", {"m": SMALL["m"], **KSP_WIDE}, max_boxes=6)
    plot_coverage(cert, tmp_path / "mksp.png")
    fig = figs[-1][0]
    panels = [a for a in fig.axes if a.get_visible()]
    assert len(panels) == 1 and panels[0].images                                 # (m, k_sp): one panel
    assert (panels[0].get_xlabel(), panels[0].get_ylabel()) == ("m [kg]", "k_sp [\u00b5m/V]")
    assert any("not split" in t and "beta = 689 MPa" in t for t in _legend_texts(fig))
    _assert_ticks_readable(fig)
    # a cell inside one box (no other split parameter: no volume above it to mix) has its status colour
    lg = fig.legends[0]
    colour = {t.get_text().split(":")[0].split(" (")[0]: h.get_facecolor()[:3]
              for t, h in zip(lg.get_texts(), lg.legend_handles)}
    corner = next(b for b in cert.boxes if b.bounds["m"][0] == SMALL["m"][0] and b.bounds["ksp"][0] == 25e-6)
    rgb = panels[0].images[0].get_array()                   # origin lower: [0, 0] is (m_lo, ksp_lo)
    np.testing.assert_allclose(rgb[0, 0], colour[corner.status])


def test_coverage_unverified_is_never_drawn_as_certified(figs, tmp_path):
    cert = _cover(tmp_path, "one", TINY)
    cert.boxes[0].status = "unverified"          # as after a failed exact re-verification
    plot_coverage(cert, tmp_path / "bad.png")
    assert "1 box: the whole range is unverified (failed exact re-verification)" in _all_texts(figs[-1][0])


def test_coverage_bad_grid(tmp_path):
    cert = _cover(tmp_path, "one", TINY)
    with pytest.raises(ValueError, match=r"`grid` must be an integer >= 1 \(cells per axis\), got 0"):
        plot_coverage(cert, tmp_path / "x.png", grid=0)
    plot_coverage(cert, tmp_path / "x.png", grid=1)


# ---------------------------------------------------------------------------
# ROA figure (certify roa --plot)
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def box_analysis():
    """Common P for the +-0.5 % box around nominal, designed for a 12 mm step (tests/test_roa.py)."""
    d = design_roa(relative_box(0.005), x_pd=0.012)
    assert d.certified
    return d.analysis


def test_plot_roa_is_self_explanatory(box_analysis, figs, tmp_path):
    an = box_analysis
    out = tmp_path / "roa.png"
    res = plot_roa(an, out, n_traj=1, seed=3, t_end=0.3, extra_steps=(0.02,))
    assert out.stat().st_size > 10_000
    fig = figs[-1][0]
    ax = fig.axes[0]
    assert ax.get_xlabel().endswith("[mm]") and ax.get_ylabel().endswith("[MPa]")
    legend = _legend_texts(fig)
    kmin, kmax = an.ranges["k"]
    assert f"{{V \u2264 c*}}: c* = {res['c_star']:.5g} (k = {kmin / 1e3:g} kN/m)" in legend
    assert f"{{V \u2264 c*}}: c* = {res['c_star']:.5g} (k = {kmax / 1e3:g} kN/m)" in legend
    assert f"face that sets c*: {res['binding_face']}" in legend
    assert any(t.startswith("validity region at P_s,min") for t in legend)
    assert f"target step x_pd = {res['x_pd'] * 1e3:.4g} mm\n(the largest certified step)" in legend
    assert f"x_pd = {res['x_pd'] * 1e3:.4g} mm: certified" in legend
    assert "x_pd = 20 mm: not certified" in legend
    assert res["x_pd"] == an.max_step(1) and res["c_star"] == an.c_star(res["x_pd"])
    # the thick line is the binding face: for "P_L <= f P_s" the horizontal line at + f P_s,min
    thick = [ln for ln in ax.lines if ln.get_linewidth() == 3.0]
    fp = an.region.pl_frac * an.ranges["Ps"][0] * 1e-6
    assert res["binding_face"] == "P_L <= f P_s" and len(thick) == 1
    np.testing.assert_allclose(thick[0].get_ydata(), [fp, fp])
    assert "NOT A PROOF" not in ax.get_title()


def test_plot_roa_without_proof_says_so(box_analysis, figs, tmp_path):
    an = dataclasses.replace(box_analysis, proof=False, reasons=["test"])
    plot_roa(an, tmp_path / "np.png", n_traj=0, t_end=0.2)
    fig = figs[-1][0]
    assert "NOT A PROOF" in fig.axes[0].get_title()
    assert any(t.endswith("inside the sublevel set (not a proof)") for t in _legend_texts(fig))


def test_plot_roa_bad_input(box_analysis, tmp_path):
    with pytest.raises(ValueError, match=r"`analysis.kind` must be 'cqlf' \(a common P\), got 'pdlf-cover'"):
        plot_roa(dataclasses.replace(box_analysis, kind="pdlf-cover"), tmp_path / "x.png")
    with pytest.raises(ValueError, match=r"`x_pd` must be a finite non-zero step \[m\], got 0.0"):
        plot_roa(box_analysis, tmp_path / "x.png", x_pd=0.0)
    with pytest.raises(ValueError, match=r"`n_traj` must be an integer >= 0, got -1"):
        plot_roa(box_analysis, tmp_path / "x.png", n_traj=-1)
    with pytest.raises(ValueError, match=r"`t_end` must be a finite time > 0 \[s\], got 0"):
        plot_roa(box_analysis, tmp_path / "x.png", t_end=0)
