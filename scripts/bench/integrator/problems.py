"""The two benchmark problems, their settings and the error measures (see the package docstring).

Problem A: the nominal closed-loop step (full model, Eq. 52), ``x_pd = 0.04 m`` from rest,
``t in [0, 1] s``. Problem B: a batch of N parameter samples uniform over ``ranges("table3")``.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from hsim.model import closed_loop as models
from hsim.model.controller import qft
from hsim.model.params import UNCERTAIN, nominal, ranges
from hsim.simulation import STATUS_NAMES, default_atol, pack_batch
from scripts.bench import common as bc

MODEL = "full"
XPD = 0.04          # step [m]
T_END = 1.0         # [s]
MAX_STEPS = 200_000
BATCH_RTOL = 1e-6
BATCH_REF_RTOL = 1e-10
SCIPY_METHODS = ("LSODA", "Radau", "BDF")
#: Problem A timing groups: the fast solvers get more rounds (``repeats_fast``); the slow
#: scipy solvers are timed in their own rounds together with ours-kernel (``repeats``).
SLOW_SOLVERS = ("scipy-Radau", "scipy-BDF")
#: Tighter tolerances run only for the cheap LSODA solvers, to extend their work-precision
#: curves to the errors ours reaches (for the equal-accuracy comparison).
EXTRA_RTOLS = (1e-9, 1e-10, 1e-11)
EXTRA_SOLVERS = ("numbalsoda", "scipy-LSODA")

CONFIGS = {
    "full": dict(rtols=[1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8], repeats=7, repeats_fast=15, target=0.02, n_batch=1000,
                 n_scipy_batch=20, batch_repeats=7, ref_rtol=1e-11, n_grid=201, breakdown_n=200_000),
    "quick": dict(rtols=[1e-4, 1e-6, 1e-8], repeats=3, repeats_fast=5, target=0.005, n_batch=100,
                  n_scipy_batch=5, batch_repeats=3, ref_rtol=1e-11, n_grid=101, breakdown_n=50_000),
}


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


class ProblemA:
    """The nominal closed-loop step and everything the solvers share."""

    def __init__(self, x_pd: float = XPD):
        self.params = nominal()
        self.ctrl = qft()
        self.x_pd = float(x_pd)
        self.p = models.pack(self.params, self.ctrl, self.x_pd)
        self.y0 = models.initial_state(MODEL, self.params, self.ctrl.order)
        self.n = self.y0.size
        self.scale = default_atol(MODEL, self.ctrl, 1.0)   # = atol / rtol
        self.rhs, self.jac, self.guard = models.MODELS[MODEL]
        self.names = models.state_names(MODEL, self.ctrl.order)

    def atol(self, rtol: float) -> np.ndarray:
        return default_atol(MODEL, self.ctrl, rtol)


def scipy_functions(p: np.ndarray, n: int):
    """Python rhs / Jacobian for solve_ivp wrapping the numba kernels (the 'scipy user' baseline)."""
    return bc.scipy_callbacks(models.full_rhs, models.full_jac, p, n)


def errors(y_final, y_grid, ref_final, ref_grid, pa: ProblemA) -> dict:
    """The three error measures of problem A against the reference (package docstring)."""
    y_final = np.asarray(y_final, float)
    ok = y_final.shape == ref_final.shape and np.all(np.isfinite(y_final))
    return {
        "err_xp_final": float(abs(y_final[0] - ref_final[0]) / pa.x_pd) if ok else float("nan"),
        "err_scaled_final": bc.scaled_error(y_final, ref_final, pa.scale),
        "err_scaled_grid": bc.scaled_error(y_grid, ref_grid, pa.scale) if y_grid is not None else float("nan"),
    }


def batch_inputs(pa: ProblemA, n: int, seed: int):
    """Problem B: ``(samples, P, Y0)``, one ``uniform(lo, hi, n)`` per name in UNCERTAIN order."""
    rng = np.random.default_rng(seed)
    box = ranges("table3")
    samples = {name: rng.uniform(box[name][0], box[name][1], n) for name in UNCERTAIN}
    P = pack_batch(samples, n, np.full(n, pa.x_pd), pa.params, pa.ctrl)
    Y0 = np.tile(models.initial_state(MODEL, pa.params, pa.ctrl.order), (n, 1))
    Y0[:, 2] = Y0[:, 3] = 0.5 * (samples["Ps"] + pa.params.Pr)   # as simulate_batch does
    return samples, P, Y0


def status_counts(status) -> dict:
    """Status name -> number of trajectories."""
    vals, cnt = np.unique(np.asarray(status), return_counts=True)
    return {STATUS_NAMES.get(int(v), str(int(v))): int(c) for v, c in zip(vals, cnt)}
