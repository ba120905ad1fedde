"""Exact and outward-rounded arithmetic: the only layer that decides "certified".

dyadic     binary64 numbers as exact dyadic rationals (one convention), float rounding of rationals
linalg     Bareiss minors, LDL^T pivots, PD / PSD tests, exact inverse, Routh-Hurwitz
rigorous   ball arithmetic (python-flint arb): parameters as balls, radii of float matrices
checks     exact verification of a common quadratic Lyapunov function (Eq. 32) with rounding margins
"""
from certify.exact.checks import Verification, rounding_margins, symmetrize_exact, verify_cqlf
from certify.exact.dyadic import ceil_float, floor_float, to_fraction_matrix
from certify.exact.linalg import is_positive_definite_exact

__all__ = ["Verification", "verify_cqlf", "rounding_margins", "symmetrize_exact", "to_fraction_matrix",
           "floor_float", "ceil_float", "is_positive_definite_exact"]
