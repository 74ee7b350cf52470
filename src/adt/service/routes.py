"""The training service's HTTP routes, beside the registry's (same tokens, same errors):

======  ==============================  =====  ==========================================
method  path                            role   does
======  ==============================  =====  ==========================================
PUT     /v1/recordings                  write  upload a recording (``?site=&name=&sha256=
                                               &kind=file|rosbag2``; a bag as a tar of its
                                               folder): 201 new, 200 held already
GET     /v1/recordings                  read   every recording (``?site=``)
GET     /v1/recordings/{id}             read   one recording
GET     /v1/jobs                        read   jobs (``?state=&site=&kind=&limit=``)
POST    /v1/jobs                        write  submit a job: ``{"kind": "retrain", "site"}``
GET     /v1/jobs/{id}                   read   one job
GET     /v1/jobs/{id}/log               read   its log lines
POST    /v1/jobs/{id}/cancel            write  cancel a queued or running job
POST    /v1/jobs/{id}/retry             write  queue a failed or cancelled job again
GET     /v1/sites                       read   every site: policy, recordings, model
GET     /v1/sites/{name}                read   one site
GET     /v1/events                      read   events after ``?since=`` (``&limit=``)
======  ==============================  =====  ==========================================
"""

from __future__ import annotations

import asyncio
from typing import Annotated, Literal

import anyio
from fastapi import APIRouter, FastAPI, Query, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.requests import ClientDisconnect

from adt.errors import AdtError, IntegrityError, JobNotFoundError, one_line
from adt.registry import (
    API_PREFIX,
    SHA256_PATTERN,
    HttpError,
    Reader,
    TokenEntry,
    Writer,
    read_body,
)
from adt.service.recordings import PendingRecording
from adt.service.records import (
    RECORDING_NAME_PATTERN,
    Event,
    Job,
    JobState,
    Recording,
    SiteStatus,
)
from adt.service.runner import TrainingService

#: Largest recording upload by default [bytes] (a day's bag of one truck fits).
MAX_RECORDING_BYTES = 64 << 30
#: Bytes of an upload gathered before they are written and hashed in a worker thread (a
#: thread hop per received chunk, often 64 KiB, halves the throughput).
WRITE_BATCH_BYTES = 4 << 20
SITE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_\-]{0,63}$"


class RecordingReceipt(BaseModel):
    """Body of ``PUT /v1/recordings``: the recording and whether it is new."""

    model_config = ConfigDict(frozen=True)

    recording: Recording
    created: bool
    job: int | None = None
    """its ingest job (new recordings)"""


