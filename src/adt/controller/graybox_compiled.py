"""The gray box's sideslip in one compiled call: the GP mean and gradient, the clamp to the
training box and the lag, for a :class:`adt.sideslip.SideslipRuntime` (numba, cached on
disk like the MPC's other kernels).

The runtime (numpy only, what a truck without numba runs) evaluates ``exp`` on a (points x
support) matrix with the C library's scalar exp (numpy has no SIMD float64 exp below
AVX-512) and walks that matrix twice; here each kernel value is made and used in registers:
exp(e) = exp(e / 64)^64 with exp(e / 64) by a degree-8 Taylor polynomial on [-1, 0], a loop
that vectorises. The polynomial's relative error at e / 64 = r is about 64 |r|^9 / 9!, and
the term it multiplies is e^e, so no term is off by more than 5e-16 sf^2 (the largest is at
e = -8; exponents below -64 count as -64, a term of 1.6e-28 sf^2); with the 6 squarings'
rounding the mean agrees with the runtime's to about 1e-12 rad for 2000 support points
(``tests/controller/test_graybox_compiled.py``, under either CPU dispatch).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from adt.numeric import FloatArray
from adt.sideslip import KernelTerms, SideslipRuntime

# reassociation lets the sums vectorise; no 'nnan' / 'ninf': NaN inputs stay NaN
_FASTMATH = {"reassoc", "contract", "nsz", "arcp"}
_SCALE = 1.0 / 64.0  # exp(e) = exp(e / 64)^64: six squarings
_FLOOR = -1.0  # e / 64 below this (e < -64) counts as -1


@numba.njit(cache=True, fastmath=_FASTMATH)
def _sums(u0: float, u1: float, u2: float, h: float, S0: FloatArray, S1: FloatArray,
          S2: FloatArray, C: FloatArray, W0: FloatArray, W1: FloatArray, W2: FloatArray,
          W3: FloatArray) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    """sum_i k_i (w s_i0, w s_i1, w s_i2, w) for one scaled point u with h = -|u|^2 / 128
    (S, C prescaled by 1/64)."""
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    for j in range(S0.shape[0]):
        r = max(S0[j] * u0 + S1[j] * u1 + S2[j] * u2 + C[j] + h, _FLOOR)
        p = 2.48015873015873e-05
        p = p * r + 0.0001984126984126984
        p = p * r + 0.001388888888888889
        p = p * r + 0.008333333333333333
        p = p * r + 0.041666666666666664
        p = p * r + 0.16666666666666666
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        p = p * p
        p = p * p
        p = p * p
        p = p * p
        p = p * p
        p = p * p
        a0 += p * W0[j]
        a1 += p * W1[j]
        a2 += p * W2[j]
        a3 += p * W3[j]
    return a0, a1, a2, a3


@numba.njit(cache=True)
def graybox_sideslip(  # pragma: no cover - compiled; tested against the numpy reference
    x: FloatArray, tau: FloatArray, lag_s: float, alpha0: float, lo: FloatArray,
    hi: FloatArray, offset: FloatArray, inv_scale: FloatArray, S0: FloatArray,
    S1: FloatArray, S2: FloatArray, C: FloatArray, W0: FloatArray, W1: FloatArray,
    W2: FloatArray, W3: FloatArray, prior: float, alpha: FloatArray, grad: FloatArray,
    outside: np.ndarray,
) -> int:
    """The sideslip at points x (n, 6) (columns 3..5: phi [rad], omega [rad/s], vx [m/s]),
    ``tau`` (n,) [s] after the measurement, into ``alpha`` (n,) [rad], ``grad`` (n, 3) and
    ``outside`` (n,) (a coordinate beyond the box [lo, hi]: clamped, its gradient zero);
    returns the number of points outside. ``lag_s`` > 0: alpha follows g from ``alpha0``
    with the zero-order-hold lag (:func:`adt.sideslip.follow_lag`), each gradient scaled by
    its step's gain; the leading points equal to the first are evaluated once."""
    n = x.shape[0]
    n_out = 0
    lead = 1  # the leading points equal to the first (the dead-time steps of a lagged model)
    if lag_s > 0.0:
        while lead < n and (x[lead, 3] == x[0, 3] and x[lead, 4] == x[0, 4]
                            and x[lead, 5] == x[0, 5]):
            lead += 1
    zc = np.empty(3)
    clip = np.empty(3, dtype=np.bool_)
    for i in range(n):
        if 0 < i < lead:
            alpha[i] = alpha[0]
            grad[i, 0] = grad[0, 0]
            grad[i, 1] = grad[0, 1]
            grad[i, 2] = grad[0, 2]
            outside[i] = outside[0]
        else:
            out = False
            for d in range(3):
                z = x[i, 3 + d]
                v = z if z != z else min(max(z, lo[d]), hi[d])  # NaN stays NaN (numpy's clip)
                zc[d] = v
                clip[d] = v != z  # and counts as clamped, as in numpy
                out = out or clip[d]
            outside[i] = out
            u0 = (zc[0] - offset[0]) * inv_scale[0]
            u1 = (zc[1] - offset[1]) * inv_scale[1]
            u2 = (zc[2] - offset[2]) * inv_scale[2]
            h = -0.5 * (u0 * u0 + u1 * u1 + u2 * u2) * _SCALE
            a0, a1, a2, a3 = _sums(u0, u1, u2, h, S0, S1, S2, C, W0, W1, W2, W3)
            alpha[i] = prior + a3
            grad[i, 0] = 0.0 if clip[0] else (a0 - u0 * a3) * inv_scale[0]
            grad[i, 1] = 0.0 if clip[1] else (a1 - u1 * a3) * inv_scale[1]
            grad[i, 2] = 0.0 if clip[2] else (a2 - u2 * a3) * inv_scale[2]
        if outside[i]:
            n_out += 1
    if lag_s > 0.0:
        a = alpha0
        t_prev = 0.0
        for i in range(n):
            gain = -math.expm1(-(tau[i] - t_prev) / lag_s)
            t_prev = tau[i]
            a = a + gain * (alpha[i] - a)
            alpha[i] = a
            grad[i, 0] *= gain
            grad[i, 1] *= gain
            grad[i, 2] *= gain
    return n_out


