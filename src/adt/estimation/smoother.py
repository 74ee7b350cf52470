"""Rauch-Tung-Striebel smoother over the stored EKF steps.

With ``F_k`` the transition from step k-1 to step k (evaluated at the posterior of step
k-1, as the filter used it) the backward pass is::

    C_k   = P_post[k] F_{k+1}^T P_prior[k+1]^{-1}
    xs[k] = x_post[k] + C_k (xs[k+1] - x_prior[k+1])
    Ps[k] = P_post[k] + C_k (Ps[k+1] - P_prior[k+1]) C_k^T

The gains are computed batched (``np.linalg.solve`` over blocks of steps, never ``inv``);
the recursion itself is compiled (:func:`adt.estimation.compiled.rts_recursion`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from adt.estimation.compiled import rts_model, rts_recursion
from adt.estimation.filter import EkfTrace
from adt.estimation.models import NS, transition
from adt.numeric import FloatArray
from adt.vehicle import KinematicParams

_BLOCK = 8192


def rts_backward(
    x_prior: FloatArray, P_prior: FloatArray, x_post: FloatArray, P_post: FloatArray,
    transitions: Callable[[int, int], FloatArray],
) -> tuple[FloatArray, FloatArray]:
    """RTS smoother for any filter's stored steps (n, d) / (n, d, d).

    ``transitions(lo, hi)`` returns F (hi - lo, d, d): F[i] maps step lo+i to lo+i+1.
    Returns the smoothed means (n, d) and standard deviations (n, d).
    """
    n, d = x_post.shape
    xs = np.empty((n, d))
    sd = np.empty((n, d))
    if n == 0:
        return xs, sd
    xs[-1] = x_post[-1]
    sd[-1] = np.sqrt(np.clip(np.diag(P_post[-1]), 0.0, None))
    x_next = np.ascontiguousarray(x_post[-1]).copy()
    P_next = np.ascontiguousarray(P_post[-1]).copy()
    hi = n - 1
    while hi > 0:
        lo = max(0, hi - _BLOCK)
        F = transitions(lo, hi)
        # C^T = P_prior[k+1]^{-1} F P_post[k] (both covariances symmetric)
        ct = np.linalg.solve(P_prior[lo + 1:hi + 1], F @ P_post[lo:hi])
        C = np.ascontiguousarray(np.swapaxes(ct, -1, -2))
        var = np.empty((hi - lo, d))
        rts_recursion(C, np.ascontiguousarray(x_post[lo:hi]),
                      np.ascontiguousarray(P_post[lo:hi]),
                      np.ascontiguousarray(x_prior[lo + 1:hi + 1]),
                      np.ascontiguousarray(P_prior[lo + 1:hi + 1]),
                      x_next, P_next, xs[lo:hi], var)
        sd[lo:hi] = np.sqrt(np.clip(var, 0.0, None))
        hi = lo
    return xs, sd


def rts_smooth(p: KinematicParams, tr: EkfTrace) -> tuple[FloatArray, FloatArray]:
    """Smoothed states (n, 7) and standard deviations (n, 7) of an EKF trace, SI."""
    if tr.P_prior is None:  # the fast backend: priors recomputed in the compiled pass
        n = tr.t.shape[0]
        xs = np.empty((n, NS))
        var = np.empty((n, NS))
        if n:
            rts_model(tr.t, tr.x_prior, tr.x_post, tr.P_post, tr.q, p.l1, p.l2, xs, var)
        return xs, np.sqrt(np.clip(var, 0.0, None))

    def transitions(lo: int, hi: int) -> FloatArray:
        return transition(p, tr.x_post[lo:hi], tr.t[lo + 1:hi + 1] - tr.t[lo:hi])

    return rts_backward(tr.x_prior, tr.P_prior, tr.x_post, tr.P_post, transitions)
