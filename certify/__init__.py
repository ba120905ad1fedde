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
"""
from certify.certificate import Certificate, load, save
from certify.exact.checks import verify_cqlf
from certify.lmi import certify_cqlf, solve_cqlf
from certify.model.sector import Region, sector_bounds
from certify.model.tsmodel import VertexModel, qft_vertices
from certify.roa import analyze as analyze_roa, design_roa

__all__ = ["Certificate", "load", "save", "verify_cqlf", "certify_cqlf", "solve_cqlf", "Region",
           "sector_bounds", "VertexModel", "qft_vertices", "analyze_roa", "design_roa"]
