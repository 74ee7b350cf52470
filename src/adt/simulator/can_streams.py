"""From sensor streams (SI, as in the MCAP table) to DBC message values (DBC units).

``adt.simulator.sensors.SensorStream`` fits :class:`SensorStreamLike`; nothing here imports it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from adt.errors import ConfigError


@runtime_checkable
class SensorStreamLike(Protocol):
    """A sensor stream: ``topic``, times ``t`` (n,) [s from start], ``fields`` (n,) in SI."""

    @property
    def topic(self) -> str: ...

    @property
    def t(self) -> NDArray[np.float64]: ...

    @property
    def fields(self) -> Mapping[str, NDArray[np.float64]]: ...


@dataclass(frozen=True, eq=False)
class MessageSamples:
    """Values of one DBC message at its send times.

    Attributes
    ----------
    message : str
        DBC message name.
    t : ndarray (n,) float64 [s from start]
    signals : dict[str, ndarray (n,)]
        Physical values in DBC units (km/h, deg, rad/s, ...), one array per DBC signal.
    """

    message: str
    t: NDArray[np.float64]
    signals: dict[str, NDArray[np.float64]]


def _field(stream: SensorStreamLike, name: str) -> NDArray[np.float64]:
    if name not in stream.fields:
        raise ConfigError(f"stream {stream.topic}: field '{name}' missing")
    values = np.asarray(stream.fields[name], dtype=np.float64)
    if values.shape != np.asarray(stream.t).shape:
        raise ConfigError(f"stream {stream.topic}: field '{name}' has the wrong length")
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.shape[0]:
        raise ConfigError(f"stream {stream.topic}: field '{name}' is not finite at {bad[0]}")
    return values


def _articulation_rate(stream: SensorStreamLike, angle: NDArray[np.float64]) -> NDArray[np.float64]:
    if "rate" in stream.fields:
        return _field(stream, "rate")
    t = np.asarray(stream.t, dtype=np.float64)
    if t.shape[0] < 2:
        return np.zeros_like(angle)
    return np.gradient(angle, t)


def stream_to_messages(stream: SensorStreamLike) -> MessageSamples | None:
    """Map one sensor stream onto its DBC message, or None for topics the bus does not carry.

    ``/wheel_speed``.speed [m/s] -> CCVS1 [km/h]; ``/imu/yaw_rate`` -> VDC2 [rad/s];
    ``/articulation``.angle [rad] -> ADT_ARTIC [deg] (rate from the field ``rate`` [rad/s]
    or a finite difference); ``/gnss/fix`` -> VP [deg]; ``/gnss/heading`` (ENU, rad) ->
    ADT_GNSS_HDG compass deg ``(90 - deg(heading)) mod 360``; ``/gnss/velocity`` ->
    ADT_GNSS_VEL [m/s].
    """
    t = np.asarray(stream.t, dtype=np.float64)
    topic = stream.topic
    if topic == "/wheel_speed":
        sig = {"WheelBasedVehicleSpeed": _field(stream, "speed") * 3.6}
        name = "CCVS1"
    elif topic == "/imu/yaw_rate":
        sig = {"YawRate": _field(stream, "yaw_rate")}
        name = "VDC2"
    elif topic == "/articulation":
        angle = _field(stream, "angle")
        rate = _articulation_rate(stream, angle)
        sig = {"ArticulationAngle": np.degrees(angle), "ArticulationRate": np.degrees(rate)}
        name = "ADT_ARTIC"
    elif topic == "/gnss/fix":
        sig = {"Latitude": _field(stream, "latitude"), "Longitude": _field(stream, "longitude")}
        name = "VP"
    elif topic == "/gnss/heading":
        sig = {"Heading": np.mod(90.0 - np.degrees(_field(stream, "heading")), 360.0)}
        name = "ADT_GNSS_HDG"
    elif topic == "/gnss/velocity":
        sig = {"VelEast": _field(stream, "v_east"), "VelNorth": _field(stream, "v_north")}
        name = "ADT_GNSS_VEL"
    else:
        return None
    return MessageSamples(message=name, t=t, signals=sig)
