"""Audit of the paper's printed numbers (Esfandiari & Sepehri, Trans. CSME 39(3), 2015).

:func:`run_audit` re-derives every printed certificate (Eqs. 39, 50, 51, 67),
every printed extremum (Eqs. 38, 48, 61), the controller realization (Eq. 55
vs Eq. 53), the vertex matrices of case 2 (Eqs. 44f, 49) and the Table 4
conclusion, and writes ``audit.json`` (a list of findings) and ``audit.md``
(a readable report) atomically.

A finding is a plain dict::

    {"item": "Eq. 39", "check": "positive definite", "holds": True, "detail": "...",
     ["paper_value": ..., "recomputed": ..., "rel_diff": ...]}

``item`` is named as the paper numbers it ("Eq. 39", "Table 4", ...);
``check`` states what was tested - as far as possible the paper's own claim,
so ``holds: false`` means the paper is wrong on that point (a few checks state
a property instead, e.g. "Table 3 ranges infeasible", where ``holds: true``
agrees with the paper); ``detail`` says what produced the answer and the
numbers. ``rel_diff`` is ``(paper - recomputed) / recomputed``.

Every number comes from the modules that own it - this module recomputes no
formula:

* sector bounds, Eqs. 21, 22, 61: :func:`certify.model.sector.compare_presets`
  (which runs :func:`~certify.model.sector.eq21_check` and
  :func:`~certify.model.sector.eq61_check`);
* case 1: :func:`certify.model.cases.alleyne_check`, :func:`~certify.model.cases.alleyne_vertices`;
* case 2: :func:`certify.model.cases.haptic_checks`, :func:`~certify.model.cases.haptic_audit`,
  :func:`~certify.model.cases.haptic_vertices`;
* printed matrices: :data:`certify.model.cases.PRINTED_P`;
* controller: :func:`hsim.model.controller.qft` (Eq. 53), :func:`hsim.model.controller.qft_printed` (Eq. 55);
* vertex models: :func:`certify.model.tsmodel.qft_vertices`, memberships
  :func:`certify.model.tsmodel.memberships`, spectral abscissae :func:`certify.model.tsmodel.vertex_eigs`;
* LMIs: :func:`certify.lmi.certify_cqlf` (every "certified" passed
  :func:`certify.exact.checks.verify_cqlf`);
* printed matrices are checked exactly: symmetry by exact comparison, positive
  definiteness by :func:`certify.exact.linalg.is_positive_definite_exact` (exact
  ``L D L^T`` pivots), vertex LMIs by :func:`certify.exact.checks.verify_cqlf`, in SI
  coordinates. Float eigenvalues are reported as detail only.

The only number computed here is the reporting estimate of Eq. 32's reach
(:func:`_region_level`): the largest level ``c`` with ``{e^T P e <= c}`` inside
the validity region's two slabs, ``c = min_i b_i^2 / (P^{-1})_ii``.
"""
from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from hsim.io import plain as _plain_io, write_text_atomic

from hsim.model import params as _hp
from hsim.model.controller import qft as _qft
from hsim.model.controller import qft_printed as _qft_printed

from certify.model.cases import (CASE1, PRINTED_HAPTIC, PRINTED_P, alleyne_check, alleyne_vertices, haptic_audit,
                    haptic_checks, haptic_vertices)
from certify.exact import is_positive_definite_exact, to_fraction_matrix, verify_cqlf
from certify.lmi import certify_cqlf
from certify.model.sector import Region, compare_presets
from certify.model.tsmodel import memberships, qft_vertices, vertex_eigs

__all__ = ["run_audit", "collect_findings", "render_markdown", "SECTIONS"]

#: Report sections in order (key -> heading).
SECTIONS = {
    "model": "Section 2: actuator model and sector bounds (Eqs. 13-22)",
    "case1": "Case study 1: Alleyne & Liu pressure control (Table 1, Eqs. 35-39)",
    "case2": "Case study 2: Zarei-nia & Sepehri haptic loop (Eqs. 40-51)",
    "qft": "Case study 3: QFT position loop (Eqs. 53-67, Table 4)",
    "claim": "What the conclusion can claim (Eq. 32, Sec. 4)",
}

_PS_RANGE = tuple(PRINTED_HAPTIC["Ps_range"])


# ---------------------------------------------------------------------------
# helpers

def _plain_f(x):
    """JSON-ready copy with non-finite floats as None."""
    return _plain_io(x, finite_only=True)


