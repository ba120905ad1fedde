"""The coverage driver: :func:`run_cover` (the box tree on Dask, resumable).

Determinism: the tree is a function of the box results only; results are ordered by box id,
never by completion order, so the tree does not depend on the number of workers (a
``time_budget`` can only leave more or fewer boxes *pending*; ``max_boxes`` stops at the same
boxes on any machine).

Scheduling on Dask: with ``max_boxes`` the tree is expanded level by level (the boxes of a
count budget are the first ``max_boxes`` in (level, index) order on any machine); without it a
finished box's children are submitted at once (eager), shallower boxes first, so no worker
waits at the end of a level for the slowest box of that level. The finished tree is the same
(each box's split is a function of that box alone); only which boxes are still pending when a
``time_budget`` expires depends on the order.

Distribution: boxes run as :mod:`dask.distributed` tasks (:func:`certify.cover.box.solve_box`),
on a ``LocalCluster`` started by :func:`run_cover` or on an existing scheduler.

Files: the complete coverage certificate is rewritten (:func:`certify.cover.store.write_cover`:
temporary file in the target directory, ``os.replace``) after every batch of finished boxes, so
an interrupted run (``kill -9`` included) always leaves the previous complete, readable file; a
restart with the same configuration skips every finished box.
"""
from __future__ import annotations

import math
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

from hsim.io import remove_stale_temps
from hsim.parallel import local_client

import certify.cover.store as _store
from certify.cover.box import _children, solve_box
from certify.cover.certificate import _box_volume
from certify.cover.config import CoverConfig, _model_of
from certify.cover.plot import plot_coverage

__all__ = ["run_cover", "run_tree", "CoverJob", "CoverRun", "incomplete_note"]


@dataclass
class CoverRun:
    """Outcome of :func:`run_cover` (the written file plus run statistics)."""

    path: Path
    coverage: float
    counts: dict
    lmi_solves: int
    seconds: float
    complete: bool
    workers: int | str
    resumed: int
    levels: int
    stopped_by: str = ""

    def to_dict(self) -> dict:
        return {"path": str(self.path), "coverage": self.coverage, "counts": self.counts,
                "lmi_solves": self.lmi_solves, "seconds": self.seconds, "complete": self.complete,
                "workers": self.workers, "resumed_boxes": self.resumed, "levels": self.levels,
                "stopped_by": self.stopped_by}


def incomplete_note(stopped_by: str) -> str:
    """What a report says about a coverage stage that a budget stopped ("" if none did)."""
    if stopped_by == "time":
        return "incomplete: stopped by its time budget; rerun to resume"
    if stopped_by == "boxes":
        return "incomplete: stopped by its box budget (--max-boxes); raise it and rerun to resume"
    return ""


class CoverJob:
    """A box tree's problem for :func:`run_tree`: what a box task is, and how the tree is stored.

    This one is the PDLF coverage (:class:`CoverConfig`, :func:`certify.cover.box.solve_box`, the coverage
    file of :mod:`certify.cover.store`); :class:`certify.steps.tree.StepJob` is the step certificates'.
    A job has ``name``, ``ranges`` (the root box), ``task`` (a module-level function ``task(payload, level,
    index, theta, threads) -> node record`` with ``status`` and, when ``"split"``, ``split_dim``),
    ``payload`` (picklable), ``key()`` (the configuration's identity), ``read_nodes(out)`` (finished records
    of a file of the same key, for resuming), ``write(nodes, meta, out)`` (atomic) and ``load(out)``.
    """

    name = "cover"

    def __init__(self, cfg: CoverConfig):
        self.cfg = cfg
        self.model = _model_of(cfg)
        self.ranges = cfg.ranges
        self.payload = cfg.to_dict()
        self.task = solve_box

    def key(self) -> str:
        return self.cfg.key()

    def read_nodes(self, out) -> list:
        return _store._read_nodes(out, self.cfg)

    def write(self, nodes: list, meta: dict, out) -> None:
        _store.write_cover(_store._pack(self.cfg, self.model, nodes, meta), out)   # patched by tests

    def load(self, out):
        return _store.load_cover(out)