class SubmitRequest(BaseModel):
    """Body of ``POST /v1/jobs``."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["retrain"]
    site: str = Field(pattern=SITE_PATTERN)
    who: str | None = Field(None, max_length=200)


class JobList(BaseModel):
    """Body of ``GET /v1/jobs``."""

    jobs: list[Job]


class JobLog(BaseModel):
    """Body of ``GET /v1/jobs/{id}/log``."""

    lines: list[str]


class EventList(BaseModel):
    """Body of ``GET /v1/events``: the events and the id to ask ``since`` next."""

    events: list[Event]
    last: int


async def _receive(request: Request, pending: PendingRecording, max_bytes: int,
                   name: str) -> None:
    """The request's body into ``pending``, in batches of :data:`WRITE_BATCH_BYTES` written
    and hashed in a worker thread while the next batch is received (one write in flight: at
    most two batches held); 413 past ``max_bytes``, 400 when the client goes away (``name``
    in the message). Every write has ended when it returns or raises."""
    loop = asyncio.get_running_loop()
    writing: asyncio.Future[None] | None = None
    batch: list[bytes] = []
    held = received = 0
    try:
        async for chunk in request.stream():
            received += len(chunk)
            if received > max_bytes:
                raise HttpError(413, f"a recording may have at most {max_bytes} bytes")
            batch.append(chunk)
            held += len(chunk)
            if held >= WRITE_BATCH_BYTES:
                if writing is not None:
                    await writing
                writing = loop.run_in_executor(None, pending.write, b"".join(batch))
                batch, held = [], 0
        if writing is not None:
            await writing
            writing = None
        if batch:
            await anyio.to_thread.run_sync(pending.write, b"".join(batch))
    except ClientDisconnect:
        raise HttpError(400, f"{name}: the upload was cut after {received} bytes (nothing "
                        "kept)") from None
    finally:
        if writing is not None:  # a refusal or a cut connection: the write in flight ends first
            await asyncio.wait([writing])


def recordings_router(service: TrainingService, *, max_bytes: int) -> APIRouter:
    """Recordings in (streamed to disk, checked against their sha256) and listed."""
    router = APIRouter(prefix=API_PREFIX)

    @router.put("/recordings", status_code=201, response_model=RecordingReceipt,
                responses={200: {"model": RecordingReceipt, "description": "held already"}})
    async def upload(
        request: Request, entry: Reader,
        site: Annotated[str, Query(pattern=SITE_PATTERN)],
        name: Annotated[str, Query(pattern=RECORDING_NAME_PATTERN)],
        sha256: Annotated[str, Query(pattern=SHA256_PATTERN.pattern)],
        kind: Literal["file", "rosbag2"] = "file",
    ) -> JSONResponse:
        """Store a recording if its bytes hash to ``sha256`` and queue its ingest."""
        who = None if entry is None else entry.name
        try:
            if request.app.state.tokens is None:
                raise HttpError(403, "this server is read-only (started without --tokens)")
            if entry is not None and not entry.may("write"):  # known, so the refusal is kept
                raise HttpError(403, f"token '{entry.name}' ({entry.role}) may not write")
            service.check_site(site)
            declared = request.headers.get("content-length")
            if declared is not None and (not declared.isdigit() or int(declared) > max_bytes):
                raise HttpError(413, f"a recording may have at most {max_bytes} bytes")
            held = service.held(sha256)
            if held is not None:
                if held.site != site:
                    raise HttpError(409, f"{name}: held already as {held.id} for site "
                                    f"'{held.site}'")
                async for _chunk in request.stream():  # drain: keeps the connection usable
                    pass
                return JSONResponse(RecordingReceipt(recording=held, created=False)
                                    .model_dump(mode="json"), status_code=200)
            pending = await anyio.to_thread.run_sync(
                lambda: service.store.begin(name, kind, sha256, max_bytes))
            try:
                await _receive(request, pending, max_bytes, name)
                try:
                    path, size = await anyio.to_thread.run_sync(pending.commit)
                except IntegrityError as exc:
                    raise HttpError(422, str(exc)) from None
            finally:
                pending.abort()
            rec, created = await anyio.to_thread.run_sync(lambda: service.keep(
                path, site=site, name=name, kind=kind, sha256=sha256, size=size,
                source="push", who=who))
        except (HttpError, AdtError, OSError) as exc:
            reason = str(exc) if isinstance(exc, HttpError) else one_line(exc)
            service.record_event("recording.refused", site,
                                 {"name": name, "sha256": sha256, "reason": reason, "who": who})
            raise
        job = next((j.id for j in service.db.jobs(kind="ingest", site=site, limit=50)
                    if j.inputs.get("recording") == rec.id), None)
        return JSONResponse(RecordingReceipt(recording=rec, created=created, job=job)
                            .model_dump(mode="json"), status_code=201 if created else 200)

    @router.get("/recordings", response_model=list[Recording])
    def list_recordings(_: Reader, site: Annotated[str | None, Query(
            pattern=SITE_PATTERN)] = None) -> list[Recording]:
        """Every recording (of ``site``), in the order received."""
        return service.db.recordings(site)

    @router.get("/recordings/{rec_id}", response_model=Recording)
    def show_recording(rec_id: str, _: Reader) -> Recording:
        """One recording."""
        got = service.db.recording(rec_id)
        if got is None:
            raise JobNotFoundError(f"no recording {rec_id}")
        return got

    return router


def jobs_router(service: TrainingService) -> APIRouter:
    """The jobs: list, show, log, submit, cancel, retry."""
    router = APIRouter(prefix=API_PREFIX)

    @router.get("/jobs", response_model=JobList)
    def list_jobs(_: Reader, state: JobState | None = None,
                  site: Annotated[str | None, Query(pattern=SITE_PATTERN)] = None,
                  kind: Literal["ingest", "retrain"] | None = None,
                  limit: Annotated[int, Query(ge=1, le=10_000)] = 1000) -> JobList:
        """Jobs, oldest first (the newest ``limit``)."""
        return JobList(jobs=service.db.jobs(state=state, site=site, kind=kind, limit=limit))

    @router.post("/jobs", status_code=201, response_model=Job)
    async def submit(request: Request, entry: Writer) -> Job:
        """Queue a retrain of a site on its accepted recordings."""
        body = await read_body(request, SubmitRequest)
        who = body.who or (None if entry is None else entry.name)
        return await anyio.to_thread.run_sync(
            lambda: service.submit_retrain(body.site, who=who))

    @router.get("/jobs/{job_id}", response_model=Job)
    def show(job_id: int, _: Reader) -> Job:
        """One job."""
        return service.db.job(job_id)

    @router.get("/jobs/{job_id}/log", response_model=JobLog)
    def logs(job_id: int, _: Reader) -> JobLog:
        """A job's log lines."""
        return JobLog(lines=service.db.logs(job_id))

    @router.post("/jobs/{job_id}/cancel", response_model=Job)
    def cancel(job_id: int, entry: Writer) -> Job:
        """Cancel a queued or running job (the job's log names the token)."""
        job = service.db.cancel(job_id)
        service.db.log(job_id, f"cancelled by {_token_name(entry)}")
        return job

    @router.post("/jobs/{job_id}/retry", response_model=Job)
    def retry(job_id: int, entry: Writer) -> Job:
        """Queue a failed or cancelled job again (the job's log names the token)."""
        job = service.db.retry(job_id)
        service.db.log(job_id, f"queued again by {_token_name(entry)}")
        service.wake()
        return job

    return router


