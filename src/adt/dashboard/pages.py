"""The dashboard's pages (HTML, server-rendered) and the JSON its scripts poll: one router,
made for one :class:`~adt.dashboard.sources.DashboardSources`. Every page reads what the
API's routes read; none writes (admin actions are the API's, sent by the page's script)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Annotated, Any, Literal, get_args

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response

from adt.dashboard import fleet_view, jobs_view, models_view, sites_view
from adt.dashboard.models_view import MAX_FILTER, VersionFilter
from adt.dashboard.sources import DashboardSources
from adt.dashboard.templating import render
from adt.dashboard.traces import has_kernel, version_trace
from adt.errors import (
    AdtError,
    ArtifactNotFoundError,
    InvalidNameError,
    JobNotFoundError,
    ModelNotFoundError,
    first_line,
)
from adt.registry import validate_alias, validate_ref
from adt.service import EventKind, JobState

if TYPE_CHECKING:
    from adt.service import TrainingService

#: Versions on one page of the models list.
MODELS_PAGE = 100
Filter = Annotated[str, Query(max_length=MAX_FILTER)]
_NOT_FOUND = (ModelNotFoundError, ArtifactNotFoundError, JobNotFoundError)


class PageError(Exception):
    """A page that cannot be shown: its status and one line (rendered as an error page)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


class NoServiceError(PageError):
    """A page of the training service's on a server that runs none."""


@contextmanager
def _as_page_error() -> Iterator[None]:
    """adt's errors as error pages: unknown things 404, bad names 422, the rest 400."""
    try:
        yield
    except _NOT_FOUND as exc:
        raise PageError(404, first_line(exc, 500)) from None
    except InvalidNameError as exc:
        raise PageError(422, first_line(exc, 500)) from None
    except AdtError as exc:
        raise PageError(400, first_line(exc, 500)) from None


