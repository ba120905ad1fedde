"""The Python API of docs/python-api.md: the page's examples run as written; hsim.monte_carlo and its result."""
import json
import re
from pathlib import Path
from types import SimpleNamespace

import control             # python-control, from the `test` extra
import numpy as np
import pytest
import scipy.signal

import hsim
from hsim import ensemble as mc
from hsim.model.controller import QFT_DEN, QFT_NUM, Controller, qft
from hsim.model.params import UNCERTAIN, nominal
from loops import FOURTH_ORDER

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "python-api.md"
NOM = nominal()
# a short, cheap ensemble: 4 samples x 3 steps over 0.3 s (the loop settles within 0.31 s, docs example)
FAST = dict(corners=False, t_end=0.3, n_eval=301)


def _python_blocks(text):
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_the_page_runs_as_written(tmp_path, monkeypatch):
    """Every ```python block of docs/python-api.md, in order, in one namespace (files go below tmp_path)."""
    blocks = _python_blocks(PAGE.read_text())
    assert len(blocks) >= 6, "the page lost its examples"
    monkeypatch.chdir(tmp_path)
    ns = {"__name__": "python_api_page"}
    for i, code in enumerate(blocks):
        exec(compile(code, f"{PAGE.name} block {i + 1}", "exec"), ns)
    assert (tmp_path / "runs" / "api" / "mc.h5").is_file()


def test_block_extraction_sees_only_python_blocks():
    text = "a\n```python\nx = 1\n```\n```py\nnot run\n```\n```bash\nls\n```\n```python\ny = 2\n```\n"
    assert _python_blocks(text) == ["x = 1\n", "y = 2\n"]


def test_monte_carlo_is_run_plus_load_results(tmp_path):
    res = hsim.monte_carlo("table4", n=4, seed=3, out=tmp_path / "a.h5", **FAST)
    cfg = mc.MCConfig(ranges=hsim.params.ranges("table4"), n=4, seed=3, range_spec="table4", **FAST)
    assert res.config == cfg
    mc.run(cfg, tmp_path / "b.h5", progress=False)
    ref = mc.load_results(tmp_path / "b.h5")
    assert res.data["run"]["fingerprint"] == ref["run"]["fingerprint"]
    np.testing.assert_array_equal(np.asarray(mc.VERDICTS)[ref["verdict"]], res.verdict)
    np.testing.assert_array_equal(ref["status"], res.status)
    for j, m in enumerate(mc.METRICS):
        np.testing.assert_array_equal(res.metrics[m.name], ref["metrics"][:, j])
        assert res.metric_units[m.name] == m.unit
    for k in UNCERTAIN:
        np.testing.assert_array_equal(res.samples[k], ref["samples"][k])
    assert len(res) == 12 and res.seed == 3 and res.summary["seed"] == 3 and res.path == tmp_path / "a.h5"
    assert res.verdicts == {"decreasing": 0, "left-region": 0, "uncertified": 12, "violation": 0, "failed": 0}
    assert list(res.statuses) == ["success"] * 12
    # the same call resumes (nothing recomputed: the file is reused) and another seed is refused
    again = hsim.monte_carlo("table4", n=4, seed=3, out=tmp_path / "a.h5", **FAST)
    np.testing.assert_array_equal(again.metrics["overshoot"], res.metrics["overshoot"])
    with pytest.raises(ValueError, match=r"holds a run with a different configuration"):
        hsim.monte_carlo("table4", n=4, seed=4, out=tmp_path / "a.h5", **FAST)


