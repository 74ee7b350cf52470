"""Eq. (2) of the paper, the kinematic-slip ADT model, and its analytic Jacobians (numpy).

The numpy reference of eq. (2); its compiled twin is :mod:`adt.vehicle.kinematic_compiled`.
The front-axle sideslip ``alpha`` is zero (eq. 1, kinematic), a parameter (kinematic-slip)
or ``g(phi, omega, vx)`` (gray-box, eq. 6; pass its gradient ``dalpha``). The prediction
models that choose alpha are :mod:`adt.controller.models`.

State  ``x = [x1, y1, psi1, phi, omega, vx]``  [m, m, rad, rad, rad/s, m/s]
Input  ``u = [v_d, omega_d]``                   [m/s, rad/s]

All functions broadcast over leading axes: ``x`` (..., 6), ``u`` (..., 2), ``alpha`` (...),
``dalpha`` (..., 3) with the gradient of alpha with respect to (phi, omega, vx).
"""

from __future__ import annotations

import numpy as np

from adt.numeric import FloatArray
from adt.vehicle.params import KinematicParams

STATE_NAMES = ("x1", "y1", "psi1", "phi", "omega", "vx")
STATE_UNITS = ("m", "m", "rad", "rad", "rad/s", "m/s")
INPUT_NAMES = ("v_d", "omega_d")
NX = 6
NU = 2


def yaw_rate(
    p: KinematicParams,
    phi: FloatArray,
    omega: FloatArray,
    vx: FloatArray,
    alpha: FloatArray | None = None,
) -> FloatArray:
    """psi1' = (sin(phi + alpha) vx + l2 omega) / (l2 + l1 cos phi) [rad/s], eq. (2c), from
    the articulation ``phi`` [rad], its rate ``omega`` [rad/s], the speed ``vx`` [m/s] and
    the front sideslip ``alpha`` [rad]; ``None`` gives eq. (1c) (sin phi, no alpha)."""
    s = np.sin(phi) if alpha is None else np.sin(phi + alpha)
    return (s * vx + p.l2 * omega) / (p.l2 + p.l1 * np.cos(phi))


