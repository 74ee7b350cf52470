"""The dynamic truck: a planar two-body articulated vehicle, the simulated plant.

Front unit (mass ``m1``, yaw inertia ``J1``, centre of mass ``a1`` ahead of the joint, front
axle ``l1`` ahead) and rear unit (``m2``, ``J2``, CoM ``a2`` behind the joint, the rear tandem
lumped into one equivalent axle ``l2`` behind) joined by a revolute joint. The hydraulic
steering is stiff, so the articulation is a prescribed motion: ``omega`` follows
``k_omega * omega_d`` with lag ``T_omega`` after the dead time ``T_d``; the driveline makes the
speed follow ``k_v * v_d`` with lag ``T_v`` after the same dead time, through a saturated drive
/ brake force. What remains free is the front unit's planar motion (3 DOF), derived with Kane's
method in the front-unit frame: generalised speeds ``w = (u, v, r1)``, the joint's velocity
along / across the front unit and its yaw rate, so that ``M(phi) dw/dt = Q - G``.

Lateral tyre forces: Fiala brush model per axle from the axle's slip angle, cornering
stiffness ``c * Fz``, friction ``mu * Fz`` reduced by the longitudinal force (friction circle).
Vertical loads are fixed (each unit's weight on its own axle).

Integration: fixed-step RK4 (default 10 ms), commands held over a step; deterministic.

State ``[X, Y, psi1, phi, omega, u, v, r1]`` [m, m, rad, rad, rad/s, m/s, m/s, rad/s], with
``(X, Y)`` the front axle in the local ENU frame.
"""

from __future__ import annotations

import math
from collections import deque

import numba
import numpy as np
from numpy.typing import NDArray

from adt.vehicle.params import GRAVITY, VehicleParams

DYNAMIC_STATE_NAMES = ("X", "Y", "psi1", "phi", "omega", "u", "v", "r1")

#: Below this speed [m/s] the slip angles use this value as the longitudinal speed, which
#: keeps the tyre model finite at standstill and the lateral mode stable at a 10 ms step.
_SLIP_SPEED_FLOOR = 0.5


@numba.njit(cache=True, fastmath=False)
def _fiala(v_lat: float, v_lon: float, stiffness: float, f_max: float) -> float:  # pragma: no cover
    """Lateral tyre force [N] (opposing the slip) of the Fiala brush model."""
    t = v_lat / max(abs(v_lon), _SLIP_SPEED_FLOOR)
    z = stiffness * abs(t)
    if z >= 3.0 * f_max:
        f = f_max
    else:
        f = z - z * z / (3.0 * f_max) + z * z * z / (27.0 * f_max * f_max)
    return -f if t > 0.0 else f


# indices into the constants vector of the compiled core
_L1, _L2, _M1, _M2, _A1, _A2, _J2, _KOM, _TOM, _FZ1, _FZ2, _C1, _C2, _MU, _CRR, _SH1, _MT, _IRR = (
    range(18)
)


