"""The EKF's models: the kinematic-slip process with alpha as a state, the sensors, the noise.

State ``x = [x1, y1, psi1, phi, omega, vx, alpha]`` [m, m, rad, rad, rad/s, m/s, rad], the
front axle in the local ENU frame. Process (continuous time, no inputs): eq. (2) of the
paper (:func:`adt.vehicle.kinematic.slip_rhs`) for x1, y1, psi1 and phi; omega, vx and
alpha are random walks. Discretised with one Euler step, so the discrete Jacobian is
``F = I + A dt`` exactly.

The batched functions here are the reference the compiled loop
(:mod:`adt.estimation.compiled`) is tested against.
"""

from __future__ import annotations

import numpy as np

from adt.estimation.settings import EkfSettings
from adt.numeric import FloatArray, wrap_angle
from adt.vehicle import STATE_NAMES as KINEMATIC_STATE_NAMES
from adt.vehicle import KinematicParams, slip_jacobians, slip_rhs, slip_sideslip_partials

NS = 7
X1, Y1, PSI, PHI, OMEGA, VX, ALPHA = range(NS)
STATE_NAMES = (*KINEMATIC_STATE_NAMES, "alpha")  # x1, y1, psi1: the front axle

#: The sensors, in the order (their code) in which samples taken at one time are fused.
SENSORS = ("yaw_rate", "articulation", "wheel_speed", "heading", "gnss_position",
           "gnss_velocity")
YAW_RATE, ARTICULATION, WHEEL_SPEED, HEADING, GNSS_POSITION, GNSS_VELOCITY = range(6)
#: Measurement dimension of each sensor code.
SENSOR_DIM = (1, 1, 1, 1, 2, 2)
#: The state each direct sensor (articulation, wheel speed, heading) reads.
DIRECT_STATE = {ARTICULATION: PHI, WHEEL_SPEED: VX, HEADING: PSI}

_ZERO_U = np.zeros(2)


def process_noise(st: EkfSettings) -> FloatArray:
    """Spectral densities q (7,) of the process noise, ``Q = diag(q) dt`` (SI per second)."""
    return np.array([st.q_position, st.q_position, st.q_psi, st.q_phi, st.q_omega, st.q_vx,
                     st.q_alpha])


def measurement_variances(st: EkfSettings) -> FloatArray:
    """Noise variance (6,) of each sensor code (SI squared), the same on both GNSS axes."""
    return np.array([st.yaw_rate_std, st.articulation_std, st.wheel_speed_std,
                     st.heading_std, st.gnss_position_std, st.gnss_velocity_std]) ** 2


def initial_covariance(st: EkfSettings) -> FloatArray:
    """The initial covariance (7, 7), diagonal from ``initial_std`` (SI squared)."""
    return np.diag(np.asarray(st.initial_std, dtype=float) ** 2)


def process_rhs(p: KinematicParams, x: FloatArray) -> FloatArray:
    """dx/dt (..., 7) of the 7-state process for ``x`` (..., 7); omega, vx, alpha constant."""
    x = np.asarray(x, dtype=float)
    out = np.zeros(x.shape)
    f6 = slip_rhs(p, x[..., :6], _ZERO_U, x[..., ALPHA])
    out[..., :4] = f6[..., :4]
    return out


def process_jacobian(p: KinematicParams, x: FloatArray) -> FloatArray:
    """df/dx (..., 7, 7) of :func:`process_rhs`: the analytic Jacobian, alpha included."""
    x = np.asarray(x, dtype=float)
    a6, _ = slip_jacobians(p, x[..., :6], x[..., ALPHA])
    A = np.zeros((*x.shape[:-1], NS, NS))
    A[..., :4, :6] = a6[..., :4, :]
    A[..., :3, ALPHA] = slip_sideslip_partials(p, x[..., :6], x[..., ALPHA])
    return A


