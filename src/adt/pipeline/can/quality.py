"""Quality counts of CAN reading and decoding (pydantic models, for the dataset's report)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class CanFileCounts(BaseModel):
    """What a reader found in one CAN log, before any decoding."""

    model_config = ConfigDict(frozen=True)

    frames: int = Field(ge=0, description="frames read (every kind)")
    data_frames: int = Field(ge=0, description="frames that are neither error nor remote")
    error_frames: int = Field(ge=0)
    remote_frames: int = Field(ge=0)
    fd_frames: int = Field(ge=0)
    extended_frames: int = Field(ge=0, description="29-bit identifiers")
    duration_s: float = Field(ge=0.0, description="last minus first timestamp [s]")


class CanQuality(BaseModel):
    """Counts from decoding one block of frames against a DBC.

    ``frames_read = frames_decoded + frames_unknown + frames_malformed + error_frames +
    remote_frames``.
    """

    model_config = ConfigDict(frozen=True)

    frames_read: int = Field(ge=0)
    frames_decoded: int = Field(ge=0, description="data frames matched to a DBC message")
    frames_unknown: int = Field(ge=0, description="data frames whose ID/PGN the DBC lacks")
    frames_malformed: int = Field(ge=0, description="matched, but shorter than the message")
    first_malformed_frame: int | None = Field(
        default=None, description="index (0-based, in file order) of the first malformed frame"
    )
    error_frames: int = Field(ge=0)
    remote_frames: int = Field(ge=0)
    unknown_ids: dict[str, int] = Field(
        default_factory=dict, description="the 10 most frequent unknown IDs (hex) and counts"
    )
    messages: dict[str, int] = Field(
        default_factory=dict, description="decoded frames per DBC message name"
    )
    signal_samples: dict[str, int] = Field(default_factory=dict)
    signal_rates_hz: dict[str, float] = Field(
        default_factory=dict, description="samples over the signal's own time span [Hz]"
    )
    non_finite: dict[str, int] = Field(
        default_factory=dict, description="NaN/inf values per signal (float signals only)"
    )
    first_non_finite_frame: dict[str, int] = Field(default_factory=dict)
    duration_s: float = Field(ge=0.0, description="last minus first timestamp [s]")
    warnings: list[str] = Field(
        default_factory=list, description="what the reader noticed (a cut file), one line each"
    )
