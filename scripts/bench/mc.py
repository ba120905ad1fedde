"""Monte Carlo throughput and memory: trajectories per second with metrics and the Lyapunov check.

Measured in one run, side by side:

* ours: ``hsim.ensemble.simulate_checked`` (full model, 1 s step, rtol 1e-6, 1001 output
  points, step metrics and the Lyapunov check against the Table 3 coverage certificate)
  on 1 and 2 numba threads; parallel efficiency t1 / (2 t2);
* scipy: ``solve_ivp(method="LSODA")`` with the numba model functions wrapped in Python
  (analytic Jacobian, the same 1001 outputs), plus the same metrics (``hsim.metrics``) and
  V = e^T P e, dV/dt along the trajectory (``hsim.lyapunov.lyapunov_point`` called point by
  point from Python), on a subset of the same trajectories;
* memory: peak RSS of ``hsim mc`` processes (no stored trajectories) for growing N;
* ``--baseline REV``: the same ``simulate_checked`` call in a git worktree of commit REV and in
  this tree, in alternating subprocesses (interleaved rounds, warm-up excluded): the speed-up
  of this tree over REV, and whether both produce the same metrics and verdicts bit for bit; also this
  tree without any certificate (no V check, metrics kept), the bound of that speed-up.

Usage: ``python -m scripts.bench.mc [--n 1000] [--repeats 3] [--scipy-n 20] [--memory 2000,20000]
[--cert FILE] [--baseline REV] [--out runs/bench]``. Writes ``mc.json`` and ``mc.md`` under ``--out``; the Table 3
coverage certificate ``--cert`` is computed first if the file does not exist (~20 s).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import sys
import time
from pathlib import Path

import numba
import numpy as np

from certify.lookup import CertificateSet
from hsim import ensemble as mc
from hsim.lyapunov import MODEL_FULL, lyapunov_point
from hsim.metrics import step_info
from hsim.model import closed_loop as models
from hsim.model.params import nominal, ranges
from hsim.simulation import default_atol
from scripts.bench.common import REPO, RUNS_BENCH, scipy_callbacks


def ensure_certificate(path: Path) -> Path:
    if path.exists():
        return path
    from hsim_certify.reproduce.coverage import reproduce_coverage
    info = reproduce_coverage(path, ranges_spec="table3", preset="physical", workers=2, time_budget=240,
                                    progress=False, maps_dir=path.parent)
    if info["status"] != "certified":
        raise SystemExit(f"coverage certificate not certified: {info}")
    return path


def ours(samples, x_pd, certs, threads, repeats):
    numba.set_num_threads(threads)
    mc.simulate_checked(samples, x_pd, certificates=certs)  # warm-up (compiled code is cached)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = mc.simulate_checked(samples, x_pd, certificates=certs)
        times.append(time.perf_counter() - t)
    return times, out


def vdot_negative(y, p, P) -> bool:
    """dV/dt < 0 [V-units/s] at every state row of ``y`` (full model, Eq. 64 error coordinates)."""
    e, xabs, edot, mag = (np.empty(P.shape[0]) for _ in range(4))
    dx = np.empty(y.shape[1])
    return all(lyapunov_point(row, p, MODEL_FULL, P, e, xabs, edot, mag, dx)[1] < 0.0 for row in y)


def scipy_lsoda(samples, x_pd, certs, n_sub):
    """scipy LSODA, the step metrics and the V check on the first ``n_sub`` trajectories: (seconds, V ok)."""
    from scipy.integrate import solve_ivp
    from hsim.model.controller import qft
    base = nominal()
    c = qft()
    Pm = certs.lookup({k: v[:n_sub] for k, v in samples.items()}).P
    t_eval = np.linspace(0.0, 1.0, 1001)
    atol = default_atol("full", c, 1e-6)
    vdot_negative(np.zeros((1, 9)), models.pack(base, c, float(x_pd[0])), Pm[0])   # compiled outside the timing
    t0 = time.perf_counter()
    verdict_ok = 0
    for i in range(n_sub):
        par = base.replace(**{k: float(v[i]) for k, v in samples.items()})
        p = models.pack(par, c, float(x_pd[i]))
        y0 = models.initial_state("full", par, 3)
        fun, jac = scipy_callbacks(models.full_rhs, models.full_jac, p, y0.size)
        r = solve_ivp(fun, (0.0, 1.0), y0, method="LSODA", rtol=1e-6, atol=atol, jac=jac, t_eval=t_eval)
        step_info(r.t, r.y[0], float(x_pd[i]))
        verdict_ok += int(vdot_negative(r.y.T, p, Pm[i]))
    return time.perf_counter() - t0, verdict_ok


def memory(ns, cert: Path, tmp: Path):
    rows = []
    for n in ns:
        out = tmp / f"mem_{n}.h5"
        code = ("import resource, sys, json; from hsim_certify.cli.hsim import main; "
                f"rc = main(['mc', '--n', '{n}', '--seed', '1', '--store', '0', '--cert', '{cert}', "
                f"'--out', '{out}', '--no-progress', '--json']); "
                "print('RSS_KB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=7200)
        wall = time.perf_counter() - t
        rss = [int(line.split()[1]) for line in r.stdout.splitlines() if line.startswith("RSS_KB")]
        summary = json.loads(r.stdout.splitlines()[0]) if r.returncode == 0 else {}
        rows.append({"n_samples": n, "n_trajectories": summary.get("n_trajectories"),
                     "peak_rss_MB": rss[0] / 1024 if rss else None, "wall_s": wall, "rc": r.returncode,
                     "verdicts": summary.get("verdicts"), "h5_MB": out.stat().st_size / 2**20 if out.exists() else None})
    return rows


#: Run in a subprocess whose sys.path starts with one source tree: time simulate_checked there.
_WORKER = r"""
import hashlib, json, sys, time
import numba, numpy as np
from certify.lookup import CertificateSet
from hsim import ensemble as mc
from hsim.model.params import ranges
n, threads, repeats, cert = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
numba.set_num_threads(threads)
certs = CertificateSet.from_paths([cert]) if cert else None   # "": no certificate, the V check is skipped
s = mc.sample(ranges("table3"), n, seed=1)
samples = {k: np.repeat(v, 3) for k, v in s.items()}
x_pd = np.tile(mc.STEPS, n)
t = time.perf_counter(); mc.simulate_checked(samples, x_pd, certificates=certs); warm = time.perf_counter() - t
times, cpus = [], []
for _ in range(repeats):
    t, c = time.perf_counter(), time.process_time()
    out = mc.simulate_checked(samples, x_pd, certificates=certs)
    times.append(time.perf_counter() - t)
    cpus.append(time.process_time() - c)
