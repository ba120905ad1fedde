"""The markdown report of one benchmark run: one function per section, each returning its lines."""
from __future__ import annotations

import math

from scripts.bench import common as bc
from scripts.bench.integrator.problems import EXTRA_RTOLS, EXTRA_SOLVERS
from scripts.bench.integrator.sweep import OURS

ACC_KEYS = ("scaled_final_median", "scaled_final_p95", "scaled_final_max", "n_compared")
#: Problem-B targets of the issue: ratio name -> (target text, test on the median).
TARGETS = {"ours 1t vs scipy LSODA, per trajectory": (">= 100", lambda v: v >= 100),
           "ours 1t vs numbalsoda loop 1t, same rtol": ("> 1", lambda v: v > 1),
           "ours 1t vs numbalsoda loop 1t, equal accuracy": ("> 1", lambda v: v > 1),
           "ours 2t vs numbalsoda prange 2t, same rtol": ("> 1", lambda v: v > 1),
           "ours 2t vs numbalsoda prange 2t, equal accuracy": ("> 1", lambda v: v > 1),
           "parallel efficiency ours solve_batch t1/(2 t2)": (">= 0.85", lambda v: v >= 0.85),
           "parallel efficiency ours simulate_batch t1/(2 t2)": (">= 0.85", lambda v: v >= 0.85)}


def _ms(x):
    return None if x is None else 1e3 * x


def _loads(xs) -> str:
    return ", ".join(f"{x:.2f}" for x in xs or [])


# ---------------------------------------------------------------------------
# header


def header(res: dict) -> list[str]:
    m, cfg = res["machine"], res["config"]
    dirty = [f for f in m["git"]["dirty_files"] if f.startswith("hsim/")]
    L = [f"# Integrator benchmark ({res['mode']})\n"]
    L.append(f"Machine: {m['cpu_model']}, os.cpu_count() = {m['os_cpu_count']}, numba threads max = "
             f"{m['numba_num_threads_max']} (layer: {res.get('threading_layer')}), load average at start "
             f"{_loads(m['loadavg_start'])}, at end {_loads(res.get('loadavg_end'))} (1-min load at each section: "
             + ", ".join(f"{k} {v:.2f}" for k, v in res.get("loadavg_1min", {}).items()) + "; a load above ~0.5 "
             "means other processes shared the 2 cores and timings are inflated). "
             f"Python {m['python']}, numpy {m['versions']['numpy']}, scipy {m['versions']['scipy']}, numba "
             f"{m['versions']['numba']}, numbalsoda {m['versions']['numbalsoda'] or 'not installed'}; hsim "
             f"commit {str(m['git']['commit'])[:10]} (hsim files modified in the work tree at start: "
             f"{', '.join(dirty) if dirty else 'none'}). Total run time {res['wall_s']:.0f} s.\n")
    L.append(f"Timings: median of interleaved rounds, warm-up excluded; ratios are medians of per-round ratios. "
             f"Problem A: {cfg['repeats_fast']} rounds for ours / numbalsoda / scipy-LSODA, {cfg['repeats']} rounds "
             f"for scipy Radau and BDF (timed in their own rounds with ours-kernel); problem B: "
             f"{cfg['batch_repeats']} rounds.\n")
    if res.get("numbalsoda_missing"):
        L.append("**numbalsoda is missing**: its rows are empty.\n\n```\n" + res["numbalsoda_missing"] + "\n```\n")
    return L


# ---------------------------------------------------------------------------
# problem A


def reference(res: dict, a: dict) -> list[str]:
    ref, cfg = a["reference"], res["config"]
    cc = ref["cross_check_ours"]
    L = ["## Problem A: nominal 1 s step, x_pd = 0.04 m, full model, QFT\n"]
    L.append(f"Reference: scipy Radau, rtol = {ref['rtol']:g}, atol = default_atol(rtol = {ref['rtol']:g}), "
             f"analytic Jacobian ({ref['wall_s']:.2f} s, {ref['nfev']} rhs calls). Cross-check against ours at "
             "the same tolerances:\n")
    L.append(bc.md_table(["ours vs reference", "\\|dx_p(1)\\|/x_pd", "final max_i \\|dy_i\\|/scale_i",
                          f"grid ({cfg['n_grid']} pts) max \\|dy_i\\|/scale_i", "ours steps", "ours time [s]"],
                         [["rtol " + f"{ref['rtol']:g}", cc["err_xp_final"], cc["err_scaled_final"],
                           cc["err_scaled_grid"], cc["stats"]["nsteps"], cc["wall_s"]]]))
    worst = max(cc["scaled_grid_per_component"].items(), key=lambda kv: kv[1])
    L.append(f"\n(largest grid difference in component {worst[0]}: {worst[1]:.2e}.) scale = "
             "default_atol(model, controller, rtol) / rtol = ["
             + ", ".join(f"{v:.3g}" for v in res["scale"]) + "] (SI, state order "
             + ", ".join(res["state_names"]) + ").\n")
    L.append(f"Rows {', '.join(f'{x:g}' for x in EXTRA_RTOLS)} run only {', '.join(EXTRA_SOLVERS)} "
             "(to extend their curves for the equal-accuracy comparison A7).\n")
    return L


