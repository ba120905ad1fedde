"""Run (or resume) an ensemble chunk by chunk: here on numba threads or on Dask workers.

Everything is checked before the first file is written (configuration, certificates
against the loop, outputs that would overwrite an input, results of another run).
An interrupted run keeps every finished chunk and the same call resumes it, to
results identical to an uninterrupted run (:mod:`hsim.ensemble.files`).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

import hsim.ensemble.files as files
from hsim.ensemble.certificates import as_certificates, kernel_arrays
from hsim.ensemble.config import MCConfig
from hsim.ensemble.design import design
from hsim.ensemble.kernel import simulate_resolved
from hsim.io import code_version, same_path, work_lock
from hsim.simulation import validate_samples

__all__ = ["run"]


def run(cfg: MCConfig, out_dir, *, certificates=None, scheduler=None, workers=None, progress=True, on_chunk=None,
        force=False) -> dict:
    """Run (or resume) an ensemble under ``out_dir``; returns the summary written into ``mc.h5``.

    Parameters
    ----------
    cfg : MCConfig
    out_dir : path
        A file ``X.h5`` (work files in ``X.parts/``) or a directory ``D`` (``D/mc.h5``,
        work files in ``D``): ``run.json`` (configuration and fingerprint), ``lock``
        (while running) and ``chunks/``. An existing ``run.json`` of the same
        configuration is resumed (its finished chunks are reused); one of another
        configuration raises ``ValueError`` unless ``force``.
    certificates : certificate set, optional
        See :mod:`hsim.ensemble.certificates` (e.g. :class:`certify.lookup.CertificateSet`);
        must describe the simulated loop (``check_loop``). Paths are refused: the caller
        loads the files.
    scheduler : str, optional
        Address of a Dask scheduler; chunks then run on its workers.
    workers : int, optional
        Run the chunks on a local Dask cluster of this many worker processes
        (:func:`hsim.parallel.local_client`); default (None or 0): here, on numba threads.
    on_chunk : callable(i), optional
        Called after each finished chunk (tests use it to interrupt a run).
    force : bool
        Discard the work files and the result of another configuration (and chunk files
        of another run) instead of refusing them.

    Raises
    ------
    ValueError
        Before anything is written: certificates that do not describe the loop, an output
        that is one of the inputs (a certificate or the range file), an existing result of
        another configuration without ``force``, a work directory locked by a live process
        (the message names its PID). While resuming: a chunk file of another run (named).
    """
    out_dir, final = files.paths(out_dir)
    certs = as_certificates(certificates)
    certs.check_loop(cfg.base, cfg.controller)
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers or workers < 0):
        raise ValueError(f"`workers` must be an integer >= 0 (0: no Dask), got {workers!r}")
    meta = {"config": cfg.to_dict(), "certificates": certs.describe(), "version": code_version()}
    meta = json.loads(json.dumps(meta))          # canonical JSON types (what run.json holds)
    fp = files.fingerprint(meta)
    meta["fingerprint"] = fp
    # -- everything is checked before the first side effect --
    inputs = [c["path"] for c in meta["certificates"] if c.get("path") is not None]
    if Path(str(cfg.range_spec)).is_file():
        inputs.append(str(cfg.range_spec))
    for src in inputs:
        for mine in (final, out_dir / "run.json"):
            if same_path(mine, src):
                raise ValueError(f"output {str(mine)!r} is the input file {str(src)!r}; an output must not overwrite "
                                 "an input: choose another --out")
        if Path(src).resolve().parent == (out_dir / "chunks").resolve():
            raise ValueError(f"input file {str(src)!r} lies in the chunk directory of --out {str(out_dir)!r}; "
                             "choose another --out")
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"work directory {str(out_dir)!r} of --out exists and is not a directory; choose another "
                         "--out or remove it")
    if final.is_dir():
        raise ValueError(f"result file {str(final)!r} of --out is a directory; choose another --out")
    why = files.work_mismatch(out_dir, meta)
    if why and not force:
        raise files.other_run(out_dir, why)
    replace_final = False
    if final.exists():
        why = files.result_mismatch(final, fp)
        if why and not force:
            raise ValueError(f"{final} already exists and {why}; use --force to overwrite it, or choose another --out")
        replace_final = bool(why)
    out_dir.mkdir(parents=True, exist_ok=True)
    with work_lock(out_dir):
        if replace_final and final.exists():
            final.unlink()
        files.prepare_work_dir(out_dir, meta, force)
        return _run_locked(cfg, certs, out_dir, final, meta, scheduler, workers, progress, on_chunk, force)


def _run_locked(cfg, certs, out_dir, final, meta, scheduler, workers, progress, on_chunk, force) -> dict:
    fp = meta["fingerprint"]
    des = design(cfg)
    M = len(des)
    nchunks = (M + cfg.chunk - 1) // cfg.chunk

    def rows(i):
        return i * cfg.chunk, min(M, (i + 1) * cfg.chunk)

    done = set()
    for i, path in sorted(files.chunk_files(out_dir).items()):
        why = (f"is not one of the {nchunks} chunks of this run" if i >= nchunks else
               files.chunk_problem(path, fp, *rows(i)))
        if not why:
            done.add(i)
        elif force:
            path.unlink()
        else:
            raise files.never_mixed(path, why)
    todo = [i for i in range(nchunks) if i not in done]
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=M, initial=M - sum(min(cfg.chunk, M - i * cfg.chunk) for i in todo), unit="traj",
                   desc="mc", dynamic_ncols=True)
    n_done_now = 0

    def task(i):
        """Plain data of chunk i: its rows and the certificates resolved to the kernel's arrays."""
        a, b = rows(i)
        samples, x_pd = des.rows(a, b)
        return (samples, x_pd, des.store[a:b], a), kernel_arrays(certs, samples, b - a, cfg.base)

    def finished(i, res):
        nonlocal n_done_now
        a, b = rows(i)
        files.write_chunk(files.chunk_path(out_dir, i), i, a, b, res, fp)
        n_done_now += b - a
        if bar is not None:
            bar.update(b - a)
        if on_chunk is not None:
            on_chunk(i)

    try:
        if scheduler is None and not workers:
            for i in todo:
                finished(i, _run_chunk(cfg, *task(i)))
        elif todo:
            from dask.distributed import as_completed

            from hsim.parallel import local_client
            with local_client(workers, scheduler=scheduler) as client:
                futs = {client.submit(_chunk_task, cfg.to_dict(), *task(i), pure=False): i for i in todo}
                for fut in as_completed(futs):
                    finished(futs[fut], fut.result())
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    return files.consolidate(cfg, des, out_dir, final, nchunks, meta, n_done_now, seconds)


def _run_chunk(cfg: MCConfig, rows, cert_arrays) -> dict:
    """Simulate one chunk: ``rows = (samples, x_pd, store, a)``, trajectories a, a + 1, ... of the run."""
    samples, x_pd, keep, a = rows
    samples, n = validate_samples(samples, cfg.base)
    res = simulate_resolved(samples, n, x_pd, cert_arrays, t_end=cfg.t_end, n_eval=cfg.n_eval, rtol=cfg.rtol,
                            model=cfg.model, base=cfg.base, controller=cfg.controller, envelope=cfg.envelope,
                            decimate=cfg.decimate, max_steps=cfg.max_steps)
    res["stored_index"] = np.flatnonzero(keep) + a
    res["dec"] = res["dec"][keep]
    return res


def _chunk_task(cfg_dict, rows, cert_arrays):
    """Dask task: one chunk from plain data (no file access on the worker)."""
    return _run_chunk(MCConfig.from_dict(cfg_dict), rows, cert_arrays)