digest = hashlib.sha256(b"".join(np.ascontiguousarray(out[k]).tobytes()
                                 for k in ("metrics", "verdict", "stats", "dec"))).hexdigest()
print("RESULT " + json.dumps({"times": times, "cpus": cpus, "warmup_s": warm, "N": int(x_pd.size), "digest": digest,
                              "verdicts": np.bincount(out["verdict"], minlength=5).tolist(), "module": mc.__file__}))
"""


def _worker(tree: Path, n: int, threads: int, repeats: int, cert: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, "-c", _WORKER, str(n), str(threads), str(repeats), str(cert)],
                       capture_output=True, text=True, cwd=tree, env=env, timeout=3600)
    line = next((x for x in r.stdout.splitlines() if x.startswith("RESULT ")), None)
    if r.returncode != 0 or line is None:
        raise SystemExit(f"baseline worker in {tree} failed (rc {r.returncode}):\n{r.stderr[-3000:]}")
    return json.loads(line[len("RESULT "):])


def baseline(rev: str, n: int, rounds: int, cert: Path, out_dir: Path) -> dict:
    """This tree against a worktree of ``rev``: alternating subprocesses, per thread count; medians."""
    commit = subprocess.run(["git", "rev-parse", rev], capture_output=True, text=True, cwd=REPO,
                            check=True).stdout.strip()
    tree = Path(tempfile.gettempdir()) / f"hsim_baseline_{commit[:10]}"
    if not tree.exists():
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), commit], cwd=REPO, check=True,
                       capture_output=True)
    res = {"rev": rev, "commit": commit, "tree": str(tree), "n_trajectories": 3 * n, "rounds": rounds}
    for threads in (1, 2):
        runs = {"baseline": [], "this": [], "this_no_check": []}
        for _ in range(rounds):
            for side, path, c in (("baseline", tree, cert), ("this", REPO, cert), ("this_no_check", REPO, "")):
                runs[side].append(_worker(path, n, threads, 1, c))
        med = {k: float(np.median([r["times"][0] for r in v])) for k, v in runs.items()}
        cpu = {k: float(np.median([r["cpus"][0] for r in v])) for k, v in runs.items()}
        res[str(threads)] = {
            "median_s": med, "traj_per_s": {k: 3 * n / v for k, v in med.items()},
            "speedup": med["baseline"] / med["this"],
            "paired_speedups": [b["times"][0] / t["times"][0] for b, t in zip(runs["baseline"], runs["this"])],
            "median_cpu_s": cpu, "cpu_speedup": cpu["baseline"] / cpu["this"],
            "speedup_no_check": med["baseline"] / med["this_no_check"],
            "same_results": len({r["digest"] for k, v in runs.items() if k != "this_no_check" for r in v}) == 1,
            "verdicts": {k: v[0]["verdicts"] for k, v in runs.items()}}
    return res


def render(res: dict, repeats: int) -> str:
    """The markdown report: throughput table, efficiency and ratios, memory table."""
    N = res["n_trajectories"]
    per1 = res["ours"]["1"]["median_s"] / N
    per2 = res["ours"]["2"]["median_s"] / N
    sp = res["scipy"]["per_traj_s"]
    lines = ["# Monte Carlo throughput (metrics and Lyapunov check included)", "",
             f"{N} trajectories (Sobol seed 1 over Table 3 x 3 steps), full model, 1 s, rtol 1e-6, 1001 outputs, "
             f"checked against `{res['cert']}`; {res['cpu_count']} CPUs, load average {res['loadavg_start'][0]:.2f} "
             f"at start, {res['loadavg_end'][0]:.2f} at end. Median of {repeats} repeats.", "",
             "| solver | threads | trajectories/s | per trajectory [ms] |", "|---|---|---|---|",
             f"| ours | 1 | {1 / per1:.0f} | {per1 * 1e3:.3f} |",
             f"| ours | 2 | {1 / per2:.0f} | {per2 * 1e3:.3f} |",
             f"| scipy LSODA (numba rhs in Python) + same metrics and V | 1 | {1 / sp:.1f} | {sp * 1e3:.1f} |", "",
             f"Parallel efficiency t1 / (2 t2) = {per1 / (2 * per2):.2f}; ours (2 threads) vs scipy per trajectory: "
             f"{sp / per2:.0f}x; ours (1 thread) vs scipy: {sp / per1:.0f}x. "
             f"Verdicts: {res['ours']['verdicts']}.", ""]
    if res.get("baseline"):
        b = res["baseline"]
        lines += [f"Against commit `{b['commit'][:10]}` (`--baseline {b['rev']}`), {b['n_trajectories']} trajectories, "
                  f"{b['rounds']} interleaved rounds of one subprocess per side (median):", "",
                  "| threads | baseline trajectories/s | this tree trajectories/s | speed-up (wall) | speed-up (process CPU) "
                  "| same metrics and verdicts | this tree without the V check: trajectories/s (speed-up) |",
                  "|---|---|---|---|---|---|---|"]
        for th in ("1", "2"):
            r = b[th]
            lines.append(f"| {th} | {r['traj_per_s']['baseline']:.0f} | {r['traj_per_s']['this']:.0f} | "
                         f"{r['speedup']:.2f} | {r['cpu_speedup']:.2f} | {'yes (bit for bit)' if r['same_results'] else 'NO'} "
                         f"| {r['traj_per_s']['this_no_check']:.0f} ({r['speedup_no_check']:.2f}) |")
        lines += ["", "Without the V check: the same call with no certificate (step metrics kept, every verdict "
                  "`uncertified`): what the integration and the metrics alone reach, the bound of the ratio above.", ""]
    if res.get("memory"):
        lines += ["| samples | trajectories | peak RSS [MB] | wall [s] | mc.h5 [MB] |", "|---|---|---|---|---|"]
        lines += [f"| {r['n_samples']} | {r['n_trajectories']} | {r['peak_rss_MB']:.0f} | {r['wall_s']:.0f} | "
                  f"{r['h5_MB']:.1f} |" for r in res["memory"]]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m scripts.bench.mc", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="parameter samples (x 3 steps = trajectories)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scipy-n", type=int, default=20)
    ap.add_argument("--memory", default="2000,20000", help="comma-separated sample counts for the memory runs ('' skips)")
    ap.add_argument("--cert", default=str(RUNS_BENCH / "cover_table3.h5"))
    ap.add_argument("--out", default=str(RUNS_BENCH))
    ap.add_argument("--baseline", default=None, metavar="REV",
                    help="also time a git worktree of commit REV against this tree (e.g. bf2f9b7)")
    ap.add_argument("--baseline-rounds", type=int, default=5, help="interleaved rounds for --baseline")
    args = ap.parse_args(argv)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    cert = ensure_certificate(Path(args.cert))
    certs = CertificateSet.from_paths([cert])
    s = mc.sample(ranges("table3"), args.n, seed=1)
    samples = {k: np.repeat(v, 3) for k, v in s.items()}
    x_pd = np.tile(mc.STEPS, args.n)
    N = x_pd.size
    res = {"n_trajectories": N, "seed": 1, "cert": str(cert), "loadavg_start": os.getloadavg(),
           "cpu_count": os.cpu_count()}
    t1, out = ours(samples, x_pd, certs, 1, args.repeats)
    t2, _ = ours(samples, x_pd, certs, 2, args.repeats)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    res["ours"] = {"1": {"median_s": float(np.median(t1)), "min_s": float(np.min(t1))},
                   "2": {"median_s": float(np.median(t2)), "min_s": float(np.min(t2))},
                   "verdicts": {v: int(np.sum(out["verdict"] == i)) for i, v in enumerate(mc.VERDICTS)}}
    ts, ok = scipy_lsoda(samples, x_pd, certs, args.scipy_n)
    res["scipy"] = {"n": args.scipy_n, "seconds": ts, "per_traj_s": ts / args.scipy_n, "vdot_negative": ok}
    if args.memory:
        import tempfile
        with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
            res["memory"] = memory([int(x) for x in args.memory.split(",")], cert, Path(tmp))
    if args.baseline:
        res["baseline"] = baseline(args.baseline, args.n, args.baseline_rounds, cert, out_dir)
    res["loadavg_end"] = os.getloadavg()
    md = render(res, args.repeats)
    (out_dir / "mc.json").write_text(json.dumps(res, indent=1, default=str))
    (out_dir / "mc.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
