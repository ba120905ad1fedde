"""Benchmarks and reproduction scripts; run from the repository root with ``python -m scripts.<...>`` (scripts/README.md)."""
