"""Which rows the GP is fitted on: a k-center (greedy farthest-point) cover of the inputs.

Covering the standardised input space gives the GP support where the truck was, rather than
the first N rows of one drive or a thousand near-copies of straight driving.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from adt.numeric import FloatArray


def k_center(x: FloatArray, k: int) -> NDArray[np.int64]:
    """Greedy farthest-point selection of ``k`` rows of ``x`` (n, d); returns indices (k,).

    Starts at the row nearest the mean; each step takes the row farthest from those chosen
    (a 2-approximation of the k-center cover). Cost O(k n d). Deterministic.
    """
    n = x.shape[0]
    if k >= n:
        return np.arange(n, dtype=np.int64)
    chosen = np.empty(k, dtype=np.int64)
    first = int(np.argmin(((x - x.mean(axis=0)) ** 2).sum(axis=1)))
    chosen[0] = first
    mind = ((x - x[first]) ** 2).sum(axis=1)
    cols = np.ascontiguousarray(x.T)
    buf = np.empty(n)
    d = np.empty(n)
    for i in range(1, k):
        j = int(np.argmax(mind))
        chosen[i] = j
        np.subtract(cols[0], cols[0, j], out=d)
        np.multiply(d, d, out=d)
        for c in range(1, cols.shape[0]):
            np.subtract(cols[c], cols[c, j], out=buf)
            np.multiply(buf, buf, out=buf)
            d += buf
        np.minimum(mind, d, out=mind)
    return chosen


def cover(
    x: FloatArray, k: int, rng: np.random.Generator, candidate_cap: int = 100_000
) -> NDArray[np.int64]:
    """``k`` row indices of ``x`` (n, d) covering its space, sorted.

    k-center runs on a random subsample of at most ``candidate_cap`` rows (the cost is
    O(k * cap)); with n <= k every row is taken.
    """
    n = x.shape[0]
    if k >= n:
        return np.arange(n, dtype=np.int64)
    cand = (
        np.sort(rng.choice(n, size=candidate_cap, replace=False))
        if n > candidate_cap else np.arange(n, dtype=np.int64)
    )
    return np.sort(cand[k_center(x[cand], k)])
