"""certify: T-S vertex models, LMI stability certificates and their exact verification.

Public API
----------
load(path)                 read a certificate file and re-verify it exactly
save(cert, path)           write a certificate atomically
certify_cqlf(model)        common quadratic Lyapunov function for a vertex model (Eq. 32)
solve_cqlf(vertices)       the LMI alone
verify_cqlf(P, vertices)   exact rational verification
qft_vertices(ranges)       the 64-vertex T-S model of the QFT loop (Eqs. 58-66)
sector_bounds(ranges)      g1, g2, h1, h2 (Eqs. 13-22, 61)
Region                     validity region of the state
analyze_roa(cert)          certified region of attraction: exact c*, largest certified step
design_roa(ranges)         an LMI that chooses P for the largest certified step
cover.run_cover(cfg, out)  parameter-dependent certificates over a partition of a box (Dask)

The names are resolved on first use (PEP 562): importing one room (e.g. ``certify.exact``) does
not load the others.
"""

import importlib

#: public name -> (module, attribute)
_PUBLIC = {
    "Certificate": ("certify.certificate", "Certificate"),
    "load": ("certify.kinds", "load"),
    "save": ("certify.kinds", "save"),
    "verify_cqlf": ("certify.exact.checks", "verify_cqlf"),
    "certify_cqlf": ("certify.lmi", "certify_cqlf"),
    "solve_cqlf": ("certify.lmi", "solve_cqlf"),
    "Region": ("certify.model.sector", "Region"),
    "sector_bounds": ("certify.model.sector", "sector_bounds"),
    "VertexModel": ("certify.model.tsmodel", "VertexModel"),
    "qft_vertices": ("certify.model.tsmodel", "qft_vertices"),
    "analyze_roa": ("certify.roa", "analyze"),
    "design_roa": ("certify.roa", "design_roa"),
}

__all__ = list(_PUBLIC)


def __getattr__(name):
    try:
        module, attr = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'certify' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