def _g(x, digits=4):
    """Short number format; 'nan' for None/NaN."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "nan"
    return f"{x:.{digits}g}"


def _rel(paper, rec):
    if rec is None or paper is None or rec == 0 or not (math.isfinite(paper) and math.isfinite(rec)):
        return None
    return (paper - rec) / rec


class _Collector:
    def __init__(self):
        self.rows = []          # (section, finding)

    def add(self, section, item, check, holds, detail, **extra):
        f = {"item": item, "check": check, "holds": bool(holds), "detail": detail}
        for key in ("paper_value", "recomputed", "rel_diff"):
            if key in extra and extra[key] is not None:
                f[key] = extra[key]
        self.rows.append((section, _plain_f(f)))
        return f


def _exact_symmetric(P) -> bool:
    return bool(np.array_equal(P, P.T))


def _exact_pd(P):
    """(pd, pivots as floats) by exact L D L^T pivots."""
    pd, piv = is_positive_definite_exact(to_fraction_matrix(P))
    return pd, [float(p) for p in piv]


def _eigs_text(P) -> str:
    return ", ".join(_g(v, 4) for v in np.linalg.eigvalsh(P))


def _cert(model, backend, **opts):
    """certify_cqlf with cvxpy's accuracy warnings silenced (the status records them)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return certify_cqlf(model, backend=backend, **opts)


def _cert_summary(c) -> str:
    ex = c.extra
    if c.certified:
        s = (f"certify.lmi: certified (exact), decay rate {_g(c.decay_rate)} 1/s "
             f"(spectral-abscissa bound {_g(ex['alpha_bound'])} 1/s), min eig P {_g(c.min_eig_P)}, "
             f"max eig(A^T P + P A) {_g(c.max_vertex_eig)}, {ex['n_solves']} solves")
        errs = [lv for lv in ex.get("levels", []) if not str(lv.get("solver_status", "")).startswith("optimal")
                or lv.get("solver_status") == "optimal_inaccurate"]
        if errs:
            s += (f"; {len(errs)} bisection level(s) ended in solver errors/inaccuracy, so the decay rate is a "
                  "verified lower bound")
        return s
    return (f"certify.lmi: {c.status} ({c.reason}); spectral-abscissa bound {_g(ex['alpha_bound'])} 1/s, "
            f"{ex['n_solves']} solve(s)")


def _lmi_check(P, vertices):
    """Exact verification of printed P against vertices; returns (ok, detail)."""
    ver = verify_cqlf(P, vertices, symmetrize=False)
    n_ok = sum(bool(v) for v in ver.vertex_ok)
    if ver.ok:
        return True, (f"certify.exact.checks.verify_cqlf: all {ver.n_vertices} vertex LMIs hold exactly "
                      f"(float max eig(A^T P + P A) = {_g(ver.max_vertex_eig)})")
    if ver.reason.startswith("P is not"):
        return False, f"certify.exact.checks.verify_cqlf: {ver.reason}; the vertex LMIs cannot hold"
    return False, (f"certify.exact.checks.verify_cqlf: fails, {n_ok}/{ver.n_vertices} vertices pass; first failure "
                   f"{ver.reason}; float max eig(A^T P + P A) = {_g(ver.max_vertex_eig)}")


def _matrix_findings(col, section, item, P, cases):
    """Symmetric / PD / vertex-LMI findings of a printed Lyapunov matrix."""
    sym = _exact_symmetric(P)
    col.add(section, item, "symmetric", sym,
            "exact entrywise comparison P == P^T" + ("" if sym else ": not symmetric"))
    pd, piv = _exact_pd(P)
    col.add(section, item, "positive definite", pd,
            f"certify.exact.linalg.is_positive_definite_exact: exact LDL^T pivots {', '.join(_g(p, 5) for p in piv)}"
            + ("" if pd else f" (pivot {len(piv)} <= 0)") + f"; float eigenvalues {_eigs_text(P)}")
    for check, vertices in cases:
        ok, det = _lmi_check(P, vertices)
        col.add(section, item, check, ok, det)


