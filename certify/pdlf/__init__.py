r"""Parameter-dependent quadratic Lyapunov functions (PDLF) for the QFT loop on a parameter box.

The T-S model of the QFT loop (Eqs. 58-66) lumps the six uncertain constants
``theta = (P_s, beta, m, d, k_sp, k)`` together with the two state-dependent sector
variables and asks for one ``P`` at all 64 vertices (Eq. 32). That treats the constants as
if they could jump arbitrarily fast in time. Here the constants are frozen and only the
sector variables vary with time::

    V(e) = e^T P(phi) e,   P(phi) = P_0 + sum_i phi_i P_i,   phi = phi(theta) constant.

Rooms (docs/pdlf.md has the proofs and the measurements):

model     the multi-affine model ``A(phi, s)`` (:class:`PolyModel`, :func:`qft_poly_model`), the
          theta-independent sector box and its ball-arithmetic proof, coefficient radii
corners   the corner points at which the conditions are imposed and checked, product merges
solve     the semidefinite program on a phi box (:func:`solve_pdlf`, :class:`RoaTarget`)
verify    the exact rational check of the conditions (:func:`verify_pdlf`), the only source
          of "certified" for a box
"""
from certify.pdlf.model import (SECTOR_PAD, SectorBox, check_sector_box, frozen_vertices, qft_poly_model,
                                rigor_reason, sector_box, term_radius)
from certify.pdlf.solve import DEFAULT_EPS, DEFAULT_P_COORDS, RoaTarget, balanced_scaling, solve_pdlf
from certify.pdlf.verify import PDLFVerification, verify_pdlf

__all__ = [
    "qft_poly_model", "frozen_vertices", "sector_box", "check_sector_box", "rigor_reason", "term_radius",
    "SectorBox", "SECTOR_PAD", "solve_pdlf", "RoaTarget", "DEFAULT_EPS", "DEFAULT_P_COORDS", "balanced_scaling",
    "verify_pdlf", "PDLFVerification",
]
