"""The dashboard put on a server's app: its pages and data routes, its static files (from
this package: nothing from a CDN), its error pages."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI, Request
from fastapi.responses import Response
from fastapi.staticfiles import StaticFiles

from adt.dashboard.pages import PageError, data_router, page_error_response, pages_router
from adt.dashboard.sources import DashboardSources
from adt.dashboard.templating import STATIC_URL
from adt.registry import LocalRegistry, TokenStore

if TYPE_CHECKING:
    from adt.service import TrainingService

STATIC_DIR = Path(__file__).resolve().parent / "static"


def mount_dashboard(app: FastAPI, sources: DashboardSources) -> FastAPI:
    """Add the dashboard of ``sources`` to ``app`` (a registry's or a service's app):
    ``/``, ``/ui/...`` and ``/ui/static``. Returns ``app``."""

    @app.exception_handler(PageError)
    async def _page_error(request: Request, exc: PageError) -> Response:
        return page_error_response(sources, request, exc)

    app.include_router(pages_router(sources))
    app.include_router(data_router(sources))
    app.mount(STATIC_URL, StaticFiles(directory=STATIC_DIR), name="dashboard-static")
    return app


def dashboard_app(registry: LocalRegistry, tokens: TokenStore | None = None, *,
                  service: TrainingService | None = None, datasets: Path | None = None,
                  **app_options: Any) -> FastAPI:
    """The app ``adt serve`` runs, with the dashboard: the registry's
    (:func:`adt.registry.server.create_app`), or with ``service`` the training service's
    (:func:`adt.service.app.create_service_app`, on the service's registry)."""
    if service is None:
        from adt.registry import create_app

        app = create_app(registry, tokens, **app_options)
    else:
        from adt.service import create_service_app

        app = create_service_app(service, tokens, **app_options)
    sources = DashboardSources(registry=service.registry if service else registry,
                               service=service, datasets=datasets, read_only=tokens is None)
    return mount_dashboard(app, sources)
