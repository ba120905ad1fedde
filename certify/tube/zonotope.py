"""Zonotope reachability by conservative linearization: the second tube engine (issue 11 asks for two).

After Althoff, Stursberg & Buss, "Reachability analysis of nonlinear systems with uncertain parameters using
conservative linearization", CDC 2008 (the method of CORA), with the parameters as states of zero dynamics:
``z = (x, theta)``, ``N = n + q`` rows. One step of length ``h`` from the zonotope ``Z = {c + G e : |e|_inf <= 1}``:

1. **a-priori box** ``B`` of every solution over ``[t, t + h]`` (the constant-enclosure Picard test; Nedialkov,
   Jackson & Corliss, Appl. Math. Comput. 105, 1999, Sec. 3.1): if ``hull(Z) + [0, h] f(B~)`` lies in the guess
   ``B~`` (and ``B~`` in the model's domain, where ``f`` is Lipschitz), every solution from ``Z`` exists on the
   step and stays in ``B = hull(Z) + [0, h] f(B~)``. The guess is widened and retried, ``h`` halved if it never
   closes; the tube fails where the box leaves the domain (``domain_ok``);
2. **linearization** at ``zs`` (the center moved half a step along ``f``, CORA's choice), ``A`` the float
   Jacobian there, ``f~`` the midpoint of ``f_box`` on the point. For ``z`` in ``B`` the remainder
   ``L(z) = f(z) - f~ - A (z - zs)`` lies in ``[f(zs)] - f~ + ([M] - A)(B - zs)``, ``[M]`` the columns of
   Hansen's successive mean-value form (column j: the interval Jacobian over the box whose coordinates before
   j, in the order theta then x, range over ``B`` and the rest are ``zs``): a bilinear term such as
   ``beta g(x)`` is counted once, where the one-box mean-value form counts it twice. Across the kink of the
   orifice law the interval Jacobian holds Clarke's (:mod:`certify.tube.reduced`), so the form holds row by row;
3. **the affine flow** maps ``Z`` exactly: with ``u = z - zs``, ``u' = A u + f~ + w(t)``, ``w(t)`` in
   ``L_c +- L_r``, so ``z(t + h)`` lies in ``zs + E (Z - zs) + Phi (f~ + L_c) + box(Phi_abs L_r)``, with
   ``E = exp(A h)``, ``Phi = int_0^h exp(A s) ds`` and ``Phi_abs = int_0^h exp(|A| s) ds`` (which bounds
   ``int_0^h |exp(A s)| ds`` entrywise);
4. **order reduction** (Girard, HSCC 2005): beyond ``max_gens`` generators the smallest (by ``|g|_1 - |g|_inf``
   in coordinates where every row of the hull has radius 1) are replaced by their interval hull; the ``q``
   parameter columns are always kept.

**Arithmetic.** Everything that bounds the set is outward-rounded: the model's ``f_box``/``jac_box`` (IEEE
plus one ulp per operation, :mod:`certify.tube.interval`) and, for the linear maps, midpoint-radius
arithmetic with a proven pad (:func:`mr_mul`): a float product of k terms errs by at most ``gamma_k |A||B|``,
``gamma_k = k u / (1 - k u) <= 2 (k + 1) u`` (Higham, *Accuracy and Stability*, 2nd ed., Sec. 3.5; any
summation order, a fused multiply-add only lowers the error), which goes into the radius; every radius is
a sum/product of non-negative floats with at most 4096 roundings of relative error ``u = 2^-53`` each, so the
true value is at most ``computed (1 + 2^-40) + 1e-290`` (:func:`ub`; the absolute term covers underflow).
``E`` and ``Phi`` come from their Taylor series in power-of-two scaled coordinates (exact scaling) with the
remainder ``|A^ h|^(K+1) / (K+2)! / (1 - |A^ h| / (K+3))`` in the infinity norm; every rounding of the
centre goes into a new box generator. The terminal inclusion (``certify.steps.zono``) is decided exactly.

Units: those of the model (SI for the actuator); ``t`` and ``h`` in seconds.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["ZonotopeTube", "reach_zonotope", "Zonotope", "mr_mul", "ub", "expm_enclosure"]

U = 2.0 ** -53
_REL = 2.0 ** -40
_ABS = 1e-290
#: Taylor terms of exp(A h) and its integral; the scaled step norm must stay below _NORM_MAX.
_TAYLOR = 24
_NORM_MAX = 2.0


def ub(x):
    """An upper bound of the exact value of a non-negative float expression with <= 4096 roundings."""
    return np.asarray(x, dtype=np.float64) * (1.0 + _REL) + _ABS


def mr_mul(Am, Ar, Bm, Br):
    """Midpoint-radius product: every ``A B`` with ``|A - Am| <= Ar``, ``|B - Bm| <= Br`` (entrywise) lies in
    ``Cm +- Cr``. ``Ar``/``Br`` may be 0 (scalars broadcast)."""
    Cm = Am @ Bm
    k = Am.shape[-1]
    aA, aB = np.abs(Am), np.abs(Bm)
    Cr = aA @ np.broadcast_to(Br, Bm.shape) + np.broadcast_to(Ar, Am.shape) @ (aB + Br) + (2 * (k + 1) * U) * (aA @ aB)
    return Cm, ub(Cr)


def _mr_add(am, ar, bm, br):
    s = am + bm
    return s, ub(ar + br + U * np.abs(s))


@njit(cache=True)
def _psi_loop(Am, Ar, K):
    """Horner loop of :func:`_series_psi` (midpoint-radius, the pads of :func:`mr_mul` written out)."""
    N = Am.shape[0]
    Tm = np.eye(N)
    Tr = np.zeros((N, N))
    Dm = np.empty((N, N))
    Dr = np.empty((N, N))
    Pm = np.empty((N, N))
    Pr = np.empty((N, N))
    g = 2.0 * (N + 1) * U
    for i in range(K + 1, 1, -1):
        for a in range(N):
            for b in range(N):
                d = Am[a, b] / i
                Dm[a, b] = d
                Dr[a, b] = (Ar[a, b] / i + U * abs(d)) * (1.0 + _REL) + _ABS
        for a in range(N):
            for b in range(N):
                m = 0.0
                r = 0.0
                e = 0.0
                for c in range(N):
                    m += Dm[a, c] * Tm[c, b]
                    r += abs(Dm[a, c]) * Tr[c, b] + Dr[a, c] * (abs(Tm[c, b]) + Tr[c, b])
                    e += abs(Dm[a, c]) * abs(Tm[c, b])
                Pm[a, b] = m
                Pr[a, b] = (r + g * e) * (1.0 + _REL) + _ABS
        for a in range(N):
            for b in range(N):
                v = Pm[a, b] + (1.0 if a == b else 0.0)
                Tm[a, b] = v
                Tr[a, b] = (Pr[a, b] + U * abs(v)) * (1.0 + _REL) + _ABS
    return Tm, Tr


def _series_psi(Am, Ar):
    """``Psi = sum_i A^i / (i+1)!`` (so ``exp(A) = I + A Psi``) for every A in ``Am +- Ar``, midpoint-radius,
    with the Taylor remainder; ``None`` if the norm bound is not below :data:`_NORM_MAX`."""
    a = float(ub(np.max(np.sum(np.abs(Am) + Ar, axis=1))))
    if not a < _NORM_MAX:
        return None
    Tm, Tr = _psi_loop(np.ascontiguousarray(Am), np.ascontiguousarray(Ar), _TAYLOR)
    K = _TAYLOR
    rem = a ** (K + 1) / math.factorial(K + 2) / (1.0 - a / (K + 3))
    return Tm, ub(Tr + ub(rem))


def scales(A, n: int) -> np.ndarray:
    """Power-of-two row scales for :func:`expm_enclosure`: LAPACK's balancing (``gebal``, no permutation) of the
    state block ``A[:n, :n]``; a parameter column j (its row is zero) gets the power of two that makes its
    largest scaled entry at most 2^-10, so it adds almost nothing to the scaled norm."""
    import scipy.linalg

    N = A.shape[0]
    s = np.ones(N)
    s[:n] = scipy.linalg.matrix_balance(A[:n, :n], permute=False, separate=True)[1][0]
    for j in range(n, N):
        col = np.max(np.abs(A[:n, j]) / s[:n])
        if col > 0.0 and np.isfinite(col):
            s[j] = math.ldexp(1.0, math.floor(math.log2(2.0 ** -10 / col)))
    return s


def expm_enclosure(A, h, s):
    """Enclosures of ``E = exp(A h)``, ``Phi = int_0^h exp(A s) ds`` (midpoint, radius) and an upper bound of
    ``Phi_abs = int_0^h exp(|A| s) ds``, for the float matrix ``A`` [1/s] and step ``h`` [s]; ``s``: the
    power-of-two scale of each row. ``None`` if the scaled step is too large (halve ``h``)."""
    S = s[:, None] / s[None, :]          # A^ = diag(1/s) A diag(s) h: entry (i, j) * s_j / s_i, exact
    Ahm = (A / S) * h
    Ahr = ub(U * np.abs(Ahm) * 2.0)
    psi = _series_psi(Ahm, Ahr)
    if psi is None:
        return None
    Pm, Pr = psi
    N = A.shape[0]
    Em, Er = mr_mul(Ahm, Ahr, Pm, Pr)
    Em, Er = _mr_add(np.eye(N), 0.0, Em, Er)
    # back to SI: X = diag(s) X^ diag(1/s) (exact but for underflow, which the absolute pad covers); Phi = h Psi
    Em, Er = Em * S, Er * S + _ABS
    Phm = Pm * S * h
    Phr = ub(Pr * S * h + U * np.abs(Phm))
    pa = _series_psi(np.abs(Ahm), Ahr)
    if pa is None:
        return None
    Pabs = ub((pa[0] + pa[1]) * S * h)
    return (Em, Er), (Phm, Phr), Pabs


@dataclass
class Zonotope:
    """``{c + G e : |e|_inf <= 1}``; rows: the model's states then theta."""

    c: np.ndarray
    G: np.ndarray

    def radius(self) -> np.ndarray:
        return ub(np.abs(self.G).sum(axis=1))

    def hull(self) -> tuple[np.ndarray, np.ndarray]:
        """Outward-rounded interval hull (lo, hi)."""
        r = self.radius()
        return np.nextafter(self.c - r, -np.inf), np.nextafter(self.c + r, np.inf)