@numba.njit(cache=True)
def _derivatives(
    s: NDArray[np.float64], k: NDArray[np.float64], drive_force: float, omega_cmd: float
) -> NDArray[np.float64]:  # pragma: no cover - compiled; tested through DynamicTruck
    psi, phi, om, u, v, r = s[2], s[3], s[4], s[5], s[6], s[7]
    l1, l2, m1, m2, a1, a2 = k[_L1], k[_L2], k[_M1], k[_M2], k[_A1], k[_A2]
    c, sn = math.cos(phi), math.sin(phi)
    r2 = r - om
    omdot = (k[_KOM] * omega_cmd - om) / k[_TOM]

    # longitudinal: drive split by load, rolling resistance at each axle
    vxf, vyf = u, v + l1 * r
    vxr, vyr = c * u - sn * v, sn * u + c * v - l2 * r2
    fx1 = k[_SH1] * drive_force - k[_CRR] * k[_FZ1] * math.tanh(vxf / 0.1)
    fx2 = (1.0 - k[_SH1]) * drive_force - k[_CRR] * k[_FZ2] * math.tanh(vxr / 0.1)
    mu1, mu2 = k[_MU] * k[_FZ1], k[_MU] * k[_FZ2]
    fmax1 = math.sqrt(max(mu1 * mu1 - fx1 * fx1, 0.01 * mu1 * mu1))
    fmax2 = math.sqrt(max(mu2 * mu2 - fx2 * fx2, 0.01 * mu2 * mu2))
    fy1 = _fiala(vyf, vxf, k[_C1], fmax1)
    fy2 = _fiala(vyr, vxr, k[_C2], fmax2)

    # generalised forces Q and inertial terms G of Kane's equations M dw/dt = Q - G
    qu = fx1 + fx2 * c + fy2 * sn
    qv = fy1 - fx2 * sn + fy2 * c
    qr = l1 * fy1 - l2 * fy2
    gu = m1 * (-v * r - a1 * r * r) + m2 * (-v * r + a2 * omdot * sn + a2 * r2 * r2 * c)
    gv = m1 * u * r + m2 * (u * r + a2 * omdot * c - a2 * r2 * r2 * sn)
    gr = m1 * a1 * u * r + m2 * a2 * (sn * v * r - c * u * r - a2 * omdot) - k[_J2] * omdot
    b0, b1, b2 = qu - gu, qv - gv, qr - gr
    # M = [[mt, 0, d], [0, mt, e], [d, e, irr]]: eliminate the first two rows
    mt = k[_MT]
    d = -m2 * a2 * sn
    e = m1 * a1 - m2 * a2 * c
    rdot = (b2 - (d * b0 + e * b1) / mt) / (k[_IRR] - (d * d + e * e) / mt)
    udot = (b0 - d * rdot) / mt
    vdot = (b1 - e * rdot) / mt

    cp, sp = math.cos(psi), math.sin(psi)
    out = np.empty(8)
    out[0] = cp * vxf - sp * vyf
    out[1] = sp * vxf + cp * vyf
    out[2] = r
    out[3] = om
    out[4] = omdot
    out[5] = udot
    out[6] = vdot
    out[7] = rdot
    return out


@numba.njit(cache=True)
def _rk4(
    s: NDArray[np.float64], k: NDArray[np.float64], drive_force: float, omega_cmd: float,
    h: float, phi_max: float,
) -> NDArray[np.float64]:  # pragma: no cover - compiled; tested through DynamicTruck
    k1 = _derivatives(s, k, drive_force, omega_cmd)
    k2 = _derivatives(s + 0.5 * h * k1, k, drive_force, omega_cmd)
    k3 = _derivatives(s + 0.5 * h * k2, k, drive_force, omega_cmd)
    k4 = _derivatives(s + h * k3, k, drive_force, omega_cmd)
    new = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    # the articulation's mechanical stop
    if new[3] > phi_max:
        new[3] = phi_max
        new[4] = min(new[4], 0.0)
    elif new[3] < -phi_max:
        new[3] = -phi_max
        new[4] = max(new[4], 0.0)
    return new


