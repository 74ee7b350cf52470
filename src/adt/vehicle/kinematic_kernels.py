"""Eq. (2) compiled (numba): the twin of :func:`adt.vehicle.kinematic.slip_rhs` and
:func:`~adt.vehicle.kinematic.slip_jacobians`, the one compiled copy the controller uses.

Units as in :mod:`adt.vehicle.kinematic`: x (6,) = [x1 m, y1 m, psi1 rad, phi rad,
omega rad/s, vx m/s], u = (v_d m/s, omega_d rad/s), sideslip [rad]; the parameters
(l1, l2 [m], k_omega, T_omega [s], k_v, T_v [s]) are passed as floats. ``a`` is the
sideslip in the velocity direction (x1', y1'), ``a_yaw`` the one in the yaw equation.

The ``*_into`` functions are the per-point kernels other compiled code calls; the batched
ones are for numpy callers and for ``tests/controller/test_fast_path.py``, which checks the
twin against the numpy reference. numba's disk cache does not notice an edit of this file in
the kernels that call it (:mod:`adt.controller.compiled`): after changing a formula here,
delete ``src/adt/controller/__pycache__/kernels.*.nbi``/``.nbc`` (the fast-path tests catch
a stale cache).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@numba.njit(cache=True)
def slip_rhs_into(  # pragma: no cover - compiled; tested against the numpy reference
    x: FloatArray, vd: float, wd: float, a: float, a_yaw: float, l1: float, l2: float,
    k_omega: float, T_omega: float, k_v: float, T_v: float, out: FloatArray,
) -> None:
    """dx/dt of eq. (2) at x (6,) for u = (vd [m/s], wd [rad/s]) into ``out`` (6,)."""
    psi = x[2]
    phi = x[3]
    om = x[4]
    vx = x[5]
    den = l2 + l1 * math.cos(phi)
    out[0] = vx * math.cos(psi + a)
    out[1] = vx * math.sin(psi + a)
    out[2] = (math.sin(phi + a_yaw) * vx + l2 * om) / den
    out[3] = om
    out[4] = (-om + k_omega * wd) / T_omega
    out[5] = (-vx + k_v * vd) / T_v


@numba.njit(cache=True)
def slip_linearise_into(  # pragma: no cover - compiled; tested against the numpy reference
    x: FloatArray, u: FloatArray, a: float, a_yaw: float, gphi: float, gom: float,
    gv: float, yaw_same: bool, l1: float, l2: float, k_omega: float, T_omega: float,
    k_v: float, T_v: float, f: FloatArray, A: FloatArray,
) -> None:
    """f (6,) and the nonzeros of df/dx (6, 6) of eq. (2) at x (6,), u (2,) into ``f`` and
    ``A`` (whose other entries the caller has zeroed).

    (gphi, gom, gv): d a / d(phi [rad], omega [rad/s], vx [m/s]); with ``yaw_same`` the yaw
    equation uses ``a`` with that gradient, else ``a_yaw`` as a parameter. df/du is constant:
    B[4, 1] = k_omega / T_omega, B[5, 0] = k_v / T_v.
    """
    psi = x[2]
    phi = x[3]
    om = x[4]
    vx = x[5]
    heading = psi + a
    ch = math.cos(heading)
    sh = math.sin(heading)
    den = l2 + l1 * math.cos(phi)
    ay = a if yaw_same else a_yaw
    cpa = math.cos(phi + ay)
    spa = math.sin(phi + ay)
    num = spa * vx + l2 * om
    f[0] = vx * ch
    f[1] = vx * sh
    f[2] = num / den
    f[3] = om
    f[4] = (-om + k_omega * u[1]) / T_omega
    f[5] = (-vx + k_v * u[0]) / T_v
    A[0, 2] = -vx * sh
    A[0, 3] = -vx * sh * gphi
    A[0, 4] = -vx * sh * gom
    A[0, 5] = ch - vx * sh * gv
    A[1, 2] = vx * ch
    A[1, 3] = vx * ch * gphi
    A[1, 4] = vx * ch * gom
    A[1, 5] = sh + vx * ch * gv
    if yaw_same:
        ya, yb, yc = gphi, gom, gv
    else:
        ya, yb, yc = 0.0, 0.0, 0.0
    A[2, 3] = cpa * (1.0 + ya) * vx / den + num * l1 * math.sin(phi) / (den * den)
    A[2, 4] = (cpa * yb * vx + l2) / den
    A[2, 5] = (cpa * yc * vx + spa) / den
    A[3, 4] = 1.0
    A[4, 4] = -1.0 / T_omega
    A[5, 5] = -1.0 / T_v


@numba.njit(cache=True)
def slip_rhs_batch(  # pragma: no cover - compiled; tested against the numpy reference
    x: FloatArray, u: FloatArray, alpha: FloatArray, alpha_yaw: FloatArray, l1: float,
    l2: float, k_omega: float, T_omega: float, k_v: float, T_v: float,
) -> FloatArray:
    """dx/dt (n, 6) of eq. (2) at x (n, 6), u (n, 2), sideslip alpha, alpha_yaw (n,) [rad]."""
    n = x.shape[0]
    out = np.empty((n, 6))
    for k in range(n):
        slip_rhs_into(x[k], u[k, 0], u[k, 1], alpha[k], alpha_yaw[k], l1, l2, k_omega,
                      T_omega, k_v, T_v, out[k])
    return out


@numba.njit(cache=True)
def slip_linearise_batch(  # pragma: no cover - compiled; tested against the numpy reference
    x: FloatArray, u: FloatArray, alpha: FloatArray, alpha_yaw: FloatArray,
    grad: FloatArray, has_grad: bool, yaw_same: bool, l1: float, l2: float,
    k_omega: float, T_omega: float, k_v: float, T_v: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(f (n, 6), df/dx (n, 6, 6), df/du (n, 6, 2)) of eq. (2) at x (n, 6), u (n, 2);
    ``grad`` (n, 3) is d alpha / d(phi, omega, vx), used when ``has_grad``."""
    n = x.shape[0]
    f = np.empty((n, 6))
    A = np.zeros((n, 6, 6))
    B = np.zeros((n, 6, 2))
    for k in range(n):
        if has_grad:
            gphi, gom, gv = grad[k, 0], grad[k, 1], grad[k, 2]
        else:
            gphi, gom, gv = 0.0, 0.0, 0.0
        slip_linearise_into(x[k], u[k], alpha[k], alpha_yaw[k], gphi, gom, gv, yaw_same,
                            l1, l2, k_omega, T_omega, k_v, T_v, f[k], A[k])
        B[k, 4, 1] = k_omega / T_omega
        B[k, 5, 0] = k_v / T_v
    return f, A, B
