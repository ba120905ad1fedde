"""Command lines `hsim` and `certify`."""