def _grid(a: dict, key: str, f=lambda x: x, skip=()) -> list[list]:
    """One row per rtol: ``f(value of key)`` per solver (None where the solver did not run)."""
    solvers = [s for s in a["solvers"] if s not in skip]
    return [[r["rtol"]] + [f(r["solvers"][s].get(key)) if s in r["solvers"] else None for s in solvers]
            for r in a["sweep"]]


def _ratio_cell(sv: dict | None):
    if sv is None or sv["ratio_to_ours_kernel"] is None:
        return None
    return f"{bc.fmt(sv['ratio_to_ours_kernel'])} ({bc.fmt(sv['cpu_ratio_to_ours_kernel'])})"


def _work_cell(sv: dict | None) -> str | None:
    if sv is None:
        return None
    c = sv["counters"]
    steps = f"{c['nsteps']}" + (f" ({c['nreject']})" if "nreject" in c else "") if "nsteps" in c else "?"
    return f"{steps} / {c.get('nfev', '?')} / {c.get('njev', 'FD')}"


def sweep_tables(res: dict, a: dict) -> list[str]:
    """A1-A6: times, ratios to ours, the three errors, the work counters."""
    hdr = ["rtol"] + a["solvers"]
    L = ["\n### A1. Wall time per solve [ms] (median)\n",
         bc.md_table(hdr, _grid(a, "time_s", lambda x: None if x is None else _ms(x["median"]))),
         "\n### A2. Time relative to ours-kernel, same rtol (> 1: slower than ours): median of per-round "
         "wall-time ratios (in brackets: process CPU-time ratio)\n",
         bc.md_table(hdr, [[r["rtol"]] + [_ratio_cell(r["solvers"].get(s)) for s in a["solvers"]]
                           for r in a["sweep"] if "ours-kernel" in r["solvers"]]),
         "\n### A3. Error: final-time \\|x_p(1) - x_p,ref(1)\\| / x_pd\n",
         bc.md_table(hdr, _grid(a, "err_xp_final")),
         "\n### A4. Error: final-time max_i \\|y_i(1) - y_ref,i(1)\\| / scale_i\n",
         bc.md_table(hdr, _grid(a, "err_scaled_final")),
         f"\n### A5. Error: max over a {res['config']['n_grid']}-point grid on [0, 1] s of "
         "max_i \\|y_i - y_ref,i\\| / scale_i\n",
         bc.md_table([h for h in hdr if h != "simulate"], _grid(a, "err_scaled_grid", skip=("simulate",))),
         "\n### A6. Work: steps (rejected) / rhs calls / Jacobians\n"]
    work = ["ours-solve", "numbalsoda", "scipy-LSODA", "scipy-Radau", "scipy-BDF"]
    rows = [[r["rtol"]] + [_work_cell(r["solvers"].get(s)) for s in work] for r in a["sweep"]]
    L.append(bc.md_table(["rtol", "ours", "numbalsoda", "scipy-LSODA", "scipy-Radau", "scipy-BDF"], rows))
    L.append("\n(numbalsoda: steps not exposed; FD = finite-difference Jacobian inside LSODA.)\n")
    return L


