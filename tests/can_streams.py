"""Smooth synthetic sensor streams, every CAN-carried sensor at its table rate (SI)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Stream:
    """Minimal sensor stream (the shape of adt.simulator.sensors.SensorStream)."""

    topic: str
    t: NDArray[np.float64]
    fields: dict[str, NDArray[np.float64]] = field(default_factory=dict)


def make_streams(duration: float) -> list[Stream]:
    """Every CAN-carried sensor at its table rate, smooth values in SI."""

    def at(rate: float) -> NDArray[np.float64]:
        return np.arange(0.0, duration, 1.0 / rate)

    t50, t100, t10 = at(50), at(100), at(10)
    return [
        Stream("/wheel_speed", t50, {"speed": 4.0 + np.sin(t50 / 10.0)}),
        Stream("/imu/yaw_rate", t100, {"yaw_rate": 0.3 * np.sin(t100 / 7.0)}),
        Stream("/articulation", t50, {"angle": 0.6 * np.sin(t50 / 9.0)}),
        Stream(
            "/gnss/fix",
            t10,
            {"latitude": -23.5 + 1e-5 * t10, "longitude": 133.1 + 2e-5 * t10},
        ),
        Stream("/gnss/heading", t10, {"heading": np.mod(t10 / 5.0, 2 * np.pi) - np.pi}),
        Stream(
            "/gnss/velocity",
            t10,
            {"v_east": 3.0 * np.cos(t10 / 20.0), "v_north": 3.0 * np.sin(t10 / 20.0)},
        ),
        Stream("/truth/state", t50, {"alpha": np.zeros_like(t50)}),
    ]
