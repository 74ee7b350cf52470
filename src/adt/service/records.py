"""What the training service keeps, as its API answers it: recordings, jobs, events, sites."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

RecordingKind = Literal["file", "rosbag2"]
RecordingState = Literal["received", "accepted", "rejected"]
JobKind = Literal["ingest", "retrain"]
JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]
#: States a job does not leave by itself.
FINAL_STATES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled"})
EventKind = Literal[
    "recording.accepted", "recording.rejected", "recording.refused", "dataset.created",
    "version.registered", "alias.moved", "job.failed", "retrain.decided", "retrain.triggered",
    "drift.detected", "site.waiting", "rollout.started", "rollout.promoted",
    "rollout.rolled_back", "rollout.stopped",
]
#: A recording's name as kept: the pushed or dropped file's or bag folder's base name.
RECORDING_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._\-]{0,199}$"

_FROZEN = ConfigDict(frozen=True, extra="forbid")


class Recording(BaseModel):
    """One recording the service holds: read-only under its sha256, with its site."""

    model_config = _FROZEN

    id: str
    """``rec-`` and the first 16 hex digits of the sha256"""
    site: str
    name: str
    kind: RecordingKind
    sha256: str
    """of the file; of a bag: over its metadata.yaml and split files (as ``adt ingest``)"""
    size: int
    """[bytes]"""
    source: Literal["push", "drop"]
    state: RecordingState
    received_at: str
    """ISO 8601, UTC"""
    who: str | None = None
    dataset: str | None = None
    """the dataset its ingest made"""
    reason: str | None = None
    """why it was rejected"""


class Job(BaseModel):
    """One unit of work, durable in the service's database."""

    model_config = _FROZEN

    id: int
    kind: JobKind
    site: str
    state: JobState
    attempts: int
    inputs: dict[str, Any]
    outputs: dict[str, Any] = Field(default_factory=dict)
    error: str | None = None
    created_at: str
    started_at: str | None = None
    finished_at: str | None = None
    who: str | None = None


class Event(BaseModel):
    """Something that happened, numbered in the order it was recorded."""

    model_config = _FROZEN

    id: int
    kind: EventKind
    at: str
    site: str | None = None
    subject: dict[str, Any] = Field(default_factory=dict)


class SiteStatus(BaseModel):
    """A site as the service sees it: its policy, its recordings, datasets and model."""

    model_config = _FROZEN

    name: str
    policy: dict[str, Any] | None
    """the site file's ``[retraining]`` table (None: retrained only when asked)"""
    recordings: int
    accepted: int
    rejected: int
    datasets: list[str]
    new_minutes: float
    """accepted driving no model of the site was trained or gated on [min]"""
    alias: str
    version: str | None
    """where ``site-NAME`` points"""
    last_decision: dict[str, Any] | None
    """the last retrain job's decision (version, promoted, reason, figures)"""
    error: str | None = None
    """why the site file could not be read"""
    fleet: dict[str, Any] | None = None
    """the trucks' telemetry on the site's model (drives, medians of the last ones), the
    last drift and the last rollout (:meth:`adt.service.fleet.FleetControl.site_fleet`)"""
