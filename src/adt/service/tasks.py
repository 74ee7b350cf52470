"""What the service's workers run: one recording's ingest, by value (picklable in, pydantic
out), on the executor seam. A site's retraining is the fleet's task
(:func:`adt.workflows.fleet.retrain_site`), which the service hands the same way."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict


class IngestTask(BaseModel):
    """One recording to ingest with its site's file."""

    model_config = ConfigDict(frozen=True)

    path: str
    """the kept file or bag folder"""
    site: str
    sites_dir: str
    datasets_dir: str


class IngestOutcome(BaseModel):
    """What one recording's ingest made: a dataset and its quality, or the reason none."""

    model_config = ConfigDict(frozen=True)

    dataset: str | None
    created: bool = False
    rows: int = 0
    minutes: float = 0.0
    """driving kept (rows over the resampling rate) [min]"""
    quality: Literal["ok", "fail"] | None = None
    reason: str | None = None
    """why no dataset, or why its quality failed"""
    warnings: list[str] = []


def ingest_recording(task: IngestTask) -> IngestOutcome:
    """Ingest ``task.path`` into ``datasets_dir/<id>`` (the id from the content, so a rerun
    finds the dataset it made); a rejected recording is an outcome with its reason."""
    from adt.pipeline import ingest, load_site

    site = load_site(task.site, Path(task.sites_dir))
    res = ingest([task.path], site, datasets_root=task.datasets_dir)
    if res.dataset is None or res.metadata is None:
        reason = res.rejected[0].reason if res.rejected else "no usable rows"
        return IngestOutcome(dataset=None, reason=reason, warnings=res.warnings[:50])
    quality = res.metadata.quality
    failed = "; ".join(quality.reasons)[:1000] or "quality checks failed"
    return IngestOutcome(
        dataset=res.id, created=res.created, rows=res.rows,
        minutes=res.rows / site.cleaning.resample_hz / 60.0, quality=quality.status,
        reason=failed if quality.status == "fail" else None,
        warnings=res.warnings[:50])
