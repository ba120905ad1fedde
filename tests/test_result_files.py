"""Result files describe themselves (issue "Users' side"): a reader that knows only the file (MATLAB, Julia,
h5dump) finds the name of every integer code, the columns and units of every table, the unit of every time
and sample dataset, rtol with the per-state atol, and the order of the axes.

The files of a tiny ``hsim simulate --out`` and a tiny Monte Carlo (4 samples, one step of 0.02 m, 0.05 s,
two chunks) are read back with h5py by attribute names only. Expected names come from the documentation:
the verdict table of docs/montecarlo.md, the state order and units of hsim/model/closed_loop.py.
"""
import json
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from hsim import ensemble as mc
from hsim.io import describe_dataset
from hsim.model.params import UNCERTAIN, nominal
from hsim_certify.cli.hsim import main

NOM = nominal()
BOX = {k: (getattr(NOM, k),) * 2 for k in UNCERTAIN} | {"k": (25e3, 35e3)}   # only k varies
K_SPLIT = 30e3                                                               # samples below: "covered"


class _TagCertificates:
    """Not a certificate: a set that "covers" the samples with k < 30 kN/m with P = I and a region
    |x_p| <= 1 mm, so that the file holds a certificate index, region exits and V values to describe."""

    def check_loop(self, base, controller):
        return None

    def describe(self):
        return [{"index": 0, "path": None, "kind": "test-tag"}]

    def lookup(self, theta):
        n = theta["k"].size
        big = np.full(n, 1e30)
        return SimpleNamespace(P=np.tile(np.eye(8), (n, 1, 1)), index=np.where(theta["k"] < K_SPLIT, 0, -1),
                               x_lo=np.full(n, -1e-3), x_hi=np.full(n, 1e-3), pl_frac=np.ones(n), g1=big, g2=-big,
                               h1=big, h2=-big, decay_rate=np.zeros(n))


def _cfg():
    return mc.MCConfig(ranges=BOX, n=4, seed=1, steps=(0.02,), corners=False, t_end=0.05, n_eval=51, chunk=2,
                       store=2, range_spec="test")


@pytest.fixture(scope="module")
def mc_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc") / "m.h5"
    mc.run(_cfg(), out, certificates=_TagCertificates(), progress=False)
    return out


@pytest.fixture(scope="module")
def sim_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "s.h5"
    assert main(["simulate", "--x-pd", "0.02", "--t-end", "0.05", "--n-eval", "51", "--out", str(out),
                 "--json"]) == 0
    return out


def _j(obj, name):
    return json.loads(obj.attrs[name])


def _datasets(fh):
    out = {}
    fh.visititems(lambda name, obj: out.__setitem__(name, obj) if isinstance(obj, h5py.Dataset) else None)
    return out


def _check_self_described(fh) -> dict:
    """The generic rules of every file; returns name -> kind ('enum', 'table', 'unit')."""
    kinds, lengths = {}, {}
    for name, d in _datasets(fh).items():
        axes = _j(d, "axes")
        assert isinstance(axes, list) and len(axes) == d.ndim, name
        for ax, n in zip(axes, d.shape):           # one axis name, one length, in the whole file
            assert lengths.setdefault(ax, n) == n, (name, ax)
        names = _j(d, "names") if "names" in d.attrs else None
        if isinstance(names, dict):
            kinds[name] = "enum"
            assert d.dtype.kind == "i" and not {"unit", "columns"} & set(d.attrs), name
            assert all(str(int(k)) == k for k in names), name
            assert {str(int(c)) for c in np.unique(d[()])} <= set(names), name     # every code present has a name
        elif "columns" in d.attrs:
            kinds[name] = "table"
            cols, units = _j(d, "columns"), _j(d, "units")
            assert len(cols) == len(units) == d.shape[-1] and len(set(cols)) == len(cols), name
            assert all(isinstance(u, str) and u for u in units) and "unit" not in d.attrs, name
            assert names is None or names == cols, name        # metrics: the older list of names, the same
        else:
            kinds[name] = "unit"
            assert isinstance(d.attrs["unit"], str) and d.attrs["unit"], name
    a = fh.attrs
    assert "C, row-major" in a["conventions"]
    assert a["rtol_unit"] == "-" and 0 < float(a["rtol"]) < 0.1
    atol = np.asarray(a["atol"])
    assert atol.ndim == 1 and np.all(atol > 0)
    assert len(_j(fh, "atol_columns")) == len(_j(fh, "atol_units")) == atol.size
    return kinds


def test_trajectory_file_describes_itself(sim_file):
    with h5py.File(sim_file, "r") as fh:
        kinds = _check_self_described(fh)
        assert kinds == {"t": "unit", "x": "table", "u": "unit"}
        t, x, u = fh["t"], fh["x"], fh["u"]
        assert t.attrs["unit"] == "s" and u.attrs["unit"] == "V"
        assert _j(x, "axes") == ["time", "state"] and x.shape == (t.shape[0], 9)   # full model, 3 controller states
        cols, units = _j(x, "columns"), _j(x, "units")
        assert cols[:6] == ["x_p", "v_p", "P_1", "P_2", "x_v", "v_v"] and units[:6] == ["m", "m/s", "Pa", "Pa", "m", "m/s"]
        assert cols == _j(fh, "state_names") == _j(fh, "atol_columns") and units == _j(fh, "atol_units")
        assert fh.attrs["x_pd_unit"] == "m" and fh.attrs["t_last_unit"] == "s"
        assert _j(fh, "params_units")["k"] == "N/m" and set(_j(fh, "params_units")) == set(_j(fh, "params"))


