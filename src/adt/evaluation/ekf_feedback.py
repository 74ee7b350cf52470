"""EKF feedback for the closed loop: the MPC sees what a truck's estimator would give it.

The plant's sensors are sampled by :class:`adt.simulator.sensors.SensorSampler` (the
recordings' sensor models: same rates, noise, bias and lever arm, seeded) and fused by
:class:`adt.estimation.fixed_lag.FixedLagEkf` (the online EKF with ingestion's models and update
equations, keeping its last ``smoother_window_s`` seconds). The controller gets the filtered
state; :meth:`EkfFeedback.smoothed` gives the fixed-lag smoothed recent past (what
``--adapt`` learns from).
"""

from __future__ import annotations

import numpy as np

from adt.errors import ConfigError
from adt.estimation import ALPHA, EkfSettings, FixedLagEkf
from adt.evaluation.plant import Plant
from adt.numeric import FloatArray
from adt.simulator import SensorSampler, SensorSettings
from adt.vehicle import DynamicTruck, KinematicParams


class EkfFeedback:
    """A :class:`~adt.evaluation.closed_loop.StateEstimator` built on simulated sensors."""

    def __init__(
        self,
        params: KinematicParams,
        sensors: SensorSettings | None = None,
        ekf: EkfSettings | None = None,
        seed: int = 0,
        smoother_window_s: float = 2.0,
    ) -> None:
        self.params = params.kinematic() if hasattr(params, "kinematic") else params
        self.sensors = sensors or SensorSettings()
        self.ekf = ekf or EkfSettings()
        self._seed = seed
        self.smoother_window_s = smoother_window_s
        """how far back [s] :meth:`smoothed` reaches"""
        self._lever = (self.sensors.lever_arm_x, self.sensors.lever_arm_y)

    def reset(self, plant: Plant) -> None:
        """Start from the plant's pose as a first GNSS fix would give it (alpha = 0)."""
        truck = _truck(plant)
        self._t = 0.0
        self._sampler = SensorSampler(self.sensors, self._seed)
        self.filter = FixedLagEkf(self.params, self.ekf, self._lever,
                                  np.append(plant.kinematic_state(), 0.0),
                                  window_s=self.smoother_window_s,
                                  max_steps=int(self.smoother_window_s / truck.dt) + 2)

    def update(self, plant: Plant) -> None:
        """Predict over one plant step [s], then fuse the sensor samples that are due."""
        truck = _truck(plant)
        dt = float(truck.dt)
        self._t += dt
        self.filter.predict(dt)
        self.filter.fuse_all(self._sampler.sample(self._t, truck.kinematic_state(),
                                                  truck.vy1, truck.yaw_rate))

    def estimate(self) -> tuple[FloatArray, float]:
        """The filtered kinematic state (6,) (SI) and alpha [rad]."""
        x = self.filter.x
        return x[:6].copy(), float(x[ALPHA])

    def smoothed(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The last ``smoother_window_s`` seconds, fixed-lag smoothed: (t (n,) [s], states
        (n, 6) (SI), alpha (n,) [rad]), oldest first; t counts from the run's start."""
        t, xs = self.filter.smoothed()
        return t, xs[:, :6], xs[:, ALPHA]


def _truck(plant: Plant) -> DynamicTruck:
    if not isinstance(plant, DynamicTruck):
        raise ConfigError("EKF feedback samples the dynamic truck's sensors: use DynamicTruck")
    return plant