def slip_rhs(
    p: KinematicParams,
    x: FloatArray,
    u: FloatArray,
    alpha: FloatArray,
    alpha_yaw: FloatArray | None = None,
) -> FloatArray:
    """dx/dt (..., 6) of eq. (2) with front sideslip ``alpha`` [rad]; ``alpha = 0`` gives
    eq. (1). ``alpha_yaw`` [rad], when given, replaces alpha in the yaw equation only."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    psi, phi, om, vx = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    heading = psi + alpha
    a_yaw = alpha if alpha_yaw is None else alpha_yaw
    out = np.empty(np.broadcast_shapes(x.shape, (*u.shape[:-1], NX)))
    out[..., 0] = vx * np.cos(heading)
    out[..., 1] = vx * np.sin(heading)
    out[..., 2] = yaw_rate(p, phi, om, vx, a_yaw)
    out[..., 3] = om
    out[..., 4] = (-om + p.k_omega * u[..., 1]) / p.T_omega
    out[..., 5] = (-vx + p.k_v * u[..., 0]) / p.T_v
    return out


def slip_jacobians(
    p: KinematicParams,
    x: FloatArray,
    alpha: FloatArray,
    dalpha: FloatArray | None = None,
    alpha_yaw: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(df/dx (..., 6, 6), df/du (..., 6, 2)) of eq. (2) with sideslip ``alpha`` [rad].

    ``dalpha`` (..., 3) is d alpha / d(phi [rad], omega [rad/s], vx [m/s]); ``None`` means
    alpha is a constant parameter (kinematic and kinematic-slip models). ``alpha_yaw``
    [rad], when given, replaces alpha in the yaw equation as a parameter (no gradient), as in
    :func:`slip_rhs`. df/du does not depend on the state.
    """
    x = np.asarray(x, dtype=float)
    batch = x.shape[:-1]
    psi, phi, om, vx = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    alpha = np.broadcast_to(np.asarray(alpha, dtype=float), batch)
    if dalpha is None:
        g = np.zeros((*batch, 3))
    else:
        g = np.broadcast_to(np.asarray(dalpha, dtype=float), (*batch, 3))
    gphi, gom, gv = g[..., 0], g[..., 1], g[..., 2]
    if alpha_yaw is None:
        a_yaw, yphi, yom, yv = alpha, gphi, gom, gv
    else:
        a_yaw = np.broadcast_to(np.asarray(alpha_yaw, dtype=float), batch)
        yphi = yom = yv = np.zeros(batch)

    heading = psi + alpha
    ch, sh = np.cos(heading), np.sin(heading)
    cpa, spa = np.cos(phi + a_yaw), np.sin(phi + a_yaw)
    den = p.l2 + p.l1 * np.cos(phi)
    num = spa * vx + p.l2 * om

    A = np.zeros((*batch, NX, NX))
    # x1' = vx cos(psi + alpha)
    A[..., 0, 2] = -vx * sh
    A[..., 0, 3] = -vx * sh * gphi
    A[..., 0, 4] = -vx * sh * gom
    A[..., 0, 5] = ch - vx * sh * gv
    # y1' = vx sin(psi + alpha)
    A[..., 1, 2] = vx * ch
    A[..., 1, 3] = vx * ch * gphi
    A[..., 1, 4] = vx * ch * gom
    A[..., 1, 5] = sh + vx * ch * gv
    # psi1' = (sin(phi + alpha_yaw) vx + l2 omega) / (l2 + l1 cos phi)
    A[..., 2, 3] = cpa * (1.0 + yphi) * vx / den + num * p.l1 * np.sin(phi) / den**2
    A[..., 2, 4] = (cpa * yom * vx + p.l2) / den
    A[..., 2, 5] = (cpa * yv * vx + spa) / den
    A[..., 3, 4] = 1.0
    A[..., 4, 4] = -1.0 / p.T_omega
    A[..., 5, 5] = -1.0 / p.T_v

    B = np.zeros((*batch, NX, NU))
    B[..., 4, 1] = p.k_omega / p.T_omega
    B[..., 5, 0] = p.k_v / p.T_v
    return A, B


def slip_sideslip_partials(p: KinematicParams, x: FloatArray, alpha: FloatArray) -> FloatArray:
    """df/d alpha (..., 3) of eq. (2)'s rows x1', y1', psi1' [m/s, m/s, 1/s per rad], the
    sideslip ``alpha`` [rad] a parameter in all three (the EKF's alpha column; the twin of
    what :func:`adt.vehicle.kinematic_compiled.kinematic_rows_into` returns)."""
    x = np.asarray(x, dtype=float)
    psi, phi, vx = x[..., 2], x[..., 3], x[..., 5]
    heading = psi + alpha
    out = np.empty((*np.broadcast_shapes(x.shape[:-1], np.shape(alpha)), 3))
    out[..., 0] = -vx * np.sin(heading)
    out[..., 1] = vx * np.cos(heading)
    out[..., 2] = np.cos(phi + alpha) * vx / (p.l2 + p.l1 * np.cos(phi))
    return out


def turning_radius(p: KinematicParams, phi: float) -> float:
    """Steady kinematic radius of the front axle's path [m] at articulation ``phi`` [rad]."""
    return float((p.l1 * np.cos(phi) + p.l2) / np.sin(phi))


def articulation_for_curvature(p: KinematicParams, kappa: FloatArray) -> FloatArray:
    """Steady articulation [rad] whose kinematic front-axle path has curvature ``kappa`` [1/m].

    Solves ``sin(phi) = kappa (l2 + l1 cos(phi))`` in closed form.
    """
    k = np.asarray(kappa, dtype=float)
    # a sin(phi) + b cos(phi) = c with a = 1, b = -kappa l1, c = kappa l2
    b = -k * p.l1
    c = k * p.l2
    r = np.sqrt(1.0 + b * b)
    return np.arcsin(np.clip(c / r, -1.0, 1.0)) - np.arctan2(b, 1.0)