def _region_level(P, bounds):
    """Largest c with {e^T P e <= c} inside the slabs |e_i| <= b_i (float, reporting only).

    ``max_{e^T P e <= c} e_i = sqrt(c (P^{-1})_ii)``, so ``c = min_i b_i^2 / (P^{-1})_ii``;
    P^{-1} is formed after an exact power-of-two diagonal equilibration (P is graded in SI units).
    """
    P = np.asarray(P, dtype=float)
    s = np.ldexp(1.0, -np.round(0.5 * np.log2(np.diag(P))).astype(int))
    Hinv = np.linalg.inv(P * s[:, None] * s[None, :])
    Pinv = Hinv * s[:, None] * s[None, :]
    return min(b * b / Pinv[i, i] for i, b in bounds.items())


# ---------------------------------------------------------------------------
# sections

def _model_section(col, cmp):
    e21 = cmp["eq21"]
    base = _hp.nominal()
    col.add("model", "Eq. 21a", "printed dz2/dx_p vanishes at the x* of Eq. 21b", False,
            f"certify.model.sector.eq21_check: printed beta (A1/V1^2 + alpha^2 A2/V2^2) is a sum of positive terms "
            f"(min over |x_p| <= 0.05 m: {_g(e21['printed_21a_min'])} Pa/m^4), so it has no root; the correct "
            f"derivative -beta A1/V1^2 + alpha^2 beta A2/V2^2 (hsim.model.valve.z2) is {_g(e21['dz2_at_x_star'], 2)} "
            f"Pa/m^4 at x* = {_g(e21['x_star'])} m (terms of size {_g(e21['dz2_scale'], 3)}): sign error in "
            "the first term (the factor beta is also dropped, which does not move the root)", recomputed=e21["printed_21a_min"])
    z_ok = (abs(e21["dz2_at_x_star"]) <= 1e-9 * e21["dz2_scale"]
            and abs(e21["z2_21b_printed"] - e21["z2_at_x_star"]) <= 1e-12 * abs(e21["z2_at_x_star"]))
    col.add("model", "Eq. 21b", "x* is the stationary point of z2 and the closed form z2(x*) is right", z_ok,
            f"certify.model.sector.eq21_check: corrected derivative at x* = {_g(e21['dz2_at_x_star'], 2)} Pa/m^4; "
            f"printed closed form {_g(e21['z2_21b_printed'], 7)} vs hsim.model.valve.z2(x*) = "
            f"{_g(e21['z2_at_x_star'], 7)} Pa/m^3",
            paper_value=e21["z2_21b_printed"], recomputed=e21["z2_at_x_star"],
            rel_diff=_rel(e21["z2_21b_printed"], e21["z2_at_x_star"]))
    col.add("model", "Eq. 21c", "second root is a stationary point of z2 with positive chamber volumes", False,
            "certify.model.sector.eq21_check: " + e21["findings"][2].split(": ", 1)[1])
    v2_L = e21["eq22_V2_at_L"]
    v2_half = base.V02 - base.A2 * 0.5 * base.L
    col.add("model", "Eq. 22b", "stroke boundary x_p = L has a positive chamber volume (Table 3 parameters)",
            v2_L > 0.0,
            f"certify.model.sector.eq21_check: V2 = V02 - A2 L = {_g(v2_L)} m^3 at x_p = L = {base.L} m; Sec. 2 measures "
            f"x_p on [0, L] from one end, Sec. 3.3 from mid-stroke (V01 = V02 = V_t/2, x_p in [-0.05, 0.05] m), "
            f"where the boundaries are +-L/2 (V2(L/2) = {_g(v2_half)} m^3 > 0): the two stroke conventions are "
            "mixed", recomputed=v2_L)


