"""Monte Carlo stability evidence: ensembles of step responses checked against Lyapunov certificates.

The ensemble is the uncertainty box sampled by Sobol, Latin hypercube or uniform
sampling plus all its corners, each crossed with the steps of Fig. 2
(:mod:`~hsim.ensemble.design`, configured by :class:`MCConfig`). Every trajectory is
simulated (full model, Eq. 52, by default) and checked in one numba kernel
(:mod:`~hsim.ensemble.kernel`: step metrics, the envelope of :class:`Envelope`, the
Lyapunov verdicts :data:`VERDICTS`); :func:`run` streams chunks to resumable HDF5
files (:mod:`~hsim.ensemble.files`), here or on Dask; :func:`falsify` checks Vdot at
random states without integrating.

Certificates come from the caller as an object with ``check_loop``, ``describe`` and
``lookup`` (:mod:`~hsim.ensemble.certificates`); hsim never reads certificate files.
The application passes :class:`certify.lookup.CertificateSet`. Without certificates
any proper controller can be simulated (every trajectory is ``uncertified``).

:func:`monte_carlo` (also ``hsim.monte_carlo``) is the one-call Python entry: it builds the
:class:`MCConfig`, runs it and returns a :class:`MonteCarloResult`.
"""
from hsim.ensemble.api import MonteCarloResult, monte_carlo
from hsim.ensemble.config import STEPS, MCConfig
from hsim.ensemble.design import box_corners, design, sample
from hsim.ensemble.envelope import Envelope
from hsim.ensemble.falsify import falsify
from hsim.ensemble.files import fingerprint, load_results
from hsim.ensemble.kernel import (METRIC_INDEX, METRICS, V_DECREASING, V_FAILED, V_LEFT, V_UNCERT, V_VIOLATION,
                                  VERDICTS, simulate_checked)
from hsim.ensemble.runner import run

__all__ = ["monte_carlo", "MonteCarloResult", "MCConfig", "run", "load_results", "simulate_checked", "falsify", "sample", "box_corners", "design",
           "Envelope", "VERDICTS", "METRICS", "METRIC_INDEX", "STEPS", "fingerprint",
           "V_DECREASING", "V_LEFT", "V_UNCERT", "V_VIOLATION", "V_FAILED"]
