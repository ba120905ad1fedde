r"""Exact verification of a PDLF on a phi box: the only source of "certified" for a box.

Conditions on a box ``B`` of phi (Gahinet, Apkarian & Chilali, IEEE TAC 41(3), 1996, with the
slack relaxation proven in docs/pdlf.md). With ``L(phi, s) = A^T P(phi) + P(phi) A``,
``A_i = dA/dphi_i``, ``a_i = A_i^T P_i + P_i A_i`` (the coefficient of ``phi_i^2`` in ``L``),
``delta_i = (hi_i - lo_i)^2 / 4`` and slack matrices ``M_i``:

1. ``P(v) > 0`` at every corner ``v`` of ``B``;
2. ``L(v, w) + 2 alpha P(v) + sum_i delta_i M_i < 0`` at every corner ``v`` and
   every sector vertex ``w`` (4 of them);
3. ``M_i >= 0`` and ``a_i(u, w) + M_i >= 0`` at every corner ``u`` of the other
   coordinates and every sector vertex ``w``.

Then ``L(phi, s) + 2 alpha P(phi) < 0`` and ``P(phi) > 0`` on all of ``B x S``.
``M_i = 0`` is the plain multi-convexity condition of Gahinet et al.; a free ``M_i`` pays
``delta_i M_i`` at the corners for the concavity it allows along ``phi_i`` (the term
vanishes quadratically as the box shrinks, so the relaxation becomes exact on small boxes).

:func:`verify_pdlf` decides 1-3 in exact rational arithmetic on the stored float64 data.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from certify.exact.checks import _lambda_min_pd, margins_int, subtract_diagonal
from certify.exact.dyadic import dyadic, dyadic_matrix, dyadic_sum, to_float
from certify.exact.linalg import pd_int, psd_int
from certify.pdlf.corners import corner_names, full_box, merge_pairs, points
from certify.pdlf.model import PolyModel

__all__ = ["PDLFVerification", "verify_pdlf"]


@dataclass
class PDLFVerification:
    """Outcome of :func:`verify_pdlf` (the only source of "certified" for a box).

    ``ok`` iff every condition held exactly; ``decay_rate_verified`` iff they held with
    the requested decay rate (``ok`` then also holds). ``reason`` names the first
    failing condition. ``min_eig_P`` / ``max_vertex_eig`` are float estimates for
    reporting (smallest eigenvalue of P over the corners, largest eigenvalue of the
    corner Lyapunov expressions). ``counts`` gives the number of matrices checked per
    condition type. ``complete``: whether the proof covers the whole claimed set (one box:
    True; a coverage file: every box of the partition certified, set by its verifier).
    """

    ok: bool
    reason: str
    decay_rate: float = 0.0
    decay_rate_verified: bool = False
    min_eig_P: float = float("nan")
    max_vertex_eig: float = float("nan")
    counts: dict = field(default_factory=dict)
    seconds: float = 0.0
    complete: bool = True

    def to_dict(self) -> dict:
        return {"ok": bool(self.ok), "reason": self.reason, "decay_rate": float(self.decay_rate),
                "decay_rate_verified": bool(self.decay_rate_verified), "min_eig_P": float(self.min_eig_P),
                "max_vertex_eig": float(self.max_vertex_eig), "counts": dict(self.counts),
                "seconds": float(self.seconds), "complete": bool(self.complete)}


def verify_pdlf(model: PolyModel, box: Mapping, P0, Pk: Mapping, Mk: Mapping, *, decay_rate: float = 0.0,
                merged=None, float_diagnostics: bool = True, term_radius: Mapping | None = None) -> PDLFVerification:
    """Exact rational verification of the PDLF conditions 1-3 (module docstring) on a phi box.

    Every float64 input (``P0``, ``Pk``, ``Mk``, the box ends, the decay rate, the model
    coefficients and the sector interval ends) is a dyadic rational and is used exactly;
    corner matrices, Lyapunov expressions and ``delta_k = (hi - lo)^2 / 4`` are formed
    without rounding, definiteness is decided by Sylvester's criterion (Bareiss) and, for
    the ``>= 0`` conditions, by the exact PSD test of :mod:`certify.exact.linalg` when the
    PD test fails.

    Parameters
    ----------
    model : PolyModel
    box : mapping coord -> (lo, hi)
        phi box (SI phi units).
    P0 : (n, n) array
    Pk, Mk : mapping coord -> (n, n) array
        Missing coordinates count as zero matrices.
    decay_rate : float
        Checked decay rate alpha [1/s] (>= 0).
    merged : list of (coord, svar), optional
        Product pairs to enumerate by their two diagonal corners; each is re-checked
        against the rule of :func:`merge_pairs` (P independent of the coordinate, the
        pair co-occurring in every monomial, positive intervals) and rejected otherwise.
        Default: all four combinations are checked.
    term_radius : mapping monomial -> (n, n) float array, optional
        Bounds ``|C_exact - C|`` of the model coefficients (:func:`certify.pdlf.model.term_radius`).
        With them the true model is ``A + dA`` with ``|dA(v)| <= sum R_mono prod |v|`` at every
        corner (multi-affine, like A), and every condition is tested with the exact
        margins of :func:`certify.exact.checks.margins_int`: (2) ``-(L) - diag(m) > 0``, (3)
        ``a_k + M_k - diag(m) >= 0`` (``a_k`` built from ``dA/dphi_k``, whose error is
        bounded the same way), so a pass proves the conditions for the exact model.

    Returns
    -------
    PDLFVerification
    """
    t0 = time.perf_counter()
    n = model.n
    alpha = float(decay_rate)
    if not (math.isfinite(alpha) and alpha >= 0.0):
        raise ValueError(f"`decay_rate` must be finite and >= 0 [1/s], got {decay_rate!r}")

    def arr(name, X):
        X = np.asarray(X, dtype=np.float64)
        if X.shape != (n, n):
            raise ValueError(f"`{name}` must have shape ({n}, {n}), got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ValueError(f"`{name}` must be finite")
        return X

    P0 = arr("P0", P0)
    Pk = {c: arr(f"Pk[{c}]", Pk[c]) for c in model.coords if c in Pk}
    Mk = {c: arr(f"Mk[{c}]", Mk[c]) for c in model.coords if c in Mk}
    counts = {"P_corners": 0, "lyapunov_corners": 0, "convexity": 0, "slack": 0}

    def fail(reason):
        return PDLFVerification(ok=False, reason=reason, decay_rate=alpha, decay_rate_verified=False,
                                counts=counts, seconds=time.perf_counter() - t0)

    fb = full_box(model, box)
    for c in model.coords:
        lo, hi = fb[c]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            return fail(f"box of `{c}` is not a finite interval lo <= hi: {box[c]!r}")
    for name, X in [("P0", P0)] + [(f"Pk[{c}]", X) for c, X in Pk.items()] + [(f"Mk[{c}]", X) for c, X in Mk.items()]:
        if not np.array_equal(X, X.T):
            return fail(f"{name} is not exactly symmetric")
    pc = tuple(c for c in model.coords if c in Pk and np.any(Pk[c] != 0.0))
    mc = tuple(c for c in model.coords if c in Mk and np.any(Mk[c] != 0.0))
    allowed = merge_pairs(model, pc, fb)
    merged = [tuple(p) for p in (merged or [])]
    for p in merged:
        if p not in allowed:
            return fail(f"pair {p} may not be merged (P depends on it, it does not enter only as a product, "
                        f"or an interval is not positive)")
    P0e = dyadic_matrix(P0)
    Pke = {c: dyadic_matrix(Pk[c]) for c in pc}
    Mke = {c: dyadic_matrix(Mk[c]) for c in mc}
    ma, ea = dyadic(alpha)

    def delta(c):
        """(hi - lo)^2 / 4 exactly (a dyadic square)."""
        mh, eh = dyadic(fb[c][1])
        ml, el = dyadic(fb[c][0])
        e = min(eh, el)
        w = (mh << (eh - e)) - (ml << (el - e))
        return w * w, 2 * e - 2

    S = None
    if mc:
        parts = []
        for c in mc:
            dm, de = delta(c)
            N, e = Mke[c]
            parts.append((N * dm, e + de))
        S = dyadic_sum(parts)

    def P_at(vals):
        parts = [P0e]
        for c in pc:
            m, e = dyadic(vals[c])
            N, eN = Pke[c]
            parts.append((N * m, eN + e))
        return dyadic_sum(parts)

    Rterms = []
    if term_radius is not None:
        for mono, R in term_radius.items():
            R = np.asarray(R, dtype=np.float64)
            if R.shape != (n, n) or not np.all(np.isfinite(R)) or np.any(R < 0):
                return fail(f"term radius of {mono} must be a finite nonnegative ({n}, {n}) array")
            if mono not in model.terms:
                return fail(f"term radius given for {mono}, which is not a monomial of the model")
            if np.any(R):
                Rterms.append((tuple(mono), R))

    def radius_at(v, terms):
        """Exact (N, e) bound ``sum_mono R_mono prod_{x in mono} |v_x|`` of |dA| at the point v."""
        parts = []
        for mono, R in terms:
            m, e = 1, 0
            for x in mono:
                mv, ev = dyadic(abs(v[x]))
                m, e = m * mv, e + ev
            N, eR = dyadic_matrix(R)
            parts.append((N * m, eR + e))
        return dyadic_sum(parts) if parts else None

    def d_terms(terms, var):
        """Radius terms of dA/d var: a list (not summed in floats, which could round down)."""
        return [(tuple(x for x in mono if x != var), R) for mono, R in terms if var in mono]

    def margin(Pn, pe, rad, Mf):
        RN, re = rad
        return margins_int(np.vectorize(abs, otypes=[object])(Pn), pe, RN, re, Mf)

    # (1) P(v) > 0 at the corners of the coordinates P depends on
    min_eig = math.inf
    for v in points(list(pc), fb, []):
        N, e = P_at(v)
        counts["P_corners"] += 1
        if not pd_int(N)[0]:
            return fail(f"P is not positive definite at the corner {v}")
        if float_diagnostics:
            min_eig = min(min_eig, _lambda_min_pd(to_float(N, e)))
    # (2) corner Lyapunov conditions (with the decay rate and the slack sum)
    max_eig = -math.inf
    fixed = {c: fb[c][0] for c in model.coords}
    for v in points(corner_names(model, pc), fb, merged, fixed):
        Pn, pe = P_at(v)
        An, ae = model.evaluate_exact(v)
        PA = Pn.dot(An)
        parts = [(PA + PA.T, pe + ae)]
        if alpha > 0.0:
            parts.append((Pn * (2 * ma), pe + ea))
        if S is not None:
            parts.append(S)
        Ln, le = dyadic_sum(parts)
        counts["lyapunov_corners"] += 1
        rad = radius_at(v, Rterms)
        if rad is not None and np.any(rad[0] != 0):
            Lneg, _ = subtract_diagonal(-Ln, le, margin(Pn, pe, rad, to_float(Ln, le)))
            counts["rounding_margins"] = counts.get("rounding_margins", 0) + 1
        else:
            Lneg = -Ln
        if not pd_int(Lneg)[0]:
            return fail(f"A^T P + P A + 2 alpha P + sum delta_k M_k is not negative definite at the "
                        f"corner {v} (alpha = {alpha!r} 1/s)")
        if float_diagnostics:
            max_eig = max(max_eig, -_lambda_min_pd(-to_float(Ln, le)))
    # (3) convexity along every coordinate P depends on: M_k >= 0, a_k + M_k >= 0
    for c in mc:
        counts["slack"] += 1
        if not psd_int(Mke[c][0]):
            return fail(f"slack M[{c}] is not positive semidefinite")
    dR = {c: d_terms(Rterms, c) for c in pc}
    for c in pc:
        dterms = model.derivative(c)
        dn = [v for v in corner_names(model, (), dterms) if v != c]
        Pn, pe = Pke[c]
        for v in points(dn, fb, merged, fixed):
            Gn, ge = model.evaluate_exact(v, dterms)
            PG = Pn.dot(Gn)
            parts = [(PG + PG.T, pe + ge)]
            if c in Mke:
                parts.append(Mke[c])
            Cn, ce = dyadic_sum(parts)
            counts["convexity"] += 1
            rad = radius_at(v, dR.get(c, []))
            if rad is not None and np.any(rad[0] != 0):
                Cn, _ = subtract_diagonal(Cn, ce, margin(Pn, pe, rad, to_float(Cn, ce)))
                counts["rounding_margins"] = counts.get("rounding_margins", 0) + 1
            if not psd_int(Cn):
                return fail(f"convexity along `{c}` fails: A_k^T P_k + P_k A_k + M_k is not positive "
                            f"semidefinite at {v}")
    return PDLFVerification(ok=True, reason="", decay_rate=alpha, decay_rate_verified=True,
                            min_eig_P=min_eig if math.isfinite(min_eig) else float("nan"),
                            max_vertex_eig=max_eig if math.isfinite(max_eig) else float("nan"),
                            counts=counts, seconds=time.perf_counter() - t0)