class DynamicTruck:
    """The articulated dump truck as a dynamic two-body plant.

    ``step(v_d, omega_d)`` advances one ``dt``; commands pass through the dead time ``T_d``.
    """

    def __init__(self, params: VehicleParams | None = None, dt: float = 0.01) -> None:
        if not 0.0 < dt <= 0.01:
            raise ValueError(f"dt must be in (0, 0.01] s, got {dt}")
        self.params = params or VehicleParams()
        self.dt = dt
        self._delay_steps = round(self.params.T_d / dt)
        self._load_constants()
        self.reset(0.0, 0.0, 0.0)

    def _load_constants(self) -> None:
        p = self.params
        g = p.ground
        fz1, fz2 = p.m1 * GRAVITY, p.m2 * GRAVITY
        self._fz_total = fz1 + fz2
        self._consts = np.array([
            p.l1, p.l2, p.m1, p.m2, p.a1, p.a2, p.J2, p.k_omega, p.T_omega,
            fz1, fz2, g.c_front * fz1, g.c_rear * fz2, g.mu, g.rolling_resistance,
            p.m1 / p.mass, p.mass, p.m1 * p.a1**2 + p.m2 * p.a2**2 + p.J1 + p.J2,
        ])

    # -- state -------------------------------------------------------------------------
    def reset(self, x1: float, y1: float, psi1: float, phi: float = 0.0, vx: float = 0.0) -> None:
        """Put the truck at rest in a steady pose: front axle at (x1, y1) [m], yaw ``psi1``
        [rad], articulation ``phi`` [rad], speed ``vx`` [m/s] along the front unit."""
        p = self.params
        # no-slip steady motion: the joint moves with the front axle, no yaw rate
        self.state = np.array([x1, y1, psi1, phi, 0.0, vx, 0.0, 0.0])
        if vx != 0.0:
            r = vx * math.sin(phi) / (p.l2 + p.l1 * math.cos(phi))
            self.state[7] = r
            self.state[6] = -p.l1 * r
        self.t = 0.0
        self._queue: deque[tuple[float, float]] = deque(
            [(vx / p.k_v, 0.0)] * self._delay_steps, maxlen=self._delay_steps + 1
        )
        self.drive_force = 0.0

    def kinematic_state(self) -> NDArray[np.float64]:
        """The MPC's state at the front axle: [x1, y1, psi1, phi, omega, vx]."""
        s = self.state
        return np.array([s[0], s[1], s[2], s[3], s[4], s[5]])

    @property
    def vx1(self) -> float:
        """Longitudinal velocity of the front axle [m/s]."""
        return float(self.state[5])

    @property
    def vy1(self) -> float:
        """Lateral velocity of the front axle [m/s] (left positive)."""
        return float(self.state[6] + self.params.l1 * self.state[7])

    @property
    def alpha(self) -> float:
        """Front-axle sideslip angle atan2(v_y1, v_x1) [rad]."""
        return math.atan2(self.vy1, self.vx1)

    @property
    def yaw_rate(self) -> float:
        """Yaw rate of the front unit [rad/s]."""
        return float(self.state[7])

    # -- dynamics ----------------------------------------------------------------------
    def drive_force_for(self, v_cmd: float, u: float) -> float:
        """Driveline force [N] that makes the speed follow ``k_v v_cmd`` with lag ``T_v``."""
        p = self.params
        resist = p.ground.rolling_resistance * self._fz_total * math.tanh(u / 0.1)
        f = p.mass * (p.k_v * v_cmd - u) / p.T_v + resist
        return min(max(f, -p.brake_force_max), p.drive_force_max)

    def derivatives(
        self, s: NDArray[np.float64], drive_force: float, omega_cmd: float
    ) -> NDArray[np.float64]:
        """d state / dt (8,) for a drive force [N] and an articulation-rate command [rad/s]."""
        return _derivatives(np.asarray(s, dtype=float), self._consts, drive_force, omega_cmd)

    def step(self, v_d: float, omega_d: float) -> None:
        """Advance one ``dt`` [s] with commands ``v_d`` [m/s], ``omega_d`` [rad/s]."""
        if self._delay_steps:
            self._queue.append((v_d, omega_d))
            v_cmd, om_cmd = self._queue.popleft()
        else:
            v_cmd, om_cmd = v_d, omega_d
        self.step_with_force(self.drive_force_for(v_cmd, float(self.state[5])), om_cmd)

    def step_with_force(self, drive_force: float, omega_cmd: float) -> None:
        """Advance one ``dt`` with a given drive force [N] and the articulation-rate command
        [rad/s] that reaches the steering now (no dead time applied here)."""
        self.state = _rk4(
            self.state, self._consts, drive_force, omega_cmd, self.dt, self.params.phi_max
        )
        self.drive_force = drive_force
        self.t += self.dt