class CompiledGrayBox:
    """:func:`graybox_sideslip` on one runtime's :class:`~adt.sideslip.runtime.KernelTerms`
    (arrays laid out and prescaled once)."""

    def __init__(self, terms: KernelTerms) -> None:
        s = np.asarray(terms.support_scaled, dtype=np.float64)
        w = np.asarray(terms.weights, dtype=np.float64)
        self._S = [np.ascontiguousarray(s[:, d] * _SCALE) for d in range(3)]
        self._C = np.ascontiguousarray(np.asarray(terms.log_coefficient) * _SCALE)
        self._W = [np.ascontiguousarray(w * s[:, d]) for d in range(3)] + [
            np.ascontiguousarray(w)]
        self._offset = np.ascontiguousarray(terms.offset, dtype=np.float64)
        self._inv_scale = np.ascontiguousarray(terms.inv_scale, dtype=np.float64)
        self._lo = np.ascontiguousarray(terms.box[0], dtype=np.float64)
        self._hi = np.ascontiguousarray(terms.box[1], dtype=np.float64)
        self._prior = float(terms.prior_mean)

    @classmethod
    def of(cls, model: object) -> CompiledGrayBox | None:
        """The compiled evaluator of ``model`` when it is a plain
        :class:`~adt.sideslip.SideslipRuntime` (its mean and clamp not overridden), else
        None."""
        if not isinstance(model, SideslipRuntime):
            return None
        t = type(model)
        if (t.mean_and_gradient is not SideslipRuntime.mean_and_gradient
                or t.clamp is not SideslipRuntime.clamp):
            return None
        return cls(model.kernel_terms())

    def sideslip(self, x: FloatArray, tau: FloatArray, lag_s: float, alpha0: float
                 ) -> tuple[FloatArray, FloatArray, np.ndarray, int]:
        """(alpha (n,) [rad], d alpha / d(phi, omega, vx) (n, 3), outside (n,), count) at x
        (n, 6), tau (n,) [s]: g clamped to the box, lagged by ``lag_s`` [s] from ``alpha0``
        [rad] when ``lag_s`` > 0."""
        n = x.shape[0]
        alpha = np.empty(n)
        grad = np.empty((n, 3))
        outside = np.empty(n, dtype=np.bool_)
        S0, S1, S2 = self._S
        W0, W1, W2, W3 = self._W
        n_out = graybox_sideslip(
            np.asarray(x, dtype=np.float64), np.asarray(tau, dtype=np.float64),
            float(lag_s), float(alpha0), self._lo, self._hi, self._offset, self._inv_scale,
            S0, S1, S2, self._C, W0, W1, W2, W3, self._prior, alpha, grad, outside)
        return alpha, grad, outside, int(n_out)
