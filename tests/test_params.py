"""hsim.model.params: SI values of Table 3, named ranges, overrides and validation messages."""
import dataclasses
import math

import pytest

from hsim.model import params as hp


def test_nominal_values_are_table3_in_si():
    p = hp.nominal()
    # Table 3 of the paper, converted: mm^2 -> m^2, mm -> m, MPa -> Pa, um/V -> m/V, kN/m -> N/m, cm^3 -> m^3
    assert p.A == 633e-6 and p.L == 0.61 and p.Kv == 0.0292 and p.w == 13.2e-3
    assert p.xi_v == 0.9 and p.omega_v == pytest.approx(2 * math.pi * 150)
    assert (p.Ps, p.Pr, p.m, p.d, p.beta, p.ksp, p.k) == (17.2e6, 0.0, 12.3, 250.0, 689e6, 28e-6, 30e3)
    assert p.V01 == p.V02 == 234e-6
    assert p.alpha == 1.0 and p.A1 == p.A2 == p.A


def test_uncertain_names_are_fields_and_replace_works():
    p = hp.nominal()
    for name in hp.UNCERTAIN:
        assert hasattr(p, name)
    q = dataclasses.replace(p, k=60e3)
    assert q.k == 60e3 and p.k == 30e3
    assert p.replace(m=13.0).m == 13.0


def test_named_ranges():
    t3 = hp.ranges("table3")
    assert tuple(t3) == hp.UNCERTAIN
    assert t3["beta"] == (345e6, 1030e6) and t3["k"] == (0.0, 60e3) and t3["ksp"] == (25e-6, 31e-6)
    t4 = hp.ranges("table4")
    assert t4["m"] == (11.0, 11.4) and t4["beta"] == (690e6, 710e6) and t4["k"] == (20e3, 36e3)
    # every nominal value of Table 3 lies in its Table 3 range
    p = hp.nominal()
    for name, (lo, hi) in t3.items():
        assert lo <= getattr(p, name) <= hi


def test_table4_volume_fraction_of_table3():
    # product of the side ratios of Table 4 over Table 3 (P_s, d equal; m 0.4/2.7; beta 20/685; ksp 5.6/6; k 16/60)
    f = hp.range_box_volume_fraction(hp.ranges("table4"), hp.ranges("table3"))
    assert f == pytest.approx((0.4 / 2.7) * (20 / 685) * (5.6 / 6) * (16 / 60), rel=1e-12)
    assert f < 0.0011


def test_toml_ranges_fill_missing_names(tmp_path):
    f = tmp_path / "box.toml"
    f.write_text("[params]\nk = 50e3\n[ranges]\nbeta = [600e6, 700e6]\nk = [40e3, 60e3]\n")
    box = hp.ranges(f)
    assert box["beta"] == (600e6, 700e6) and box["k"] == (40e3, 60e3)
    assert box["m"] == (12.3, 12.3)  # omitted: fixed at the base value
    params, box2 = hp.load_config(f)
    assert params.k == 50e3 and box2 == box


@pytest.mark.parametrize("field, value, message", [
    ("m", -1.0, r"`m` must be positive \[kg\], got -1.0"),
    ("beta", 0.0, r"`beta` must be positive \[Pa\], got 0.0"),
    ("A", float("nan"), r"`A` must be finite \[m\^2\], got nan"),
    ("omega_v", float("inf"), r"`omega_v` must be finite \[rad/s\], got inf"),
    ("xi_v", -0.1, r"`xi_v` must be non-negative \[-\], got -0.1"),
    ("Pr", -5.0, r"`Pr` must be non-negative \[Pa\], got -5.0"),
    ("V01", -1e-6, r"`V01` must be positive \[m\^3\], got -1e-06"),
])
def test_invalid_parameter_messages(field, value, message):
    with pytest.raises(ValueError, match=message):
        hp.Params(**{field: value})


def test_supply_must_exceed_return():
    with pytest.raises(ValueError, match=r"`Ps` must be greater than Pr = 20000000.0 \[Pa\], got 17200000.0"):
        hp.Params(Pr=2e7)


def test_unknown_and_malformed_overrides():
    with pytest.raises(ValueError, match=r"unknown parameter `mass`"):
        hp.apply_overrides(hp.nominal(), {"mass": 12.0})
    with pytest.raises(ValueError, match=r"--param expects NAME=VALUE, got 'k'"):
        hp.parse_overrides(["k"])
    with pytest.raises(ValueError, match=r"`k` must be a real number \[N/m\], got 'abc'"):
        hp.parse_overrides(["k=abc"])
    assert hp.parse_overrides(["k=60e3", "m = 12"]) == {"k": 60e3, "m": 12.0}


def test_invalid_ranges():
    with pytest.raises(ValueError, match=r"range of `m` must have lo <= hi \[kg\], got \[13.0, 11.0\]"):
        hp.ranges({"m": (13.0, 11.0)})
    with pytest.raises(ValueError, match=r"range of `beta` must be finite \[Pa\], got \[nan, 1.0\]"):
        hp.ranges({"beta": (float("nan"), 1.0)})
    with pytest.raises(ValueError, match=r"unknown uncertain parameter `L`"):
        hp.ranges({"L": (0.5, 0.7)})
    with pytest.raises(ValueError, match=r"`m` must be positive \[kg\], got -1.0"):
        hp.ranges({"m": (-1.0, 2.0)})
    with pytest.raises(ValueError, match=r"unknown range set 'table5'"):
        hp.ranges("table5")


def test_toml_errors(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[ranges]\nk = [40e3, 60e3]\n")
    with pytest.raises(ValueError, match=r"base value of `k` = 30000.0 \[N/m\] must lie inside its range"):
        hp.load_config(f)
    f.write_text("[parameters]\nk = 1\n")
    with pytest.raises(ValueError, match=r"unknown table\(s\) \['parameters'\]"):
        hp.load_config(f)
    f.write_text("[params]\nkk = 1\n")
    with pytest.raises(ValueError, match=r"unknown parameter `kk`"):
        hp.load_config(f)
    with pytest.raises(ValueError, match=r"does not exist"):
        hp.load_config(tmp_path / "missing.toml")
