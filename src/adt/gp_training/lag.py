"""Labels for a lagged sideslip model: the static target a first-order lag follows.

If alpha' = (g - alpha) / T, then g = alpha + T dalpha/dt: fitting g to that target and
filtering its predictions (:func:`adt.sideslip.follow_lag`) models a sideslip that
trails the static map by T seconds.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from adt.numeric import FloatArray
from adt.sideslip import follow_lag


def _runs(t: FloatArray, group: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """Row indices of each group in time order."""
    return [idx[np.argsort(t[idx], kind="stable")]
            for idx in (np.flatnonzero(group == g) for g in np.unique(group))]


def lag_targets(alpha: FloatArray, t: FloatArray, group: NDArray[np.int64], lag_s: float
                ) -> FloatArray:
    """alpha + lag_s dalpha/dt (n,) [rad], the derivative taken within each group (segment)
    over its times ``t`` [s] (a group of one row keeps its label)."""
    out = np.array(alpha, dtype=np.float64, copy=True)
    if lag_s <= 0.0:
        return out
    for idx in _runs(t, group):
        if idx.shape[0] < 2:
            continue
        tt = t[idx]
        if not np.all(np.diff(tt) > 0.0):
            raise ValueError("a lagged sideslip model needs finite times that increase within "
                             "each segment (or use --sideslip-lag 0)")
        out[idx] = alpha[idx] + lag_s * np.gradient(alpha[idx], tt)
    return out


def follow_lag_by_group(g: FloatArray, t: FloatArray, group: NDArray[np.int64], lag_s: float
                        ) -> FloatArray:
    """The lagged model's alpha (n,) [rad] along each group's rows from its predictions of the
    static map ``g``; each group starts at its first g (no label is used)."""
    if lag_s <= 0.0:
        return np.asarray(g, dtype=np.float64).copy()
    out = np.empty_like(np.asarray(g, dtype=np.float64))
    for idx in _runs(t, group):
        dt = np.diff(t[idx], prepend=t[idx[0]])
        out[idx] = follow_lag(g[idx], dt, lag_s, float(g[idx[0]]))[0]
    return out
