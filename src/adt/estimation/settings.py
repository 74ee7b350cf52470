"""The EKF's settings: process noise, measurement noise, gating, initial state, backend."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

InitialStd = Annotated[float, Field(gt=0, le=1e6)]
"""One initial state standard deviation (SI)."""


class EkfSettings(BaseModel):
    """Noise of the EKF: process noise spectral densities and measurement standard deviations.

    State ``[x1, y1, psi1, phi, omega, vx, alpha]`` [m, m, rad, rad, rad/s, m/s, rad]. The
    process noise is white with the given spectral densities, so ``Q = diag(q) * dt``.
    Measurement deviations include model error where the kinematic-slip model is not the
    plant (the yaw-rate relation ignores rear-axle slip).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    q_position: float = Field(1e-3, gt=0, le=1e6, description="x1, y1 [m^2/s]")
    q_psi: float = Field(1e-3, gt=0, le=1e6, description="psi1 [rad^2/s]")
    q_phi: float = Field(1e-6, gt=0, le=1e6, description="phi [rad^2/s]")
    q_omega: float = Field(0.05, gt=0, le=1e6, description="omega random walk [rad^2/s^3]")
    q_vx: float = Field(0.2, gt=0, le=1e6, description="vx random walk [m^2/s^3]")
    q_alpha: float = Field(3e-4, gt=0, le=1e6, description="alpha random walk [rad^2/s]")
    gnss_position_std: float = Field(0.02, gt=0, le=1e3, description="[m]")
    gnss_velocity_std: float = Field(0.03, gt=0, le=1e3, description="[m/s]")
    heading_std: float = Field(math.radians(0.2), gt=0, le=1e3, description="[rad]")
    yaw_rate_std: float = Field(0.3, gt=0, le=1e3, description="sensor + model error [rad/s]")
    articulation_std: float = Field(math.radians(0.1), gt=0, le=1e3, description="[rad]")
    wheel_speed_std: float = Field(0.02, gt=0, le=1e3, description="[m/s]")
    gate_probability: float = Field(
        0.9999, gt=0.5, lt=1, description="chi-square gate: innovations beyond it are outliers"
    )
    max_consecutive_outliers: int = Field(
        5, ge=0, le=10_000,
        description="after this many gated samples in a row a sensor's next sample "
        "is used anyway, so the filter cannot lock itself out"
    )
    initial_std: tuple[InitialStd, InitialStd, InitialStd, InitialStd, InitialStd, InitialStd,
                      InitialStd] = Field(
        (1.0, 1.0, 0.1, 0.05, 0.1, 0.5, 0.1), description="initial state std (SI)"
    )
    backend: Literal["fast", "filterpy", "numpy"] = Field(
        "fast",
        description="'fast': the loop compiled with numba; 'filterpy': filterpy's "
        "ExtendedKalmanFilter (same equations, about 5x slower); 'numpy': the online "
        "filter's python update over the events (the reference, slowest)",
    )