def _case1_section(col, backend):
    rows = alleyne_check()
    # half a unit of the last printed digit
    tol = {"Eq. 38": 0.5e6, "Eq. 38a": 0.05e12, "Eq. 38b": 0.05e12, "Sec. 3.1": 0.05e12}
    A_table = 3.26e4
    col.add("case1", "Table 1", "piston area A = 3.26e4 m^2 is physical", False,
            f"a 3.26e4 m^2 piston (180 m x 180 m) is a typo for 3.26e-4 m^2 (hsim.model.params.CASE1.A = "
            f"{CASE1.A} m^2, a 20 mm bore); A enters only the slide dynamics Eq. 33b, not the error dynamics "
            "Eqs. 35-39, so the case-1 certificate is unaffected",
            paper_value=A_table, recomputed=CASE1.A, rel_diff=_rel(A_table, CASE1.A))
    for r in rows:
        eq = r["equation"]
        if r["quantity"].startswith("unit"):
            col.add("case1", "Eq. 38", "unit of t_i is sqrt(Pa)", False, "certify.model.cases.alleyne_check: " + r["note"])
            continue
        q = r["quantity"]
        if eq == "Eq. 38" and q.startswith("P_L bound"):
            check = "(2/3) P_s = 7 MPa (to the printed precision)"
        elif eq == "Eq. 38a":
            check = "t1 = max gamma sqrt(P_s - sgn(x2) x1) = 3.4e12 (Eq. 38a)"
        elif eq == "Eq. 38b":
            check = "t2 = min gamma sqrt(P_s - sgn(x2) x1) = 1.5e12 (Eq. 38b)"
        else:
            check = "k1 = max|g1| = 2.3e12 (Sec. 3.1, used in Eq. 36)"
        holds = abs(r["printed"] - r["recomputed"]) <= tol[eq]
        col.add("case1", "Eq. 38", check, holds,
                f"certify.model.cases.alleyne_check: printed {_g(r['printed'])}, recomputed {_g(r['recomputed'], 5)} "
                f"({q}); {r['note']}",
                paper_value=r["printed"], recomputed=r["recomputed"], rel_diff=r["rel_diff"])
    derived, printed = alleyne_vertices(), alleyne_vertices(printed=True)
    for model, label in ((derived, "recomputed t_i and k1 = t1"), (printed, "printed t_i, k1")):
        c = _cert(model, backend)
        col.add("case1", "Eq. 36", f"certify.lmi finds a CQLF for the two vertices ({label})", c.certified,
                _cert_summary(c) + "; the decay rate cannot exceed k2 = 1000 1/s")
    _matrix_findings(col, "case1", "Eq. 39", PRINTED_P["Eq. 39"], [
        ("vertex LMIs of case 1 hold in SI coordinates (printed t_i, k1)", printed.vertices),
        ("vertex LMIs of case 1 hold in SI coordinates (recomputed t_i, k1 = t1)", derived.vertices),
    ])


def _case2_section(col, backend):
    checks = haptic_checks()
    for r in checks:
        eq = r["equation"]
        if eq == "Eq. 43":
            col.add("case2", "Eq. 43", "labels of Eqs. 43b, 43c (x2ss, x3ss) name the right states", False,
                    "certify.model.cases.haptic_checks: " + r["note"])
            continue
        if eq.startswith("Eq. 45"):
            col.add("case2", "Eq. 45", f"{r['quantity']} ({eq}) holds for the gains of Sec. 3.2", r["consistent"],
                    "certify.model.cases.haptic_checks: " + r["note"])
            continue
        item = "Eq. 51" if eq == "Eq. 51" else "Eq. 48"
        col.add("case2", item, f"printed {r['quantity']} = {_g(r['printed'])} ({eq})", r["consistent"],
                f"certify.model.cases.haptic_checks: recomputed {_g(r['recomputed'], 6)}; {r['note']}",
                paper_value=r["printed"], recomputed=r["recomputed"], rel_diff=r["rel_diff"])
    # Eq. 44f / Eq. 49: every entry that differs from the derivation
    for r in haptic_audit():
        col.add("case2", r["equation"],
                f"entry (row {r['row']}, col {r['col']}) equals the derivation from Eqs. 40-41",
                False,
                f"certify.model.cases.haptic_audit: printed {r['printed_expr']} = {_g(r['printed_value'], 7)}, derived "
                f"{r['derived_expr']} = {_g(r['derived_value'], 7)} (vertex h_s1, h_c1): {r['note']}",
                paper_value=r["printed_value"], recomputed=r["derived_value"])
    own = {}
    for label, ps in (("nominal P_s", None), ("P_s in [13.8, 22.6] MPa", _PS_RANGE)):
        pm = haptic_vertices(printed=True, Ps_range=ps)
        ab = vertex_eigs(pm)
        bad = [i + 1 for i, a in enumerate(ab) if a >= 0.0]
        col.add("case2", "Eq. 49", f"printed vertex matrices are Hurwitz ({label}, printed sectors)", not bad,
                f"certify.model.tsmodel.vertex_eigs (float): max Re eig per vertex rho = 1..4: "
                f"{', '.join(_g(a) for a in ab)} 1/s; unstable vertices rho = {bad}")
        cp = _cert(pm, backend, decay_rate=0.0)
        col.add("case2", "Eq. 49", f"Eq. 32 LMIs feasible for the printed Eq. 49 vertices ({label})", cp.certified,
                _cert_summary(cp))
        dm = haptic_vertices(Ps_range=ps)
        cd = _cert(dm, backend)
        own[label] = (dm, cd)
        col.add("case2", "Eq. 49", f"the derived vertex matrices (Eqs. 40-41) admit a CQLF ({label})",
                cd.certified, _cert_summary(cd) + " (derived matrices, recomputed sectors)")
    for item, ps, label in (("Eq. 50", None, "nominal P_s"), ("Eq. 51", _PS_RANGE, "P_s in [13.8, 22.6] MPa")):
        dm, cd = own[label]
        pm = haptic_vertices(printed=True, Ps_range=ps)
        _matrix_findings(col, "case2", item, PRINTED_P[item], [
            (f"vertex LMIs hold in SI coordinates, derived vertices ({label})", dm.vertices),
            (f"vertex LMIs hold in SI coordinates, printed Eq. 49 vertices ({label})", pm.vertices),
        ])
        col.add("case2", item, f"our own LMI for case 2 ({label}) is feasible", cd.certified,
                _cert_summary(cd) + "; derived vertex matrices, recomputed sectors "
                f"h_s = [{_g(dm.sector['h_s2'], 5)}, {_g(dm.sector['h_s1'], 5)}], "
                f"h_c = [{_g(dm.sector['h_c2'], 5)}, {_g(dm.sector['h_c1'], 5)}] Pa^0.5")


