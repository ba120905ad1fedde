"""Rosenbrock-Wanner coefficients and their order conditions.

:data:`RODAS5P` is the 8-stage, order-5 (embedded order 4), L-stable, stiffly
accurate method of G. Steinebach, "Construction of Rosenbrock-Wanner method
Rodas5P and numerical benchmarks within the Julia Differential Equations
package", BIT Numer. Math. 63 (2023). The numbers are the published coefficients
as distributed in OrdinaryDiffEq.jl (``rosenbrock_tableaus.jl``), stored in the
transformed ("A, C") form of Hairer & Wanner, Solving ODEs II, Sec. IV.7,
Eq. (7.25):

    (I/(h gamma) - J) U_i = f(t0 + c_i h, y0 + sum_j a_ij U_j) + sum_j (C_ij / h) U_j + d_i h f_t

with y1 = y0 + sum_j m_j U_j. For Rodas5P stages 7 and 8 are evaluated at the
stage-6 and stage-7 solutions (``a_7 = (a_6, 1)``, ``a_8 = (a_6, 1, 1)``), the
solution is ``y1 = y0 + sum_{j<=7} a_8j U_j + U_8`` and the error estimate is
``U_8`` (embedded solution ``y0 + sum_j a_8j U_j``).

Dense output (``H``, three rows): with ``K_r = sum_j H_rj U_j``,
``y(t0 + s h) = (1 - s) y0 + s (y1 + (1 - s)(K_1 + s (K_2 + s K_3)))``.

:meth:`Tableau.classical` maps back to the original (alpha, Gamma, b) form and
:func:`order_residuals` evaluates the Rosenbrock order conditions
``sum_i b_i Phi_i(t) = 1/gamma(t)`` for every rooted tree t (Hairer & Wanner
IV.7, Table 7.1, generated recursively), so the coefficients are checked rather
than trusted.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Tableau", "RODAS5P", "order_residuals", "rooted_trees"]


@dataclass(frozen=True)
class Tableau:
    """Transformed Rosenbrock coefficients (see module docstring).

    Attributes
    ----------
    name : str
    order, embedded_order : int
    gamma : float
    a : (s, s) ndarray   strictly lower, stage evaluation points in U
    C : (s, s) ndarray   strictly lower
    c : (s,) ndarray     stage times
    d : (s,) ndarray     time-derivative coefficients
    m : (s,) ndarray     solution weights in U
    m_hat : (s,) ndarray embedded solution weights in U
    H : (3, s) ndarray   dense output
    """

    name: str
    order: int
    embedded_order: int
    gamma: float
    a: np.ndarray
    C: np.ndarray
    c: np.ndarray
    d: np.ndarray
    m: np.ndarray
    m_hat: np.ndarray
    H: np.ndarray

    def __post_init__(self):
        s = self.c.size
        for name in ("a", "C"):
            M = getattr(self, name)
            if M.shape != (s, s) or np.any(np.triu(M) != 0.0):
                raise ValueError(f"tableau {self.name}: `{name}` must be strictly lower triangular {s}x{s}")
        if self.m.shape != (s,) or self.m_hat.shape != (s,) or self.d.shape != (s,) or self.H.shape[1] != s:
            raise ValueError(f"tableau {self.name}: inconsistent stage count")

    @property
    def stages(self) -> int:
        return self.c.size

    def classical(self):
        """(alpha, Gamma, b, b_hat) of the untransformed method.

        Gamma^{-1} = diag(1/gamma) - C, alpha = a Gamma, b = m Gamma.
        """
        s = self.stages
        Gi = np.eye(s) / self.gamma - self.C
        G = np.linalg.inv(Gi)
        return self.a @ G, G, self.m @ G, self.m_hat @ G


def _rows(n, vals):
    M = np.zeros((n, n))
    k = 0
    for i in range(n):
        for j in range(i):
            M[i, j] = vals[k]
            k += 1
    return M


_g = 0.21193756319429014
_a6 = [-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256,
       0.030198172008377946]
_a = _rows(8, [
    3.0,
    2.849394379747939, 0.45842242204463923,
    -6.954028509809101, 2.489845061869568, -10.358996098473584,
    2.8029986275628964, 0.5072464736228206, -0.3988312541770524, -0.04721187230404641,
    *_a6,
    *_a6, 1.0,
    *_a6, 1.0, 1.0,
])
_C = _rows(8, [
    -14.155112264123755,
    -17.97296035885952, -2.859693295451294,
    147.12150275711716, -1.41221402718213, 71.68940251302358,
    165.43517024871676, -0.4592823456491126, 42.90938336958603, -5.961986721573306,
    24.854864614690072, -3.0009227002832186, 47.4931110020768, 5.5814197821558125, -0.6610691825249471,
    30.91273214028599, -3.1208243349937974, 77.79954646070892, 34.28646028294783, -19.097331116725623,
    -28.087943162872662,
    37.80277123390563, -3.2571969029072276, 112.26918849496327, 66.9347231244047, -40.06618937091002,
    -54.66780262877968, -9.48861652309627,
])

RODAS5P = Tableau(
    name="Rodas5P", order=5, embedded_order=4, gamma=_g, a=_a, C=_C,
    c=np.array([0.0, 0.6358126895828704, 0.4095798393397535, 0.9769306725060716,
                0.4288403609558664, 1.0, 1.0, 1.0]),
    d=np.array([_g, -0.42387512638858027, -0.3384627126235924, 1.8046452872882734,
                2.325825639765069, 0.0, 0.0, 0.0]),
    m=np.array(_a6 + [1.0, 1.0, 1.0]),
    m_hat=np.array(_a6 + [1.0, 1.0, 0.0]),
    H=np.array([
        [25.948786856663858, -2.5579724845846235, 10.433815404888879, -2.3679251022685204,
         0.524948541321073, 1.1241088310450404, 0.4272876194431874, -0.17202221070155493],
        [-9.91568850695171, -0.9689944594115154, 3.0438037242978453, -24.495224566215796,
         20.176138334709044, 15.98066361424651, -6.789040303419874, -6.710236069923372],
        [11.419903575922262, 2.8879645146136994, 72.92137995996029, 80.12511834622643,
         -52.072871366152654, -59.78993625266729, -0.15582684282751913, 4.883087185713722],
    ]),
)


# ---------------------------------------------------------------------------
# Order conditions

@lru_cache(maxsize=None)
def rooted_trees(order: int) -> tuple:
    """All rooted trees with ``order`` vertices, as sorted tuples of child trees."""
    if order == 1:
        return ((),)
    out = set()

    def partitions(n, max_part):
        # multisets of subtree sizes summing to n
        if n == 0:
            yield []
            return
        for k in range(min(n, max_part), 0, -1):
            for rest in partitions(n - k, k):
                yield [k] + rest

    def forests(sizes):
        if not sizes:
            yield ()
            return
        first, rest = sizes[0], sizes[1:]
        for t in rooted_trees(first):
            for f in forests(rest):
                yield (t,) + f

    for sizes in partitions(order - 1, order - 1):
        for f in forests(sizes):
            out.add(tuple(sorted(f)))
    return tuple(sorted(out))


def _density(t) -> int:
    n = 1 + sum(_size(c) for c in t)
    out = n
    for c in t:
        out *= _density(c)
    return out


def _size(t) -> int:
    return 1 + sum(_size(c) for c in t)


def order_residuals(alpha, Gamma, b, order: int) -> dict:
    """Residuals ``sum_i b_i Phi_i(t) - 1/gamma(t)`` for all trees of order <= ``order``.

    Phi_i(leaf) = 1; Phi_i([t1]) = sum_{j<=i} (alpha_ij + Gamma_ij) Phi_j(t1);
    Phi_i([t1..tk]) = prod_l sum_j alpha_ij Phi_j(t_l) for k >= 2
    (B-series of a Rosenbrock method with exact Jacobian, Hairer & Wanner IV.7).
    """
    beta = alpha + Gamma
    cache = {}

    def phi(t):
        if t in cache:
            return cache[t]
        if t == ():
            v = np.ones(len(b))
        elif len(t) == 1:
            v = beta @ phi(t[0])
        else:
            v = np.ones(len(b))
            for c in t:
                v = v * (alpha @ phi(c))
        cache[t] = v
        return v

    out = {}
    for q in range(1, order + 1):
        for t in rooted_trees(q):
            out[t] = float(b @ phi(t) - 1.0 / _density(t))
    return out