def equal_accuracy(res: dict, a: dict) -> list[str]:
    """A7: the other solvers' time at ours' error, for both scaled error measures; A7s: the same against
    ``hsim.simulate`` (1001 outputs, the whole Python layer)."""
    others = [s for s in a["solvers"] if s not in OURS]
    L = []
    cases = [(key, tag, who, measure, title)
             for key, tag, who in (("equal_accuracy", "A7", "ours-kernel"),
                                   ("equal_accuracy_simulate", "A7s", "hsim.simulate (1001 outputs)"))
             for measure, title in (("err_scaled_grid", "grid scaled error (A5)"),
                                    ("err_scaled_final", "final-time scaled error (A4)")) if key in res]
    for key, tag, who, measure, title in cases:
        L.append(f"\n### {tag}. At equal accuracy ({title}): other solver's time / {who} time at the error "
                 "ours reaches (log-log interpolation; '-' = outside the other solver's range; in brackets the "
                 "rtol it needs)\n")
        rows = []
        for r in res[key][measure]:
            row = [r["rtol_ours"], r["error"], _ms(r["time_ours_s"])]
            for s in others:
                o = r["others"][s]
                row.append("-" if o["ratio"] is None else f"{o['ratio']:.3g} ({o['rtol']:.2g})")
            rows.append(row)
        L.append(bc.md_table(["ours rtol", "ours error", "ours [ms]"] + others, rows))
    return L


def overhead(res: dict) -> list[str]:
    """A8: the Python layer around the kernel."""
    ov = res.get("overhead")
    if not ov:
        return []
    mn = res.get("overhead_min") or {}
    L = ["\n### A8. Python-level overhead of ours at rtol = 1e-6 [ms] (median and best of the interleaved rounds)\n",
         bc.md_table(["call", "median ms", "x kernel", "best ms", "x kernel (best)"],
                     [[k, _ms(v), v / ov["ours-kernel"], _ms(mn.get(k)),
                       (mn[k] / mn["ours-kernel"]) if k in mn else None] for k, v in ov.items()])]
    for src, what in ((ov, "medians"), (mn, "best rounds")):
        k1001, sim = src.get("ours-kernel (1001 outputs)"), src.get("simulate() defaults (1001 outputs)")
        if k1001 and sim:
            L.append(f"\n`hsim.simulate()` (1001 outputs, validation, Trajectory) costs {100 * (sim / k1001 - 1):.1f} % "
                     f"more than the specialized kernel it runs with the same 1001 outputs ({what}).\n")
    return L


def pure_python(res: dict) -> list[str]:
    """A9: scipy LSODA with the model run by the interpreter, against ours-kernel at rtol 1e-6."""
    pp = res.get("pure_python_scipy")
    if not (pp and "1e-06" in pp):
        return []
    r = pp["1e-06"]
    ours = None
    a = res.get("problem_a")
    if a:
        row = next((x for x in a["sweep"] if math.isclose(x["rtol"], 1e-6)), None)
        if row and "ours-kernel" in row["solvers"]:
            ours = row["solvers"]["ours-kernel"]["time_s"]["median"]
    return ["\n### A9. scipy LSODA with the model as plain Python (NUMBA_DISABLE_JIT=1), rtol = 1e-6\n",
            "The usual scipy set-up: the same model functions run by the interpreter, analytic Jacobian. "
            "Timed in a separate process (not interleaved with ours).\n",
            bc.md_table(["solver", "median [ms]", "min [ms]", "rhs calls", "x_p(1) [m]", "ours-kernel [ms]",
                         "ratio (median / ours)"],
                        [["scipy-LSODA, pure-Python rhs", _ms(r["median_s"]), _ms(r["min_s"]), r["nfev"],
                          r["x_p_final"], _ms(ours) if ours else "-", (r["median_s"] / ours) if ours else "-"]])]


# ---------------------------------------------------------------------------
# problem B


def batch_cases(b: dict) -> list[str]:
    L = [f"\n## Problem B: batch of {b['n']} samples uniform over table3 (seed {b['seed']}), "
         f"x_pd = 0.04 m, 1 s, rtol = {b['rtol']:g}\n"]
    L.append(f"Reference statuses (ours at rtol {b['ref_rtol']:g}): {b['ref_status_counts']}; ours at "
             f"rtol {b['rtol']:g}: {b['ours_status_counts']}; mean per trajectory: "
             + ", ".join(f"{k} {v:.0f}" for k, v in b["ours_stats_mean"].items())
             + f". solve_batch set-up reproduces simulate_batch bit for bit: "
               f"{bc.fmt(b['solve_batch_equals_simulate_batch'])}.\n")
    rows = [[name, c["threads"], c.get("rtol", b["rtol"]), c["n_traj"], c["outputs"], _ms(c["time_s"]["median"]),
             _ms(c["time_s"]["min"]), c["time_s"]["iqr_rel"], _ms(c["per_traj_s"]), c["traj_per_s"], c["cores_used"]]
            for name, c in b["cases"].items()]
    L.append(bc.md_table(["case", "threads", "rtol", "trajectories", "outputs", "batch [ms] median",
                          "batch [ms] best", "IQR/median", "per trajectory [ms]", "trajectories/s", "CPU/wall"], rows))
    L.append("\n(CPU/wall: process CPU time over wall time, the cores the case actually got; with the omp "
             "layer it includes worker spin-waiting.)\n")
    return L


