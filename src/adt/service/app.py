"""The served registry with the training service's routes beside its own."""

from __future__ import annotations

from fastapi import FastAPI

from adt.registry import MAX_OBJECT_BYTES, TokenStore, create_app
from adt.service.fleet_routes import rollouts_router, telemetry_router
from adt.service.routes import (
    MAX_RECORDING_BYTES,
    describe_service,
    events_router,
    jobs_router,
    recordings_router,
    sites_router,
)
from adt.service.runner import TrainingService


def create_service_app(service: TrainingService, tokens: TokenStore | None = None, *,
                       max_object_bytes: int = MAX_OBJECT_BYTES,
                       max_recording_bytes: int = MAX_RECORDING_BYTES) -> FastAPI:
    """The registry's app (:func:`adt.registry.server.create_app`) of ``service``'s registry
    with the recordings, jobs, sites, events, telemetry and rollouts routes, and a truck's
    resolve answered by the site's rollout; ``tokens`` None: read-only."""
    app = create_app(service.registry, tokens, max_object_bytes=max_object_bytes)
    app.title = "adt model registry and training service"
    app.include_router(recordings_router(service, max_bytes=max_recording_bytes))
    app.include_router(jobs_router(service))
    app.include_router(sites_router(service))
    app.include_router(events_router(service))
    app.include_router(telemetry_router(service))
    app.include_router(rollouts_router(service))
    app.state.truck_ref = service.fleet.ref_for_truck  # ?truck= on a resolve: its canary
    describe_service(app)
    return app