@dataclass
class ZonotopeTube:
    """Result of :func:`reach_zonotope`.

    ``t`` (K+1,) step boundaries [s]; ``lo``, ``hi`` (K, n): a box of the states over each step (the Picard
    box, valid for every theta of the box and every t in ``[t_k, t_k+1]``); ``final``: the zonotope at ``t[-1]``;
    ``status`` ``"ok"``,
    ``"stopped"`` (``stop`` returned True) or why it failed (``"domain"``: a box left the model's domain;
    ``"picard"``: no a-priori box closed at the smallest step; ``"nonfinite"``), at ``failed_at`` [s];
    ``seconds`` the wall time; ``halvings`` how many steps were shortened; ``centers`` (K+1, n) and ``param_gens``
    (K+1, n, q): the zonotope's centre and parameter columns at each ``t_k`` (its affine part ``c + G_theta
    (theta - theta_c) / r_theta``; informative, not part of the enclosure's proof); ``attribution`` (q,): see
    ``attribute_every`` of :func:`reach_zonotope` (zeros without it).
    """

    t: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    final: Zonotope
    status: str
    failed_at: float
    seconds: float
    halvings: int
    centers: np.ndarray
    param_gens: np.ndarray
    attribution: np.ndarray


def _hansen(tm, p, n, q, Bl, Bh, zs, Jl, Jh, Tl, Th):
    """Interval columns ``[Ml, Mh]`` (n x (n + q)) with ``f(z) - f(zs) in [M](z - zs)`` for every z in the box."""
    N = n + q
    order = list(range(n, N)) + list(range(n))
    Ml, Mh = np.empty((n, N)), np.empty((n, N))
    lo, hi = zs.copy(), zs.copy()
    for j in order:
        lo[j], hi[j] = Bl[j], Bh[j]
        tm.jac_box(lo[:n].copy(), hi[:n].copy(), lo[n:].copy(), hi[n:].copy(), p, 0, Jl, Jh, Tl, Th)
        if j < n:
            Ml[:, j], Mh[:, j] = Jl[:, j], Jh[:, j]
        else:
            Ml[:, j], Mh[:, j] = Tl[:, j - n], Th[:, j - n]
    return Ml, Mh


def _remainder(tm, p, n, q, Bl, Bh, zs, A, fl, fh, fm, Jl, Jh, Tl, Th):
    """``[Ll, Lh]`` containing ``f(z) - f~ - A (z - zs)`` for every z in the box ``[Bl, Bh]`` (step 2 of the module
    docstring; ``[fl, fh]`` encloses ``f(zs)``, ``fm`` is f~)."""
    Ml, Mh = _hansen(tm, p, n, q, Bl, Bh, zs, Jl, Jh, Tl, Th)
    dl = np.nextafter(Bl - zs, -np.inf)
    dh = np.nextafter(Bh - zs, np.inf)
    Ll, Lh = _imatvec(Ml - A[:n], Mh - A[:n], dl, dh)   # (M - A) formed in float: padded below
    corr = ub(2.0 * U * (np.abs(Ml) + np.abs(Mh) + np.abs(A[:n])) @ np.maximum(np.abs(dl), np.abs(dh)))
    return Ll - corr + np.nextafter(fl - fm, -np.inf), Lh + corr + np.nextafter(fh - fm, np.inf)


def _imatvec(Ml, Mh, vl, vh):
    """``[Ml, Mh] @ [vl, vh]`` as an outward interval vector: each of the N products and N additions of a row errs
    by at most u times the sum of the products' magnitudes, so the pad ``2^-44 sum |p|`` covers N <= 256."""
    prods = np.stack([Ml * vl, Ml * vh, Mh * vl, Mh * vh])
    lo = prods.min(axis=0).sum(axis=1)
    hi = prods.max(axis=0).sum(axis=1)
    pad = ub(2.0 ** -44 * np.abs(prods).max(axis=0).sum(axis=1))
    return lo - pad, hi + pad


