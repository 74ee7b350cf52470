"""The online EKF: predict over a time step, fuse one sensor sample at a time.

The closed loop's ``--feedback ekf`` runs it on the plant's simulated sensors; the segment
EKF's ``numpy`` backend (:mod:`adt.estimation.filter`) runs it over a recording's events.
Both therefore use :func:`~adt.estimation.equations.predict` and
:func:`~adt.estimation.equations.gated_update`, the reference of the compiled loop.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from adt.estimation.equations import gated_update, gates, predict
from adt.estimation.models import (
    SENSOR_DIM,
    SENSORS,
    YAW_RATE,
    initial_covariance,
    innovation,
    measurement_variances,
    process_noise,
)
from adt.estimation.settings import EkfSettings
from adt.numeric import FloatArray
from adt.vehicle import KinematicParams

_CODE = {name: code for code, name in enumerate(SENSORS)}


class OnlineEkf:
    """The 7-state EKF of :mod:`adt.estimation.models`, updated sample by sample.

    ``x0`` (7,) is the initial state (SI), ``lever_arm`` the GNSS antenna (x fwd, y left)
    [m] from the front axle. ``updates`` and ``outliers`` count samples per sensor.
    """

    def __init__(
        self, params: KinematicParams, settings: EkfSettings, lever_arm: tuple[float, float],
        x0: ArrayLike,
    ) -> None:
        self.params = params
        self.settings = settings
        self.lever_arm = (float(lever_arm[0]), float(lever_arm[1]))
        self.x: FloatArray = np.array(x0, dtype=float)
        self.P: FloatArray = initial_covariance(settings)
        self._q = process_noise(settings)
        self._r = measurement_variances(settings)
        g1, g2 = gates(settings)
        self._gate = {1: g1, 2: g2}
        self._streak = [0] * len(SENSORS)
        self.last_yaw_rate = 0.0
        self.updates = dict.fromkeys(SENSORS, 0)
        self.outliers = dict.fromkeys(SENSORS, 0)

    def predict(self, dt: float) -> None:
        """Propagate the state and covariance over ``dt`` [s] (nothing for ``dt <= 0``)."""
        if dt > 0.0:
            self.x, self.P = predict(self.params, self.x, self.P, self._q, dt)

    def fuse(self, sensor: str, z: ArrayLike) -> bool:
        """Fuse one sample ``z`` (SI, 2 values for the GNSS sensors) of ``sensor`` (a name
        of :data:`~adt.estimation.models.SENSORS`); False if it was gated out."""
        return self.fuse_code(_CODE[sensor], z)

    def fuse_code(self, code: int, z: ArrayLike) -> bool:
        """:meth:`fuse` by sensor code (the index in ``SENSORS``)."""
        zv = np.atleast_1d(np.asarray(z, dtype=float))
        if code == YAW_RATE:
            self.last_yaw_rate = float(zv[0])
        dim = SENSOR_DIM[code]
        y, H = innovation(self.params, code, self.x, zv[:dim], self.lever_arm,
                          self.last_yaw_rate)
        force = self._streak[code] >= self.settings.max_consecutive_outliers
        self.x, self.P, ok = gated_update(self.x, self.P, y, H, float(self._r[code]),
                                          self._gate[dim], force)
        name = SENSORS[code]
        if ok:
            self.updates[name] += 1
            self._streak[code] = 0
        else:
            self.outliers[name] += 1
            self._streak[code] += 1
        return ok

    def fuse_all(self, samples: Mapping[str, ArrayLike]) -> None:
        """Fuse samples taken at one time, in the order of ``SENSORS`` (as ingestion does)."""
        unknown = set(samples) - set(SENSORS)
        if unknown:
            raise ValueError(f"unknown sensors {sorted(unknown)}: use {SENSORS}")
        for name in SENSORS:
            if name in samples:
                self.fuse(name, samples[name])
