"""Sensor models for the simulated truck, all seeded.

GNSS (RTK-like position, velocity, dual-antenna heading) at 10 Hz, IMU yaw rate at 100 Hz,
articulation angle and wheel speed at 50 Hz. Noise standard deviations, biases and optional
dropouts are settings. Measurements are computed from the plant's truth sampled at its step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from adt.geodetic import from_local_enu
from adt.numeric import FloatArray, wrap_angle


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

    gnss_rate: float = Field(10.0, gt=0, le=1000, description="GNSS rate [Hz]")
    gnss_position_std: float = Field(0.02, ge=0, le=1e3, description="RTK position noise [m]")
    gnss_velocity_std: float = Field(0.03, ge=0, le=1e3, description="GNSS velocity noise [m/s]")
    heading_std: float = Field(math.radians(0.2), ge=0, le=1e3,
                               description="dual-antenna heading [rad]")
    imu_rate: float = Field(100.0, gt=0, le=1000, description="yaw-rate rate [Hz]")
    yaw_rate_std: float = Field(0.003, ge=0, le=1e3, description="yaw-rate noise [rad/s]")
    yaw_rate_bias: float = Field(0.0005, ge=-10, le=10,
                                 description="constant yaw-rate bias [rad/s]")
    articulation_rate: float = Field(50.0, gt=0, le=1000,
                                     description="articulation sensor rate [Hz]")
    articulation_std: float = Field(math.radians(0.1), ge=0, le=1e3, description="noise [rad]")
    wheel_rate: float = Field(50.0, gt=0, le=1000, description="wheel speed rate [Hz]")
    wheel_speed_std: float = Field(0.02, ge=0, le=1e3, description="wheel speed noise [m/s]")
    wheel_speed_scale: float = Field(1.0, gt=0, le=10, description="wheel radius scale error [-]")
    dropout: float = Field(0.0, ge=0, lt=1, description="probability a sample is lost [-]")
    lever_arm_x: float = Field(-0.8, ge=-20, le=20,
                               description="GNSS antenna ahead of the front axle [m]")
    lever_arm_y: float = Field(0.4, ge=-20, le=20,
                               description="GNSS antenna left of the front axle [m]")
    origin_latitude: float = Field(-23.36, ge=-90, le=90, description="local frame origin [deg]")
    origin_longitude: float = Field(119.73, ge=-180, le=180, description="origin [deg]")
    origin_altitude: float = Field(520.0, ge=-12_000, le=10_000,
                                   description="origin altitude [m]")
    truth_rate: float = Field(50.0, gt=0, le=1000, description="rate of /truth/state [Hz]")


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


# -- the sensor models: truth arrays (n,) in, noisy samples (n,) out, noise drawn in order --
def gnss_position_sample(
    x1: FloatArray, y1: FloatArray, psi1: FloatArray, st: SensorSettings,
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray]:
    """Antenna east, north [m] from the front axle's pose [m, m, rad] and the lever arm."""
    c, s = np.cos(psi1), np.sin(psi1)
    lx, ly = st.lever_arm_x, st.lever_arm_y
    east = x1 + c * lx - s * ly + rng.normal(0, st.gnss_position_std, psi1.size)
    north = y1 + s * lx + c * ly + rng.normal(0, st.gnss_position_std, psi1.size)
    return east, north


def gnss_velocity_sample(
    psi1: FloatArray, vx: FloatArray, vy: FloatArray, yaw_rate: FloatArray,
    st: SensorSettings, rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray]:
    """Antenna v_east, v_north [m/s] from heading [rad], front-axle vx, vy [m/s] and the
    yaw rate [rad/s] (the lever arm adds ``yaw_rate x lever``)."""
    c, s = np.cos(psi1), np.sin(psi1)
    lx, ly = st.lever_arm_x, st.lever_arm_y
    vbx = vx - yaw_rate * ly
    vby = vy + yaw_rate * lx
    v_east = c * vbx - s * vby + rng.normal(0, st.gnss_velocity_std, psi1.size)
    v_north = s * vbx + c * vby + rng.normal(0, st.gnss_velocity_std, psi1.size)
    return v_east, v_north


def heading_sample(psi1: FloatArray, st: SensorSettings, rng: np.random.Generator) -> FloatArray:
    """Dual-antenna heading [rad, ENU] in [-pi, pi) from psi1 [rad]."""
    return wrap_angle(psi1 + rng.normal(0, st.heading_std, psi1.size))


def yaw_rate_sample(
    yaw_rate: FloatArray, st: SensorSettings, rng: np.random.Generator
) -> FloatArray:
    """IMU yaw rate [rad/s] with its bias and noise."""
    return yaw_rate + st.yaw_rate_bias + rng.normal(0, st.yaw_rate_std, yaw_rate.size)


def articulation_sample(
    phi: FloatArray, st: SensorSettings, rng: np.random.Generator
) -> FloatArray:
    """Articulation angle [rad] with noise."""
    return phi + rng.normal(0, st.articulation_std, phi.size)


