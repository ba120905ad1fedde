"""Problem A: the reference solution, the work-precision sweep, equal accuracy and the Python overhead."""
from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

import hsim
from hsim.model.controller import qft
from hsim.ode.solve import solve
from hsim.ode.specialize import specialize
from hsim.simulation import default_atol
from scripts.bench import common as bc
from scripts.bench.integrator.problems import (EXTRA_RTOLS, EXTRA_SOLVERS, MAX_STEPS, MODEL, SLOW_SOLVERS, T_END,
                                               ProblemA, errors, log, scipy_functions)
from scripts.bench.integrator.solvers import Numbalsoda, problem_a_cases

#: Solvers the equal-accuracy comparison measures against ours-kernel (all but ours' own calls).
OURS = ("ours-kernel", "ours-generic", "ours-solve", "simulate")


def reference(pa: ProblemA, cfg: dict, t_grid: np.ndarray) -> dict:
    """Radau at rtol = ref_rtol, and ours at the same tolerances as a cross-check."""
    rtol = cfg["ref_rtol"]
    atol = pa.atol(rtol)
    fun, jacf = scipy_functions(pa.p, pa.n)
    log(f"reference: scipy Radau rtol={rtol:g} ...")
    t = time.perf_counter()
    r = solve_ivp(fun, (0.0, T_END), pa.y0, method="Radau", rtol=rtol, atol=atol, jac=jacf, t_eval=t_grid)
    t_radau = time.perf_counter() - t
    if r.status != 0:
        raise RuntimeError(f"reference Radau failed: {r.message}")
    ref_grid = r.y.T.copy()
    ref_final = ref_grid[-1].copy()
    t = time.perf_counter()
    s = solve(pa.rhs, pa.jac, pa.y0, (0.0, T_END), t_eval=t_grid, p=pa.p, rtol=rtol, atol=atol, guard=pa.guard,
              autonomous=True, max_steps=MAX_STEPS)
    t_ours = time.perf_counter() - t
    cross = errors(s.y[-1], s.y, ref_final, ref_grid, pa)
    per_comp = (np.max(np.abs(s.y - ref_grid), axis=0) / pa.scale).tolist()
    return {"method": "scipy Radau", "rtol": rtol, "atol": atol, "wall_s": t_radau, "nfev": int(r.nfev),
            "njev": int(r.njev), "nlu": int(r.nlu), "t_grid": t_grid, "y_final": ref_final, "y_grid": ref_grid,
            "cross_check_ours": {"wall_s": t_ours, "status": s.message, "stats": s.stats, **cross,
                                 "scaled_grid_per_component": dict(zip(pa.names, per_comp))}}


def _accuracy(cases: dict, ref: dict, pa: ProblemA) -> dict:
    """name -> errors and counters; ours-kernel (no accuracy function) copies ours-solve: same steps."""
    acc = {}
    for name, (_, acc_fn) in cases.items():
        if acc_fn is None:
            continue
        y_final, y_grid, counters = acc_fn()
        acc[name] = {**errors(y_final, y_grid, ref["y_final"], ref["y_grid"], pa), "counters": counters}
    for k in ("ours-generic", "ours-kernel"):  # bit-identical to ours-solve (checked in its counters)
        if k in cases:
            acc = {k: dict(acc["ours-solve"]), **acc}
    return acc


def _timing_record(tm: dict, base: dict | None, group: str) -> dict:
    """Times of one solver and its per-round ratios to ours-kernel timed in the same rounds."""
    return {"time_s": bc.spread(tm["times"]), "times_s": tm["times"],
            "cpu_s": bc.spread(tm["cpu"]), "cpus_s": tm["cpu"], "number": tm["number"],
            "warmup_s": tm["warmup_s"],
            "ratio_to_ours_kernel": bc.paired_ratio(tm["times"], base["times"]) if base else None,
            "cpu_ratio_to_ours_kernel": bc.paired_ratio(tm["cpu"], base["cpu"]) if base else None,
            "group": group}


def _time_cases(cases: dict, acc: dict, cfg: dict) -> None:
    """Interleaved timing: the fast group, and the slow scipy solvers in their own rounds with ours-kernel."""
    fast = {k: v[0] for k, v in cases.items() if k not in SLOW_SOLVERS}
    slow = {k: v[0] for k, v in cases.items() if k in SLOW_SOLVERS or k == "ours-kernel"}
    timing = bc.interleaved(fast, cfg["repeats_fast"], cfg["target"])
    timing_slow = bc.interleaved(slow, cfg["repeats"], cfg["target"]) if len(slow) > 1 else {}
    for name in cases:
        is_slow = name in SLOW_SOLVERS
        grp = timing_slow if is_slow else timing
        acc[name].update(_timing_record(grp[name], grp.get("ours-kernel"), "slow" if is_slow else "fast"))
    if "ours-kernel" in timing_slow:
        acc["ours-kernel"]["time_s_slow_group"] = bc.spread(timing_slow["ours-kernel"]["times"])


