"""Start-up cost in fresh processes: import, first-ever compile, numba's on-disk cache, and
scipy LSODA with the model as plain Python (``NUMBA_DISABLE_JIT=1``)."""
from __future__ import annotations

import os
import tempfile

from scripts.bench import common as bc
from scripts.bench.integrator.problems import log

_READY_SNIPPET = r"""
import time, json, sys
t0 = time.perf_counter()
import hsim
t1 = time.perf_counter()
sig_after_import = "scipy.signal" in sys.modules
tr = hsim.simulate()
t2 = time.perf_counter()
tr = hsim.simulate()
t3 = time.perf_counter()
print("BENCH_JSON " + json.dumps({"import_hsim_s": t1 - t0, "first_simulate_s": t2 - t1,
      "second_simulate_s": t3 - t2, "ready_s": t2 - t0, "status": tr.status,
      "scipy_signal_loaded_by_import": sig_after_import,
      "scipy_signal_loaded_by_first_simulate": "scipy.signal" in sys.modules}))
"""

_DEPS_SNIPPET = r"""
import time, json
r = {}
t = time.perf_counter(); import numpy; r["numpy"] = time.perf_counter() - t
t = time.perf_counter(); import numba; r["numba"] = time.perf_counter() - t
t = time.perf_counter(); import scipy.signal; r["scipy.signal"] = time.perf_counter() - t
t = time.perf_counter(); import scipy.integrate; r["scipy.integrate"] = time.perf_counter() - t
print("BENCH_JSON " + json.dumps(r))
"""

_IMPORTTIME_TOP = 14

_PURE_SNIPPET = r"""
import json, time
import numpy as np
from scipy.integrate import solve_ivp
from hsim.model import closed_loop as models
from hsim.model import params
from hsim.model.controller import qft
from hsim.simulation import default_atol
from scripts.bench.common import scipy_callbacks
# NUMBA_DISABLE_JIT=1: models.full_rhs / full_jac are the plain-Python functions (what a scipy user writes)
c = qft(); par = params.nominal(); p = models.pack(par, c, 0.04)
y0 = models.initial_state("full", par, 3)
fun, jac = scipy_callbacks(models.full_rhs, models.full_jac, p, 9)
out = {}
for rtol in (1e-6,):
    ts = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        r = solve_ivp(fun, (0.0, 1.0), y0, method="LSODA", rtol=rtol, atol=default_atol("full", c, rtol),
                      jac=jac, t_eval=[1.0])
        ts.append(time.perf_counter() - t)
    out[str(rtol)] = {"median_s": float(np.median(ts)), "min_s": float(np.min(ts)), "nfev": int(r.nfev),
                      "status": int(r.status), "x_p_final": float(r.y[0, -1])}
print("BENCH_JSON " + json.dumps(out))
"""


def pure_python_scipy(repeats: int) -> dict:
    """scipy LSODA with the model as plain Python (numba disabled): the usual scipy set-up."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = bc.run_snippet(_PURE_SNIPPET.replace("REPEATS", str(int(repeats))), env)
    r.pop("_stderr", None)
    return r


def _importtime_top(stderr: str) -> dict:
    """The largest cumulative import times [s] of ``-X importtime`` (hsim modules, top-level packages)."""
    cum = {}
    for line in stderr.splitlines():
        if not line.startswith("import time:"):
            continue
        parts = [s.strip() for s in line[len("import time:"):].split("|")]
        if len(parts) != 3 or parts[2] in cum:
            continue
        name = parts[2]
        if name.startswith("hsim") or name.count(".") <= 1 and not name.startswith("_"):
            try:
                cum[name] = int(parts[1]) * 1e-6
            except ValueError:
                pass
    return dict(sorted(cum.items(), key=lambda kv: -kv[1])[:_IMPORTTIME_TOP])


def compile_and_cache() -> dict:
    """Import and first simulate() in three fresh processes sharing an initially empty NUMBA_CACHE_DIR."""
    out = {"runs": []}
    with tempfile.TemporaryDirectory(prefix="hsim-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("first-ever compile (empty NUMBA_CACHE_DIR)", "second process (on-disk cache)",
                      "third process (on-disk cache)"):
            log(f"compile: {label}")
            r = bc.run_snippet(_READY_SNIPPET, env)
            r.pop("_stderr", None)
            out["runs"].append({"label": label, **r})
        out["cache_files"] = sum(len(f) for _, _, f in os.walk(cache))
        log("compile: import breakdown (-X importtime, warm cache)")
        r = bc.run_snippet("import hsim", env, ("-X", "importtime"))
        out["importtime_cumulative_s"] = _importtime_top(r["_stderr"])
        deps = bc.run_snippet(_DEPS_SNIPPET, env)
        deps.pop("_stderr", None)
        out["deps_import_s"] = deps
    return out
