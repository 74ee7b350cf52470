"""EKF feedback for the closed loop: the MPC sees what a truck's estimator would give it.

The plant's sensors are sampled as ``adt.vehicle.sensors`` models them (same rates, noise
and lever arm, seeded), and an online extended Kalman filter with the ingestion EKF's models
(:mod:`adt.pipeline.ekf_model`: the kinematic-slip process with alpha as a random walk)
fuses them. Unlike ingestion there is no smoother: the controller gets the filtered state.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from adt.controller.plant import Plant
from adt.errors import ConfigError
from adt.pipeline import ekf_model as em
from adt.pipeline.site import EkfSettings
from adt.vehicle.params import KinematicParams
from adt.vehicle.sensors import SensorSettings
from adt.vehicle.truck import DynamicTruck

FloatArray = NDArray[np.float64]


class EkfFeedback:
    """A :class:`~adt.controller.closed_loop.StateEstimator` built on simulated sensors."""

    def __init__(
        self,
        params: KinematicParams,
        sensors: SensorSettings | None = None,
        ekf: EkfSettings | None = None,
        seed: int = 0,
    ) -> None:
        self.params = params.kinematic() if hasattr(params, "kinematic") else params
        self.sensors = sensors or SensorSettings()
        self.ekf = ekf or EkfSettings()
        self._seed = seed
        e = self.ekf
        self._q = np.array([e.q_position, e.q_position, e.q_psi, e.q_phi, e.q_omega, e.q_vx,
                            e.q_alpha])
        self._lever = (self.sensors.lever_arm_x, self.sensors.lever_arm_y)

    def reset(self, plant: Plant) -> None:
        """Start from the plant's pose as a first GNSS fix would give it."""
        self._rng = np.random.default_rng(self._seed)
        self._t = 0.0
        self._next = {"gnss": 0.0, "imu": 0.0, "art": 0.0, "wheel": 0.0}
        x6 = plant.kinematic_state()
        self.x = np.append(x6, 0.0)
        self.P = np.diag(np.square(self.ekf.initial_std))
        self._yaw_rate = _truck(plant).yaw_rate

    def update(self, plant: Plant) -> None:
        """Predict over one plant step, then fuse the sensors whose sample is due."""
        truck = _truck(plant)
        dt = float(truck.dt)
        self._t += dt
        F = em.transition(self.params, self.x, np.asarray(dt))
        self.x = self.x + em.process_rhs(self.params, self.x) * dt
        self.P = F @ self.P @ F.T + np.diag(self._q * dt)
        st, rng, truth = self.sensors, self._rng, plant.kinematic_state()
        if self._t >= self._next["imu"]:
            self._next["imu"] += 1.0 / st.imu_rate
            z = truck.yaw_rate + st.yaw_rate_bias + rng.normal(0, st.yaw_rate_std)
            self._yaw_rate = float(z)
            h, H = em.yaw_rate_model(self.params, self.x)
            self._fuse(np.array([z]), np.atleast_1d(h), H[None, :], self.ekf.yaw_rate_std)
        if self._t >= self._next["art"]:
            self._next["art"] += 1.0 / st.articulation_rate
            self._fuse_direct(em.PHI, truth[3] + rng.normal(0, st.articulation_std),
                              self.ekf.articulation_std)
        if self._t >= self._next["wheel"]:
            self._next["wheel"] += 1.0 / st.wheel_rate
            self._fuse_direct(em.VX, truth[5] * st.wheel_speed_scale
                              + rng.normal(0, st.wheel_speed_std), self.ekf.wheel_speed_std)
        if self._t >= self._next["gnss"]:
            self._next["gnss"] += 1.0 / st.gnss_rate
            self._gnss(truck, truth)

    def _gnss(self, plant: DynamicTruck, truth: FloatArray) -> None:
        st, rng = self.sensors, self._rng
        lx, ly = self._lever
        c, s = math.cos(truth[2]), math.sin(truth[2])
        pos = np.array([truth[0] + c * lx - s * ly, truth[1] + s * lx + c * ly])
        pos += rng.normal(0, st.gnss_position_std, 2)
        h, H = em.gnss_position_model(self.x, self._lever)
        self._fuse(pos, h, H, self.ekf.gnss_position_std)
        r = float(plant.yaw_rate)
        bx, by = truth[5] - r * ly, float(plant.vy1) + r * lx
        vel = np.array([c * bx - s * by, s * bx + c * by]) + rng.normal(0, st.gnss_velocity_std, 2)
        h, H = em.gnss_velocity_model(self.x, self._lever, self._yaw_rate)
        self._fuse(vel, h, H, self.ekf.gnss_velocity_std)
        heading = truth[2] + rng.normal(0, st.heading_std)
        innov = math.remainder(heading - self.x[em.PSI], math.tau)
        Hh = np.zeros((1, em.NS))
        Hh[0, em.PSI] = 1.0
        self._fuse(np.array([self.x[em.PSI] + innov]), self.x[[em.PSI]], Hh, self.ekf.heading_std)

    def _fuse_direct(self, index: int, z: float, std: float) -> None:
        H = np.zeros((1, em.NS))
        H[0, index] = 1.0
        self._fuse(np.array([z]), self.x[[index]], H, std)

    def _fuse(self, z: FloatArray, h: FloatArray, H: FloatArray, std: float) -> None:
        S = H @ self.P @ H.T + np.eye(z.size) * std * std
        K = np.linalg.solve(S, H @ self.P).T
        self.x = self.x + K @ (z - h)
        I_KH = np.eye(em.NS) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + (K * (std * std)) @ K.T

    def estimate(self) -> tuple[FloatArray, float]:
        """The filtered kinematic state (6,) and alpha [rad]."""
        return self.x[:6].copy(), float(self.x[em.ALPHA])


def _truck(plant: Plant) -> DynamicTruck:
    if not isinstance(plant, DynamicTruck):
        raise ConfigError("EKF feedback samples the dynamic truck's sensors: use DynamicTruck")
    return plant