def _qft_section(col, cmp, backend):
    base = _hp.nominal()
    c53, c55 = _qft(), _qft_printed()
    z53, z55 = c53.zeros(), c55.zeros()
    k53, k55 = c53.dc_gain(), c55.dc_gain()
    col.add("qft", "Eq. 55", "C_c realizes the zero of Eq. 53 (s = -25)", bool(np.allclose(z55, z53)),
            f"hsim.model.controller: zeros of Eq. 55 as printed {np.round(z55.real, 6).tolist()}, of Eq. 53 "
            f"{np.round(z53.real, 6).tolist()}; C_c = [0, 2.76e6, 6.9e8] puts the zero at s = -250; the "
            f"realization of Eq. 53 is C_c = {c53.C.ravel().tolist()}",
            paper_value=float(z55.real[0]), recomputed=float(z53.real[0]),
            rel_diff=_rel(float(z55.real[0]), float(z53.real[0])))
    col.add("qft", "Eq. 55", "DC gain equals that of Eq. 53", math.isclose(k55, k53, rel_tol=1e-9),
            f"hsim.model.controller Controller.dc_gain: Eq. 55 {_g(k55, 6)} V/m, Eq. 53 {_g(k53, 6)} V/m, ratio "
            f"{_g(k55 / k53, 6)}", paper_value=k55, recomputed=k53, rel_diff=_rel(k55, k53))
    p53, p55 = np.sort_complex(c53.poles()), np.sort_complex(c55.poles())
    col.add("qft", "Eq. 55", "A_c, B_c realize the poles of Eq. 53", bool(np.allclose(p55, p53, rtol=1e-9)),
            f"hsim.model.controller poles: Eq. 55 {np.round(p55, 4).tolist()}, Eq. 53 {np.round(p53, 4).tolist()}")
    m55 = qft_vertices("table4", preset="paper", controller=c55)
    ab = vertex_eigs(m55)
    bad = [i + 1 for i, a in enumerate(ab) if a >= 0.0]
    col.add("qft", "Eq. 55", "closed loop with the printed Eq. 55 has Hurwitz vertices (Table 4, paper preset)",
            not bad,
            f"certify.model.tsmodel.vertex_eigs (float): {len(bad)} of 64 vertices unstable (worst max Re eig "
            f"{_g(float(ab.max()))} 1/s at rho = {int(np.argmax(ab)) + 1}), so no P (Eq. 67 included) can satisfy "
            "Eq. 32 with Eq. 55 as printed; the rest of the audit uses the realization of Eq. 53")

    # Eq. 61
    e61 = cmp["eq61"]
    phys, paper = cmp["physical"], cmp["paper"]
    what = {"g1": "max of z1 over P_s in [13.8, 18.6] MPa, |P_L| <= (2/3) P_s, both signs of x_v",
            "g2": "min of z1 over P_s in [13.8, 18.6] MPa, |P_L| <= (2/3) P_s, both signs of x_v",
            "h1": "max of z2 over beta in [690, 710] MPa, |x_p| <= 0.05 m",
            "h2": "min of z2 over beta in [690, 710] MPa, |x_p| <= 0.05 m"}
    for k in ("g1", "g2", "h1", "h2"):
        pv, rv = paper[k], phys[k]
        col.add("qft", "Eq. 61", f"printed {k} = {_g(pv)} is the {what[k]} (Table 4)",
                math.isclose(pv, rv, rel_tol=5e-4),
                f"certify.model.sector.compare_presets: recomputed (physical preset) {k} = {_g(rv, 6)}, printed "
                f"{_g(pv)}, ratio {_g(cmp['ratio'][k], 5)}",
                paper_value=pv, recomputed=rv, rel_diff=cmp["rel_diff"][k])
    fnd = e61["findings"]
    ratio = e61["g_ratio"]
    col.add("qft", "Eq. 61", "printed g1, g2 evaluate the printed formula K_v w/sqrt(2) sqrt(.)",
            math.isclose(ratio["g1"], 1.0, rel_tol=5e-4),
            "certify.model.sector.eq61_check: " + fnd[1].split(": ", 1)[1],
            paper_value=e61["printed"]["g1"], recomputed=e61["as_printed"]["g1"],
            rel_diff=_rel(e61["printed"]["g1"], e61["as_printed"]["g1"]))
    col.add("qft", "Eq. 61", "Eq. 61b uses P_s,min = 13.8 MPa of Table 3", False,
            "certify.model.sector.eq61_check: " + fnd[0].split(": ", 1)[1]
            + f"; printed g2 / (K_v w/sqrt(2) sqrt(.)) = {_g(ratio['g2@13.8'], 5)} at 13.8 MPa vs "
            f"{_g(ratio['g2@13.6'], 5)} at 13.6 MPa (g1: {_g(ratio['g1'], 5)}): 13.6 is a typo in the formula",
            paper_value=13.6e6, recomputed=13.8e6, rel_diff=_rel(13.6e6, 13.8e6))
    col.add("qft", "Eq. 61", "unit of g_i is m^5 Pa/kg^3", False, "certify.model.sector.eq61_check: " + fnd[2])
    col.add("qft", "Eq. 61", "printed h1, h2 follow from the Table 3 volumes and the Table 4 beta range", False,
            "certify.model.sector.eq61_check: " + fnd[3].split(": ", 1)[1],
            paper_value=e61["printed"]["h2"], recomputed=e61["as_printed"]["h2"],
            rel_diff=_rel(e61["printed"]["h2"], e61["as_printed"]["h2"]))
    for fn, (lo, hi_) in (("z1", ("g2", "g1")), ("z2", ("h2", "h1"))):
        ok = cmp["paper_is_sector"][fn]
        disjoint = paper[hi_] < phys[lo] or paper[lo] > phys[hi_]
        col.add("qft", "Eq. 61", f"the printed sector [{lo}, {hi_}] contains the range of {fn} (Table 4, region)", ok,
                f"certify.model.sector.compare_presets: printed [{_g(paper[lo])}, {_g(paper[hi_])}], physical "
                f"[{_g(phys[lo], 5)}, {_g(phys[hi_], 5)}]"
                + ("; the two intervals are disjoint: with the printed bounds the T-S model never equals the "
                   "plant" if disjoint else "; the T-S model with the printed bounds is not exact on the region"))

    # Table 4 LMIs (paper and physical presets)
    t3, t4 = _hp.ranges("table3"), _hp.ranges("table4")
    pap4 = _cert(qft_vertices("table4", preset="paper"), backend)
    col.add("qft", "Table 4", "paper preset (printed Eq. 61 bounds): the 64 LMIs are feasible for the Table 4 ranges",
            pap4.certified, _cert_summary(pap4))
    pap3 = _cert(qft_vertices("table3", preset="paper"), backend, decay_rate=0.0)
    col.add("qft", "Table 4", "paper preset: the 64 LMIs are infeasible for the Table 3 ranges (paper: ranges "
            "must be reduced)", not pap3.certified and pap3.status == "infeasible", _cert_summary(pap3))
    phy4 = _cert(qft_vertices("table4", preset="physical"), backend, decay_rate=0.0)
    sec4 = phy4.sector
    col.add("qft", "Table 4", "physical preset (recomputed sector bounds): the 64 LMIs are feasible for the "
            "Table 4 ranges", phy4.certified,
            _cert_summary(phy4) + f"; g = [{_g(sec4['g2'], 5)}, {_g(sec4['g1'], 5)}] m^2/s, "
            f"h = [{_g(sec4['h2'], 5)}, {_g(sec4['h1'], 5)}] Pa/m^3"
            + ("; every vertex is Hurwitz (bound > 0) but no common quadratic Lyapunov function exists: the "
               "paper's Table 4 conclusion does not hold for the plant" if not phy4.certified
               and phy4.extra["alpha_bound"] > 0 else ""))
    phy3 = _cert(qft_vertices("table3", preset="physical"), backend, decay_rate=0.0)
    col.add("qft", "Table 4", "physical preset: the 64 LMIs are infeasible for the Table 3 ranges",
            not phy3.certified and phy3.status == "infeasible", _cert_summary(phy3))
    nom = _cert(qft_vertices({}, preset="physical"), backend)
    col.add("qft", "Table 4", "physical preset: the nominal plant (Table 3 nominal parameters, only z1 and z2 "
            "vary over the region) admits a CQLF", nom.certified,
            _cert_summary(nom) + "; this is what holds with recomputed bounds (no parametric uncertainty)")
    inside = {n: t4[n][0] <= getattr(base, n) <= t4[n][1] for n in _hp.UNCERTAIN}
    outside = [f"{n} = {_g(getattr(base, n))} {_hp.UNITS[n]} (range [{_g(t4[n][0])}, {_g(t4[n][1])}])"
               for n, ok in inside.items() if not ok]
    col.add("qft", "Table 4", "the Table 4 ranges contain the nominal plant of Table 3", all(inside.values()),
            "hsim.model.params: outside: " + "; ".join(outside) if outside else "hsim.model.params: all nominal values inside")
    frac = _hp.range_box_volume_fraction(t4, t3)
    sub = all(t3[n][0] <= t4[n][0] and t4[n][1] <= t3[n][1] for n in _hp.UNCERTAIN)
    col.add("qft", "Table 4", "the Table 4 box lies inside the Table 3 box", sub,
            f"hsim.model.params.range_box_volume_fraction: Table 4 is {frac * 100:.3g} % of the Table 3 box volume "
            "(6 uncertain parameters); the certified set is a small corner of the design set",
            recomputed=frac)

    # Eq. 67
    _matrix_findings(col, "qft", "Eq. 67", PRINTED_P["Eq. 67"], [
        ("vertex LMIs hold in SI coordinates (Table 4, paper preset)", qft_vertices("table4", preset="paper").vertices),
    ])
    return {"paper4": pap4, "nominal": nom}


