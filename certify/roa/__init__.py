"""Certified region of attraction (ROA) of the QFT loop: which steps from rest are proven to converge.

analysis   analyze(cert) -> RoaAnalysis: exact c*, largest certified step, whether it is a proof;
           check_trajectory: V(t) and region containment along a simulated trajectory (float cross-check)
design     design_roa(ranges) -> RoaDesign: the ROA LMI that chooses a common P for the region

The exact sublevel-set bounds per parameter box are in :mod:`certify.bounds`; the plot with
simulated trajectories is :func:`hsim_certify.roa_plot.plot_roa`. What is proven: ``docs/roa.md``.
"""
from certify.roa.analysis import RoaAnalysis, analyze, check_trajectory
from certify.roa.design import RoaDesign, design_roa, nominal_ranges, relative_box

__all__ = ["RoaAnalysis", "analyze", "check_trajectory", "RoaDesign", "design_roa", "nominal_ranges",
           "relative_box"]