def test_monte_carlo_bad_input_before_any_file(tmp_path):
    out = tmp_path / "x.h5"
    with pytest.raises(TypeError, match=r"seed"):
        hsim.monte_carlo("table4", n=4, out=out)
    with pytest.raises(ValueError, match=r"`seed` must be an integer >= 0, got None"):
        hsim.monte_carlo("table4", n=4, seed=None, out=out)
    with pytest.raises(ValueError, match=r"`n` must be an integer >= 0, got -1"):
        hsim.monte_carlo("table4", n=-1, seed=1, out=out)
    with pytest.raises(ValueError, match=r"unknown range set 'table5'"):
        hsim.monte_carlo("table5", n=4, seed=1, out=out)
    with pytest.raises(ValueError, match=r"hsim does not load certificate files"):
        hsim.monte_carlo("table4", n=4, seed=1, out=out, certificates="cert.h5")
    with pytest.raises(ValueError, match=r"transfer function must be proper"):
        hsim.monte_carlo("table4", n=4, seed=1, out=out, controller=([1.0, 0.0, 0.0], [1.0, 1.0]))
    assert not out.exists() and not (tmp_path / "x.parts").exists()


def test_monte_carlo_takes_python_control_and_static_gains(tmp_path):
    ref = hsim.monte_carlo({"k": (20e3, 40e3)}, n=4, seed=1, out=tmp_path / "q.h5", **FAST)
    res = hsim.monte_carlo({"k": (20e3, 40e3)}, n=4, seed=1, out=tmp_path / "pc.h5",
                           controller=control.tf(list(QFT_NUM), list(QFT_DEN)), **FAST)
    # the same realization (tf2ss of Eq. 53), so the same trajectories bit for bit; only the name differs
    np.testing.assert_array_equal(res.metrics["overshoot"], ref.metrics["overshoot"])
    assert res.config.controller.name == "controller" and ref.config.controller is qft()
    # a proportional controller (no state) and a 4-state python-control controller run without certificates
    # (orders 0 and 4: the kernels tests/test_hsim_safety.py compiles for its controllers)
    fourth = control.tf(*map(list, FOURTH_ORDER))
    for c, nc in ((50.0, 0), (fourth, 4)):
        r = hsim.monte_carlo({"k": (20e3, 40e3)}, n=2, seed=1, out=tmp_path / f"c{nc}.h5", **FAST, controller=c)
        assert r.config.controller.order == nc and r.verdicts["uncertified"] == len(r) == 6
        rec = json.loads((tmp_path / f"c{nc}.parts" / "run.json").read_text())["config"]["controller"]
        assert np.array(rec["A"]).size == nc ** 2


class _CoversAll:
    """A certificate set following hsim.ensemble.certificates whose lookup covers every sample (identity P)."""

    def __init__(self):
        self.loops = []

    def check_loop(self, base, controller):
        self.loops.append(controller)

    def describe(self):
        return [{"path": None, "kind": "test"}]

    def lookup(self, theta):
        n = len(theta["k"])
        return SimpleNamespace(P=np.tile(np.eye(8), (n, 1, 1)), index=np.zeros(n, dtype=np.int64),
                               x_lo=np.full(n, -0.05), x_hi=np.full(n, 0.05), pl_frac=np.full(n, 2 / 3),
                               g1=np.full(n, 1.0), g2=np.full(n, 0.0), h1=np.full(n, 1e20), h2=np.full(n, 0.0),
                               decay_rate=np.zeros(n))


def test_certificates_follow_the_protocol_and_need_three_states(tmp_path):
    certs = _CoversAll()
    res = hsim.monte_carlo({"k": (20e3, 40e3)}, n=2, seed=1, out=tmp_path / "c.h5", certificates=certs, **FAST)
    assert certs.loops == [qft()] and res.verdicts["uncertified"] == 0   # every trajectory got a Lyapunov verdict
    assert res.data["run"]["certificates"] == [{"path": None, "kind": "test"}]
    # the Lyapunov check is written for the 8-state T-S loop: with certificates, 3 controller states
    with pytest.raises(ValueError, match=r"controller must have 3 states, got 0"):
        hsim.monte_carlo({"k": (20e3, 40e3)}, n=2, seed=1, out=tmp_path / "g.h5", certificates=_CoversAll(),
                         controller=50.0, **FAST)


