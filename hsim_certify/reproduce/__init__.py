"""The main job: the paper end to end on its defaults (``hsim reproduce``).

1. the audit of the paper's printed numbers (``certify audit``),
2. common-P certificates (Eq. 32) for the Table 4 box with the ``physical`` and the
   ``paper`` sector presets, and for a +-0.5 % box around the nominal point,
3. the Table 3 coverage by parameter-dependent certificates (``certify cover``),
4. a Monte Carlo ensemble over Table 3 x the three steps of Fig. 2 with the
   Lyapunov cross-check against the applicable certificates (``hsim mc``), and a
   smaller one over Table 4 checked against the paper-preset certificate,
5. the region of attraction: the largest step each certificate proves (``certify roa``),
6. the figures and ``<out>/report.md`` with a verdict table.

The stages that compute are in :mod:`~hsim_certify.reproduce.stages`, the report in
:mod:`~hsim_certify.reproduce.report`. Every number in the report comes from this run;
the seed and versions are recorded.
"""
from hsim_certify.reproduce.stages import MAX_BOXES, ROA_COVERS, RoaCover, reproduce

__all__ = ["reproduce", "MAX_BOXES", "ROA_COVERS", "RoaCover"]
