"""The fleet's HTTP routes, beside the service's (same tokens, same errors):

======  ============================  ======  =============================================
method  path                          role    does
======  ============================  ======  =============================================
POST    /v1/telemetry                 report  a batch of the trucks' reports: each stored
                                              once per (truck, drive, seq), or refused
                                              with its reason (a ``truck`` token: its own
                                              truck only)
GET     /v1/telemetry/drives          read    drives' figures (``?site=&truck=&limit=``)
GET     /v1/rollouts                  read    rollouts (``?site=&state=``)
GET     /v1/rollouts/{id}             read    one rollout
POST    /v1/rollouts                  admin   put a version on a site's canary by hand
POST    /v1/rollouts/{id}/stop        admin   end it: the canary trucks go back
POST    /v1/rollouts/{id}/promote     admin   end it: site-NAME moves to the candidate now
======  ============================  ======  =============================================
"""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

import anyio
from fastapi import APIRouter, Query, Request
from pydantic import BaseModel, ConfigDict, Field

from adt.registry import (
    API_PREFIX,
    TRUCK_PATTERN,
    Admin,
    HttpError,
    Reader,
    Reporter,
    TokenEntry,
    read_body,
    read_limited,
)
from adt.service.rollouts import Rollout
from adt.service.runner import TrainingService
from adt.service.telemetry import (
    MAX_BATCH_BYTES,
    MAX_BATCH_REPORTS,
    DriveFigures,
    ReportResult,
)

SITE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_\-]{0,63}$"
_TRUCK = f"^{TRUCK_PATTERN.pattern}$"


class TelemetryReceipt(BaseModel):
    """Body of the answer to ``POST /v1/telemetry``: one result per report, in order."""

    model_config = ConfigDict(frozen=True)

    results: list[ReportResult]
    accepted: int
    duplicates: int
    refused: int


class DriveList(BaseModel):
    """Body of ``GET /v1/telemetry/drives``."""

    drives: list[DriveFigures]


class RolloutList(BaseModel):
    """Body of ``GET /v1/rollouts``."""

    rollouts: list[Rollout]


class RolloutRequest(BaseModel):
    """Body of ``POST /v1/rollouts``."""

    model_config = ConfigDict(extra="forbid", strict=True)

    site: str = Field(pattern=SITE_PATTERN)
    version: str = Field(pattern=r"^v?[1-9][0-9]{0,17}$")
    trucks: list[Annotated[str, Field(pattern=_TRUCK)]] | None = Field(None, max_length=100)
    who: str | None = Field(None, max_length=200)


class RolloutAct(BaseModel):
    """Body of ``POST /v1/rollouts/{id}/stop`` and ``.../promote`` (optional)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    who: str | None = Field(None, max_length=200)


def _batch(raw: bytes) -> list[Any]:
    """The reports of a batch body ``{"reports": [...]}`` (each validated later, alone)."""
    try:
        doc = json.loads(raw)
    except (ValueError, RecursionError):
        raise HttpError(422, "bad request body: not JSON") from None
    if not isinstance(doc, dict) or set(doc) != {"reports"} or not isinstance(
            doc["reports"], list):
        raise HttpError(422, 'bad request body: expected {"reports": [...]}')
    if not 1 <= len(doc["reports"]) <= MAX_BATCH_REPORTS:
        raise HttpError(422, f"bad request body at reports: 1 to {MAX_BATCH_REPORTS} reports "
                        f"a batch, got {len(doc['reports'])}")
    return list(doc["reports"])


def telemetry_router(service: TrainingService) -> APIRouter:
    """The trucks' telemetry in, and the drives' figures out."""
    router = APIRouter(prefix=API_PREFIX)

    @router.post("/telemetry", response_model=TelemetryReceipt)
    async def report(request: Request, entry: Reporter) -> TelemetryReceipt:
        """Store a batch of reports (each once; a bad one refused with its reason)."""
        items = _batch(await read_limited(request, MAX_BATCH_BYTES, "a telemetry batch"))
        who = None if entry is None else entry.name
        only = who if entry is not None and entry.role == "truck" else None
        results = await anyio.to_thread.run_sync(
            lambda: service.fleet.report(items, who=who, truck_only=only))
        statuses = [r.status for r in results]
        return TelemetryReceipt(results=results, accepted=statuses.count("accepted"),
                                duplicates=statuses.count("duplicate"),
                                refused=statuses.count("refused"))

    @router.get("/telemetry/drives", response_model=DriveList)
    def drives(_: Reader, site: Annotated[str | None, Query(pattern=SITE_PATTERN)] = None,
               truck: Annotated[str | None, Query(pattern=_TRUCK)] = None,
               limit: Annotated[int, Query(ge=1, le=10_000)] = 1000) -> DriveList:
        """Drives' figures (ended or not), oldest first (the newest ``limit``)."""
        return DriveList(drives=service.fleet.telemetry.drives(site=site, truck=truck,
                                                               final=None, limit=limit))

    return router


def rollouts_router(service: TrainingService) -> APIRouter:
    """The rollouts: list, show, and an admin's start, stop and promote."""
    router = APIRouter(prefix=API_PREFIX)

    @router.get("/rollouts", response_model=RolloutList)
    def rollouts(_: Reader, site: Annotated[str | None, Query(pattern=SITE_PATTERN)] = None,
                 state: Literal["active", "promoted", "rolled_back", "stopped"] | None = None,
                 limit: Annotated[int, Query(ge=1, le=10_000)] = 1000) -> RolloutList:
        """Rollouts, oldest first."""
        return RolloutList(rollouts=service.fleet.store.rollouts(site=site, state=state,
                                                                 limit=limit))

    @router.get("/rollouts/{rollout_id}", response_model=Rollout)
    def show(rollout_id: int, _: Reader) -> Rollout:
        """One rollout."""
        return service.fleet.store.rollout(rollout_id)

    @router.post("/rollouts", status_code=201, response_model=Rollout)
    async def start(request: Request, entry: Admin) -> Rollout:
        """Put a registered version on a site's canary by hand (no gate)."""
        body = await read_body(request, RolloutRequest)
        who = body.who or (entry.name if entry is not None else "admin")
        return await anyio.to_thread.run_sync(lambda: service.fleet.start(
            body.site, body.version, body.trucks, who=who, token=_name(entry)))

    def _name(entry: TokenEntry | None) -> str | None:
        """The token's name, kept in the alias history (None on an open server)."""
        return None if entry is None else entry.name

    async def _act(request: Request, entry: Any) -> str:
        """Who acts: the body's ``who`` (optional), else the token's name."""
        who = None
        if request.headers.get("content-length", "0") != "0":
            who = (await read_body(request, RolloutAct, limit=4096)).who
        return who or (entry.name if entry is not None else "admin")

    @router.post("/rollouts/{rollout_id}/stop", response_model=Rollout)
    async def stop(rollout_id: int, request: Request, entry: Admin) -> Rollout:
        """End an active rollout: its canary trucks go back to the incumbent."""
        who = await _act(request, entry)
        return await anyio.to_thread.run_sync(
            lambda: service.fleet.stop(rollout_id, who=who, token=_name(entry)))

    @router.post("/rollouts/{rollout_id}/promote", response_model=Rollout)
    async def promote(rollout_id: int, request: Request, entry: Admin) -> Rollout:
        """End an active rollout by moving site-NAME to its candidate now."""
        who = await _act(request, entry)
        return await anyio.to_thread.run_sync(
            lambda: service.fleet.promote(rollout_id, who=who, token=_name(entry)))

    return router