def pages_router(sources: DashboardSources) -> APIRouter:
    """The pages of ``sources``: ``/`` and ``/ui/...``."""
    router = APIRouter(include_in_schema=False)
    registry = sources.registry

    def page(request: Request, template: str, section: str, title: str, *,
             status: int = 200, **context: Any) -> HTMLResponse:
        return render(sources, request, template, section, title, status=status, **context)

    def need_service() -> TrainingService:
        if sources.service is None:
            raise NoServiceError(503, "the training service is not running on this server")
        return sources.service

    @router.get("/", response_class=HTMLResponse)
    def overview(request: Request) -> HTMLResponse:
        versions = registry.list()
        aliases = registry.aliases()
        context: dict[str, Any] = {"versions": len(versions),
                                   "newest": versions[-1] if versions else None,
                                   "aliases": sorted(aliases.items()),
                                   "counts": {}, "events": [], "running": []}
        if sources.service is not None:
            db = sources.service.db
            context.update(counts=db.job_counts(), events=db.latest_events(10),
                           running=db.jobs(state="running", limit=20)[::-1])
        return page(request, "overview.html", "overview", "Overview", **context)

    # -- models -----------------------------------------------------------------------

    @router.get("/ui/models", response_class=HTMLResponse)
    def models(request: Request, site: Filter = "", method: Filter = "", labels: Filter = "",
               alias: Filter = "", tag: Filter = "", dataset: Filter = "", q: Filter = "",
               page_no: Annotated[int, Query(alias="page", ge=1, le=10**6)] = 1
               ) -> HTMLResponse:
        flt = VersionFilter(site=site, method=method, labels=labels, alias=alias, tag=tag,
                            dataset=dataset, q=q)
        versions = registry.list()
        aliases = registry.aliases()
        rows = models_view.version_rows(versions, aliases, flt)
        shown = rows[(page_no - 1) * MODELS_PAGE: page_no * MODELS_PAGE]
        chart = {"number": [r.version.number for r in rows[::-1]],
                 "alpha_mae_deg": [r.metrics.get("alpha_mae_deg") for r in rows[::-1]]}
        return page(request, "models.html", "models", "Models", rows=shown, total=len(rows),
                    all_versions=len(versions), flt=flt,
                    facets=models_view.facets(versions, aliases), page_no=page_no,
                    pages=max(1, -(-len(rows) // MODELS_PAGE)),
                    columns=models_view.METRIC_COLUMNS, chart=chart)

    @router.get("/ui/models/{ref}", response_class=HTMLResponse)
    def version_page(request: Request, ref: str) -> HTMLResponse:
        with _as_page_error():
            version = registry.resolve(validate_ref(ref))
        versions = registry.list()
        aliases = registry.aliases()
        facts = models_view.version_facts(version, versions, aliases, sources.datasets)
        site = version.metadata.site
        targets = sorted({*aliases, "production", *([f"site-{site}"] if site else [])})
        others = [f"v{n}" for n in sorted({*aliases.values(), *(
            [version.metadata.parent_version] if version.metadata.parent_version else [])})
            if n != version.number]
        return page(request, "version.html", "models", version.name, facts=facts,
                    plot_datasets=models_view.plot_datasets([version], sources.datasets)
                    if has_kernel(version) else [],
                    aliases=aliases, targets=targets, compare_with=others)

    @router.get("/ui/compare", response_class=HTMLResponse)
    def compare(request: Request, a: Filter = "", b: Filter = "") -> HTMLResponse:
        versions = registry.list()
        if not (a and b):
            return page(request, "compare_pick.html", "models", "Compare two versions",
                        versions=versions[::-1], a=a, b=b)
        with _as_page_error():
            va, vb = registry.resolve(validate_ref(a)), registry.resolve(validate_ref(b))
        both = [va, vb] if has_kernel(va) and has_kernel(vb) else []
        return page(request, "compare.html", "models", f"{va.name} and {vb.name}",
                    a=va, b=vb, sections=models_view.compare(va, vb),
                    plot_datasets=models_view.plot_datasets(both, sources.datasets))

    # -- aliases ----------------------------------------------------------------------

    @router.get("/ui/aliases", response_class=HTMLResponse)
    def aliases_page(request: Request) -> HTMLResponse:
        rows = []
        for name, number in sorted(registry.aliases().items()):
            history = registry.alias_history(name)
            rows.append((name, number, history[-1] if history else None, len(history)))
        return page(request, "aliases.html", "aliases", "Aliases", rows=rows)

    @router.get("/ui/aliases/{name}", response_class=HTMLResponse)
    def alias_page(request: Request, name: str) -> HTMLResponse:
        with _as_page_error():
            history = registry.alias_history(validate_alias(name))
        current = registry.aliases().get(name)
        moves = []
        for move in history[::-1]:
            job = jobs_view.service_job(move.who)
            why = None
            if job is not None and sources.service is not None:
                try:
                    why = sources.service.db.job(job).outputs.get("reason")
                except JobNotFoundError:
                    why = None
            moves.append((move, job, why))
        earlier = list(dict.fromkeys(m.to_version for m in history[::-1]
                                     if m.to_version != current))
        return page(request, "alias.html", "aliases", name, name=name, current=current,
                    moves=moves, earlier=earlier[:10])

    # -- the service's: sites, jobs, events -----------------------------------------------

    @router.get("/ui/sites", response_class=HTMLResponse)
    def sites(request: Request) -> HTMLResponse:
        service = need_service()
        active = {r.site: r for r in service.fleet.store.rollouts(state="active")}
        return page(request, "sites.html", "sites", "Sites",
                    rows=sites_view.site_rows(service), active=active)

    @router.get("/ui/sites/{name}", response_class=HTMLResponse)
    def site_page(request: Request, name: str) -> HTMLResponse:
        service = need_service()
        with _as_page_error():
            got = sites_view.site_page(service, name, sources.datasets)
        return page(request, "site.html", "sites", f"Site {name}", site=got)

    @router.get("/ui/jobs", response_class=HTMLResponse)
    def jobs(request: Request, state: JobState | None = None, site: Filter = "",
             kind: Literal["ingest", "retrain"] | None = None,
             before: Annotated[int | None, Query(ge=1)] = None) -> HTMLResponse:
        service = need_service()
        got = jobs_view.job_list(service.db, state=state, site=site or None,
                                 kind=kind, before=before)
        return page(request, "jobs.html", "jobs", "Jobs", got=got, state=state or "",
                    site=site, kind=kind or "", before=before)

    @router.get("/ui/jobs/{job_id}", response_class=HTMLResponse)
    def job_page(request: Request, job_id: int) -> HTMLResponse:
        service = need_service()
        with _as_page_error():
            state = jobs_view.job_state(service.db, job_id)
        return page(request, "job.html", "jobs", f"Job {job_id}", s=state)

    @router.get("/ui/events", response_class=HTMLResponse)
    def events(request: Request, kind: Filter = "",
               before: Annotated[int | None, Query(ge=1)] = None) -> HTMLResponse:
        service = need_service()
        got, older = jobs_view.event_list(service.db, kind=kind or None, before=before)
        return page(request, "events.html", "events", "Events", events=got, older=older,
                    kind=kind, kinds=get_args(EventKind))

    @router.get("/ui/trucks", response_class=HTMLResponse)
    def trucks(request: Request, site: Filter = "") -> HTMLResponse:
        service = need_service()
        with _as_page_error():
            got = fleet_view.trucks_page(service, site)
        return page(request, "trucks.html", "trucks", f"Trucks of {site}" if site else "Trucks",
                    t=got)

    return router


def data_router(sources: DashboardSources) -> APIRouter:
    """The JSON the pages' scripts fetch: a job while it runs, a version's plot data. Open
    like the pages (read-only)."""
    router = APIRouter(prefix="/ui/data", include_in_schema=False)

    @router.get("/jobs/{job_id}")
    def job(job_id: int) -> Response:
        if sources.service is None:
            return _json_error(503, "the training service is not running")
        try:
            return JSONResponse(jobs_view.job_state(sources.service.db, job_id),
                                headers={"Cache-Control": "no-store"})
        except JobNotFoundError as exc:
            return _json_error(404, first_line(exc, 500))

    @router.get("/models/{ref}/trace")
    def trace(ref: str, dataset: Annotated[str, Query(pattern=r"^ds-[0-9a-f]{16}$")]
              ) -> Response:
        try:
            version = sources.registry.resolve(validate_ref(ref))
            folder = models_view.dataset_folder(sources.datasets, dataset)
            if folder is None:
                return _json_error(404, f"no dataset {dataset} on this server")
            return JSONResponse(version_trace(sources.registry, version, folder),
                                headers={"Cache-Control": "no-store"})
        except _NOT_FOUND as exc:
            return _json_error(404, first_line(exc, 500))
        except AdtError as exc:
            return _json_error(400, first_line(exc, 500))

    return router


def _json_error(status: int, message: str) -> Response:
    return JSONResponse({"error": message}, status_code=status,
                        headers={"Cache-Control": "no-store"})


def page_error_response(sources: DashboardSources, request: Request, exc: PageError
                        ) -> HTMLResponse:
    """The error page of ``exc`` (the service's pages: that it is not running)."""
    if isinstance(exc, NoServiceError):
        section = request.url.path.removeprefix("/ui/").split("/")[0]
        return render(sources, request, "no_service.html", section, "Service not running",
                      status=exc.status)
    return render(sources, request, "error.html", "", f"Error {exc.status}",
                  status=exc.status, message=str(exc))
