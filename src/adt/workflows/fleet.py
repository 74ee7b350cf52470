"""A fleet's retraining on an executor (:mod:`adt.workflows.executor`): one task per site
(ingest, one task per file, is :func:`adt.pipeline.ingest` given the executor). Each task is a plain
function of serialisable inputs (paths, pydantic models) returning a serialisable result, so
``local`` and ``ray`` run the same code and give the same results; on a cluster the paths
must be visible to the workers (a shared file system) and the registry a shared folder or
an ``adt serve`` URL. What a task writes (a model version) is written by this process after
the tasks, in the order the sites were given, so version numbers do not depend on which
task finished first.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from adt.errors import AdtError, ConfigError, DatasetError, one_line
from adt.gp_training import GpSettings
from adt.workflows.executor import Executor
from adt.workflows.retrain import (
    RetrainPlan,
    RetrainResult,
    finish_retrain,
    incumbent_for,
    prepare_retrain,
)


class SiteRetrainTask(BaseModel):
    """One site's retraining, by value: everything a worker needs to run it."""

    model_config = ConfigDict(frozen=True)

    site: str
    data: list[str]
    """the site's dataset folders"""
    registry: str
    """registry folder or ``http(s)://`` URL (token: ``$ADT_REGISTRY_TOKEN``)"""
    sites_dir: str | None = None
    datasets_dir: str | None = None
    """where the incumbent's datasets are found by id (``--with-parent-data``)"""
    settings: GpSettings = GpSettings()
    from_ref: str | None = None
    with_parent_data: bool = False
    margin_pct: float = 2.0
    track: str = "haul-road"
    laps: float = 1.0
    accept_quality_warnings: bool = False
    candidate: str | None = None
    """a registered version to gate instead of training one"""


class SiteOutcome(BaseModel):
    """One site's retrain result, or why it failed (the other sites go on)."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    site: str
    result: RetrainResult | None = None
    error: str | None = None
    exception: Exception | None = Field(None, exclude=True, repr=False)
    """what the site's task raised (not in the JSON)"""


def retrain_site(task: SiteRetrainTask) -> RetrainPlan:
    """One site's training and gate (:func:`adt.workflows.retrain.prepare_retrain`), what a
    worker runs; it writes nothing (:func:`retrain_sites` registers)."""
    from adt.pipeline import load_dataset, load_site
    from adt.registry import open_registry
    from adt.tracks import load_track

    cfg = load_site(task.site, Path(task.sites_dir) if task.sites_dir else None)
    reg = open_registry(task.registry)
    data = [load_dataset(p) for p in task.data]
    parent = []
    if task.with_parent_data:
        inc = incumbent_for(reg, task.site, task.from_ref)
        if inc is not None:
            root = Path(task.datasets_dir or ".")
            parent = [load_dataset(root / ds) for ds in inc.metadata.dataset_ids]
    return prepare_retrain(
        reg, task.site, data, params=cfg.vehicle_params(), track=load_track(task.track),
        settings=task.settings, from_ref=task.from_ref, parent_data=parent,
        margin_pct=task.margin_pct, laps=task.laps,
        accept_quality_warnings=task.accept_quality_warnings, candidate=task.candidate)


def retrain_sites(tasks: Sequence[SiteRetrainTask], executor: Executor,
                  on_done: Callable[[SiteOutcome], None] | None = None) -> list[SiteOutcome]:
    """Retrain each site on ``executor``, in parallel; then, in the order of ``tasks``,
    register each site's version and move its alias (:func:`finish_retrain`), so version
    numbers follow the order the sites were given on any executor and any ``jobs``.
    Outcomes in the order of ``tasks``; ``on_done`` as each is registered."""
    from adt.registry import open_registry

    names = [t.site for t in tasks]
    if len(set(names)) != len(names):
        raise ConfigError(f"a site is named twice: {', '.join(names)}")
    plans = executor.map(retrain_site, list(tasks))
    outs = []
    for task, o in zip(tasks, plans, strict=True):
        if o.value is not None:
            try:
                out = SiteOutcome(site=task.site,
                                  result=finish_retrain(open_registry(task.registry), o.value))
            except Exception as exc:  # this site's failure (reported), the others go on
                out = SiteOutcome(site=task.site, error=one_line(exc), exception=exc)
        else:
            f = o.failure
            raised = f.error if f is not None and isinstance(f.error, Exception) else None
            out = SiteOutcome(site=task.site, error=f.reason if f else "no result",
                              exception=raised)
        outs.append(out)
        if on_done:
            on_done(out)
    return outs


def data_by_site(sites: Sequence[str], data: Sequence[str]) -> dict[str, list[str]]:
    """Assign dataset folders to sites: with one site, all of them; with several, by the site
    each dataset was ingested with (its metadata). A dataset of none of ``sites``, or a site
    without data, is a :class:`DatasetError`."""
    if not sites:
        raise ConfigError("give at least one --site")
    if len(sites) == 1:
        return {sites[0]: list(data)}
    from adt.pipeline import load_dataset

    out: dict[str, list[str]] = {s: [] for s in sites}
    for path in data:
        name = str(load_dataset(path).metadata.site.get("name", ""))
        if name not in out:
            raise DatasetError(f"{path}: ingested for site '{name}', which is none of the "
                               f"--site given ({', '.join(sites)})")
        out[name].append(path)
    empty = [s for s, d in out.items() if not d]
    if empty:
        raise DatasetError(f"no --data for site(s) {', '.join(empty)} (datasets go to the "
                           "site they were ingested with)")
    return out


def site_failure(outcomes: Sequence[SiteOutcome]) -> Exception | None:
    """What to raise when sites failed (None when none did): one site's own exception; for
    several, an :class:`AdtError` naming them (a bug's exception, not an AdtError, first)."""
    bad = [o for o in outcomes if o.error is not None]
    if not bad:
        return None
    bugs = [o.exception for o in bad
            if o.exception is not None and not isinstance(o.exception, AdtError)]
    if len(outcomes) == 1 or bugs:
        return bugs[0] if bugs else bad[0].exception or AdtError(bad[0].error)
    return AdtError(f"{len(bad)} of {len(outcomes)} sites failed; {bad[0].site}: "
                    f"{bad[0].error}", details={"sites": [o.model_dump() for o in outcomes]})
