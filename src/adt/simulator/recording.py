"""Drive a track with the dynamic truck and its sensors: the data behind ``adt simulate``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from adt.errors import ConfigError
from adt.simulator.driver import (
    HUMAN_VARIATION,
    STEADY,
    DriverSettings,
    DriverVariation,
    PurePursuitDriver,
)
from adt.simulator.sensors import (
    SensorSettings,
    SensorStream,
    TruthTrace,
    measure,
    truth_stream,
)
from adt.tracks import Track
from adt.vehicle import DynamicTruck, VehicleParams

DRIVER_PERIOD = 0.1  # s between driver commands


@dataclass(frozen=True)
class Recording:
    """A simulated drive: sensor streams, the truth, and what produced them."""

    track: str
    seed: int
    duration: float
    streams: list[SensorStream]
    truth: SensorStream
    trace: TruthTrace
    sensors: SensorSettings
    variation: DriverVariation = STEADY
    """the driver's wander the drive was made with"""

    @property
    def alpha_max(self) -> float:
        """Largest |front sideslip| over the drive [rad]."""
        return float(np.max(np.abs(self.trace.alpha))) if self.trace.alpha.size else 0.0

    @property
    def origin(self) -> tuple[float, float, float]:
        """Geodetic origin of the local ENU frame (lat [deg], lon [deg], alt [m])."""
        s = self.sensors
        return (s.origin_latitude, s.origin_longitude, s.origin_altitude)

    @property
    def lever_arm(self) -> tuple[float, float]:
        """GNSS antenna position relative to the front axle in the front-unit frame [m]."""
        return (self.sensors.lever_arm_x, self.sensors.lever_arm_y)


def simulate_drive(
    track: Track,
    duration: float,
    seed: int = 0,
    params: VehicleParams | None = None,
    sensors: SensorSettings | None = None,
    driver: DriverSettings | None = None,
    variation: DriverVariation = HUMAN_VARIATION,
    dt: float = 0.01,
    progress: Callable[[float], None] | None = None,
) -> Recording:
    """Drive ``track`` for ``duration`` [s] with the preview driver, the plant stepped every
    ``dt`` [s]; closed tracks are lapped, open ones must be long enough
    (``load_track('test', length=...)``). ``seed`` seeds the sensor noise and the driver's
    wander (``variation``; ``DriverVariation()`` drives every lap alike)."""
    if not duration > 0:
        raise ConfigError(f"duration must be > 0 s, got {duration}")
    if seed < 0:
        raise ConfigError(f"seed must be >= 0, got {seed}")
    params = params or VehicleParams()
    sensors = sensors or SensorSettings()
    truck = DynamicTruck(params, dt=dt)
    x0, y0, h0, _, v0 = (float(a) for a in track.at(np.array(0.0)))
    truck.reset(x0, y0, h0, 0.0, v0)
    drv = PurePursuitDriver(track, params, driver, variation, seed)
    n = round(duration / dt) + 1
    rec = np.empty((n, 10))
    every = max(1, round(DRIVER_PERIOD / dt))
    cmd = (v0, 0.0)
    l1 = params.l1
    report_every = max(1, n // 100)
    for k in range(n):
        st = truck.state
        vy = st[6] + l1 * st[7]
        rec[k] = (truck.t, st[0], st[1], st[2], st[3], st[4], st[5], vy,
                  math.atan2(vy, st[5]), st[7])
        if k % every == 0:
            cmd = drv.command(st[0], st[1], st[2], st[3], st[5], st[7], t=truck.t)
        truck.step(*cmd)
        if progress is not None and k % report_every == 0:
            progress(k / n)
    trace = TruthTrace(*(np.ascontiguousarray(rec[:, j]) for j in range(10)))
    return Recording(
        track=track.name,
        seed=seed,
        duration=duration,
        streams=measure(trace, sensors, seed),
        truth=truth_stream(trace, sensors.truth_rate),
        trace=trace,
        sensors=sensors,
        variation=variation,
    )
