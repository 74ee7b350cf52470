"""Shared fixtures: smooth synthetic sensor streams and a small mixed J1939 log."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from adt.simulator.can_writer import write_can_log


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


@pytest.fixture(scope="session")
def streams_factory() -> Callable[[float], list[Stream]]:
    return make_streams


@pytest.fixture(scope="session")
def mixed_blf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 s, every DBC message, background to 1500 frames/s, several source addresses
    (CCVS1 and VDC2 sent from addresses the DBC does not list)."""
    path = tmp_path_factory.mktemp("can") / "mixed.blf"
    write_can_log(
        path,
        make_streams(20.0),
        bus_load=1500.0,
        seed=7,
        source_addresses={"CCVS1": 0x17, "VDC2": 0x0C},
    )
    return path
