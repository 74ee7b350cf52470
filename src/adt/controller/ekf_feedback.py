"""EKF feedback for the closed loop: the MPC sees what a truck's estimator would give it.

The plant's sensors are sampled by :class:`adt.vehicle.sensors.SensorSampler` (the
recordings' sensor models: same rates, noise, bias and lever arm, seeded) and fused by
:class:`adt.estimation.online.OnlineEkf` (ingestion's models and update equations). Unlike
ingestion there is no smoother: the controller gets the filtered state.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from adt.controller.plant import Plant
from adt.errors import ConfigError
from adt.estimation.models import ALPHA
from adt.estimation.online import OnlineEkf
from adt.estimation.settings import EkfSettings
from adt.vehicle.params import KinematicParams
from adt.vehicle.sensors import SensorSampler, SensorSettings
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
        self._lever = (self.sensors.lever_arm_x, self.sensors.lever_arm_y)

    def reset(self, plant: Plant) -> None:
        """Start from the plant's pose as a first GNSS fix would give it (alpha = 0)."""
        _truck(plant)
        self._t = 0.0
        self._sampler = SensorSampler(self.sensors, self._seed)
        self.filter = OnlineEkf(self.params, self.ekf, self._lever,
                                np.append(plant.kinematic_state(), 0.0))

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


def _truck(plant: Plant) -> DynamicTruck:
    if not isinstance(plant, DynamicTruck):
        raise ConfigError("EKF feedback samples the dynamic truck's sensors: use DynamicTruck")
    return plant
