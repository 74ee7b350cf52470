"""Sensor models for the simulated truck, all seeded.

GNSS (RTK-like position, velocity, dual-antenna heading) at 10 Hz, IMU yaw rate at 100 Hz,
articulation angle and wheel speed at 50 Hz. Noise standard deviations, biases and optional
dropouts are settings. Measurements are computed from the plant's truth sampled at its step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorStream:
    """One sensor's samples: times ``t`` (n,) [s from start] and named fields (n,) in SI."""

    topic: str
    t: FloatArray
    fields: dict[str, FloatArray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.size)


class SensorSettings(BaseModel):
    """Rates [Hz], noise standard deviations (SI), biases and dropouts of the sensors."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    gnss_rate: float = Field(10.0, gt=0, description="GNSS rate [Hz]")
    gnss_position_std: float = Field(0.02, ge=0, description="RTK position noise [m]")
    gnss_velocity_std: float = Field(0.03, ge=0, description="GNSS velocity noise [m/s]")
    heading_std: float = Field(math.radians(0.2), ge=0, description="dual-antenna heading [rad]")
    imu_rate: float = Field(100.0, gt=0, description="yaw-rate rate [Hz]")
    yaw_rate_std: float = Field(0.003, ge=0, description="yaw-rate noise [rad/s]")
    yaw_rate_bias: float = Field(0.0005, description="constant yaw-rate bias [rad/s]")
    articulation_rate: float = Field(50.0, gt=0, description="articulation sensor rate [Hz]")
    articulation_std: float = Field(math.radians(0.1), ge=0, description="noise [rad]")
    wheel_rate: float = Field(50.0, gt=0, description="wheel speed rate [Hz]")
    wheel_speed_std: float = Field(0.02, ge=0, description="wheel speed noise [m/s]")
    wheel_speed_scale: float = Field(1.0, gt=0, description="wheel radius scale error [-]")
    dropout: float = Field(0.0, ge=0, lt=1, description="probability a sample is lost [-]")
    lever_arm_x: float = Field(-0.8, description="GNSS antenna ahead of the front axle [m]")
    lever_arm_y: float = Field(0.4, description="GNSS antenna left of the front axle [m]")
    origin_latitude: float = Field(-23.36, ge=-90, le=90, description="local frame origin [deg]")
    origin_longitude: float = Field(119.73, ge=-180, le=180, description="origin [deg]")
    origin_altitude: float = Field(520.0, description="origin altitude [m]")
    truth_rate: float = Field(50.0, gt=0, description="rate of /truth/state [Hz]")


@dataclass(frozen=True)
class TruthTrace:
    """The plant's truth at every plant step (n,) arrays, SI, front axle, local ENU."""

    t: FloatArray
    x1: FloatArray
    y1: FloatArray
    psi1: FloatArray
    phi: FloatArray
    omega: FloatArray
    vx: FloatArray
    vy: FloatArray
    alpha: FloatArray
    yaw_rate: FloatArray


def _every(trace_dt: float, rate: float, n: int) -> NDArray[np.int64]:
    step = max(1, round(1.0 / (rate * trace_dt)))
    return np.arange(0, n, step)


def measure(truth: TruthTrace, settings: SensorSettings, seed: int) -> list[SensorStream]:
    """Sensor streams from a truth trace, deterministic for ``seed``."""
    rng = np.random.default_rng(seed)
    dt = float(truth.t[1] - truth.t[0]) if truth.t.size > 1 else 0.01
    n = truth.t.size
    st = settings
    streams: list[SensorStream] = []

    def keep(idx: NDArray[np.int64]) -> NDArray[np.int64]:
        if st.dropout <= 0:
            return idx
        return idx[rng.random(idx.size) >= st.dropout]

    # GNSS: antenna position and velocity with the lever arm, heading of the front unit
    g = keep(_every(dt, st.gnss_rate, n))
    c, s = np.cos(truth.psi1[g]), np.sin(truth.psi1[g])
    lx, ly = st.lever_arm_x, st.lever_arm_y
    east = truth.x1[g] + c * lx - s * ly + rng.normal(0, st.gnss_position_std, g.size)
    north = truth.y1[g] + s * lx + c * ly + rng.normal(0, st.gnss_position_std, g.size)
    up = rng.normal(0, 2 * st.gnss_position_std, g.size)
    lat, lon, alt = pymap3d.enu2geodetic(
        east, north, up, st.origin_latitude, st.origin_longitude, st.origin_altitude
    )
    var = st.gnss_position_std**2
    streams.append(
        SensorStream(
            "/gnss/fix", truth.t[g],
            {"latitude": np.asarray(lat), "longitude": np.asarray(lon),
             "altitude": np.asarray(alt), "position_variance": np.full(g.size, var)},
        )
    )
    r = truth.yaw_rate[g]
    vbx = truth.vx[g] - r * ly
    vby = truth.vy[g] + r * lx
    streams.append(
        SensorStream(
            "/gnss/velocity", truth.t[g],
            {"v_east": c * vbx - s * vby + rng.normal(0, st.gnss_velocity_std, g.size),
             "v_north": s * vbx + c * vby + rng.normal(0, st.gnss_velocity_std, g.size)},
        )
    )
    h = keep(_every(dt, st.gnss_rate, n))
    heading = np.mod(truth.psi1[h] + rng.normal(0, st.heading_std, h.size) + np.pi, 2 * np.pi)
    streams.append(SensorStream("/gnss/heading", truth.t[h], {"heading": heading - np.pi}))

    i = keep(_every(dt, st.imu_rate, n))
    streams.append(
        SensorStream(
            "/imu/yaw_rate", truth.t[i],
            {"yaw_rate": truth.yaw_rate[i] + st.yaw_rate_bias
             + rng.normal(0, st.yaw_rate_std, i.size)},
        )
    )
    a = keep(_every(dt, st.articulation_rate, n))
    streams.append(
        SensorStream(
            "/articulation", truth.t[a],
            {"angle": truth.phi[a] + rng.normal(0, st.articulation_std, a.size),
             "rate": truth.omega[a]},
        )
    )
    w = keep(_every(dt, st.wheel_rate, n))
    streams.append(
        SensorStream(
            "/wheel_speed", truth.t[w],
            {"speed": truth.vx[w] * st.wheel_speed_scale
             + rng.normal(0, st.wheel_speed_std, w.size)},
        )
    )
    return streams


def truth_stream(truth: TruthTrace, rate: float) -> SensorStream:
    """``/truth/state`` at ``rate`` [Hz]."""
    dt = float(truth.t[1] - truth.t[0]) if truth.t.size > 1 else 0.01
    k = _every(dt, rate, truth.t.size)
    names = ("x1", "y1", "psi1", "phi", "omega", "vx", "vy", "alpha", "yaw_rate")
    return SensorStream("/truth/state", truth.t[k], {nm: getattr(truth, nm)[k] for nm in names})
