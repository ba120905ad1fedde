"""Helpers shared by the benchmark scripts (``scripts/bench/``).

What lives here, and the rules it implements:

* :func:`machine_info` - what the numbers were measured on (CPU count, numba
  threads and threading layer, package versions, git revision, load average).
* Timing - :func:`interleaved` measures several callables in *rounds*: every
  round calls each callable once (in a rotated order), so that all solvers see
  the same background load of this shared, noisy machine. One untimed warm-up
  call per callable (JIT compilation, caches) comes first and is excluded; it
  also calibrates how many calls one timing sample batches (``number``), so a
  sample lasts at least ``target`` seconds and timer resolution does not
  matter. The summary is the median over rounds; ratios between two callables
  are the median of the per-round ratios (:func:`paired_ratio`).
* :func:`run_snippet` - a code snippet timed in a fresh process (start-up, compile, cache).
* :func:`scipy_callbacks` - the numba model kernels as ``solve_ivp`` callbacks (the one wrapper).
* Error measures and log-log interpolation of work-precision curves.
* Markdown formatting and JSON-safe conversion.

Nothing in here edits or monkey-patches :mod:`hsim`; the model kernels are only
called.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
#: Where every benchmark writes its results by default.
RUNS_BENCH = REPO / "runs" / "bench"

# ---------------------------------------------------------------------------
# machine and software
# ---------------------------------------------------------------------------


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def git_revision(repo: Path = REPO) -> dict:
    """HEAD commit and whether the work tree differs from it (other files may be in edit)."""
    def run(*args):
        try:
            return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, timeout=10).stdout
        except (OSError, subprocess.SubprocessError):
            return ""
    return {"commit": run("rev-parse", "HEAD").strip() or None,
            "dirty_files": [ln[3:] for ln in run("status", "--porcelain").splitlines() if ln.strip()]}


def machine_info() -> dict:
    """CPU, thread and version facts of this process (call after numba has been imported)."""
    import numba
    info = {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "platform": platform.platform(),
        "cpu_model": _cpu_model(),
        "os_cpu_count": os.cpu_count(),
        "sched_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "numba_num_threads_max": numba.config.NUMBA_NUM_THREADS,
        "numba_num_threads_default": numba.get_num_threads(),
        "python": sys.version.split()[0],
        "executable": sys.executable,
        "versions": {d: _version(d) for d in ("numpy", "scipy", "numba", "llvmlite", "numbalsoda",
                                               "hsim-certify")},
        "git": git_revision(),
        "loadavg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
    return info


def threading_layer() -> str | None:
    """numba's threading layer, known only after a parallel kernel has run."""
    import numba
    try:
        return numba.threading_layer()
    except ValueError:
        return None


def run_snippet(code: str, env: dict, extra_args=()) -> dict:
    """Run ``python -c code`` in a fresh process (cwd: the repository, so ``scripts`` imports).

    Returns the process wall time [s], the return code, the JSON object of every stdout line
    starting with ``BENCH_JSON ``, the stderr tail on failure and the whole stderr as ``_stderr``.
    """
    t = time.perf_counter()
    r = subprocess.run([sys.executable, *extra_args, "-c", code], env=env, capture_output=True, text=True,
                       cwd=REPO, timeout=600)
    wall = time.perf_counter() - t
    res = {"process_wall_s": wall, "returncode": r.returncode}
    for line in r.stdout.splitlines():
        if line.startswith("BENCH_JSON "):
            res.update(json.loads(line[len("BENCH_JSON "):]))
    if r.returncode != 0:
        res["stderr_tail"] = r.stderr[-2000:]
    res["_stderr"] = r.stderr
    return res


# ---------------------------------------------------------------------------
# timing
# ---------------------------------------------------------------------------


def calibrate(fn, target: float, cap: int = 10_000) -> tuple[int, float]:
    """Number of calls per timing sample so that a sample lasts about ``target`` s.

    Returns ``(number, t_one)`` where ``t_one`` is the duration of one (post warm-up) call.
    """
    t = time.perf_counter()
    fn()
    t_one = time.perf_counter() - t
    number = 1 if t_one >= target else min(cap, max(1, int(math.ceil(target / max(t_one, 1e-9)))))
    return number, t_one


def sample(fn, number: int) -> tuple[float, float]:
    """(wall, process CPU) seconds per call, averaged over ``number`` back-to-back calls.

    CPU time counts all threads of this process, so CPU / wall is the number of
    cores the call actually got (less than the thread count when other processes
    of the shared machine compete for them).
    """
    c = time.process_time()
    t = time.perf_counter()
    for _ in range(number):
        fn()
    wall = time.perf_counter() - t
    return wall / number, (time.process_time() - c) / number


