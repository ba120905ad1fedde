"""The desirable envelope of operation of Fig. 2 (an assumption: the paper gives no formula)."""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

__all__ = ["Envelope"]


@dataclass(frozen=True)
class Envelope:
    """Desirable envelope of the normalized position x_p/x_pd [-] (Fig. 2 grey region).

    The bounds are step responses of two transfer functions (QFT tracking-bound
    style): ``lower`` an overdamped third-order model, ``upper`` an underdamped
    second-order model with a zero, plus an absolute band ``tol`` [-] around them.
    Defaults are an *assumption* (docs/montecarlo.md): lower 1/(0.05 s + 1)^3
    (slowest acceptable: 90 % at about 0.27 s), upper
    (0.05 s + 1) * 25^2 / (s^2 + 2*0.6*25 s + 25^2) (fastest acceptable; its running
    maximum is used, peak about 1.28), tol 0.02. Polynomial coefficients are in
    descending powers of s [s^k].
    """

    lower_num: tuple = (1.0,)
    lower_den: tuple = tuple(np.polymul(np.polymul([0.05, 1.0], [0.05, 1.0]), [0.05, 1.0]))
    upper_num: tuple = tuple(np.polymul([0.05, 1.0], [625.0]))
    upper_den: tuple = (1.0, 30.0, 625.0)
    tol: float = 0.02

    def bounds(self, t):
        """(lo, hi) arrays [-] on the grid t [s]."""
        t = np.asarray(t, dtype=float)
        lo, hi = _bounds(self, t.tobytes())
        return lo.copy(), hi.copy()

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "Envelope":
        """Inverse of :meth:`to_dict`."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@functools.lru_cache(maxsize=16)
def _bounds(env: Envelope, t_bytes: bytes):
    import scipy.signal
    t = np.frombuffer(t_bytes)
    _, lo = scipy.signal.step((env.lower_num, env.lower_den), T=t)
    _, hi = scipy.signal.step((env.upper_num, env.upper_den), T=t)
    # the upper bound is the running maximum of T_U's response: an envelope, not a trajectory
    lo, hi = np.ascontiguousarray(lo - env.tol), np.ascontiguousarray(np.maximum.accumulate(hi) + env.tol)
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi
