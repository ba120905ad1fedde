"""Would generators with their own first-order theta dependence stop the zonotope tube pumping? A measurement of
the engine docs/steps.md Sec. 10.1 specifies, built in floating point with some leftovers bounded and some sampled; **not
a proof** (issue 11, goals 2 and 3).

The set (reduced model, states x, theta = theta_c + diag(r) alpha, |alpha|_inf <= 1, |e|_inf <= 1):

    X = { c + G_theta alpha + G e + sum_j alpha_j H_j e }

so every generator ``G_i + sum_j alpha_j H_ji`` carries a first-order theta dependence. One step of length h,
linearized at ``x_s`` (as :func:`certify.tube.zonotope.reach_zonotope`: the centre moved a quarter step along f)
and ``theta_c``, with ``u = x - x_s``:

    f(x, theta) = f_0 + B alpha + (A_0 + sum_j alpha_j A_j) u + L(x, alpha),

``A_j = r_j d^2 f / dx dtheta_j`` (here central differences of the model's Jacobian, 1e-4 of r_j). The affine
part is flowed exactly in the augmented coordinates ``(u, 1, alpha)``: ``exp((M_0 + sum_j alpha_j M_j) h) = E_0 +
sum_j alpha_j E_j + R_2(alpha)`` with ``E_j`` the Frechet derivative (``scipy.linalg.expm_frechet``), so the
products ``alpha_j e_i`` stay in ``H``; what is second order in alpha (``alpha_j alpha_k`` of the flow, ``R_2``)
and the remainder ``L`` are boxed into new generators, which acquire their own theta dependence from the next step
on. Order reduction (Girard) scores a generator by ``|G_i| + sum_j |H_ji|``. ``--order 2`` adds the theta
monomials ``sum_{j<=k} alpha_j alpha_k K_jk`` (fed by the flow's ``E_j G_theta`` and by f's second theta
derivatives, central differences), ``--order 3`` also ``sum_{j<=k} alpha_j alpha_k H2_jk e`` (fed by ``E_j H``);
what is of the next order is boxed.

What is measured and what is not bounded (so the tube may miss true states; every row of the output says which):

* ``L``'s state curvature at theta_c: bounded in interval arithmetic (the shipped remainder over the a-priori box
  with theta thin, as the ``theta-thin`` variant of ``tube_engines --cases remainder``);
* ``L``'s theta part (second order in alpha, and the third-order variation of ``A_j`` over the box): **sampled**
  at the corners of the a-priori box (256) times the corners of the theta box (64), not bounded;
* ``R_2``: ``bound`` -- the entrywise bound by nonnegative series (the (1,3) block of ``exp([[P, Q, 0], [0, P, Q],
  [0, 0, P + Q]])``, ``P = |M_0 h|``, ``Q = sum_j |M_j h|``, which dominates every word of the exponential series
  with at least two factors ``M_j``), computed in floating point; ``sample`` -- the largest entry of ``|exp(M(alpha)
  h) - E_0 - sum alpha_j E_j|`` over the 64 corners of alpha (not a bound);
* no outward rounding anywhere.

Against the true spread of the 64 corners (hsim, rtol 1e-9), the boxes of ``tube_engines --cases remainder``.

Usage: ``python -m scripts.reproduce.tube_theta_linear [--boxes table3:0.25,table3:0.5,table4:0.5,table4:1]
[--order 1 2] [--r2 bound sample] [--t-max 0.6] [--rate 5000] [--max-gens 400] [--out runs/steps/engines]`` ->
``theta_linear.md`` (0.1-3 min per box, order and variant; docs/steps.md Sec. 10.2). ``reach_theta_linear(...,
diag={})`` also returns, per step, the box each source adds (``curv``, ``rest``, ``flow_aa``, ``cubic``, ``R2``,
``L``) and the radii of the parameter, other and theta-dependent generators.
"""
from __future__ import annotations

import argparse
import itertools
import math
import time
from pathlib import Path

import numpy as np
import scipy.linalg
from numba import njit

import certify.tube.zonotope as zm
from certify.steps.zono import _loop_data
from certify.tube.engine import MODELS
from hsim.model.controller import qft
from hsim.model.params import centre_box, nominal, ranges
from scripts.reproduce.common import corner_spread, width_cells, width_header


@njit(cache=True)
def _sampled_rest(f_box, p, Bl, Bh, xs, thc, r, b, Aj, n, q, Qf, pairs):
    """Over the corners of the x box [Bl, Bh] and of alpha: min / max of f(x, theta) - f(x, theta_c) - sum_j
    alpha_j (b_j + A_j (x - x_s)) (the theta part of the remainder)."""
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    x = np.empty(n)
    th = np.empty(q)
    o1l = np.empty(n)
    o1h = np.empty(n)
    o2l = np.empty(n)
    o2h = np.empty(n)
    for cx in range(2 ** n):
        for i in range(n):
            x[i] = Bh[i] if (cx >> i) & 1 else Bl[i]
        f_box(x, x, thc, thc, p, o2l, o2h)
        for ca in range(2 ** q):
            for j in range(q):
                th[j] = thc[j] + (r[j] if (ca >> j) & 1 else -r[j])
            f_box(x, x, th, th, p, o1l, o1h)
            for i in range(n):
                v = 0.5 * (o1l[i] + o1h[i]) - 0.5 * (o2l[i] + o2h[i])
                for j in range(q):
                    a = 1.0 if (ca >> j) & 1 else -1.0
                    s = b[i, j]
                    for k in range(n):
                        s += Aj[j, i, k] * (x[k] - xs[k])
                    v -= a * s
                for m in range(pairs.shape[0]):
                    aj = 1.0 if (ca >> pairs[m, 0]) & 1 else -1.0
                    ak = 1.0 if (ca >> pairs[m, 1]) & 1 else -1.0
                    v -= aj * ak * Qf[m, i]
                lo[i] = min(lo[i], v)
                hi[i] = max(hi[i], v)
    return lo, hi


def _jac(tm, p, x, th, n, q):
    Jl, Jh, Tl, Th = np.empty((n, n)), np.empty((n, n)), np.empty((n, q)), np.empty((n, q))
    tm.jac_box(x.copy(), x.copy(), th.copy(), th.copy(), p, 0, Jl, Jh, Tl, Th)
    return 0.5 * (Jl + Jh), 0.5 * (Tl + Th)


def _r2_bound(M0, Ms, h):
    """Entrywise bound of exp((M0 + sum a_j M_j) h) - E0 - sum a_j E_j over |a| <= 1 (floating point)."""
    N = M0.shape[0]
    P = np.abs(M0 * h)
    Q = sum(np.abs(Mj * h) for Mj in Ms)
    big = np.zeros((3 * N, 3 * N))
    big[:N, :N] = big[N:2 * N, N:2 * N] = P
    big[2 * N:, 2 * N:] = P + Q
    big[:N, N:2 * N] = big[N:2 * N, 2 * N:] = Q
    return np.abs(scipy.linalg.expm(big)[:N, 2 * N:])


def _r2_sample(M0, Ms, h, E0, Es):
    q = len(Ms)
    worst = np.zeros_like(M0)
    for bits in itertools.product((-1.0, 1.0), repeat=q):
        M = M0 + sum(a * Mj for a, Mj in zip(bits, Ms))
        D = scipy.linalg.expm(M * h) - E0 - sum(a * Ej for a, Ej in zip(bits, Es))
        worst = np.maximum(worst, np.abs(D))
    return worst


def _phi(M, h):
    """int_0^h exp(M s) ds (floating point; Van Loan's block exponential)."""
    N = M.shape[0]
    big = np.zeros((2 * N, 2 * N))
    big[:N, :N] = M * h
    big[:N, N:] = np.eye(N) * h
    return scipy.linalg.expm(big)[:N, N:]


def reach_theta_linear(tm, p, x0, tl, th, t_end, h, *, r2="bound", max_gens=400, picard_iter=10, diag=None, order=1):
    """The tube of the module docstring from ``x0`` over [0, t_end] [s], steps of h [s] (halved where the
    a-priori box does not close). Returns ``dict(t, lo, hi, status, failed_at, seconds)``."""
    t0 = time.perf_counter()
    tl, th, x0 = (np.asarray(v, dtype=np.float64) for v in (tl, th, x0))
    if not (tl.shape == th.shape and np.all(np.isfinite(tl)) and np.all(np.isfinite(th)) and np.all(tl <= th)):
        raise ValueError(f"theta box: lo and hi must be finite, of one shape, lo <= hi; got {tl} .. {th}")
    if not (np.all(np.isfinite(x0)) and math.isfinite(h) and h > 0.0 and math.isfinite(t_end) and t_end > 0.0):
        raise ValueError(f"x0 must be finite and h, t_end finite and > 0 [s]; got x0 = {x0}, h = {h!r}, t_end = {t_end!r}")
    if order not in (1, 2, 3) or r2 not in ("bound", "sample"):
        raise ValueError(f"`order` must be 1, 2 or 3 and `r2` 'bound' or 'sample'; got {order!r}, {r2!r}")
    n, q = x0.size, tl.size
    thc = 0.5 * (tl + th)
    r = 0.5 * (th - tl)
    Nt = n + 1 + q
    c = x0.astype(float).copy()
    Gt = np.zeros((n, q))
    G = np.zeros((n, 0))
    H = np.zeros((q, n, 0))
    pairs = [(j, k) for j in range(q) for k in range(j, q)]
    K = np.zeros((len(pairs), n))                 # order 2: the alpha_j alpha_k monomials (j <= k)
    H2 = np.zeros((len(pairs), n, 0))             # order 3: alpha_j alpha_k e_i (j <= k)
    Fl, Fh, fl, fh = (np.empty(n) for _ in range(4))
    Jl, Jh, Tl, Th = np.empty((n, n)), np.empty((n, n)), np.empty((n, q)), np.empty((n, q))
    ts, los, his = [0.0], [], []
    t, status, failed = 0.0, "ok", math.nan
    while t < t_end - 1e-15:
        rad = np.abs(Gt).sum(1) + np.abs(G).sum(1) + np.abs(H).sum(axis=(0, 2)) + np.abs(K).sum(0) + np.abs(H2).sum(axis=(0, 2))
        N = n + q
        B0l, B0h = np.empty(N), np.empty(N)
        B0l[:n], B0h[:n] = c - rad, c + rad
        B0l[n:], B0h[n:] = tl, th
        hk = min(h, t_end - t)
        while True:
            B, why = zm._picard(tm, p, n, B0l, B0h, tl, th, hk, picard_iter, Fl, Fh)
            if B is not None or why in ("domain", "nonfinite") or hk / 2 < h / 64:
                break
            hk /= 2
        if B is None:
            status, failed = why, t
            break
        Bl, Bh = B
        xs = c.copy()
        tm.f_box(xs, xs, thc, thc, p, fl, fh)
        xs = np.clip(xs + 0.25 * hk * (fl + fh), Bl[:n], Bh[:n])
        tm.f_box(xs.copy(), xs.copy(), thc.copy(), thc.copy(), p, fl, fh)
        f0 = 0.5 * (fl + fh)
        A0, T0 = _jac(tm, p, xs, thc, n, q)
        b = T0 * r[None, :]
        Aj = np.empty((q, n, n))
        for j in range(q):
            d = np.zeros(q)
            d[j] = 1e-4 * r[j]
            Ap, _ = _jac(tm, p, xs, thc + d, n, q)
            Am, _ = _jac(tm, p, xs, thc - d, n, q)
            Aj[j] = (Ap - Am) / (2e-4)
        Qf = np.zeros((len(pairs), n))             # order 2: r_j r_k d^2 f / dtheta_j dtheta_k (1/2 on j = k)
        if order >= 2:
            for i, (j, k) in enumerate(pairs):
                dj = np.zeros(q)
                dj[j] = 1e-3 * r[j]
                dk = np.zeros(q)
                dk[k] = 1e-3 * r[k]
                v = []
                for sj, sk in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                    tm.f_box(xs.copy(), xs.copy(), thc + sj * dj + sk * dk, thc + sj * dj + sk * dk, p, fl, fh)
                    v.append(0.5 * (fl + fh))
                Qf[i] = (v[0] - v[1] - v[2] + v[3]) / (4e-6) * (0.5 if j == k else 1.0)
            tm.f_box(xs.copy(), xs.copy(), thc.copy(), thc.copy(), p, fl, fh)
        # state curvature at theta_c (bounded), as the shipped remainder with theta thin
        zs = np.concatenate([xs, thc])
        Aaug = np.zeros((N, N))
        Aaug[:n, :n], Aaug[:n, n:] = A0, T0
        Bt_l, Bt_h = Bl.copy(), Bh.copy()
        Bt_l[n:] = Bt_h[n:] = thc
        Ll, Lh = zm._remainder(tm, p, n, q, Bt_l, Bt_h, zs, Aaug, fl, fh, f0, Jl, Jh, Tl, Th)
        sl, sh = _sampled_rest(tm.f_box, p, Bl[:n].copy(), Bh[:n].copy(), xs, thc, r, b, Aj, n, q,
                                Qf, np.array(pairs, dtype=np.int64).reshape(-1, 2))
        if diag is not None:
            diag.setdefault("curv", []).append(0.5 * (Lh - Ll))
            diag.setdefault("rest", []).append(0.5 * (sh - sl))
        Ll, Lh = Ll + sl, Lh + sh
        if not (np.all(np.isfinite(Ll)) and np.all(np.isfinite(Lh))):
            status, failed = "nonfinite", t
            break
        Lc, Lr = 0.5 * (Ll + Lh), 0.5 * (Lh - Ll)
        # augmented flow (u, 1, alpha): the constant input f0 + Lc and the theta columns b inside the exponential
        M0 = np.zeros((Nt, Nt))
        M0[:n, :n], M0[:n, n], M0[:n, n + 1:] = A0, f0 + Lc, b
        Ms = []
        for j in range(q):
            Mj = np.zeros((Nt, Nt))
            Mj[:n, :n] = Aj[j]
            Ms.append(Mj)
        E0 = scipy.linalg.expm(M0 * hk)
        Es = [scipy.linalg.expm_frechet(M0 * hk, Mj * hk, compute_expm=False) for Mj in Ms]
        R2 = _r2_bound(M0, Ms, hk) if r2 == "bound" else _r2_sample(M0, Ms, hk, E0, Es)
        # the set in augmented coordinates
        dt = np.concatenate([c - xs, [1.0], np.zeros(q)])
        Gtt = np.vstack([Gt, np.zeros((1, q)), np.eye(q)])
        size = np.abs(dt) + np.abs(Gtt).sum(1)
        size[:n] += np.abs(G).sum(1) + np.abs(H).sum(axis=(0, 2)) + np.abs(K).sum(0) + np.abs(H2).sum(axis=(0, 2))
        c_new = xs + (E0 @ dt)[:n]
        Gt_new = (E0 @ Gtt)[:n] + np.stack([(Es[j] @ dt)[:n] for j in range(q)], axis=1)
        E0x = E0[:n, :n]
        G_new = E0x @ G
        H_new = np.stack([E0x @ H[j] + Es[j][:n, :n] @ G for j in range(q)])
        aa = np.zeros(n)
        cub = np.zeros(n)
        Phi0x = _phi(A0, hk) if order >= 2 else None   # int_0^h exp(A0 s) ds (the x block; float)
        K_new = (E0x @ K.T).T + (Qf @ Phi0x.T if order >= 2 else 0.0)
        for j in range(q):
            EjG = Es[j] @ Gtt                                   # alpha_j alpha_k terms of the flow
            if order >= 2:
                for i, (a_, b_) in enumerate(pairs):
                    if a_ == j:
                        K_new[i] += EjG[:n, b_]
                    if b_ == j and a_ != b_:
                        K_new[i] += EjG[:n, a_]
                cub += np.abs(Es[j][:n, :n] @ K.T).sum(1)
            else:
                aa += np.abs(EjG[:n]).sum(1)
            if order < 3:
                cub += (np.abs(Es[j][:n, :n]) @ np.abs(H).sum(axis=0)).sum(1) if H.shape[2] else 0.0
            elif H2.shape[2]:
                cub += (np.abs(Es[j][:n, :n]) @ np.abs(H2).sum(axis=0)).sum(1)
        if order >= 3:
            H2_new = np.stack([E0x @ H2[i] + Es[a_][:n, :n] @ H[b_] + (Es[b_][:n, :n] @ H[a_] if a_ != b_ else 0.0)
                               for i, (a_, b_) in enumerate(pairs)])
        r2b = (R2 @ size)[:n]
        Mabs = np.abs(M0) + sum(np.abs(Mj) for Mj in Ms)
        lb = _phi(Mabs, hk)[:n, :n] @ Lr
        box = aa + cub + r2b + lb
        if diag is not None:
            for key, v in (("flow_aa", aa), ("cubic", cub), ("R2", r2b), ("L", lb)):
                diag.setdefault(key, []).append(v)
            diag.setdefault("t", []).append(t)
            diag.setdefault("Gt_rad", []).append(np.abs(Gt).sum(1))
            diag.setdefault("G_rad", []).append(np.abs(G).sum(1))
            diag.setdefault("H_rad", []).append(np.abs(H).sum(axis=(0, 2)))
        keep = box > 0
        G = np.hstack([G_new, np.diag(box)[:, keep]])
        H = np.concatenate([H_new, np.zeros((q, n, int(keep.sum())))], axis=2)
        if order >= 3:
            H2 = np.concatenate([H2_new, np.zeros((len(pairs), n, int(keep.sum())))], axis=2)
        c, Gt = c_new, Gt_new
        if order >= 2:
            K = K_new
        if G.shape[1] > max_gens:
            G, H, H2 = _reduce(G, H, H2, max_gens - n)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(G)) and np.all(np.isfinite(H))):
            status, failed = "nonfinite", t
            break
        t += hk
        ts.append(t)
        los.append(Bl[:n].copy())
        his.append(Bh[:n].copy())
    return dict(t=np.array(ts), lo=np.array(los), hi=np.array(his), status=status, failed_at=failed,
                seconds=time.perf_counter() - t0)