def _token_name(entry: TokenEntry | None) -> str:
    return "a request without a token" if entry is None else f"token '{entry.name}'"


def sites_router(service: TrainingService) -> APIRouter:
    """The sites as the service sees them."""
    router = APIRouter(prefix=API_PREFIX)

    @router.get("/sites", response_model=list[SiteStatus])
    def sites(_: Reader) -> list[SiteStatus]:
        """Every site."""
        return service.sites()

    @router.get("/sites/{name}", response_model=SiteStatus)
    def site(name: str, _: Reader) -> SiteStatus:
        """One site."""
        service.check_site(name)
        return service.site_status(name)

    return router


def events_router(service: TrainingService) -> APIRouter:
    """``GET /v1/events``: for clients that poll."""
    router = APIRouter(prefix=API_PREFIX)

    @router.get("/events", response_model=EventList)
    def events(_: Reader, since: Annotated[int, Query(ge=0)] = 0,
               limit: Annotated[int, Query(ge=1, le=10_000)] = 1000) -> EventList:
        """Events numbered above ``since``, oldest first."""
        got = service.db.events_since(since, limit)
        return EventList(events=got, last=got[-1].id if got else since)

    return router


def describe_service(app: FastAPI) -> None:
    """What the service's routes answer beyond their signatures, for the app's OpenAPI
    description (:mod:`adt.registry.openapi`): the bodies they read themselves, their
    statuses, their path parameters' patterns."""
    app.state.request_bodies.update({("put", "/v1/recordings"): "binary",
                                     ("post", "/v1/jobs"): SubmitRequest})
    bad = "a setting, site or parameter is invalid"
    app.state.statuses.update({
        ("put", "/v1/recordings"): {
            200: "held already", 400: "the upload was cut, or an unknown site",
            409: "held already for another site", 422: "the bytes do not hash to sha256",
            507: "the server's disk is full"},
        ("get", "/v1/recordings/{rec_id}"): {404: "no such recording"},
        ("post", "/v1/jobs"): {400: bad, 422: "a bad body"},
        ("get", "/v1/jobs/{job_id}"): {404: "no such job"},
        ("get", "/v1/jobs/{job_id}/log"): {404: "no such job"},
        ("post", "/v1/jobs/{job_id}/cancel"): {404: "no such job"},
        ("post", "/v1/jobs/{job_id}/retry"): {404: "no such job",
                                              400: "the job is neither failed nor cancelled"},
        ("get", "/v1/sites/{name}"): {400: "no such site"},
    })
    app.state.path_patterns.update({("/v1/sites/{name}", "name"): SITE_PATTERN})
