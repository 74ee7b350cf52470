"""What a reader hands to the cleaning stage: per-quantity time series in SI, plus counts.

Readers (MCAP, CAN) are adapters; everything after them sees only :class:`SourceSignals`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adt.errors import ConfigError
from adt.numeric import FloatArray

_TO_SI: dict[str, float] = {
    "rad": 1.0,
    "deg": np.pi / 180.0,
    "m/s": 1.0,
    "km/h": 1.0 / 3.6,
    "rad/s": 1.0,
    "deg/s": np.pi / 180.0,
}
_KIND: dict[str, str] = {
    "rad": "angle", "deg": "angle", "m/s": "speed", "km/h": "speed",
    "rad/s": "rate", "deg/s": "rate",
}
_QUANTITY_KIND: dict[str, str] = {
    "articulation": "angle", "heading": "angle", "latitude": "angle", "longitude": "angle",
    "wheel_speed": "speed", "vel_east": "speed", "vel_north": "speed", "yaw_rate": "rate",
}


@dataclass(frozen=True, eq=False)
class Series:
    """One quantity over time.

    t : ndarray (n,) float64 [s since the Unix epoch], non-decreasing
    values : ndarray (n,) float64, SI (latitude/longitude in degrees)
    """

    t: FloatArray
    values: FloatArray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def rate_hz(self) -> float:
        """Samples per second over the series' own span (0 for fewer than 2 samples)."""
        n = self.t.shape[0]
        span = float(self.t[-1] - self.t[0]) if n > 1 else 0.0
        return (n - 1) / span if span > 0 else 0.0


def to_si(quantity: str, values: FloatArray, unit: str, convention: str = "enu") -> FloatArray:
    """Convert ``values`` in ``unit`` to the quantity's SI unit.

    Latitude and longitude stay in degrees. A compass heading (clockwise from north) becomes
    an ENU yaw (counter-clockwise from east) in rad.
    """
    if _KIND.get(unit) != _QUANTITY_KIND[quantity]:
        raise ConfigError(f"unit '{unit}' does not fit quantity '{quantity}'")
    if quantity in ("latitude", "longitude"):
        return values * (180.0 / np.pi) * _TO_SI[unit] if unit == "rad" else values
    out = values * _TO_SI[unit]
    if quantity == "heading" and convention == "compass":
        out = np.pi / 2.0 - out
    return out


@dataclass
class ReadCounts:
    """Counts a reader collects (messages for MCAP, frames for CAN)."""

    read: int = 0
    decoded: int = 0
    unknown: int = 0
    malformed: int = 0
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class SourceSignals:
    """Everything one input file contributes, before cleaning.

    signals : quantity -> :class:`Series` (SI)
    truth : ``/truth/state`` fields (``t`` plus x1, y1, psi1, phi, omega, vx, vy, alpha,
        yaw_rate), or None
    origin : (lat [deg], lon [deg], alt [m]) from the file's metadata, or None
    lever_arm : (x [m], y [m]) from the file's metadata, or None
    """

    path: str
    kind: str
    signals: dict[str, Series]
    counts: ReadCounts
    truth: dict[str, FloatArray] | None = None
    origin: tuple[float, float, float] | None = None
    lever_arm: tuple[float, float] | None = None