def interleaved(cases: dict, repeats: int, target: float, *, warmup: bool = True, setup=None,
                pause: float = 0.0) -> dict:
    """Time every callable of ``cases`` in ``repeats`` rounds (see the module docstring).

    ``setup``, if given, maps a case name to a function called before each of its
    samples (not timed; e.g. ``numba.set_num_threads``). ``pause`` [s] is slept
    before every sample, so helper threads that a previous case left spinning
    (OpenBLAS workers busy-wait ~0.1 s after a BLAS call) do not steal a core
    from the next case.

    Returns ``{name: {"times": [s per call, one per round], "cpu": [process CPU s per call],
    "number": n, "warmup_s": t}}``.
    """
    setup = setup or {}
    out = {}
    for name, fn in cases.items():
        if name in setup:
            setup[name]()
        t_warm = None
        if warmup:
            t = time.perf_counter()
            fn()
            t_warm = time.perf_counter() - t
        number, t_one = calibrate(fn, target)
        out[name] = {"times": [], "cpu": [], "number": number, "warmup_s": t_warm, "calibration_s": t_one}
    names = list(cases)
    for r in range(repeats):
        k = r % len(names)
        for name in names[k:] + names[:k]:
            if name in setup:
                setup[name]()
            if pause > 0:
                time.sleep(pause)
            wall, cpu = sample(cases[name], out[name]["number"])
            out[name]["times"].append(wall)
            out[name]["cpu"].append(cpu)
    return out


def median(xs) -> float:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.median(xs)) if xs else float("nan")


def spread(xs) -> dict:
    """Median, min, max and the interquartile range relative to the median."""
    a = np.asarray([x for x in xs if x is not None and math.isfinite(x)], dtype=float)
    if a.size == 0:
        return {"median": float("nan"), "min": float("nan"), "max": float("nan"), "iqr_rel": float("nan"), "n": 0}
    q1, q2, q3 = np.percentile(a, [25, 50, 75])
    return {"median": float(q2), "min": float(a.min()), "max": float(a.max()),
            "iqr_rel": float((q3 - q1) / q2) if q2 > 0 else float("nan"), "n": int(a.size)}


def paired_ratio(num_times, den_times) -> float:
    """Median over rounds of ``num[r] / den[r]`` (both measured in the same round)."""
    r = [a / b for a, b in zip(num_times, den_times) if a and b and math.isfinite(a) and math.isfinite(b)]
    return float(np.median(r)) if r else float("nan")


# ---------------------------------------------------------------------------
# the model as scipy callbacks
# ---------------------------------------------------------------------------


def scipy_callbacks(rhs, jac, p: np.ndarray, n: int):
    """``(fun, jac)`` for :func:`scipy.integrate.solve_ivp` calling the numba kernels of
    :mod:`hsim.model.closed_loop` (``rhs(t, y, p, dy)``, ``jac(t, y, p, J)``) with the packed
    parameters ``p``; ``n`` states. Every call returns a fresh array: scipy keeps references to
    returned arrays, so reusing one buffer would corrupt its state."""
    def fun(t, y):
        dy = np.empty(n)
        rhs(t, y, p, dy)
        return dy

    def jacf(t, y):
        J = np.empty((n, n))
        jac(t, y, p, J)
        return J

    return fun, jacf


# ---------------------------------------------------------------------------
# errors and work-precision curves
# ---------------------------------------------------------------------------


def scaled_error(y, y_ref, scale) -> float:
    """max over components (and rows, if 2-D) of |y - y_ref| / scale."""
    y = np.asarray(y, dtype=float)
    y_ref = np.asarray(y_ref, dtype=float)
    if y.shape != y_ref.shape or not np.all(np.isfinite(y)):
        return float("nan")
    return float(np.max(np.abs(y - y_ref) / scale))


def interp_loglog(x_pts, y_pts, x) -> float | None:
    """y(x) by linear interpolation of log10 y over log10 x; None outside the data (no extrapolation).

    Points are sorted by x; non-finite or non-positive points are dropped.
    """
    pts = sorted((float(a), float(b)) for a, b in zip(x_pts, y_pts)
                 if a is not None and b is not None and math.isfinite(a) and math.isfinite(b) and a > 0 and b > 0)
    if len(pts) < 2 or x is None or not (x > 0):
        return None
    lx = np.log10([p[0] for p in pts])
    ly = np.log10([p[1] for p in pts])
    v = math.log10(x)
    if v < lx[0] - 1e-12 or v > lx[-1] + 1e-12:
        return None
    return float(10 ** np.interp(v, lx, ly))


# ---------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------


def fmt(x, digits: int = 3) -> str:
    """Compact number for a table cell ('-' for None / NaN)."""
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    if not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{max(digits - 1, 1)}e}"


def md_table(headers, rows) -> str:
    """A GitHub markdown table; cells are formatted with :func:`fmt`."""
    cells = [[fmt(c) for c in row] for row in rows]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(lines)


def jsonable(obj):
    """JSON-ready copy with non-finite floats as None (:func:`hsim.io.plain`)."""
    from hsim.io import plain
    return plain(obj, finite_only=True)