def _hint(job, nodes, nd) -> dict:
    """The task's ``hint`` keyword for node ``nd``: what ``job.child_hint`` (optional) derives from the node's
    parent record, e.g. the steps tree's metric; the same whether the parent was solved in this run or read back
    from the file. Empty for a root, a job without ``child_hint``, or a parent it gives nothing for."""
    derive = getattr(job, "child_hint", None)
    parent = nodes.get((nd["level"] - 1, nd["index"] // 2)) if nd["level"] > 0 else None
    h = None if derive is None or parent is None else derive(parent)
    return {} if h is None else {"hint": h}


def _submit(cl, job, nodes, nd, key8):
    # shallower (larger) boxes first: with a time budget, coverage grows fastest that way
    return cl.submit(job.task, job.payload, nd["level"], nd["index"], nd["theta"], 1, pure=False,
                     priority=-int(nd["level"]),
                     key=f"{job.name}-box-{nd['level']}-{nd['index']}-{key8}-{time.time_ns()}",
                     **_hint(job, nodes, nd))


def _eager(cl, job, nodes, pending, finish, expand, write, write_interval, time_budget, t_start,
           last_write, stopped) -> int:
    """Run the pending boxes and every box they split into on ``cl`` until none is left or the
    time budget is spent (then ``stopped[0] = "time"``, unfinished boxes stay pending).
    Returns the number of tree levels touched."""
    from distributed import wait

    key8 = job.key()[:8]
    running = {_submit(cl, job, nodes, nodes[k], key8): k for k in pending}
    seen = {k[0] for k in pending}
    while running:
        left = None if time_budget is None else time_budget - (time.perf_counter() - t_start)
        if left is not None and left <= 0.0:
            stopped[0] = "time"
            for f in running:
                f.cancel()
            break
        tmo = write_interval if left is None else max(0.05, min(write_interval, left))
        try:
            done, _ = wait(list(running), timeout=tmo, return_when="FIRST_COMPLETED")
        except TimeoutError:
            done = set()
        for fut in sorted(done, key=lambda f: running[f]):
            running.pop(fut)
            r = fut.result()
            finish(r)
            expand(r)
            if r["status"] == "split":
                for ch in _children(r):
                    k2 = (ch["level"], ch["index"])
                    running[_submit(cl, job, nodes, nodes[k2], key8)] = k2
                    seen.add(k2[0])
        if done and time.perf_counter() - last_write[0] >= write_interval:
            write()
    write()
    return len(seen)


def run_cover(cfg: CoverConfig, out, *, workers: int = 2, scheduler: str | None = None,
              time_budget: float | None = None, max_boxes: int | None = None, progress: bool = True,
              restart: bool = False, plot=None, write_interval: float = 2.0, client=None,
              eager: bool = True) -> CoverRun:
    """Cover ``cfg.ranges`` with certified boxes, writing ``out`` after every batch.

    Parameters
    ----------
    cfg : CoverConfig
    out : path
        HDF5 coverage file; if it exists and was written for the same configuration,
        its finished boxes are kept and skipped (resume).
    workers : int
        Local Dask workers (:func:`hsim.parallel.local_client`: one thread each, no dashboard,
        an orderly shutdown); 0 runs in-process.
    scheduler : str, optional
        Address of an existing Dask scheduler (then ``workers`` is ignored).
    time_budget : float, optional
        Seconds after which no further box is started; unfinished boxes stay *pending*
        (reported, resumable). The result then depends on the machine's speed: prefer
        ``max_boxes``.
    max_boxes : int, optional
        Count budget: at most this many box solves in the file (resumed ones included).
        Boxes are solved level by level in box-id order, so the result does not depend
        on the machine's speed or the number of workers.
    progress : bool
        tqdm progress bar on stderr.
    restart : bool
        Ignore (overwrite) an existing file.
    plot : path, optional
        Coverage map PNG written at the end.
    client : distributed.Client, optional
        Use this client (tests).
    eager : bool
        On Dask without ``max_boxes``: submit a finished box's children at once (default) rather
        than level by level (the scheduling before; same tree, benchmarks compare the two).
    """
    t_start = time.perf_counter()
    cert, st = run_tree(CoverJob(cfg), out, workers=workers, scheduler=scheduler, time_budget=time_budget,
                        max_boxes=max_boxes, progress=progress, restart=restart, write_interval=write_interval,
                        client=client, eager=eager, desc="certify cover")
    if plot:
        plot_coverage(cert, plot)
    return CoverRun(path=Path(out), coverage=cert.coverage, counts=cert.counts, lmi_solves=cert.counts["lmi_solves"],
                    seconds=time.perf_counter() - t_start, complete=bool(cert.extra.get("complete")),
                    workers=scheduler or workers, resumed=st["resumed"], levels=st["levels"],
                    stopped_by=st["stopped_by"])


def run_tree(job, out, *, workers: int = 2, scheduler: str | None = None, time_budget: float | None = None,
             max_boxes: int | None = None, progress: bool = True, restart: bool = False, write_interval: float = 2.0,
             client=None, eager: bool = True, desc: str = "boxes"):
    """The box tree of ``job`` (:class:`CoverJob` protocol; an optional ``job.child_hint(parent_record)`` gives
    each child's task a ``hint``) from ``job.ranges``, written to ``out`` after every batch; the options are
    :func:`run_cover`'s. Returns (``job.load(out)``, ``{"resumed", "levels", "stopped_by"}``)."""
    t_start = time.perf_counter()
    out = Path(out)
    if max_boxes is not None and (isinstance(max_boxes, bool) or not isinstance(max_boxes, int) or max_boxes < 1):
        raise ValueError(f"`max_boxes` must be an integer >= 1 (box solves), got {max_boxes!r}")
    if time_budget is not None and not (isinstance(time_budget, (int, float)) and math.isfinite(time_budget)
                                        and time_budget > 0):
        raise ValueError(f"`time_budget` must be a finite number of seconds > 0, got {time_budget!r}")
    nodes: dict = {}
    resumed = 0
    if out.parent.exists():
        remove_stale_temps(out)
    if out.exists() and not restart:
        for rec in job.read_nodes(out):
            nodes[(rec["level"], rec["index"])] = rec
            resumed += rec["status"] != "pending"
    if not nodes:
        nodes[(0, 0)] = {"level": 0, "index": 0, "theta": dict(job.ranges), "status": "pending"}
    # expand split nodes whose children are missing (a file written mid-level)
    for key in sorted(list(nodes)):
        nd = nodes[key]
        if nd["status"] == "split":
            for ch in _children(nd):
                k2 = (ch["level"], ch["index"])
                if k2 not in nodes:
                    nodes[k2] = dict(ch, status="pending")
    meta = {"workers": scheduler or workers, "time_budget": time_budget, "max_boxes": max_boxes}
    last_write = [0.0]
    stopped = [""]

    def write(final=False):
        m = dict(meta, complete=final and not any(nd["status"] == "pending" for nd in nodes.values()),
                 wall_seconds=time.perf_counter() - t_start, stopped_by=stopped[0])
        job.write(list(nodes.values()), m, out)
        last_write[0] = time.perf_counter()

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(nodes), initial=resumed, unit="box", desc=desc, dynamic_ncols=True)

    def finish(res):
        key = (res["level"], res["index"])
        nodes[key] = res
        if bar is not None:
            cov = sum(_box_volume(nd["theta"], job.ranges) for nd in nodes.values() if nd.get("status") == "certified")
            bar.set_postfix(coverage=f"{100 * cov:.2f}%")
            bar.update(1)

    def expand(res):
        if res["status"] == "split":
            for ch in _children(res):
                nodes[(ch["level"], ch["index"])] = dict(ch, status="pending")
                if bar is not None:
                    bar.total += 1
                    bar.refresh()

    stack = ExitStack()
    cl = client
    levels = 0
    budget_hit = False
    try:
        has_work = any(nd["status"] == "pending" for nd in nodes.values())
        if (workers or scheduler) and cl is None and has_work:
            cl = stack.enter_context(local_client(workers, scheduler=scheduler))
        write()
        while True:
            pending = sorted(k for k, nd in nodes.items() if nd["status"] == "pending")
            if not pending:
                break
            if time_budget is not None and time.perf_counter() - t_start >= time_budget:
                budget_hit, stopped[0] = True, "time"
                break
            if max_boxes is not None:
                left_boxes = max_boxes - sum(1 for nd in nodes.values() if nd["status"] != "pending")
                if left_boxes <= 0:
                    budget_hit, stopped[0] = True, "boxes"
                    break
                pending = pending[:left_boxes]
            if cl is not None and max_boxes is None and eager:
                # eager: a finished box's children are submitted at once (no barrier at the end of a
                # level, so no worker waits for the slowest box of a level); same tree, see the docstring
                levels = max(levels, _eager(cl, job, nodes, pending, finish, expand, write, write_interval,
                                            time_budget, t_start, last_write, stopped))
                budget_hit = bool(stopped[0])
                break
            levels += 1
            batch_results = []
            if cl is None:
                for k in pending:
                    if time_budget is not None and time.perf_counter() - t_start >= time_budget:
                        budget_hit, stopped[0] = True, "time"
                        break
                    nd = nodes[k]
                    r = job.task(job.payload, nd["level"], nd["index"], nd["theta"], threads=0, **_hint(job, nodes, nd))
                    finish(r)
                    batch_results.append(r)
                    if time.perf_counter() - last_write[0] >= write_interval:
                        write()
            else:
                from distributed import wait
                futs = [_submit(cl, job, nodes, nodes[k], job.key()[:8]) for k in pending]
                not_done = set(futs)
                while not_done:
                    left = None if time_budget is None else time_budget - (time.perf_counter() - t_start)
                    if left is not None and left <= 0.0:
                        budget_hit, stopped[0] = True, "time"
                        for f2 in not_done:
                            f2.cancel()
                        break
                    tmo = write_interval if left is None else max(0.05, min(write_interval, left))
                    try:
                        done, not_done = wait(not_done, timeout=tmo, return_when="FIRST_COMPLETED")
                    except TimeoutError:
                        done = set()
                    for fut in sorted(done, key=lambda f: f.key):
                        r = fut.result()
                        finish(r)
                        batch_results.append(r)
                    if done and time.perf_counter() - last_write[0] >= write_interval:
                        write()
            # the tree grows only after the level, in box-id order (determinism)
            for r in sorted(batch_results, key=lambda x: (x["level"], x["index"])):
                expand(r)
            write()
            if budget_hit:
                break
        if not stopped[0] and max_boxes is not None and any(nd["status"] == "pending" for nd in nodes.values()):
            stopped[0] = "boxes"
        write(final=True)
    finally:
        if bar is not None:
            bar.close()
        stack.close()
    return job.load(out), {"resumed": resumed, "levels": levels, "stopped_by": stopped[0]}