def _reduce(G, H, H2, keep):
    """Girard's reduction with the theta dependence: keep the ``keep`` largest generators, box the rest."""
    w = np.abs(G) + np.abs(H).sum(axis=0) + (np.abs(H2).sum(axis=0) if H2.shape[2] else 0.0)
    rad = w.sum(1)
    sc = w / np.where(rad > 0, rad, 1.0)[:, None]
    score = sc.sum(0) - sc.max(0)
    order = np.argsort(score, kind="stable")[::-1]
    k, bx = order[:keep], order[keep:]
    boxed = w[:, bx].sum(1)
    n, q = G.shape[0], H.shape[0]
    H2 = np.concatenate([H2[:, :, k], np.zeros((H2.shape[0], n, n))], axis=2) if H2.shape[2] else H2
    return (np.hstack([G[:, k], np.diag(boxed)]), np.concatenate([H[:, :, k], np.zeros((q, n, n))], axis=2), H2)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--boxes", default="table3:0.25,table3:0.5,table4:0.5,table4:1")
    ap.add_argument("--r2", nargs="+", default=["bound", "sample"], choices=("bound", "sample"))
    ap.add_argument("--t-max", type=float, default=0.6)
    ap.add_argument("--rate", type=float, default=5000.0)
    ap.add_argument("--max-gens", type=int, default=400)
    ap.add_argument("--order", type=int, nargs="+", default=[1, 2], choices=(1, 2, 3),
                    help="1: first-order theta generators; 2: plus the alpha_j alpha_k monomials; 3: plus alpha_j alpha_k e_i")
    ap.add_argument("--out", default="runs/steps/engines")
    a = ap.parse_args(argv)
    for name, v in (("--t-max", a.t_max), ("--rate", a.rate)):
        if not (math.isfinite(v) and v > 0.0):
            ap.error(f"{name} must be finite and > 0, got {v!r}")
    if a.max_gens < 20:
        ap.error(f"--max-gens must be >= 20 (the state size plus room to reduce), got {a.max_gens!r}")
    boxes = []
    for spec in a.boxes.split(","):
        name, sep, frac = spec.partition(":")
        try:
            f = float(frac)
        except ValueError:
            f = math.nan
        if not sep or name not in ("table3", "table4") or not 0.0 < f <= 1.0:
            ap.error(f"--boxes entry {spec!r} must be NAME:FRAC with NAME table3 or table4 and 0 < FRAC <= 1 "
                     "(the box around the table's centre with every side FRAC of the table's)")
        boxes.append((name, f, frac))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ts = tuple(t for t in (0.05, 0.1, 0.2, 0.3, 0.6, 1.0) if t <= a.t_max + 1e-12)
    tm = MODELS["reduced"]
    lines = ["# Theta-dependent generators, measured (`python -m scripts.reproduce.tube_theta_linear`)", "",
             f"{time.strftime('%Y-%m-%d %H:%M')}; 40 mm, reduced model, steps of 1/{a.rate:g} s, {a.max_gens} "
             f"generators, {a.t_max} s; **not a proof** (the module docstring: the theta part of the remainder is "
             "sampled, no outward rounding). x_p half-width [um] of the tube's step box at t against the true "
             "half-spread of the 64 corners (hsim, rtol 1e-9).", "",
             *width_header("R_2, order", ts, ["seconds"])]
    for name, f, frac in boxes:
        box = centre_box(ranges(name), f)
        base = nominal().replace(**{k: 0.5 * (lo + hi) for k, (lo, hi) in box.items()})
        names = tm.theta
        tl = np.array([box[k][0] for k in names])
        th = np.array([box[k][1] for k in names])
        p, x0 = _loop_data(box, 0.04, base, qft(), "reduced")
        true = corner_spread(box, base, 0.04, ts)
        label = f"{'Table 3' if name == 'table3' else 'Table 4'}" + ("" if f == 1 else f" centre, sides {frac}")
        for r2, order in itertools.product(a.r2, a.order):
            res = reach_theta_linear(tm, p, x0, tl, th, a.t_max, 1.0 / a.rate, r2=r2, max_gens=a.max_gens, order=order)
            verdict = "reaches the end" if res["status"] == "ok" else f"{res['status']} at {res['failed_at']:.3g} s"
            cells = width_cells(res["t"], res["lo"], res["hi"], ts, true)
            lines.append(f"| {label} | {r2}, order {order} | {verdict} | " + " | ".join(cells) + f" | {res['seconds']:.0f} |")
            print(lines[-1], flush=True)
    (out / "theta_linear.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'theta_linear.md'}")


if __name__ == "__main__":
    main()
