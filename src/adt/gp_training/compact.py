"""The truck's variance factor: a low-rank form of ``var_neg`` (and ``var_pos``) that keeps the
latent variance within a stated tolerance where the model is used, so that the artifact fits
a radio link (the dense factor of a 2000-point exact GP is 15.5 MB, the mean needs 64 KB).

The variance reduction is q(z) = k(z)^T M k(z) with M = var_neg^T var_neg - var_pos^T var_pos
(exact GP: (K + s^2 I)^-1). With any factor M = R^T R, q(z) = |R k(z)|^2; the rank-p factor
F = A_p^T R keeps the p leading principal directions A_p of the vectors R k(x_j) at the
points x_j it is checked at (the top eigenvectors of G G^T, G = R K(X, x)), the best rank-p
subspace for them. |F k|^2 <= |R k|^2: the truncated variance is never below the full one.
The rank is the smallest whose dropped part is within ``tolerance`` of the latent variance at
every support point and at the rows given (the training rows: between the support points an
SGPR's variance needs more directions than at them); the factor is stored in float32 where
that rounding keeps the latent variance there within twice the tolerance, else in float64.
Why, with the figures: ``docs/decisions/0010-compact-variance.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from adt.gp_training.export import KernelData
from adt.numeric import FloatArray
from adt.sideslip import VARIANCE_FACTOR_KIND, SideslipRuntime

VARIANCE_TOLERANCE = 1e-3
"""The most the dropped part of the factor may change the latent variance at a support
point, relative to it (0.1 %: the latent std by 0.05 %)."""
VARIANCE_FLOOR = 1e-9
"""Latent variances below this share of sigma_F^2 count as this much in the relative test."""
MAX_ROWS = 2000
"""The most rows, beside the support points, the factor is checked at."""
FIRST_RANK = 64  # eigenvectors computed first; doubled until the tolerance is met


def _reduction_factor(var_neg: FloatArray, var_pos: FloatArray) -> FloatArray:
    """R with R^T R = var_neg^T var_neg - var_pos^T var_pos (var_neg itself when var_pos is
    empty, as for an exact GP).

    For an SGPR (var_neg = Lu^-1, var_pos = LB^-1 Lu^-1) the difference of the two products
    cancels (Lu^-1 holds numbers of 1e4 where the latent variance is 1e-6 sigma_F^2), so R is
    E var_neg with E^T E = I - W^T W, W = var_pos var_neg^-1 = LB^-1: the subtraction is
    done where its terms are at most 1."""
    if var_pos.shape[0] == 0:
        return var_neg
    if var_neg.shape[0] == var_neg.shape[1]:
        w = np.linalg.solve(var_neg.T, var_pos.T).T
        d, q = np.linalg.eigh(np.eye(w.shape[1]) - w.T @ w)
        return np.asarray((np.sqrt(np.maximum(d, 0.0))[:, None] * q.T) @ var_neg)
    d, q = np.linalg.eigh(var_neg.T @ var_neg - var_pos.T @ var_pos)
    keep = d > 0.0
    return np.asarray(np.sqrt(d[keep])[:, None] * q[:, keep].T)


def _top_eigenvectors(c: FloatArray, k: int) -> FloatArray:
    """The ``k`` leading eigenvectors (columns, largest first) of the symmetric ``c``."""
    n = c.shape[0]
    _, vec = scipy.linalg.eigh(c, subset_by_index=[n - k, n - 1], driver="evr")
    return np.ascontiguousarray(vec[:, ::-1])


def _rank(g: FloatArray, a: FloatArray, q: FloatArray, floor: FloatArray,
          tolerance: float) -> int | None:
    """The smallest p whose first p columns of ``a`` leave at most ``tolerance`` x ``floor``
    of each point's reduction ``q`` out, or None if all of them do not."""
    kept = np.cumsum((a.T @ g) ** 2, axis=0)  # (k, n): reduction kept with the first p+1
    ok = np.nonzero(((q[None, :] - kept) <= tolerance * floor[None, :]).all(axis=1))[0]
    return int(ok[0]) + 1 if ok.size else None


