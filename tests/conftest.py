import shutil

import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


def _central_differences(rhs, y, p):
    """Jacobian of a kernel ``rhs(t, y, p, dy)`` by central differences at t = 0.

    Step ``1e-7 max(|y_j|, s_j)`` with the floor ``s_j = 1 Pa`` for the pressure state P_L / P_1
    (index 2) and ``1e-6`` (SI) for every other state.
    """
    n = y.size
    J = np.empty((n, n))
    for j in range(n):
        h = 1e-7 * max(abs(y[j]), 1e-6 if j != 2 else 1.0)
        yp, ym = y.copy(), y.copy()
        yp[j] += h
        ym[j] -= h
        fp, fm = np.empty(n), np.empty(n)
        rhs(0.0, yp, p, fp)
        rhs(0.0, ym, p, fm)
        J[:, j] = (fp - fm) / (2 * h)
    return J


@pytest.fixture
def fd_jac():
    """:func:`_central_differences`: an independent Jacobian of a closed-loop kernel."""
    return _central_differences


@pytest.fixture
def tampered(tmp_path):
    """``tampered(src, edit)``: ``certify.load`` of a copy of the file ``src`` (``tmp_path / "bad.h5"``) after
    ``edit(f)`` on the copy opened with h5py in ``r+`` mode; the original is untouched."""
    import h5py

    import certify

    def load_edited(src, edit):
        dst = tmp_path / "bad.h5"
        shutil.copy(src, dst)
        with h5py.File(dst, "r+") as f:
            edit(f)
        return certify.load(dst)

    return load_edited