def batch_accuracy(b: dict) -> list[str]:
    L = ["\nAccuracy of the batches (final state vs ours at rtol 1e-10, max_i \\|dy_i\\|/scale_i over "
         "trajectories):\n"]
    arows = [["ours rtol 1e-6", *(b["ours_accuracy"][k] for k in ACC_KEYS)]]
    if "numbalsoda_accuracy" in b:
        arows.append(["numbalsoda rtol 1e-6", *(b["numbalsoda_accuracy"][k] for k in ACC_KEYS)])
        mt = b.get("numbalsoda_matched", {})
        if mt.get("accuracy"):
            arows.append([f"numbalsoda rtol {mt['rtol']:.3g} (matched)", *(mt["accuracy"][k] for k in ACC_KEYS)])
    arows.append(["scipy LSODA subset", *(b["scipy_accuracy"][k] for k in ACC_KEYS)])
    L.append(bc.md_table(["batch", "median", "95th pct", "max", "n"], arows))
    if "numbalsoda_thread_safe_check" in b:
        ts = b["numbalsoda_thread_safe_check"]
        L.append(f"\nnumbalsoda prange ({ts['threads']} threads) identical to the serial loop bit for bit: "
                 f"{bc.fmt(ts['identical_to_serial'])}. numbalsoda succeeded on {b['numbalsoda_success']} of "
                 f"{b['n']}; mean rhs calls {b['numbalsoda_nfev_mean']:.0f}. Matched-accuracy rtol: "
                 f"{bc.fmt(b['numbalsoda_matched']['rtol'])} (problem-A grid error of ours at 1e-6: "
                 f"{bc.fmt(b['numbalsoda_matched']['ours_problem_a_err_scaled_grid'])}).\n")
    return L


def batch_ratios(b: dict) -> list[str]:
    rows = []
    for k, v in b["ratios"].items():
        tgt = TARGETS.get(k)
        med = v["median"]
        rows.append([k, med, v["min"], tgt[0] if tgt else "",
                     (bc.fmt(bool(tgt[1](med))) if tgt and med == med else "")])
    return ["\n### B. Ratios (speed-ups: time of the other / time of ours)\n",
            bc.md_table(["ratio", "median of per-round ratios", "from best rounds (min)", "target", "met (median)"],
                        rows)]


def blas_probe(b: dict) -> list[str]:
    bp = b.get("blas_probe")
    if not bp:
        return []
    L = [f"\nOpenBLAS-thread probe ({bp['n']} samples, fresh subprocesses): do OpenBLAS worker "
         "threads, woken by BLAS calls in the Python layer (numpy/scipy) and busy-waiting afterwards, "
         "compete with numba's threads? Same cases with the default OpenBLAS threads and with "
         "OPENBLAS_NUM_THREADS=1:\n"]
    rows = []
    for label, r in bp["runs"].items():
        for name in ("solve_batch 1001 outputs", "simulate_batch"):
            if f"{name} 1t" not in r:
                continue
            rows.append([label, name, _ms(r[f"{name} 1t"]["median_s"]), r[f"{name} 1t"]["cpu_per_wall"],
                         _ms(r[f"{name} 2t"]["median_s"]), r[f"{name} 2t"]["cpu_per_wall"],
                         r.get(f"efficiency {name}")])
    L.append(bc.md_table(["environment", "call", "1t [ms]", "1t CPU/wall", "2t [ms]", "2t CPU/wall",
                          "efficiency t1/(2 t2)"], rows))
    return L


def work_balance(b: dict) -> list[str]:
    return [f"\nStatic 2-way split work balance of the batch (sum of step attempts / (2 x larger half)): "
            f"{b['work_balance_static_2']:.3f} (upper bound on efficiency from load imbalance alone, if numba "
            f"splits the range in two contiguous halves).\n"]


# ---------------------------------------------------------------------------
# compile time, per-step cost


