"""Exact and outward-rounded arithmetic: rational checks of certificates and ball enclosures."""
