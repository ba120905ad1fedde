"""Which trajectories an ensemble runs: points of the uncertainty box crossed with the steps.

Trajectory order: the box corners first (corner-major, then step), then the random
samples (sample-major, then step). Trajectory ``i`` is the same whatever the
chunking, the number of threads or of Dask workers.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from hsim.model.params import UNCERTAIN

__all__ = ["sample", "box_corners", "Design", "design", "METHODS"]

METHODS = ("sobol", "lhs", "uniform")


def _varied(box) -> list:
    """Names of the non-degenerate sides of the box, in UNCERTAIN order."""
    return [k for k in UNCERTAIN if box[k][1] > box[k][0]]


def sample(box, n: int, *, method: str = "sobol", seed: int) -> dict[str, np.ndarray]:
    """n points [SI] of the box (name -> (lo, hi) for every name of UNCERTAIN) with an explicit seed.

    ``method`` in :data:`METHODS`: scrambled Sobol, Latin hypercube (``scipy.stats.qmc``)
    or uniform (``numpy.random.default_rng``). A degenerate side gives its one value.
    """
    from scipy.stats import qmc
    if seed is None or int(seed) != seed or seed < 0:
        raise ValueError(f"`seed` must be a non-negative integer, got {seed!r}")
    if int(n) != n or n < 0:
        raise ValueError(f"`n` must be a non-negative integer, got {n!r}")
    n = int(n)
    names = _varied(box)
    if method == "uniform":
        u = np.random.default_rng(int(seed)).random((n, len(names)))
    elif method == "lhs":
        u = qmc.LatinHypercube(d=len(names), seed=int(seed)).random(n) if names else np.zeros((n, 0))
    elif method == "sobol":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # balance warning for n not a power of 2
            u = qmc.Sobol(d=len(names), scramble=True, seed=int(seed)).random(n) if names else np.zeros((n, 0))
    else:
        raise ValueError(f"`method` must be one of 'sobol', 'lhs', 'uniform', got {method!r}")
    out = {}
    for name in UNCERTAIN:
        lo, hi = box[name]
        out[name] = np.full(n, float(lo)) if hi == lo else lo + (hi - lo) * u[:, names.index(name)]
    return out


def box_corners(box) -> dict[str, np.ndarray]:
    """All 2^d corners [SI] of the box (d = number of non-degenerate sides), in UNCERTAIN bit order."""
    names = _varied(box)
    d = len(names)
    idx = np.arange(2**d)
    out = {}
    for name in UNCERTAIN:
        lo, hi = box[name]
        if name in names:
            bit = (idx >> (d - 1 - names.index(name))) & 1
            out[name] = np.where(bit == 1, hi, lo).astype(float)
        else:
            out[name] = np.full(2**d, float(lo))
    return out


@dataclass
class Design:
    """The M trajectories of an ensemble, as arrays of length M."""

    samples: dict            # name -> (M,) parameter values [SI]
    x_pd: np.ndarray         # (M,) step [m]
    kind: np.ndarray         # (M,) 0 corner, 1 random
    sample_id: np.ndarray    # (M,) index of the corner / random sample
    store: np.ndarray        # (M,) bool: decimated trajectory kept

    def __len__(self):
        return self.x_pd.size

    def rows(self, a, b):
        """(samples, x_pd) of trajectories [a, b)."""
        return {k: v[a:b] for k, v in self.samples.items()}, self.x_pd[a:b]


def design(cfg) -> Design:
    """The trajectory list of a configuration (:class:`hsim.ensemble.MCConfig`), in the module's order."""
    steps = np.asarray(cfg.steps, float)
    parts = []
    if cfg.corners:
        parts.append((box_corners(cfg.ranges), 0))
    parts.append((sample(cfg.ranges, cfg.n, method=cfg.method, seed=cfg.seed), 1))
    samples = {k: [] for k in UNCERTAIN}
    x_pd, kind, sid, store = [], [], [], []
    for s, k in parts:
        m = len(s[UNCERTAIN[0]])
        for name in UNCERTAIN:
            samples[name].append(np.repeat(s[name], steps.size))
        x_pd.append(np.tile(steps, m))
        kind.append(np.full(m * steps.size, k, dtype=np.int8))
        ids = np.repeat(np.arange(m), steps.size)
        sid.append(ids)
        store.append(np.ones(m * steps.size, bool) if k == 0 else ids < cfg.store)
    return Design({k: np.concatenate(v) for k, v in samples.items()}, np.concatenate(x_pd), np.concatenate(kind),
                  np.concatenate(sid), np.concatenate(store))