def test_monte_carlo_file_describes_itself(mc_file):
    with h5py.File(mc_file, "r") as fh:
        kinds = _check_self_described(fh)
        assert {k for k, v in kinds.items() if v == "enum"} == {"kind", "status", "verdict", "exit_code", "cert_id"}
        assert {k for k, v in kinds.items() if v == "table"} == {"stats", "counters", "metrics", "traj"}
        # verdict codes as in the table of docs/montecarlo.md
        assert _j(fh["verdict"], "names") == {"0": "decreasing", "1": "left-region", "2": "uncertified",
                                              "3": "violation", "4": "failed"}
        # the tag set covers k < 30 kN/m only and its region ends at x_p = 1 mm: both sides appear
        assert set(np.unique(fh["cert_id"][()])) == {-1, 0} and _j(fh["cert_id"], "names")["-1"] == "none"
        assert 0 in fh["exit_code"][()] and np.any(fh["exit_code"][()] != 0)
        M = fh["x_pd"].shape[0]
        assert M == 4 and fh["x_pd"].attrs["unit"] == "m"
        for name in ("exit_time", "t_last", "traj_t"):
            assert fh[name].attrs["unit"] == "s", name
        g = fh["samples"]
        assert sorted(_j(g, "columns")) == sorted(g) == sorted(UNCERTAIN) and len(_j(g, "units")) == len(g)
        for k, unit in zip(_j(g, "columns"), _j(g, "units")):
            assert g[k].attrs["unit"] == unit and _j(g[k], "axes") == ["trajectory"] and g[k].shape == (M,)
        assert g["k"].attrs["unit"] == "N/m" and g["Ps"].attrs["unit"] == "Pa"
        for name in ("stats", "counters", "metrics"):
            assert _j(fh[name], "axes")[0] == "trajectory" and fh[name].shape[0] == M, name
        traj = fh["traj"]
        assert _j(traj, "axes") == ["stored", "time", "quantity"]
        assert traj.shape == (fh["traj_index"].shape[0], fh["traj_t"].shape[0], 3) == (2, 11, 3)   # store=2, 51/5
        assert _j(traj, "columns") == ["x_p", "u_v", "V"] and _j(traj, "units")[:2] == ["m", "V"]
        assert _j(fh, "atol_units")[:4] == ["m", "m/s", "Pa", "Pa"] and len(_j(fh, "atol_columns")) == 9


def test_resume_from_chunks_in_the_earlier_format(tmp_path, mc_file):
    """The chunk files keep the format they had before the files described themselves (the datasets and
    attributes of files.write_chunk); a resumed run consolidates them to the same values, fingerprint and
    attributes as the uninterrupted run."""
    def stop(i):
        raise KeyboardInterrupt

    out = tmp_path / "r.h5"
    with pytest.raises(KeyboardInterrupt):
        mc.run(_cfg(), out, certificates=_TagCertificates(), progress=False, on_chunk=stop)
    chunks = sorted((tmp_path / "r.parts" / "chunks").glob("chunk_*.h5"))
    assert len(chunks) == 1 and not out.exists()
    with h5py.File(chunks[0], "r") as ch:
        assert set(ch) == {"status", "n_out", "t_last", "stats", "counters", "metrics", "verdict", "exit_time",
                           "exit_code", "cert_id", "stored_index", "dec"}
        assert set(ch.attrs) == {"chunk", "start", "stop", "fingerprint"}
        assert not any(ch[k].attrs for k in ch)
    mc.run(_cfg(), out, certificates=_TagCertificates(), progress=False)
    with h5py.File(mc_file, "r") as a, h5py.File(out, "r") as b:
        da, db = _datasets(a), _datasets(b)
        assert da.keys() == db.keys()
        for k in da:
            np.testing.assert_array_equal(da[k][()], db[k][()], err_msg=k)
            assert dict(da[k].attrs) == dict(db[k].attrs), k
        assert a.attrs["fingerprint"] == b.attrs["fingerprint"] == json.loads(
            (tmp_path / "r.parts" / "run.json").read_text())["fingerprint"]


def test_describe_dataset_checks_the_shape(tmp_path):
    with h5py.File(tmp_path / "d.h5", "w") as fh:
        d = fh.create_dataset("a", data=np.zeros((4, 3)))
        describe_dataset(d, ["row", "column"], columns=["p", "q", "r"], units=["m", "s", "-"])   # 3 == 3
        assert _j(d, "columns") == ["p", "q", "r"] and _j(d, "units") == ["m", "s", "-"]
        for cols in (["p", "q"], ["p", "q", "r", "s"]):                                         # 3 -+ 1
            with pytest.raises(ValueError, match=r"`columns` of /a must have one entry per index of its last axis"):
                describe_dataset(d, ["row", "column"], columns=cols, units=["-"] * len(cols))
        with pytest.raises(ValueError, match=r"`units` of /a must have one entry"):
            describe_dataset(d, ["row", "column"], columns=["p", "q", "r"], units=["m"])
        with pytest.raises(ValueError, match=r"`columns` and `units` of /a must be given together"):
            describe_dataset(d, ["row", "column"], columns=["p", "q", "r"])
        with pytest.raises(ValueError, match=r"`axes` of /a must name each of its 2 dimensions, got \['row'\]"):
            describe_dataset(d, ["row"], unit="m")
        e = fh.create_dataset("e", data=np.array([0, 2, -1]))
        describe_dataset(e, ["trajectory"], names={-1: "none", 0: "zero", 2: "two"})
        assert _j(e, "names") == {"-1": "none", "0": "zero", "2": "two"}