def _claim_section(col, certs):
    base = _hp.nominal()
    region = Region()
    th = {"Ps": base.Ps, "beta": 700e6, "m": 11.2, "d": base.d, "ksp": base.ksp, "k": base.k}
    phys = qft_vertices("table4", preset="physical")
    paper = qft_vertices("table4", preset="paper")
    x_out = 0.1
    q_out = memberships([x_out, 0, 0, 0, 0], th, x_pd=0.0, model=phys)
    q_eq = memberships([0, 0, 0, 0, 0], th, x_pd=0.0, model=paper)
    nom = certs["nominal"]
    reach = ""
    if nom.certified:
        f = region.pl_frac
        c = _region_level(nom.P, {0: region.xp[1], 2: f * base.Ps})
        dx = math.sqrt(c / nom.P[0, 0])
        reach = (f" For the one certificate that does apply (nominal plant, recomputed bounds, x_pd = 0), the "
                 f"largest level set of V = e^T P e inside the region, {{V <= {_g(c, 4)}}}, is a region of "
                 f"attraction; with the other error states at zero it covers initial position errors up to "
                 f"{dx * 1e3:.3g} mm only (float estimate for this P; another P may give more).")
    col.add("claim", "Eq. 32", "'globally asymptotically stable' follows for the nonlinear plant", False,
            "The sector representation (Eqs. 14-20, 61) is exact only inside the validity region "
            f"(|x_p| <= {region.xp[1]} m of the +-{base.L / 2} m stroke, |P_L| <= (2/3) P_s, parameters in the box): "
            "there the memberships are in [0, 1] and a CQLF makes V decrease; outside it they are not (certify."
            f"tsmodel.memberships at x_p = {x_out} m: min q = {_g(float(q_out.min()))}), and Eq. 32 says nothing. "
            "A CQLF therefore proves at most regional asymptotic stability with the largest sublevel set of V "
            "inside the region as region of attraction, not global stability." + reach
            + " With the printed Eq. 61 bounds the T-S model does not contain the plant even at the equilibrium "
            f"(min q = {_g(float(q_eq.min()))} at e = 0, beta = 700 MPa), and with the recomputed bounds no CQLF "
            "exists for Table 4: the paper's conclusion that the QFT loop is stable over Table 4 is not established.")