def _picard(tm, p, n, B0l, B0h, tl, th, h, iters, Fl, Fh):
    """``(Bl, Bh)``: a box of every solution from ``[B0l, B0h]`` over ``[0, h]``, or ``(None, reason)``."""
    def dom(lo, hi):
        return tm.domain_ok(lo[:n].copy(), hi[:n].copy(), tl, th, p)

    def grow(lo, hi):
        """[lo, hi] + [0, h] f([lo, hi]), outward."""
        tm.f_box(lo[:n].copy(), hi[:n].copy(), tl, th, p, Fl, Fh)
        nl, nh = B0l.copy(), B0h.copy()
        nl[:n] = np.nextafter(B0l[:n] + np.minimum(np.nextafter(h * Fl, -np.inf), 0.0), -np.inf)
        nh[:n] = np.nextafter(B0h[:n] + np.maximum(np.nextafter(h * Fh, np.inf), 0.0), np.inf)
        return nl, nh

    if not dom(B0l, B0h):
        return None, "domain"
    gl, gh = grow(B0l, B0h)
    w = gh[:n] - gl[:n]
    gl[:n] -= 0.1 * w
    gh[:n] += 0.1 * w
    for _ in range(iters):
        if not dom(gl, gh):
            return None, "domain"
        nl, nh = grow(gl, gh)
        if not (np.all(np.isfinite(nl)) and np.all(np.isfinite(nh))):
            return None, "nonfinite"
        if np.all(nl[:n] >= gl[:n]) and np.all(nh[:n] <= gh[:n]):
            return (nl, nh), "ok"
        w = nh[:n] - nl[:n]
        gl[:n] = np.minimum(gl[:n], nl[:n] - 0.1 * w)
        gh[:n] = np.maximum(gh[:n], nh[:n] + 0.1 * w)
    return None, "picard"


def _reduce(G, q, max_gens):
    """Girard's reduction: keep the first ``q`` columns and the largest others, box the rest (upper-padded)."""
    if G.shape[1] <= max_gens:
        return G
    rest = G[:, q:]
    N = G.shape[0]
    keep = max(max_gens - q - N, 0)
    r = np.abs(G).sum(axis=1)
    sc = np.abs(rest) / np.where(r > 0.0, r, 1.0)[:, None]
    score = sc.sum(axis=0) - sc.max(axis=0)
    order = np.argsort(score, kind="stable")[::-1]
    kept, boxed = rest[:, order[:keep]], rest[:, order[keep:]]
    return np.hstack([G[:, :q], kept, np.diag(ub(np.abs(boxed).sum(axis=1)))])


