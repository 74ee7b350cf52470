"""What the registry records about a model: its metadata, its version, the moves of an alias.

All three are pydantic models, stored as JSON text in the SQLite index (never pickled).
"""

from __future__ import annotations

import functools
import subprocess
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, StrictInt, computed_field, field_validator

import adt
from adt.registry.layout import MAX_VERSION, SHA256_PATTERN, validate_file_name


def utc_now() -> datetime:
    """The current time, timezone-aware, in UTC."""
    return datetime.now(UTC)


def as_utc(when: datetime) -> datetime:
    """``when`` in UTC; a naive datetime is taken to be UTC already."""
    if when.tzinfo is None:
        return when.replace(tzinfo=UTC)
    return when.astimezone(UTC)


@functools.cache
def git_commit() -> str | None:
    """The commit of the adt source tree, best effort (None when unknown).

    Runs ``git rev-parse HEAD`` in the package folder with a short timeout; an installed
    (non-git) package, a missing git or a slow file system all give None.
    """
    try:
        result = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(adt.__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=2.0,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None  # best effort by contract: no git, or it hung
    commit = result.stdout.strip()
    if result.returncode != 0 or len(commit) != 40:
        return None
    return commit


class ModelMetadata(BaseModel):
    """The facts about a trained model that make it traceable.

    Attributes
    ----------
    dataset_ids : ids of the datasets it was trained on.
    site : the site it was trained for, or None.
    method : the fitting method (``exact``, ``sparse``, ...).
    hyperparameters : name -> value (a float, a string or a list of floats).
    labels : where the training labels came from (``truth`` or ``ekf``).
    validation_metrics : metric name -> value (degrees and percent as the keys say).
    created_at : when it was made, UTC (naive datetimes are read as UTC).
    package_version : the adt version that made it.
    git_commit : the adt source commit, when known.
    parent_version : the version it retrains, if any (an integer, not a bool).
    description : what the model is for, in the words of whoever trained it.
    tags : short labels (``site-survey=2026-11``, ``candidate``), name -> value.
    extra : free-form JSON (for example a retrain comparison).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", ser_json_inf_nan="constants")

    dataset_ids: list[str] = Field(default_factory=list)
    site: str | None = None
    method: str
    hyperparameters: dict[str, float | str | list[float]] = Field(default_factory=dict)
    labels: str
    validation_metrics: dict[str, float] = Field(default_factory=dict)
    created_at: datetime = Field(default_factory=utc_now)
    package_version: str = Field(default_factory=lambda: adt.__version__)
    git_commit: str | None = Field(default_factory=git_commit)
    parent_version: StrictInt | None = Field(default=None, ge=1, le=MAX_VERSION)
    description: str = Field("", max_length=2000)
    tags: dict[str, str] = Field(default_factory=dict)
    extra: dict[str, Any] = Field(default_factory=dict)

    @field_validator("created_at")
    @classmethod
    def _created_at_utc(cls, value: datetime) -> datetime:
        return as_utc(value)


class ModelVersion(BaseModel):
    """One immutable version of a model: its number, metadata and artifact digests.

    Attributes
    ----------
    number : 1, 2, ...; :attr:`name` is ``v{number}``.
    metadata : the :class:`ModelMetadata` it was registered with.
    files : artifact file name -> sha256 (hex).
    sizes : artifact file name -> size in bytes.
    """

    model_config = ConfigDict(frozen=True)

    number: int = Field(ge=1)
    metadata: ModelMetadata
    files: dict[str, str]
    sizes: dict[str, int]

    @computed_field  # type: ignore[prop-decorator]
    @property
    def name(self) -> str:
        """The version's name, ``v{number}``."""
        return f"v{self.number}"

    @field_validator("files")
    @classmethod
    def _safe_files(cls, value: dict[str, str]) -> dict[str, str]:
        for file_name, digest in value.items():
            validate_file_name(file_name)
            if SHA256_PATTERN.fullmatch(digest) is None:
                raise ValueError(f"{file_name}: {digest!r} is not a sha256 hex digest")
        return value


class AliasMove(BaseModel):
    """One move of an alias: from which version to which, by whom, when (UTC).

    ``who`` is the actor the mover named (default: the login name, or the token's name);
    ``token`` is the name of the server token that authorised it (None for a local move).
    """

    model_config = ConfigDict(frozen=True)

    alias: str
    from_version: int | None
    to_version: int
    who: str
    at: datetime
    token: str | None = None