def problem_a(pa: ProblemA, cfg: dict, nb: Numbalsoda | None) -> dict:
    """Reference, then for every rtol (and the extra ones for EXTRA_SOLVERS) errors, counters and times."""
    t_grid = np.linspace(0.0, T_END, cfg["n_grid"])
    ref = reference(pa, cfg, t_grid)
    sweep = []
    for rtol in list(cfg["rtols"]) + list(EXTRA_RTOLS):
        extra = rtol not in cfg["rtols"]
        log(f"problem A: rtol={rtol:g}" + (f" (only {', '.join(EXTRA_SOLVERS)})" if extra else ""))
        cases = problem_a_cases(pa, rtol, t_grid, nb)
        if extra:
            cases = {k: v for k, v in cases.items() if k in EXTRA_SOLVERS}
        acc = _accuracy(cases, ref, pa)
        _time_cases(cases, acc, cfg)
        sweep.append({"rtol": rtol, "atol": pa.atol(rtol), "solvers": acc, "extra": extra})
    return {"reference": ref, "sweep": sweep, "solvers": list(sweep[0]["solvers"])}


def _curve(a: dict, solver: str, measure: str):
    """(errors, median times, rtols) of one solver over the sweep rows it ran."""
    rows = [r for r in a["sweep"] if solver in r["solvers"]]
    return ([r["solvers"][solver][measure] for r in rows], [r["solvers"][solver]["time_s"]["median"] for r in rows],
            [r["rtol"] for r in rows])


def equal_accuracy(a: dict, measure: str, ours: str = "ours-kernel") -> list[dict]:
    """For each rtol of ours: the time every other solver needs for ours' error there (``ours``: which of
    ours is timed; ``simulate`` has ours-kernel's error, the same steps)."""
    others = [s for s in a["solvers"] if s not in OURS]
    curves = {s: _curve(a, s, measure) for s in others}
    rows = []
    for r in a["sweep"]:
        if ours not in r["solvers"]:
            continue
        e = r["solvers"]["ours-kernel"][measure]
        t_ours = r["solvers"][ours]["time_s"]["median"]
        row = {"rtol_ours": r["rtol"], "error": e, "time_ours_s": t_ours, "others": {}}
        for s in others:
            errs, times, rtols = curves[s]
            t_s = bc.interp_loglog(errs, times, e)
            rt_s = bc.interp_loglog(errs, rtols, e)
            row["others"][s] = {"time_s": t_s, "rtol": rt_s,
                                "ratio": (t_s / t_ours) if (t_s is not None and t_ours) else None}
        rows.append(row)
    return rows


def overhead(pa: ProblemA, cfg: dict) -> dict:
    """Where the Python layer spends time around the kernel (rtol = 1e-6)."""
    rtol = 1e-6
    atol = pa.atol(rtol)
    cases = problem_a_cases(pa, rtol, np.array([T_END]), None)
    te = np.linspace(0.0, T_END, 1001)
    Y = np.empty((te.size, pa.n))
    st = np.zeros(5, dtype=np.int64)
    cn = np.zeros(4, dtype=np.int64)
    yl = np.empty(pa.n)
    fixed = specialize(pa.rhs, pa.jac, pa.guard, pa.n)

    def kernel_1001():
        st[:] = 0
        cn[:] = 0
        return fixed(pa.y0, 0.0, T_END, te, pa.p, rtol, atol, 0.0, np.inf, MAX_STEPS, True, Y, st, cn, yl)

    tests = {
        "ours-kernel": cases["ours-kernel"][0],
        "ours-kernel (1001 outputs)": kernel_1001,
        "ours-generic": cases["ours-generic"][0],
        "ours-solve": cases["ours-solve"][0],
        "simulate(t_eval=[1], atol=given, params/controller given)":
            lambda: hsim.simulate(pa.params, pa.x_pd, T_END, t_eval=[T_END], rtol=rtol, atol=atol,
                                  controller=pa.ctrl),
        "simulate(t_eval=[1])": lambda: hsim.simulate(x_pd=pa.x_pd, t_end=T_END, t_eval=[T_END], rtol=rtol),
        "simulate() defaults (1001 outputs)": lambda: hsim.simulate(x_pd=pa.x_pd, t_end=T_END, rtol=rtol),
        "default_atol() alone": lambda: default_atol(MODEL, pa.ctrl, rtol),
        "qft() alone": qft,
    }
    # small differences of close numbers: three times the rounds, and the best round of each call too
    t = bc.interleaved(tests, 3 * cfg["repeats"], cfg["target"])
    return {k: bc.median(v["times"]) for k, v in t.items()}, {k: min(v["times"]) for k, v in t.items()}
