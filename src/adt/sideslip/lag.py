"""The lagged sideslip model: alpha' = (g(phi, omega, vx) - alpha) / T.

With a lag T > 0 [s] the sideslip follows the static map g with a first-order lag; with
T = 0, alpha = g (the paper's static map). Why the default is T = 0.3 s and why the
zero-order hold: ``docs/decisions/0002-lagged-sideslip.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from adt.numeric import FloatArray

LAG_CLOSED_FORM_ROWS = 256  # follow_lag without a loop up to this many points


def follow_lag(target: ArrayLike, dt: ArrayLike, lag_s: float, start: float
               ) -> tuple[FloatArray, FloatArray]:
    """alpha (n,) [rad] of alpha' = (target - alpha) / lag_s, exact for a target held at its
    end value over each step (zero-order hold): alpha_i = alpha_{i-1} + gain_i (target_i -
    alpha_{i-1}), gain_i = 1 - exp(-dt_i / lag_s), from alpha = ``start`` [rad] before the
    first step. ``dt`` (n,) [s] >= 0 are the steps before each point; returns (alpha, gain)
    (gain: d alpha_i / d target_i). lag_s = 0: alpha = target.

    The hold leads a ramping target by dt / 2, so the effective lag is about lag_s - dt / 2."""
    g = np.asarray(target, dtype=np.float64).reshape(-1)
    steps = np.asarray(dt, dtype=np.float64).reshape(-1)
    if steps.shape != g.shape or not np.all(steps >= 0.0):
        raise ValueError("dt must be (n,) finite and >= 0 like target")
    if lag_s <= 0.0:
        return g.copy(), np.ones_like(g)
    gain = -np.expm1(-steps / lag_s)
    s = np.cumsum(steps) / lag_s
    if g.shape[0] <= LAG_CLOSED_FORM_ROWS and (s.size == 0 or s[-1] < 500.0):
        # alpha_i = e^-s_i (start + sum_{j <= i} gain_j g_j e^s_j), s_i = t_i / lag_s: no
        # Python loop for a horizon (e^500 is still far from overflowing)
        e = np.exp(s)
        return (float(start) + np.cumsum(gain * g * e)) / e, gain
    alpha = np.empty_like(g)
    a = float(start)
    for i, (gi, ki) in enumerate(zip(g.tolist(), gain.tolist(), strict=True)):
        a += ki * (gi - a)
        alpha[i] = a
    return alpha, gain


def follow_lag_std(target_std: ArrayLike, dt: ArrayLike, lag_s: float, start_std: float
                   ) -> FloatArray:
    """Standard deviation (n,) [rad] of :func:`follow_lag`'s output for a target with
    standard deviation ``target_std`` (n,) [rad] and a start known to ``start_std`` [rad].

    The GP's errors along a path are strongly correlated (its length scales span many
    steps), so the errors are taken as fully correlated: the filter acts on the standard
    deviation itself. That bounds the independent-error case from above.
    """
    std = np.asarray(target_std, dtype=np.float64)
    if np.any(std < 0.0) or start_std < 0.0:
        raise ValueError("standard deviations must be >= 0")
    return follow_lag(std, dt, lag_s, start_std)[0]
