"""Eq. (2) compiled (numba): the twin of :func:`adt.vehicle.kinematic.slip_rhs` and
:func:`~adt.vehicle.kinematic.slip_jacobians`, the one compiled copy the controller and the
EKF use.

Units as in :mod:`adt.vehicle.kinematic`: x (6,) = [x1 m, y1 m, psi1 rad, phi rad,
omega rad/s, vx m/s], u = (v_d m/s, omega_d rad/s), sideslip [rad]; the parameters
(l1, l2 [m], k_omega, T_omega [s], k_v, T_v [s]) are passed as floats. ``a`` is the
sideslip in the velocity direction (x1', y1'), ``a_yaw`` the one in the yaw equation.

The rows of eq. (2) and their partials are written once, in :func:`yaw_rate_terms` (psi1')
and :func:`kinematic_rows_into` (x1', y1', psi1', phi': the rows without the input);
:func:`slip_linearise_into` (the controller's linearisation) and the compiled EKF
(:mod:`adt.estimation.compiled`, alpha a state) call them. Both are ``inline="always"``:
numba pastes them into the caller, so a call costs nothing and rounds exactly as code
written in place would (the EKF's output over a drive is bit-identical to its former
inline copy, ``benchmarks/ekf.py``).

The ``*_into`` functions are the per-point ones other compiled code calls; the batched
ones are for numpy callers and for ``tests/controller/test_fast_path.py``, which checks the
twin against the numpy reference. numba's disk cache does not notice an edit of this file in
the compiled loops that call it (:mod:`adt.controller.compiled` and
:mod:`adt.estimation.compiled`): after changing a formula here, delete their
``__pycache__/*.nbi``/``.nbc`` files under ``src/adt/controller`` and ``src/adt/estimation``
(the fast-path and equation tests catch a stale cache).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from adt.numeric import FloatArray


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


@numba.njit(cache=True, inline="always")
def yaw_rate_terms(  # pragma: no cover - compiled; tested against the numpy reference
    phi: float, om: float, vx: float, a_yaw: float, yphi: float, yom: float, yv: float,
    l1: float, l2: float,
) -> tuple[float, float, float, float, float]:
    """psi1' = (sin(phi + a_yaw) vx + l2 omega) / (l2 + l1 cos phi) of eq. (2) [rad/s] and
    its partials: (psi1', d/dphi, d/domega, d/dvx, d/da_yaw).

    (yphi, yom, yv): d a_yaw / d(phi [rad], omega [rad/s], vx [m/s]), folded into the
    three state partials (zero: a_yaw a parameter); d/da_yaw [1/s] is the partial with
    a_yaw a parameter (the EKF's alpha column).
    """
    den = l2 + l1 * math.cos(phi)
    cpa = math.cos(phi + a_yaw)
    spa = math.sin(phi + a_yaw)
    num = spa * vx + l2 * om
    return (num / den,
            cpa * (1.0 + yphi) * vx / den + num * l1 * math.sin(phi) / (den * den),
            (cpa * yom * vx + l2) / den,
            (cpa * yv * vx + spa) / den,
            cpa * vx / den)


@numba.njit(cache=True, inline="always")
def kinematic_rows_into(  # pragma: no cover - compiled; tested against the numpy reference
    x: FloatArray, a: float, a_yaw: float, gphi: float, gom: float, gv: float,
    yaw_same: bool, l1: float, l2: float, f: FloatArray, A: FloatArray,
) -> tuple[float, float, float]:
    """Rows x1', y1', psi1', phi' of eq. (2) (those without the input) at x[:6]: f[0:4] and
    the nonzeros of A[0:4, 2:6] = df/dx (``f``, ``A`` may be larger; the caller has zeroed
    A's other entries). Returns df/da of x1', y1' and df/da_yaw of psi1' [m/s, m/s, 1/s]
    (the sideslip a parameter).

    (gphi, gom, gv): d a / d(phi [rad], omega [rad/s], vx [m/s]); with ``yaw_same`` the yaw
    equation uses ``a`` with that gradient, else ``a_yaw`` as a parameter.
    """
    psi = x[2]
    phi = x[3]
    om = x[4]
    vx = x[5]
    heading = psi + a
    ch = math.cos(heading)
    sh = math.sin(heading)
    f[0] = vx * ch
    f[1] = vx * sh
    A[0, 2] = -vx * sh
    A[0, 3] = -vx * sh * gphi
    A[0, 4] = -vx * sh * gom
    A[0, 5] = ch - vx * sh * gv
    A[1, 2] = vx * ch
    A[1, 3] = vx * ch * gphi
    A[1, 4] = vx * ch * gom
    A[1, 5] = sh + vx * ch * gv
    if yaw_same:
        ay, ya, yb, yc = a, gphi, gom, gv
    else:
        ay, ya, yb, yc = a_yaw, 0.0, 0.0, 0.0
    r, r_phi, r_om, r_vx, r_a = yaw_rate_terms(phi, om, vx, ay, ya, yb, yc, l1, l2)
    f[2] = r
    A[2, 3] = r_phi
    A[2, 4] = r_om
    A[2, 5] = r_vx
    f[3] = om
    A[3, 4] = 1.0
    return -vx * sh, vx * ch, r_a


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
    kinematic_rows_into(x, a, a_yaw, gphi, gom, gv, yaw_same, l1, l2, f, A)
    f[4] = (-x[4] + k_omega * u[1]) / T_omega
    f[5] = (-x[5] + k_v * u[0]) / T_v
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
