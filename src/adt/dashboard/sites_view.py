"""The sites pages' data, from the training service: each site's aliases (``site-NAME`` and
any ``site-NAME-*``, a canary among them), policy, last gate decision with its figures,
recordings, and datasets with their quality results."""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from adt.dashboard.models_view import GateFigures, dataset_folder, gate_figures
from adt.registry import AliasMove, ModelVersion
from adt.service import Job, Recording, Rollout, SiteStatus

if TYPE_CHECKING:
    from adt.service import TrainingService

#: Most recordings, datasets and retrain jobs a site's page lists (the newest).
MAX_LISTED = 200
#: Aliases a site's model is named by start so.
SITE_PREFIX = "site-"


def site_of_alias(alias: str, sites: Iterable[str]) -> str | None:
    """The site whose alias ``alias`` is (``site-NAME`` or ``site-NAME-...``): the longest
    such NAME among ``sites``, so ``site-pit-3`` is pit-3's, not pit's; None if none."""
    best = None
    for s in sites:
        own = SITE_PREFIX + s
        if (alias == own or alias.startswith(own + "-")) and (best is None or len(s) > len(best)):
            best = s
    return best


def aliases_of_site(aliases: dict[str, int], site: str, sites: Iterable[str]
                    ) -> list[tuple[str, int]]:
    """The aliases of ``site`` and the version number of each, ``site-NAME`` first."""
    known = {*sites, site}
    mine = [(a, n) for a, n in aliases.items() if site_of_alias(a, known) == site]
    return sorted(mine, key=lambda an: (an[0] != SITE_PREFIX + site, an[0]))


@dataclass(frozen=True)
class DatasetRow:
    """A dataset a site's recordings made, with its quality results."""

    id: str
    job: int
    recording: str | None
    rows: int
    minutes: float
    quality: str | None
    reason: str | None
    warnings: list[str]
    report: dict[str, Any] | None
    """its ``metadata.json`` quality report (rows, segments, outliers gated, reasons), if
    the folder is on this server"""
    versions: list[int]
    """the versions trained on it"""


@functools.lru_cache(maxsize=4096)
def _quality_report(folder: Path) -> dict[str, Any] | None:
    """The quality report of the dataset at ``folder`` (its metadata; datasets never change,
    so read once)."""
    from adt.pipeline import METADATA_FILE, DatasetMetadata

    meta = DatasetMetadata.model_validate_json((folder / METADATA_FILE).read_bytes())
    q = meta.quality
    return {"status": q.status, "rows": q.rows, "segments": q.segments,
            "outliers_gated": q.outliers_gated, "rejected": len(q.rejected),
            "warnings": list(q.warnings), "reasons": list(q.reasons),
            "sources": [s.name for s in meta.sources]}


def dataset_rows(ingests: Sequence[Job], versions: Sequence[ModelVersion],
                 datasets_dir: Path | None) -> list[DatasetRow]:
    """The datasets of the succeeded ``ingests``, newest first, each once."""
    used: dict[str, list[int]] = {}
    for v in versions:
        for d in v.metadata.dataset_ids:
            used.setdefault(d, []).append(v.number)
    rows: dict[str, DatasetRow] = {}
    for j in sorted(ingests, key=lambda j: -j.id):
        ds = j.outputs.get("dataset")
        if j.state != "succeeded" or not isinstance(ds, str) or ds in rows:
            continue
        folder = dataset_folder(datasets_dir, ds)
        rows[ds] = DatasetRow(
            id=ds, job=j.id, recording=j.inputs.get("recording"),
            rows=int(j.outputs.get("rows", 0)), minutes=float(j.outputs.get("minutes", 0.0)),
            quality=j.outputs.get("quality"), reason=j.outputs.get("reason"),
            warnings=[str(w) for w in j.outputs.get("warnings", [])],
            report=None if folder is None else _quality_report(folder),
            versions=used.get(ds, []))
    return list(rows.values())


@dataclass(frozen=True)
class SitePage:
    """Everything a site's page shows."""

    status: SiteStatus
    aliases: list[tuple[str, int]]
    gate: GateFigures | None
    recordings: list[Recording]
    datasets: list[DatasetRow]
    retrains: list[Job]
    history: list[AliasMove]
    rollouts: list[Rollout]
    """its rollouts of a canary, newest first"""


def site_page(service: TrainingService, name: str, datasets_dir: Path | None) -> SitePage:
    """The page of site ``name`` (a ConfigError if the service knows no such site)."""
    service.check_site(name)
    status = service.site_status(name)
    registry = service.registry
    aliases = registry.aliases()
    recs = service.db.recordings(name, newest=MAX_LISTED)[::-1]
    ingests = service.db.jobs(kind="ingest", site=name, limit=MAX_LISTED * 2)
    retrains = service.db.jobs(kind="retrain", site=name, limit=20)[::-1]
    history = registry.alias_history(status.alias) if status.alias in aliases else []
    decision = status.last_decision or {}
    return SitePage(
        status=status,
        aliases=aliases_of_site(aliases, name, [name]),
        gate=gate_figures(decision.get("metrics")),
        recordings=recs,
        datasets=dataset_rows(ingests, registry.list(), datasets_dir)[:MAX_LISTED],
        retrains=retrains,
        history=history[::-1][:50],
        rollouts=service.fleet.store.rollouts(site=name, limit=10)[::-1])


def site_rows(service: TrainingService) -> list[tuple[SiteStatus, list[tuple[str, int]]]]:
    """Every site the service knows, with its aliases."""
    statuses = service.sites()
    aliases = service.registry.aliases()
    names = [s.name for s in statuses]
    return [(s, aliases_of_site(aliases, s.name, names)) for s in statuses]