def reach_zonotope(tm, p, x0, theta_lo, theta_hi, t_end: float, h: float, *, S0=None,
                   max_gens: int = 800, picard_iter: int = 10, min_h: float | None = None, stop=None,
                   stop_every: int = 1, attribute_every: int = 0) -> ZonotopeTube:
    """Reachable tube of ``x' = f(x, theta)`` from ``x0 + S0 (theta - theta_c)`` for every constant ``theta`` in
    the box ``[theta_lo, theta_hi]``, over ``[0, t_end]`` [s] in steps of ``h`` [s] (halved, down to ``min_h``
    (default h / 64), where the a-priori box does not close or the scaled step is too large).

    ``tm``: a :class:`certify.tube.engine.TubeModel` (``f_box``, ``jac_box``, ``domain_ok``); ``p`` its float
    parameter vector; ``S0`` (n, q), default 0; ``stop(k, t, Z) -> bool`` is asked every ``stop_every`` steps with the zonotope at ``t``
    and ends the tube there (status ``"stopped"``) when it returns True. ``attribute_every`` > 0: every that many
    steps, the remainder bound is recomputed with each parameter's side thin at the centre, and the drop (largest
    over the states, per unit of the step box's half-width, times the step) is summed per parameter into
    ``ZonotopeTube.attribution`` (a split heuristic, not part of the proof).
    """
    t_start = time.perf_counter()
    x0 = np.asarray(x0, dtype=np.float64)
    tl = np.ascontiguousarray(theta_lo, dtype=np.float64)
    th = np.ascontiguousarray(theta_hi, dtype=np.float64)
    if not (np.all(np.isfinite(tl)) and np.all(np.isfinite(th)) and np.all(tl <= th)):
        raise ValueError(f"theta box: every bound must be finite with lo <= hi, got {tl} .. {th}")
    if not (np.all(np.isfinite(x0))):
        raise ValueError(f"x0 must be finite, got {x0}")
    if not (h > 0.0 and t_end > 0.0 and math.isfinite(h) and math.isfinite(t_end)):
        raise ValueError(f"`h` and `t_end` must be positive and finite [s], got {h}, {t_end}")
    for name, v, least in (("max_gens", max_gens, 1), ("picard_iter", picard_iter, 1), ("stop_every", stop_every, 1),
                           ("attribute_every", attribute_every, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
            raise ValueError(f"`{name}` must be an integer >= {least}, got {v!r}")
    if min_h is not None and not (math.isfinite(min_h) and 0.0 < min_h <= h):
        raise ValueError(f"`min_h` must satisfy 0 < min_h <= h [s], got {min_h!r}")
    if tl.shape != th.shape or tl.ndim != 1:
        raise ValueError(f"theta box: lo and hi must be 1-D of one length, got shapes {tl.shape}, {th.shape}")
    n, q = x0.size, tl.size
    if S0 is not None and np.shape(S0) != (n, q):
        raise ValueError(f"`S0` must have shape (n, q) = {(n, q)}, got {np.shape(S0)}")
    N = n + q
    min_h = h / 64.0 if min_h is None else float(min_h)
    thc = 0.5 * (tl + th)
    thr = ub(np.maximum(th - thc, thc - tl))
    S0 = np.zeros((n, q)) if S0 is None else np.asarray(S0, dtype=np.float64)
    Gx, Gxr = mr_mul(S0, 0.0, np.diag(thr), 0.0)
    c = np.concatenate([x0, thc])
    G = np.vstack([Gx, np.diag(thr)])
    if np.any(Gxr[:n] > 0.0):
        G = np.hstack([G, np.diag(np.concatenate([Gxr.sum(axis=1), np.zeros(q)]))])
    Z = Zonotope(c, G)
    fl, fh, Fl, Fh = (np.empty(n) for _ in range(4))
    Jl, Jh = np.empty((n, n)), np.empty((n, n))
    Tl, Th = np.empty((n, q)), np.empty((n, q))
    ts, los, his = [0.0], [], []
    cs, gs = [Z.c[:n].copy()], [Z.G[:n, :q].copy()]
    attribution = np.zeros(q)
    t = 0.0
    k = 0
    halved = 0
    status, failed = "ok", math.nan
    while t < t_end:
        if stop is not None and k % stop_every == 0 and k > 0 and stop(k, t, Z):
            status = "stopped"
            break
        B0l, B0h = Z.hull()
        B0l[n:], B0h[n:] = tl, th
        hk = min(h, t_end - t)
        while True:
            B, why = _picard(tm, p, n, B0l, B0h, tl, th, hk, picard_iter, Fl, Fh)
            enc = None
            if B is not None:
                Bl, Bh = B
                zs = Z.c.copy()
                xs, ths = zs[:n].copy(), zs[n:].copy()
                tm.f_box(xs, xs, ths, ths, p, fl, fh)
                zs[:n] += 0.25 * hk * (fl + fh)
                zs = np.clip(zs, Bl, Bh)
                xs = zs[:n].copy()
                tm.f_box(xs, xs, ths, ths, p, fl, fh)
                tm.jac_box(xs, xs, ths, ths, p, 0, Jl, Jh, Tl, Th)
                A = np.zeros((N, N))
                A[:n, :n] = 0.5 * (Jl + Jh)
                A[:n, n:] = 0.5 * (Tl + Th)
                enc = expm_enclosure(A, hk, scales(A, n)) if np.all(np.isfinite(A)) else None
                if enc is None:
                    why = "nonfinite" if not np.all(np.isfinite(A)) else "step"
            if enc is not None or why in ("domain", "nonfinite") or hk / 2.0 < min_h:
                break
            hk /= 2.0
            halved += 1
        if enc is None:
            status, failed = ("picard" if why == "step" else why), t
            break
        (Em, Er), (Phm, Phr), Pabs = enc
        fm = 0.5 * (fl + fh)
        Ll, Lh = _remainder(tm, p, n, q, Bl, Bh, zs, A, fl, fh, fm, Jl, Jh, Tl, Th)
        if attribute_every and k % attribute_every == 0:
            # the remainder each parameter's range causes: the box with that side thin at the centre (a
            # heuristic for the partition's split, not part of the enclosure)
            r0 = 0.5 * (Lh - Ll)
            wid = np.maximum(0.5 * (Bh[:n] - Bl[:n]), 1e-300)
            for j in range(q):
                tl2, th2 = Bl.copy(), Bh.copy()
                tl2[n + j] = th2[n + j] = zs[n + j]
                lj, hj = _remainder(tm, p, n, q, tl2, th2, zs, A, fl, fh, fm, Jl, Jh, Tl, Th)
                attribution[j] += float(np.max(np.maximum(r0 - 0.5 * (hj - lj), 0.0) * hk / wid))
        if not (np.all(np.isfinite(Ll)) and np.all(np.isfinite(Lh))):
            status, failed = "nonfinite", t
            break
        Lc = np.zeros(N)
        Lr = np.zeros(N)
        Lc[:n] = 0.5 * (Ll + Lh)
        Lr[:n] = ub(np.maximum(np.nextafter(Lh - Lc[:n], np.inf), np.nextafter(Lc[:n] - Ll, np.inf)))
        # centre: zs + E (c - zs) + Phi (f~ + L_c), midpoint-radius
        dm = Z.c - zs
        dr = ub(U * np.abs(dm))
        Edm, Edr = mr_mul(Em, Er, dm, dr)
        gm = np.zeros(N)
        gm[:n] = fm + Lc[:n]
        gr = ub(U * np.abs(gm))
        Pgm, Pgr = mr_mul(Phm, Phr, gm, gr)
        cm = zs + Edm + Pgm
        cr = ub(Edr + Pgr + 2.0 * U * (np.abs(zs) + np.abs(Edm) + np.abs(Pgm)))
        # generators: Em G (float) and the box of Er |G|, the product's rounding, the centre's and the remainder's
        aG = np.abs(Z.G)
        EG = Em @ Z.G
        box = ub(Er @ aG.sum(axis=1) + (2 * (N + 1) * U) * (np.abs(Em) @ aG.sum(axis=1)) + cr + ub(Pabs @ Lr))
        if not (np.all(np.isfinite(cm)) and np.all(np.isfinite(EG)) and np.all(np.isfinite(box))):
            status, failed = "nonfinite", t
            break
        keep = box > 0.0
        Gn = np.hstack([EG, np.diag(box)[:, keep]])
        Z = Zonotope(cm, _reduce(Gn, q, max_gens))
        t = t + hk
        k += 1
        ts.append(t)
        los.append(Bl[:n])
        his.append(Bh[:n])
        cs.append(Z.c[:n].copy())
        gs.append(Z.G[:n, :q].copy())
    lo = np.array(los).reshape(-1, n)
    hi = np.array(his).reshape(-1, n)
    return ZonotopeTube(t=np.array(ts), lo=lo, hi=hi, final=Z, status=status, failed_at=failed,
                        seconds=time.perf_counter() - t_start, halvings=halved, centers=np.array(cs),
                        param_gens=np.array(gs), attribution=attribution)