def _loaded_by(r: dict) -> str:
    if r.get("scipy_signal_loaded_by_import"):
        return "import"
    return "first simulate" if r.get("scipy_signal_loaded_by_first_simulate") else "no"


def compile_time(c: dict) -> list[str]:
    L = ["\n## Compile time and caching (fresh subprocesses)\n"]
    rows = [[r["label"], r.get("import_hsim_s"), r.get("first_simulate_s"), r.get("ready_s"),
             r.get("second_simulate_s"), r["process_wall_s"], _loaded_by(r), r["returncode"]] for r in c["runs"]]
    L.append(bc.md_table(["process", "import hsim [s]", "first simulate() [s]", "ready (import + first) [s]",
                          "second simulate() [s]", "process wall [s]", "scipy.signal loaded by", "rc"], rows))
    warm = [r.get("ready_s") for r in c["runs"][1:] if r.get("ready_s") is not None]
    if warm:
        L.append(f"\nTarget: second process ready in < 2 s -> {warm[0]:.2f} s "
                 f"({'met' if warm[0] < 2 else 'NOT met'}).\n")
    d = c["deps_import_s"]
    L.append("Dependencies alone (fresh process): " + ", ".join(
        f"import {k} {v:.2f} s" for k, v in d.items() if k not in ("process_wall_s", "returncode")) + ".\n")
    if c["importtime_cumulative_s"]:
        L.append("`python -X importtime -c 'import hsim'` (warm cache), largest cumulative times (hsim modules "
                 "and top-level packages):\n")
        L.append(bc.md_table(["module", "cumulative [s]"], sorted(c["importtime_cumulative_s"].items(),
                                                                key=lambda kv: -kv[1])))
    return L


def breakdown(bd: dict) -> list[str]:
    L = [f"\n## Per-step cost of ours (rtol = {bd['rtol']:g}, n = {bd['n']}, Jacobian nonzeros "
         f"{bd['jacobian_nonzeros']})\n",
         "njit micro-loops over hsim's kernels, interleaved with the whole kernel; process CPU time medians.\n"]
    cn = bd["counters"]
    calls = {"rhs": cn["nfev"], "jac": cn["njev"], "W + lu_factor": cn["nlu"], "lu_solve": cn["nlu"] * bd["stages"]}
    rows = [[k, bd["ns_per_call"][k], calls[k], 1e-6 * bd["parts_ns_per_solve"][k],
             bd["parts_ns_per_solve"][k] / bd["kernel_ns"]] for k in bd["ns_per_call"]]
    rows.append(["other (stage sums, norm, control, dense output)", None, None, 1e-6 * bd["other_ns_per_solve"],
                 bd["other_ns_per_solve"] / bd["kernel_ns"]])
    rows.append(["generic kernel (measured)", None, bd["attempts"], 1e-6 * bd["kernel_ns"], 1.0])
    L.append(bc.md_table(["piece", "ns per call", "calls per solve", "ms per solve", "share"], rows))
    if "specialized_ns_per_attempt" in bd:
        L.append(f"\nSpecialized kernel (what simulate runs): {bd['specialized_ns_per_attempt'] / 1e3:.2f} us per "
                 f"step attempt, {bd['kernel_ns_per_attempt'] / bd['specialized_ns_per_attempt']:.2f}x faster than "
                 "the generic one below (the pieces above are measured with a run-time size, as in the generic "
                 "kernel).\n")
    L.append(f"\nGeneric kernel time per step attempt: {bd['kernel_ns_per_attempt'] / 1e3:.2f} us "
             f"({bd['stages']} stages: {bd['stages'] - 1} rhs + 1 after acceptance, 1 Jacobian, 1 LU, "
             f"{bd['stages']} solves).\n")
    return L


def render(res: dict) -> str:
    """The whole report: header, problem A (A1-A9), problem B, compile time, per-step cost."""
    L = header(res)
    a = res.get("problem_a")
    if a:
        L += reference(res, a) + sweep_tables(res, a) + equal_accuracy(res, a) + overhead(res)
    L += pure_python(res)
    b = res.get("problem_b")
    if b:
        L += batch_cases(b) + batch_accuracy(b) + batch_ratios(b) + blas_probe(b) + work_balance(b)
    if res.get("compile"):
        L += compile_time(res["compile"])
    if res.get("breakdown"):
        L += breakdown(res["breakdown"])
    return "\n".join(L) + "\n"