@dataclass(frozen=True)
class LowRank:
    """A low-rank variance factor and what it was checked against."""

    factor: FloatArray
    """F (p, n): the latent variance is sigma_F^2 - |F k(z)|^2"""
    reduction: FloatArray
    """the full factor's variance reduction q at the points checked (m,) [rad^2]"""
    floor: FloatArray
    """the latent variance at the points checked (m,) [rad^2], at least
    VARIANCE_FLOOR sigma_F^2: what a change is relative to"""

    def change(self, factor: FloatArray | np.ndarray, kernel_at: FloatArray) -> float:
        """The largest relative change of the latent variance at a point checked that
        ``factor`` (any float dtype) makes, against the full factor; ``kernel_at`` as for
        :func:`low_rank_factor`."""
        q = ((np.asarray(factor, dtype=np.float64) @ kernel_at) ** 2).sum(axis=0)
        return float((np.abs(self.reduction - q) / self.floor).max())


def low_rank_factor(kernel_at: FloatArray, var_neg: FloatArray, var_pos: FloatArray,
                    signal_variance: float, tolerance: float = VARIANCE_TOLERANCE) -> LowRank:
    """The low-rank factor for the kernel between the support and the points it is checked
    at (n, m) [rad^2] (the support points, then rows like the training rows), the stored
    factors and sigma_F^2 [rad^2]: see the module's docstring."""
    r = _reduction_factor(var_neg, var_pos)
    g = r @ kernel_at
    q = (g**2).sum(axis=0)
    floor = np.maximum(signal_variance - q, VARIANCE_FLOOR * signal_variance)
    c = g @ g.T
    k = min(FIRST_RANK, c.shape[0])
    while True:
        a = _top_eigenvectors(c, k)
        p = _rank(g, a, q, floor, tolerance)
        if p is not None or k == c.shape[0]:
            break
        k = min(2 * k, c.shape[0])
    f = a[:, : p if p is not None else k].T @ r
    return LowRank(np.ascontiguousarray(f), q, floor)


def compact_variance(kernel: KernelData, rows: FloatArray | None = None,
                     tolerance: float = VARIANCE_TOLERANCE) -> KernelData:
    """``kernel`` with its variance factor in low rank (``var_neg`` (p, n), ``var_pos``
    empty), checked at the support points and at ``rows`` (m, 3) of (phi [rad], omega
    [rad/s], vx [m/s]), typically the training rows (at most :data:`MAX_ROWS` of them, evenly
    spaced, are used): in float32 where that keeps the latent variance there within
    2 x ``tolerance``, else float64, and ``kernel.json``'s ``variance_factor`` saying so;
    unchanged where the low-rank factor would not be smaller than the dense one."""
    a = {k: np.asarray(v, dtype=np.float64) for k, v in kernel.arrays.items()}
    n = a["support"].shape[0]
    rt = SideslipRuntime(a, kernel.full_metadata())
    at = rt.support
    if rows is not None and len(rows):
        step = max(1, -(-len(rows) // MAX_ROWS))
        at = np.vstack([at, np.asarray(rows, dtype=np.float64)[::step]])
    kk = np.ascontiguousarray(rt.kernel_vector(at).T)  # (n, n + m)
    low = low_rank_factor(kk, a["var_neg"], a["var_pos"], rt.signal_variance, tolerance)
    p = low.factor.shape[0]
    if p >= n // 2:  # float64 rows of n: no smaller than the dense triangle
        return kernel
    f32 = low.factor.astype(np.float32)
    change32 = low.change(f32, kk)
    stored: np.ndarray = f32 if change32 <= 2.0 * tolerance else low.factor
    change = change32 if stored is f32 else low.change(low.factor, kk)
    arrays = {**kernel.arrays, "var_neg": stored, "var_pos": np.zeros((0, n), stored.dtype)}
    record: dict[str, Any] = {
        "kind": VARIANCE_FACTOR_KIND, "rank": p, "of": n, "dtype": str(stored.dtype),
        "tolerance": tolerance, "max_change": change, "checked_at": int(kk.shape[1]),
    }
    return KernelData(arrays, {**kernel.metadata, "variance_factor": record})