# ---------------------------------------------------------------------------
# public API

def collect_findings(*, backend: str = "cvxpy") -> list[tuple[str, dict]]:
    """All findings as ``(section key, finding)`` pairs, in report order.

    Parameters
    ----------
    backend : {"cvxpy", "clarabel"}
        Backend of :func:`certify.lmi.solve_cqlf`.
    """
    col = _Collector()
    cmp = compare_presets("table4")
    _model_section(col, cmp)
    _case1_section(col, backend)
    _case2_section(col, backend)
    certs = _qft_section(col, cmp, backend)
    _claim_section(col, certs)
    return col.rows


def _md_cell(s) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def render_markdown(rows, *, seconds: float | None = None) -> str:
    """The readable report: a summary table (item | check | holds | detail), then one section per group."""
    findings = [f for _, f in rows]
    n_fail = sum(not f["holds"] for f in findings)
    lines = ["# Audit of Esfandiari & Sepehri (2015): printed numbers, certificates and Table 4", "",
             f"{len(findings)} findings, {n_fail} with `holds = false`. Each check states the paper's claim "
             "(or a property); `false` on a claim means the paper is wrong there. All matrices are in SI "
             "units; positive definiteness and vertex LMIs of printed matrices are decided exactly "
             "(certify.exact.checks), float eigenvalues are reported as detail only; \"certified\" means an LMI "
             "solution from certify.lmi passed the exact check.", ""]
    if seconds is not None:
        lines += [f"Run time: {seconds:.1f} s.", ""]
    lines += ["## Summary", "", "| # | item | check | holds | detail |", "|---|---|---|---|---|"]
    for i, f in enumerate(findings, 1):
        lines.append(f"| {i} | {_md_cell(f['item'])} | {_md_cell(f['check'])} | "
                     f"{'yes' if f['holds'] else '**no**'} | {_md_cell(f['detail'])} |")
    lines.append("")
    i = 0
    for key, title in SECTIONS.items():
        sec = [(n, f) for n, (s, f) in enumerate(rows, 1) if s == key]
        if not sec:
            continue
        lines += [f"## {title}", ""]
        for n, f in sec:
            lines.append(f"**{n}. {f['item']}: {f['check']}**: {'holds' if f['holds'] else 'does NOT hold'}.")
            lines.append("")
            lines.append(f["detail"])
            extra = [f"{k.replace('_', ' ')} = {_g(f[k], 6)}" for k in ("paper_value", "recomputed", "rel_diff")
                     if k in f]
            if extra:
                lines += ["", "(" + ", ".join(extra) + ")"]
            lines.append("")
            i += 1
    lines += ["## Reproduce", "", "```", "certify audit --out-dir runs/audit",
              "certify lmi --case qft --preset paper --ranges table4 --out runs/cert/qft_paper_table4.h5",
              "certify lmi --case qft --preset paper --ranges table3 --out runs/cert/qft_paper_table3.h5",
              "certify lmi --case qft --preset physical --ranges table4 --out runs/cert/qft_physical_table4.h5",
              "certify lmi --case haptic --preset physical --uncertain-ps 13.8e6 22.6e6 --out runs/cert/haptic.h5",
              "certify verify runs/cert/qft_paper_table4.h5", "```", ""]
    return "\n".join(lines)


def run_audit(out_dir="runs/audit", *, backend: str = "cvxpy") -> list[dict]:
    """Run the audit and write ``audit.json`` and ``audit.md`` into ``out_dir`` (atomically).

    Parameters
    ----------
    out_dir : str or path-like
        Output directory (created).
    backend : {"cvxpy", "clarabel"}
        Backend of the LMI solves.

    Returns
    -------
    list of dict
        The findings (the content of ``audit.json``).
    """
    t0 = time.perf_counter()
    rows = collect_findings(backend=backend)
    findings = [f for _, f in rows]
    seconds = time.perf_counter() - t0
    out = Path(out_dir)
    write_text_atomic(out / "audit.json", json.dumps(findings, indent=1, allow_nan=False) + "\n")
    write_text_atomic(out / "audit.md", render_markdown(rows, seconds=seconds))
    return findings
