"""EKF feedback: the online EKF on the dynamic truck's simulated sensors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adt.errors import ConfigError
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.vehicle.params import VehicleParams
from adt.vehicle.truck import DynamicTruck


def test_tracks_a_turning_truck() -> None:
    truck = DynamicTruck(VehicleParams())
    truck.reset(0.0, 0.0, 0.3, 0.0, 6.0)
    fb = EkfFeedback(VehicleParams(), seed=3)
    fb.reset(truck)
    err_alpha, err_pos = [], []
    for k in range(1500):  # 15 s: straight, then a steady turn
        truck.step(6.0 / truck.params.k_v, 0.0 if k < 300 else 0.03)
        fb.update(truck)
        if k >= 500:
            x, alpha = fb.estimate()
            err_alpha.append(alpha - truck.alpha)
            err_pos.append(math.hypot(*(x[:2] - truck.kinematic_state()[:2])))
    assert np.sqrt(np.mean(np.square(err_alpha))) < math.radians(0.5)
    assert max(err_pos) < 0.1
    ups = fb.filter.updates
    assert ups["yaw_rate"] + fb.filter.outliers["yaw_rate"] == 1500
    # GNSS at t = 0.01, 0.1, 0.2, ..., 15 s
    assert ups["gnss_position"] + fb.filter.outliers["gnss_position"] == 151


def test_needs_the_dynamic_truck() -> None:
    with pytest.raises(ConfigError):
        EkfFeedback(VehicleParams()).reset(object())  # type: ignore[arg-type]
