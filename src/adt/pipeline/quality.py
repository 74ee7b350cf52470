"""The quality report of an ingestion run (part of a dataset's metadata)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from adt.pipeline.plausibility import Check


class FileQuality(BaseModel):
    """What reading and cleaning found in one accepted file."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    path: str
    kind: str = Field(description="'mcap' or 'can'")
    read: int = Field(ge=0, description="messages (MCAP) or frames (CAN) read")
    decoded: int = Field(ge=0, description="of those, decoded for the site")
    unknown: int = Field(ge=0, description="on channels / IDs the site or DBC does not use")
    malformed: int = Field(ge=0, description="could not be decoded")
    signal_rates_hz: dict[str, float]
    gaps: int = Field(ge=0, description="gaps longer than the threshold in required signals")
    standstills: int = Field(ge=0)
    segments: int = Field(ge=0)
    segments_dropped_short: int = Field(ge=0)
    rows: int = Field(ge=0)
    rows_dropped: int = Field(ge=0, description="grid rows trimmed at segment ends or not finite")
    ekf_steps: int = Field(ge=0)
    updates: dict[str, int]
    outliers_gated: dict[str, int]
    origin: tuple[float, float, float] | None = Field(description="ENU origin used")
    lever_arm: tuple[float, float]
    has_truth: bool
    warnings: list[str]
    checks: list[Check] = Field(
        default_factory=list, description="plausibility and cross-sensor consistency")


class Rejection(BaseModel):
    """A file that was not used, and why (one line naming the file and where)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    path: str
    reason: str
    details: dict[str, Any] = Field(
        default_factory=dict, description="the reason as data, where it has some (for "
        "missing signals: 'missing' [{quantity, source, reason}], 'topics' {topic: type})")


class QualityReport(BaseModel):
    """Per-file quality, rejections and totals."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    files: list[FileQuality]
    rejected: list[Rejection]
    rows: int
    segments: int
    outliers_gated: int
    warnings: list[str]
    status: Literal["ok", "fail"] = Field(
        "ok", description="'fail' when a plausibility check failed: training refuses it")
    reasons: list[str] = Field(default_factory=list, description="why it failed, one line each")
