"""The files of a run: work directory, chunk files, fingerprint, consolidated result.

``run(cfg, "X.h5")`` keeps its work files in ``X.parts/`` (a directory ``D`` keeps them
in ``D`` and the result in ``D/mc.h5``): ``run.json`` (configuration, certificates,
code version and their fingerprint), ``lock`` while a run uses the directory
(:func:`hsim.io.work_lock`) and ``chunks/chunk_NNNNNN.h5``, each written atomically
with its rows and the fingerprint. The consolidated file is assembled chunk by chunk
(memory does not grow with the number of trajectories). A file of another run is
never mixed into this one.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np

from hsim.ensemble.kernel import COUNTERS, DECIMATED, METRIC_INDEX, METRICS, VERDICTS, integration_failed
from hsim.io import CONTROLLER_STATE_UNIT, CONVENTIONS, atomic_h5, code_version, describe_dataset, write_text_atomic
from hsim.lyapunov import EXIT_NAMES
from hsim.model.closed_loop import STATE_UNITS, state_names
from hsim.model.params import UNCERTAIN, UNITS
from hsim.ode.common import STATS_FIELDS
from hsim.simulation import STATUS_NAMES, default_atol

__all__ = ["fingerprint", "load_results"]

#: Per-trajectory datasets of a chunk file (besides ``stored_index`` and ``dec``).
PER_TRAJ = ("status", "n_out", "t_last", "stats", "counters", "metrics", "verdict", "exit_time", "exit_code",
            "cert_id")
_ENV = METRIC_INDEX["in_envelope"]
#: Codes of the result's ``kind`` dataset (:class:`hsim.ensemble.design.Design`).
KIND_NAMES = {0: "corner", 1: "random"}


def fingerprint(meta: dict) -> str:
    """SHA-256 (hex) of the canonical JSON of a run's configuration, certificates and code version."""
    core = {k: meta[k] for k in ("config", "certificates", "version")}
    return hashlib.sha256(json.dumps(core, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def paths(out):
    """``X.h5`` -> (X.parts/, X.h5); a directory D -> (D/, D/mc.h5)."""
    out = Path(out)
    if out.suffix == ".h5":
        return out.parent / (out.stem + ".parts"), out
    return out, out / "mc.h5"


def chunk_path(out_dir: Path, i: int) -> Path:
    return out_dir / "chunks" / f"chunk_{i:06d}.h5"


def result_mismatch(final: Path, fp: str) -> str:
    """Why an existing file is not the consolidated result of the run with fingerprint ``fp`` ('' if it is)."""
    try:
        with h5py.File(final, "r") as fh:
            got = fh.attrs.get("fingerprint")
    except OSError:
        return "is not an hsim mc result (not a readable HDF5 file)"
    if got is None:
        return "is not the result of an hsim mc run of this configuration (no run fingerprint)"
    got = got.decode() if isinstance(got, bytes) else str(got)
    if got != fp:
        return f"holds the result of another configuration (fingerprint {got[:12]}..., this run {fp[:12]}...)"
    return ""


def work_mismatch(out_dir: Path, meta: dict) -> str:
    """Why ``<out_dir>/run.json`` is not this run's ('' if it is or if there is none)."""
    run_json = out_dir / "run.json"
    if not run_json.is_file():
        return ""
    try:
        old = json.loads(run_json.read_text())
    except (ValueError, UnicodeDecodeError):
        return f"{run_json} is not readable JSON"
    if not isinstance(old, dict):
        return f"{run_json} is not a run description"
    if old.get("fingerprint") == meta["fingerprint"]:
        return ""
    what = [k for k in ("config", "certificates", "version")      # compared as JSON text: NaN == NaN
            if json.dumps(old.get(k), sort_keys=True) != json.dumps(meta[k], sort_keys=True)]
    return f"{', '.join(what)} differ" if what else "no run fingerprint recorded"


def other_run(out_dir: Path, why: str) -> ValueError:
    return ValueError(f"{out_dir} holds a run with a different configuration or certificates ({why}); use "
                      f"--force to discard it, another --out, or delete {out_dir}")


def prepare_work_dir(out_dir: Path, meta: dict, force: bool) -> None:
    """Check (or write) ``run.json``; with ``force`` discard the work files of another configuration."""
    run_json = out_dir / "run.json"
    why = work_mismatch(out_dir, meta)
    if why:
        if not force:
            raise other_run(out_dir, why)
        for f in chunk_files(out_dir).values():   # this module's work files only, nothing else in the directory
            f.unlink(missing_ok=True)
        run_json.unlink(missing_ok=True)
    if not run_json.exists():
        write_text_atomic(run_json, json.dumps(meta, indent=1))


def chunk_files(out_dir: Path) -> dict:
    """index -> path of the chunk files present."""
    out = {}
    d = out_dir / "chunks"
    if d.is_dir():
        for f in d.glob("chunk_*.h5"):
            try:
                out[int(f.stem.split("_", 1)[1])] = f
            except ValueError:
                continue
    return out


def chunk_problem(path: Path, fp: str, a: int, b: int) -> str:
    """Why a chunk file cannot be reused by the run with fingerprint ``fp`` for rows [a, b) ('' if it can)."""
    try:
        with h5py.File(path, "r") as ch:
            got, start, stop = ch.attrs.get("fingerprint"), ch.attrs.get("start"), ch.attrs.get("stop")
    except OSError as exc:
        return f"cannot be read ({exc})"
    got = got.decode() if isinstance(got, bytes) else (None if got is None else str(got))
    if got != fp:
        return (f"belongs to another run (fingerprint {str(got)[:12]}..., this run {fp[:12]}...)" if got else
                "records no run fingerprint")
    if start is None or (int(start), int(stop)) != (a, b):
        return f"holds rows [{start}, {stop}), expected [{a}, {b})"
    return ""


def never_mixed(path: Path, why: str) -> ValueError:
    return ValueError(f"chunk file {path} {why}; it is never mixed into this run: delete it or use --force "
                      "to recompute it")


def write_chunk(path: Path, i: int, a: int, b: int, res: dict, fp: str) -> None:
    """One chunk file (atomic), with its rows and the run's fingerprint ``fp``."""
    with atomic_h5(path) as fh:
        for k in PER_TRAJ + ("stored_index", "dec"):
            fh.create_dataset(k, data=res[k])
        fh.attrs.update({"chunk": i, "start": a, "stop": b, "fingerprint": fp})


def summary(verdict, status, in_envelope, n_traj, seconds) -> dict:
    """Verdict and status counts; ``n_failed`` / ``failed`` count the integration failures by status."""
    counts = {name: int(np.sum(verdict == i)) for i, name in enumerate(VERDICTS)}
    st = {STATUS_NAMES[int(s)]: int(c) for s, c in zip(*np.unique(status, return_counts=True))}
    bad = integration_failed(status)
    failed = {STATUS_NAMES[int(s)]: int(c) for s, c in zip(*np.unique(np.asarray(status)[bad], return_counts=True))}
    return {"verdicts": counts, "status": st, "n_failed": int(bad.sum()), "failed": failed,
            "envelope_fraction": float(np.mean(in_envelope)) if n_traj else None,
            "trajectories_per_s": n_traj / seconds if seconds > 0 else None, "seconds": seconds}


def consolidate(cfg, des, out_dir, final, nchunks, meta, n_done_now, seconds) -> dict:
    """Assemble the chunk files into ``final``, chunk by chunk; returns the summary it records."""
    M = len(des)
    verdict = np.empty(M, dtype=np.int64)
    status = np.empty(M, dtype=np.int64)
    env = np.empty(M)
    with atomic_h5(final) as fh:
        g = fh.create_group("samples")
        for k, v in des.samples.items():
            g.create_dataset(k, data=v)
        fh.create_dataset("x_pd", data=des.x_pd)
        fh.create_dataset("kind", data=des.kind)
        fh.create_dataset("sample_id", data=des.sample_id)
        dsets = {}
        stored_idx, n_dec = [], None
        fp = meta["fingerprint"]
        for i in range(nchunks):
            path = chunk_path(out_dir, i)
            a, b = i * cfg.chunk, min(M, (i + 1) * cfg.chunk)
            why = chunk_problem(path, fp, a, b) if path.exists() else "is missing"
            if why:
                raise never_mixed(path, why)
            with h5py.File(path, "r") as ch:
                for k in PER_TRAJ:
                    data = ch[k][()]
                    if k not in dsets:
                        dsets[k] = fh.create_dataset(k, shape=(M,) + data.shape[1:], dtype=data.dtype)
                    dsets[k][a:b] = data
                verdict[a:b] = ch["verdict"][()]
                status[a:b] = ch["status"][()]
                env[a:b] = ch["metrics"][:, _ENV]
                dec = ch["dec"][()]
                n_dec = dec.shape[1]
                if "dec" not in dsets:
                    dsets["dec"] = fh.create_dataset("traj", shape=(0, n_dec, 3), maxshape=(None, n_dec, 3),
                                                     dtype=float, chunks=True)
                if dec.shape[0]:
                    k0 = dsets["dec"].shape[0]
                    dsets["dec"].resize(k0 + dec.shape[0], axis=0)
                    dsets["dec"][k0:] = dec
                stored_idx.append(ch["stored_index"][()])
        fh.create_dataset("traj_index", data=np.concatenate(stored_idx) if stored_idx else np.zeros(0, int))
        fh.create_dataset("traj_t", data=np.linspace(0, cfg.t_end, cfg.n_eval)[::cfg.decimate])
        fh["metrics"].attrs["names"] = json.dumps([m.name for m in METRICS])   # = columns; read by load_results
        describe_result(fh, cfg, meta)
        out = summary(verdict, status, env, M, 0.0)
        out.update({"n": cfg.n, "n_trajectories": M, "seed": cfg.seed, "method": cfg.method,
                    "ranges": cfg.range_spec, "seconds_this_run": seconds,
                    "trajectories_per_s": n_done_now / seconds if seconds > 0 and n_done_now else None,
                    "exit_names": list(EXIT_NAMES)})
        out.pop("seconds")
        fh.attrs["summary"] = json.dumps(out)
        fh.attrs["run"] = json.dumps(meta)
        fh.attrs["fingerprint"] = fp
        fh.attrs["seed"] = cfg.seed
        fh.attrs["version"] = code_version()
    out["out"] = str(final)
    return out


def describe_result(fh, cfg, meta) -> None:
    """Label every dataset of a consolidated result (:func:`hsim.io.describe_dataset`) and record the
    tolerances; attributes only: no value and no fingerprint changes."""
    T, S = ["trajectory"], ["stored"]
    g = fh["samples"]
    cols = [k for k in UNCERTAIN if k in g]          # the project's order of the uncertain parameters
    g.attrs["columns"] = json.dumps(cols)
    g.attrs["units"] = json.dumps([UNITS[k] for k in cols])
    for k in cols:
        describe_dataset(g[k], T, unit=UNITS[k])
    certs = {i: (c.get("path") if isinstance(c, dict) else None) or f"certificate {i}"
             for i, c in enumerate(meta["certificates"])}
    for name, axes, kw in (
            ("x_pd", T, {"unit": "m"}), ("kind", T, {"names": KIND_NAMES}), ("sample_id", T, {"unit": "-"}),
            ("status", T, {"names": STATUS_NAMES}), ("n_out", T, {"unit": "-"}), ("t_last", T, {"unit": "s"}),
            ("verdict", T, {"names": dict(enumerate(VERDICTS))}), ("exit_time", T, {"unit": "s"}),
            ("exit_code", T, {"names": dict(enumerate(EXIT_NAMES))}), ("cert_id", T, {"names": {-1: "none", **certs}}),
            ("stats", T + ["stat"], {"columns": STATS_FIELDS, "units": ["-"] * len(STATS_FIELDS)}),
            ("counters", T + ["counter"], {"columns": COUNTERS, "units": ["-"] * len(COUNTERS)}),
            ("metrics", T + ["metric"], {"columns": [m.name for m in METRICS], "units": [m.unit for m in METRICS]}),
            ("traj", S + ["time", "quantity"], {"columns": [c.name for c in DECIMATED],
                                                "units": [c.unit for c in DECIMATED]}),
            ("traj_index", S, {"unit": "-"}), ("traj_t", ["time"], {"unit": "s"})):
        describe_dataset(fh[name], axes, **kw)
    fh["metrics"].attrs["descriptions"] = json.dumps([m.description for m in METRICS])
    fh["traj"].attrs["descriptions"] = json.dumps([c.description for c in DECIMATED])
    names = state_names(cfg.model, cfg.controller.order)
    a = fh.attrs
    a["rtol"] = cfg.rtol
    a["rtol_unit"] = "-"
    a["atol"] = default_atol(cfg.model, cfg.controller, cfg.rtol)     # as the kernel's (simulate_resolved)
    a["atol_columns"] = json.dumps(list(names))
    a["atol_units"] = json.dumps([STATE_UNITS.get(s, CONTROLLER_STATE_UNIT) for s in names])
    a["conventions"] = CONVENTIONS


def load_results(path) -> dict:
    """Read a consolidated result (``mc.h5``) into a dict of arrays (and the decoded summary / run metadata)."""
    with h5py.File(path, "r") as fh:
        out = {k: fh[k][()] for k in fh if isinstance(fh[k], h5py.Dataset)}
        out["samples"] = {k: fh["samples"][k][()] for k in fh["samples"]}
        out["summary"] = json.loads(fh.attrs["summary"])
        out["run"] = json.loads(fh.attrs["run"])
        out["metric_names"] = json.loads(fh["metrics"].attrs["names"])
    return out