def transition(p: KinematicParams, x: FloatArray, dt: FloatArray | float) -> FloatArray:
    """Discrete Jacobian ``F = I + A(x) dt`` (..., 7, 7) for steps ``dt`` (...) [s]."""
    A = process_jacobian(p, x)
    return np.eye(NS) + A * np.asarray(dt, dtype=float)[..., None, None]


def yaw_rate_model(p: KinematicParams, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """psi1_dot (...) [rad/s] the model predicts, and its gradient (..., 7)."""
    x = np.asarray(x, dtype=float)
    return process_rhs(p, x)[..., PSI], process_jacobian(p, x)[..., PSI, :]


def gnss_position_model(
    x: FloatArray, lever: tuple[float, float]
) -> tuple[FloatArray, FloatArray]:
    """Antenna east/north (..., 2) [m] and H (..., 2, 7) for lever arm (x fwd, y left) [m]."""
    x = np.asarray(x, dtype=float)
    lx, ly = lever
    c, s = np.cos(x[..., PSI]), np.sin(x[..., PSI])
    h = np.stack([x[..., X1] + c * lx - s * ly, x[..., Y1] + s * lx + c * ly], axis=-1)
    H = np.zeros((*x.shape[:-1], 2, NS))
    H[..., 0, X1] = 1.0
    H[..., 1, Y1] = 1.0
    H[..., 0, PSI] = -s * lx - c * ly
    H[..., 1, PSI] = c * lx - s * ly
    return h, H


def gnss_velocity_model(
    x: FloatArray, lever: tuple[float, float], yaw_rate: FloatArray | float
) -> tuple[FloatArray, FloatArray]:
    """Antenna v_east/v_north (..., 2) [m/s] and H (..., 2, 7).

    The front axle moves at (vx, vx tan(alpha)) in the front-unit frame; the antenna adds
    ``yaw_rate x lever``, with the measured yaw rate [rad/s] taken as known.
    """
    x = np.asarray(x, dtype=float)
    lx, ly = lever
    r = np.asarray(yaw_rate, dtype=float)
    c, s = np.cos(x[..., PSI]), np.sin(x[..., PSI])
    ta = np.tan(x[..., ALPHA])
    vx = x[..., VX]
    bx = vx - r * ly
    by = vx * ta + r * lx
    ve = c * bx - s * by
    vn = s * bx + c * by
    H = np.zeros((*x.shape[:-1], 2, NS))
    H[..., 0, PSI] = -vn
    H[..., 1, PSI] = ve
    H[..., 0, VX] = c - s * ta
    H[..., 1, VX] = s + c * ta
    sec2 = 1.0 + ta * ta
    H[..., 0, ALPHA] = -s * vx * sec2
    H[..., 1, ALPHA] = c * vx * sec2
    return np.stack([ve, vn], axis=-1), H


def innovation(
    p: KinematicParams, code: int, x: FloatArray, z: FloatArray,
    lever: tuple[float, float], yaw_rate: float,
) -> tuple[FloatArray, FloatArray]:
    """Innovation y (m,) and H (m, 7) of sensor ``code`` for one sample ``z`` (m,) (SI).

    ``lever`` is the GNSS antenna's lever arm [m]; ``yaw_rate`` [rad/s] the last measured
    yaw rate (the GNSS velocity model takes it as known). Heading innovations are wrapped.
    """
    z = np.asarray(z, dtype=float)
    if code == GNSS_POSITION:
        h, H = gnss_position_model(x, lever)
        return z[:2] - h, H
    if code == GNSS_VELOCITY:
        h, H = gnss_velocity_model(x, lever, yaw_rate)
        return z[:2] - h, H
    if code == YAW_RATE:
        hy, Hy = yaw_rate_model(p, x)
        return z[:1] - hy, Hy[None, :]
    i = DIRECT_STATE[code]
    H1 = np.zeros((1, NS))
    H1[0, i] = 1.0
    y = z[:1] - x[i]
    return (wrap_angle(y) if code == HEADING else y), H1
