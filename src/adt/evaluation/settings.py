"""How the closed loop is run and judged (a frozen pydantic model)."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field


class ClosedLoopSettings(BaseModel):
    """How the closed loop is run and judged."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    plant_dt: float = Field(0.01, gt=0, le=0.01, description="plant integration step [s]")
    log_every: int = Field(5, ge=1, le=10_000, description="record the plant every n plant steps")
    duration: float | None = Field(
        None, gt=0, le=86_400,
        description="simulated time [s]; None: one lap / the whole open track"
    )
    laps: float = Field(1.0, gt=0, le=100,
                        description="laps of a closed track when duration is None")
    diverged_lateral_error: float = Field(
        15.0, gt=0, le=1000, description="a run stops as diverged beyond this lateral error [m]"
    )
    diverged_heading_error: float = Field(
        math.radians(90.0), gt=0, le=2 * math.pi,
        description="a run stops as diverged (spun out) beyond this heading error [rad]",
    )
    safe_deceleration: float = Field(
        1.0, gt=0, le=20, description="speed-command ramp-down on a NaN state [m/s^2]"
    )
