"""Reproduction scripts: sweeps that regenerate the tables and figures of docs/ (scripts/README.md)."""