def wheel_speed_sample(vx: FloatArray, st: SensorSettings, rng: np.random.Generator) -> FloatArray:
    """Wheel speed [m/s]: vx scaled by the wheel radius error, with noise."""
    return vx * st.wheel_speed_scale + rng.normal(0, st.wheel_speed_std, vx.size)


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
    east, north = gnss_position_sample(truth.x1[g], truth.y1[g], truth.psi1[g], st, rng)
    up = rng.normal(0, 2 * st.gnss_position_std, g.size)
    lat, lon, alt = from_local_enu(
        east, north, up, (st.origin_latitude, st.origin_longitude, st.origin_altitude)
    )
    var = st.gnss_position_std**2
    streams.append(
        SensorStream(
            "/gnss/fix", truth.t[g],
            {"latitude": np.asarray(lat), "longitude": np.asarray(lon),
             "altitude": np.asarray(alt), "position_variance": np.full(g.size, var)},
        )
    )
    v_east, v_north = gnss_velocity_sample(truth.psi1[g], truth.vx[g], truth.vy[g],
                                           truth.yaw_rate[g], st, rng)
    streams.append(SensorStream("/gnss/velocity", truth.t[g],
                                {"v_east": v_east, "v_north": v_north}))
    h = keep(_every(dt, st.gnss_rate, n))
    streams.append(SensorStream("/gnss/heading", truth.t[h],
                                {"heading": heading_sample(truth.psi1[h], st, rng)}))

    i = keep(_every(dt, st.imu_rate, n))
    streams.append(SensorStream("/imu/yaw_rate", truth.t[i],
                                {"yaw_rate": yaw_rate_sample(truth.yaw_rate[i], st, rng)}))
    a = keep(_every(dt, st.articulation_rate, n))
    streams.append(
        SensorStream(
            "/articulation", truth.t[a],
            {"angle": articulation_sample(truth.phi[a], st, rng), "rate": truth.omega[a]},
        )
    )
    w = keep(_every(dt, st.wheel_rate, n))
    streams.append(SensorStream("/wheel_speed", truth.t[w],
                                {"speed": wheel_speed_sample(truth.vx[w], st, rng)}))
    return streams


class SensorSampler:
    """The same sensors sampled online, one plant step at a time, deterministic for ``seed``.

    :meth:`sample` takes the truth at time ``t`` [s] and returns the samples now due (each
    sensor at its rate, first at ``t = 0``, lost with probability ``dropout``) by name:
    ``yaw_rate`` [rad/s], ``articulation`` [rad], ``wheel_speed`` [m/s], ``heading`` [rad],
    ``gnss_position`` (east, north) [m] and ``gnss_velocity`` (v_east, v_north) [m/s] of
    the antenna, in the local ENU frame.
    """

    _EPS = 1e-9

    def __init__(self, settings: SensorSettings, seed: int) -> None:
        self.settings = settings
        self._rng = np.random.default_rng(seed)
        st = settings
        self._period = {"gnss": 1.0 / st.gnss_rate, "imu": 1.0 / st.imu_rate,
                        "articulation": 1.0 / st.articulation_rate,
                        "wheel": 1.0 / st.wheel_rate}
        self._next = dict.fromkeys(self._period, 0.0)

    def _due(self, name: str, t: float) -> bool:
        if t + self._EPS < self._next[name]:
            return False
        self._next[name] += self._period[name]
        if self._next[name] <= t:  # a step longer than the period: no backlog
            self._next[name] = t + self._period[name]
        return True

    def _kept(self) -> bool:
        dropout = self.settings.dropout
        return dropout <= 0 or bool(self._rng.random() >= dropout)

    def sample(
        self, t: float, state: FloatArray, vy: float, yaw_rate: float
    ) -> dict[str, FloatArray]:
        """Samples due at ``t`` [s] for the kinematic ``state`` [x1, y1, psi1, phi, omega,
        vx] (SI), front-axle lateral velocity ``vy`` [m/s] and yaw rate [rad/s]."""
        st, rng = self.settings, self._rng
        x1, y1, psi1, phi, _, vx = np.asarray(state, dtype=float).reshape(6, 1)
        r = np.array([yaw_rate], dtype=float)
        out: dict[str, FloatArray] = {}
        if self._due("imu", t) and self._kept():
            out["yaw_rate"] = yaw_rate_sample(r, st, rng)
        if self._due("articulation", t) and self._kept():
            out["articulation"] = articulation_sample(phi, st, rng)
        if self._due("wheel", t) and self._kept():
            out["wheel_speed"] = wheel_speed_sample(vx, st, rng)
        if self._due("gnss", t):
            if self._kept():
                out["gnss_position"] = np.concatenate(
                    gnss_position_sample(x1, y1, psi1, st, rng))
                out["gnss_velocity"] = np.concatenate(
                    gnss_velocity_sample(psi1, vx, np.array([vy], dtype=float), r, st, rng))
            if self._kept():
                out["heading"] = heading_sample(psi1, st, rng)
        return out


def truth_stream(truth: TruthTrace, rate: float) -> SensorStream:
    """``/truth/state`` at ``rate`` [Hz]."""
    dt = float(truth.t[1] - truth.t[0]) if truth.t.size > 1 else 0.01
    k = _every(dt, rate, truth.t.size)
    names = ("x1", "y1", "psi1", "phi", "omega", "vx", "vy", "alpha", "yaw_rate")
    return SensorStream("/truth/state", truth.t[k], {nm: getattr(truth, nm)[k] for nm in names})
