"""Benchmarks: timings of the integrator, the LMI, Monte Carlo and the coverage (scripts/README.md)."""
