"""Linear position controllers, realized in state space.

The controller acts on the tracking error ``e = x_pd - x_p`` [m] and outputs the
valve voltage ``u_v = C_c x_c + D_c e`` [V], with ``x_c' = A_c x_c + B_c e``. A static
gain (``u_v = D_c e``) is the realization with no state (``nc = 0``: A_c is 0 x 0).

:func:`qft` is the QFT controller of Eq. 53 (Karpenko & Sepehri 2008),

    G(s) = 2.76e6 (s + 25) / ((s + 16)(s^2 + 108 s + 120^2))   [V/m],

realized in controllable canonical form (the structure of Eq. 55) by
``scipy.signal.tf2ss``. Eq. 55c as printed, ``C_c = [0, 2.76e6, 6.9e8]``, has a
zero at s = -250, not at s = -25: :func:`qft_printed` keeps that realization for
the audit, and the derived one is ``C_c = [0, 2.76e6, 6.9e7]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Controller", "qft", "qft_printed", "QFT_NUM", "QFT_DEN"]

#: Eq. 53 numerator and denominator, descending powers of s.
QFT_NUM = (2.76e6, 2.76e6 * 25.0)
QFT_DEN = tuple(np.polymul([1.0, 16.0], [1.0, 108.0, 120.0**2]))


def _as_matrix(name, value, shape=None):
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"controller `{name}` must be a real array, got {value!r}") from None
    if arr.size == 0 and name in ("A", "B", "C"):
        # no state (a static gain): [] or any empty array is the 0 x 0 / 0 x 1 / 1 x 0 matrix
        arr = np.zeros({"A": (0, 0), "B": (0, 1), "C": (1, 0)}[name])
    elif arr.ndim == 1:
        arr = arr[None, :] if name == "C" else arr[:, None] if name == "B" else arr
    arr = np.atleast_2d(arr)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"controller `{name}` must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"controller `{name}` must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class Controller:
    """A single-input single-output linear controller in state space.

    Attributes
    ----------
    A : (nc, nc) ndarray   [1/s]
    B : (nc, 1) ndarray    [state/(m s)]
    C : (1, nc) ndarray    [V/state]
    D : (1, 1) ndarray     [V/m]
    name : str
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    name: str = "controller"

    @classmethod
    def from_ss(cls, A, B, C, D=0.0, name="controller") -> "Controller":
        """Controller from a state-space realization; shapes are checked."""
        A = _as_matrix("A", A)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ValueError(f"controller `A` must be square, got shape {A.shape}")
        B = _as_matrix("B", B, (n, 1))
        C = _as_matrix("C", C, (1, n))
        D = _as_matrix("D", np.reshape(np.asarray(D, dtype=float), (1, 1)) if np.size(D) == 1 else D, (1, 1))
        for arr in (A, B, C, D):
            arr.setflags(write=False)
        return cls(A, B, C, D, name)

    @classmethod
    def from_tf(cls, num, den, name="controller") -> "Controller":
        """Controller from a proper transfer function (descending powers of s).

        A denominator of degree 0 is a static gain ``num[0] / den[0]`` [V/m], realized
        with no state. Raises ``ValueError`` for a non-proper transfer function
        (deg num > deg den), a zero leading denominator coefficient or non-finite
        coefficients.
        """
        num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
        den = np.atleast_1d(np.asarray(den, dtype=float))
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise ValueError(f"transfer function coefficients must be finite, got num={num.tolist()}, den={den.tolist()}")
        if den.size == 0 or den[0] == 0.0:
            raise ValueError(f"leading denominator coefficient must be non-zero, got den={den.tolist()}")
        if num.size == 0:
            num = np.zeros(1)
        if num.size > den.size:
            raise ValueError(
                f"transfer function must be proper: numerator degree {num.size - 1} exceeds "
                f"denominator degree {den.size - 1}")
        if den.size == 1:
            # static gain: no controller state, u_v = D_c e
            return cls.from_ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), num[0] / den[0], name)
        import scipy.signal  # imported here: scipy.signal costs ~1 s of import time
        A, B, C, D = scipy.signal.tf2ss(num, den)
        return cls.from_ss(A, B, C, D, name)

    @property
    def order(self) -> int:
        return self.A.shape[0]

    def packed(self) -> np.ndarray:
        """``[nc, A (row-major), B, C, D]`` as a float64 vector for the numba kernels."""
        return np.concatenate([[float(self.order)], self.A.ravel(), self.B.ravel(), self.C.ravel(), self.D.ravel()])

    def tf(self):
        """(num, den) of the realization, descending powers of s."""
        if self.order == 0:
            return np.array([float(self.D[0, 0])]), np.array([1.0])
        import scipy.signal
        num, den = scipy.signal.ss2tf(self.A, self.B, self.C, self.D)
        return np.asarray(num[0]), np.asarray(den)

    def zeros(self) -> np.ndarray:
        num, _ = self.tf()
        # ss2tf leaves round-off in the leading coefficients of a strictly proper G
        big = np.max(np.abs(num)) if num.size else 0.0
        lead = np.nonzero(np.abs(num) > 1e-12 * big)[0]
        return np.roots(num[lead[0]:]) if lead.size else np.array([])

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def dc_gain(self) -> float:
        """G(0) [V/m]."""
        return float((self.D - self.C @ np.linalg.solve(self.A, self.B))[0, 0])

    def to_dict(self) -> dict:
        return {"name": self.name, "A": self.A.tolist(), "B": self.B.ravel().tolist(),
                "C": self.C.ravel().tolist(), "D": float(self.D[0, 0])}


def qft() -> Controller:
    """The QFT controller of Eq. 53, realized from its transfer function."""
    return Controller.from_tf(QFT_NUM, QFT_DEN, name="qft-eq53")


def qft_printed() -> Controller:
    """Eq. 55 exactly as printed (its C_c realizes a zero at s = -250, not Eq. 53)."""
    A = [[-124.0, -16128.0, -230400.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    return Controller.from_ss(A, [1.0, 0.0, 0.0], [0.0, 2.76e6, 6.9e8], 0.0, name="qft-eq55-printed")
