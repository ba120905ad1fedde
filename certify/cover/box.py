"""One box of the tree, one Dask task: :func:`solve_box` (refutation, PDLF solve, exact
verification, decay-rate bisection, split choice) and the children of a split box.

1. *refutation* (:func:`refute`): the frozen T-S vertex matrices ``A(phi(theta), s_w)`` at the
   box corners and centre are tested; a matrix with an eigenvalue of non-negative real part
   (confirmed exactly by :func:`certify.exact.linalg.hurwitz_exact`) proves that no T-S certificate of
   any kind can exist on the box. Such a box is split without an LMI solve; at the minimum
   width it is a *refuted* leaf with that witness;
2. a PDLF search (:func:`certify.pdlf.solve_pdlf`); only a box whose stored claim passes
   :func:`certify.pdlf.verify_pdlf` (and, in ROA mode, the exact ROA box bound of
   :mod:`certify.cover.target`) is *certified*;
3. otherwise the box is split (:func:`certify.cover.split.choose_split`) or, when no dimension
   may be split any more, *undecided*.

Children of box ``(level, i)`` are ``(level + 1, 2 i)`` (lower half) and ``(level + 1, 2 i + 1)``.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping

import numpy as np

from hsim.model.params import UNCERTAIN as _NAMES

from certify import pdlf as _pdlf
from certify.exact.linalg import hurwitz_exact
from certify.cover.config import CoverConfig, _model_of
from certify.cover.split import choose_split
from certify.cover.target import _roa_bound, roa_target
from certify.model import coords as _coords

__all__ = ["solve_box", "refute"]


def _theta_corners(box):
    names = [n for n in _NAMES]
    out = []
    for bits in range(2 ** len(names)):
        out.append({n: box[n][(bits >> k) & 1] for k, n in enumerate(names)})
    out.append({n: 0.5 * (box[n][0] + box[n][1]) for n in names})
    return out


def refute(theta_box: Mapping, model) -> dict | None:
    """A witness that no T-S certificate exists on the box, or None.

    The frozen vertex matrices at the corners and the centre of the box are tested in
    floats; a candidate with ``max Re eig >= -1e-9 |eig|`` is confirmed exactly
    (:func:`certify.exact.linalg.hurwitz_exact`, Routh array of the exact characteristic
    polynomial). Returns ``{"theta", "vertex", "s", "eig", "exact": True}`` for the
    first confirmed matrix (corner order, then sector-vertex order).
    """
    for th in _theta_corners(theta_box):
        V = _pdlf.frozen_vertices(th, model)
        for w, A in enumerate(V):
            ev = np.linalg.eigvals(A)
            j = int(np.argmax(ev.real))
            if ev[j].real >= -1e-9 * max(1.0, abs(ev[j])):
                if not hurwitz_exact(A):
                    return {"theta": {k: float(v) for k, v in th.items()}, "vertex": w,
                            "s": [float(x) for x in model.sector.vertices()[w]],
                            "eig": [float(ev[j].real), float(ev[j].imag)], "exact": True}
    return None


def _decay_bound(theta_box, model) -> float:
    """min over box corners/centre and sector vertices of -max Re eig (no quadratic certificate can beat it)."""
    b = math.inf
    for th in _theta_corners(theta_box):
        for A in _pdlf.frozen_vertices(th, model):
            b = min(b, -float(np.max(np.linalg.eigvals(A).real)))
    return b


def solve_box(cfg_dict: dict, level: int, index: int, theta_box: dict, threads: int = 1) -> dict:
    """Process one box (refutation check, PDLF search, exact verification, split choice).

    A pure function of its arguments (safe to run anywhere, in any order).

    Returns
    -------
    dict
        ``level``, ``index``, ``theta`` (the box), ``status`` ("certified", "refuted",
        "split" or "undecided"), ``phi`` (phi box), ``P0``, ``Pk``, ``Mk`` (arrays or
        None), ``decay_rate``, ``merged``, ``witness``, ``split_dim`` and ``info``.
    """
    t0 = time.perf_counter()
    cfg = CoverConfig.from_dict(cfg_dict)
    model = _model_of(cfg)
    theta_box = {k: (float(v[0]), float(v[1])) for k, v in theta_box.items()}
    out = {"level": int(level), "index": int(index), "theta": theta_box, "status": "split", "phi": None,
           "P0": None, "Pk": None, "Mk": None, "decay_rate": float("nan"), "merged": [], "witness": None,
           "split_dim": -1, "reason": "",
           "info": {"n_solves": 0, "solve_seconds": 0.0, "verify_seconds": 0.0, "tau": float("nan"),
                    "iterations": -1, "decay_bound": float("nan")}}
    wit = refute(theta_box, model)
    if wit is not None:
        # no certificate can exist on this box: isolate the unstable part by splitting
        # (no LMI solve); at the minimum width the box is a refuted leaf with the witness
        out.update(witness=wit, reason="frozen T-S vertex matrix not Hurwitz (exact)")
        d = choose_split(theta_box, cfg, model) if level < cfg.max_level else -1
        out.update(status="split" if d >= 0 else "refuted", split_dim=d)
        out["info"]["wall_seconds"] = time.perf_counter() - t0
        return out
    phi = _coords.phi_box(theta_box, model.base.Pr, model.coords)
    out["phi"] = phi
    opts = cfg.solver_opts(threads)
    info = out["info"]
    target = roa_target(theta_box, cfg, model) if cfg.roa_step is not None else None

    def attempt(alpha):
        """``(result, ok, roa_max_step, reason)``: ``ok`` = certified and, in ROA mode, the step
        proven by the exact box bound (the test :func:`certify.roa.analyze` applies)."""
        r = _pdlf.solve_pdlf(model, phi, p_coords=cfg.p_coords, slack=cfg.slack, decay_rate=alpha, eps=cfg.eps,
                             solver_opts=opts, post_decay=True, roa=target)
        info["n_solves"] += 1
        info["solve_seconds"] += r.solver_seconds
        info["verify_seconds"] += r.verify_seconds
        if target is None or r.P0 is None:
            return r, r.certified, None, r.reason
        info.setdefault("roa_gamma", r.gamma)
        if not r.certified:
            return r, False, None, r.reason
        t1 = time.perf_counter()
        try:
            bb = _roa_bound(r.P0, r.Pk, theta_box, cfg, model)
        except ValueError as exc:
            ok, step, why = False, None, f"ROA bound: {exc}"
        else:
            ok, step = bb.ok(cfg.roa_step), bb.max_step(1)
            why = "" if ok else (f"step {cfg.roa_step!r} m not certified by the exact ROA box bound (largest "
                                 f"certified step of this P: {step!r} m, solver gamma {r.gamma:.6g})")
        info["verify_seconds"] += time.perf_counter() - t1
        return r, ok, step, why

    r, ok, step, why = attempt(cfg.decay_rate)
    if ok:
        best, best_step = r, step
        if cfg.decay_steps > 0:
            lo, hi = best.decay_rate, _decay_bound(theta_box, model)
            info["decay_bound"] = hi
            for _ in range(cfg.decay_steps):
                if not hi > lo:
                    break
                mid = 0.5 * (lo + hi)
                rm, okm, stepm, _ = attempt(mid)
                if okm:
                    best, best_step, lo = rm, stepm, max(mid, rm.decay_rate)
                else:
                    hi = mid
        out.update(status="certified", P0=best.P0, Pk=best.Pk, Mk=best.Mk, decay_rate=float(best.decay_rate),
                   merged=[list(p) for p in best.scaling["merged"]])
        if target is not None:
            info["roa_gamma"] = float(best.gamma)
            info["roa_max_step"] = float(best_step)
        info["tau"] = float(best.tau)
        info["iterations"] = int(best.iterations or -1)
        # margins (float estimates of the exactly verified matrices, reporting only)
        info["min_eig_P"] = float(best.verification.min_eig_P)
        info["max_lyapunov_eig"] = float(best.verification.max_vertex_eig)
        info["eps"] = float(best.eps)
    else:
        out["reason"] = why
        info["iterations"] = int(r.iterations or -1)
        if step is not None:
            info["roa_max_step"] = float(step)
        if level >= cfg.max_level:
            out["status"] = "undecided"
        else:
            sol = {"P0": r.P0, "Pk": r.Pk} if (target is not None and r.P0 is not None) else None
            d = choose_split(theta_box, cfg, model, sol)
            out["split_dim"] = d
            out["status"] = "split" if d >= 0 else "undecided"
    info["wall_seconds"] = time.perf_counter() - t0
    return out


def _children(node: dict) -> list:
    d = node["split_dim"]
    name = _NAMES[d]
    lo, hi = node["theta"][name]
    mid = 0.5 * (lo + hi)
    out = []
    for k, (a, b) in enumerate(((lo, mid), (mid, hi))):
        th = dict(node["theta"])
        th[name] = (a, b)
        out.append({"level": node["level"] + 1, "index": 2 * node["index"] + k, "theta": th})
    return out