def _toml(tmp_path, controller_table):
    f = tmp_path / "run.toml"
    f.write_text("[params]\nk = 50e3\n[ranges]\nk = [40e3, 60e3]\n" + controller_table)
    return f


def test_run_configuration_with_a_controller_table(tmp_path):
    f = _toml(tmp_path, "[controller]\nname = \"half\"\nnum = [1.38e6, 3.45e7]\nden = [1, 124, 16128, 230400]\n")
    cfg = mc.MCConfig.from_toml(f, n=2, seed=1)
    half = Controller.from_tf(np.array(QFT_NUM) / 2, QFT_DEN, name="half")     # 2.76e6 / 2 = 1.38e6, ...
    assert cfg.controller == half and cfg.base.k == 50e3 and cfg.ranges["k"] == (40e3, 60e3)
    assert cfg.ranges["m"] == (NOM.m, NOM.m) and cfg.range_spec == str(f)
    res = hsim.monte_carlo(f, n=2, seed=1, out=tmp_path / "r.h5", **FAST)
    assert res.config.controller == half and res.data["run"]["config"]["controller"]["name"] == "half"
    # state space, the same loop; D defaults to 0
    f2 = tmp_path / "ss.toml"
    f2.write_text("[ranges]\nk = [20e3, 40e3]\n[controller]\nA = [[-1.0]]\nB = [1.0]\nC = [10.0]\n")
    assert mc.MCConfig.from_toml(f2, n=1, seed=1).controller.packed().tolist() == [1.0, -1.0, 1.0, 10.0, 0.0]
    # one source for the loop and for the box
    with pytest.raises(ValueError, match=r"the controller is given twice"):
        mc.MCConfig.from_toml(f, n=2, seed=1, controller=qft())
    with pytest.raises(ValueError, match=r"`base` comes from the \[params\] table"):
        hsim.monte_carlo(f, n=2, seed=1, out=tmp_path / "b.h5", base=NOM)
    with pytest.raises(ValueError, match=r"`ranges` comes from the run configuration"):
        mc.MCConfig.from_toml(f, ranges={}, seed=1)
    # without [controller] the default (Eq. 53), and controller= may choose another
    f3 = tmp_path / "plain.toml"
    f3.write_text("[ranges]\nk = [20e3, 40e3]\n")
    assert mc.MCConfig.from_toml(f3, seed=1).controller is qft()
    assert mc.MCConfig.from_toml(f3, seed=1, controller=50.0).controller.order == 0
    f4 = tmp_path / "noranges.toml"
    f4.write_text("[params]\nk = 50e3\n")
    with pytest.raises(ValueError, match=r"no \[ranges\] table"):
        mc.MCConfig.from_toml(f4, seed=1)
    bad = _toml(tmp_path, "[controller]\nnum = [1, 2, 3]\nden = [1, 1]\n")
    with pytest.raises(ValueError, match=r"run.toml: \[controller\]: transfer function must be proper"):
        mc.MCConfig.from_toml(bad, seed=1)


def test_mcconfig_converts_and_round_trips_controllers():
    cfg = mc.MCConfig(ranges=hsim.params.ranges("table4"), seed=1,
                      controller=scipy.signal.lti([2.76e4, 6.9e5], [1.0, 108.0, 120.0 ** 2]))
    assert isinstance(cfg.controller, Controller) and cfg.controller.order == 2
    assert mc.MCConfig.from_dict(cfg.to_dict()) == cfg
    assert mc.MCConfig(ranges=hsim.params.ranges("table4"), seed=1, controller=None).controller is qft()
    with pytest.raises(ValueError, match=r"`controller` must be a hsim Controller, a number"):
        mc.MCConfig(ranges=hsim.params.ranges("table4"), seed=1, controller=object())


def test_package_root_exports():
    for name in ("monte_carlo", "MonteCarloResult", "Status", "as_controller", "simulate", "Trajectory"):
        assert name in hsim.__all__ and getattr(hsim, name) is not None
    assert hsim.monte_carlo is mc.monte_carlo and hsim.Status is hsim.simulation.Status
