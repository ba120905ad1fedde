"""Test data shared by several test files (imported by name: pytest puts tests/ on sys.path).

``FOURTH_ORDER`` (num, den) [V/m]: Eq. 53 with one more real pole at 200 rad/s, a proper 4-state
controller. The orders 0 and 4 are the ends of the range the tests run (the QFT loop has 3); each order
compiles its own Monte Carlo and batch kernels (~20 s from a cold cache), so every test that needs a
controller of another order uses this one.
"""
import numpy as np

from hsim.model.controller import QFT_DEN, QFT_NUM

FOURTH_ORDER = (tuple(np.polymul(QFT_NUM, [1 / 200, 1.0])), tuple(np.polymul(QFT_DEN, [1 / 200, 1.0])))
