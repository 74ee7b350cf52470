"""The routers of ``adt serve``, one job each: health, model versions, aliases, artifact
objects, verification. :func:`adt.registry.server.create_app` mounts them; the API they make
is described in :mod:`adt.registry.server` and ``docs/http-api.md``.

Each router is made for one registry (``*_router(registry, ...)``); the bearer-token check is
a dependency (:data:`Reader`, :data:`Writer`) reading the app's token store
(``app.state.tokens``; None: read-only and open).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import anyio
from fastapi import APIRouter, Depends, Query, Request, Security
from fastapi.responses import FileResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, ConfigDict, Field, StrictInt, ValidationError

from adt.errors import IntegrityError
from adt.registry.layout import (
    API_PREFIX,
    MAX_VERSION,
    SHA256_PATTERN,
    TRUCK_PATTERN,
    parse_version_ref,
    validate_alias,
    validate_ref,
)
from adt.registry.metadata import AliasMove, ModelMetadata, ModelVersion
from adt.registry.objects import file_sha256, sha256_hex
from adt.registry.store import LocalRegistry
from adt.registry.tokens import PROTECTED_ALIASES, Permission, TokenEntry, TokenStore

ModelT = TypeVar("ModelT", bound=BaseModel)

#: Largest JSON request body [bytes] (metadata, alias moves).
MAX_JSON_BYTES = 1 << 20
#: Cache lifetime of artifact downloads [s] (they never change: named by their hash).
IMMUTABLE_MAX_AGE_S = 31_536_000


class RegisterRequest(BaseModel):
    """Body of ``POST /v1/models``: uploaded objects by file name, the metadata, and an
    optional request id (a retry with the same id returns the version made the first time)."""

    model_config = ConfigDict(extra="forbid")

    files: dict[str, str]
    metadata: ModelMetadata
    request_id: str | None = Field(default=None, pattern=r"^[A-Za-z0-9\-_]{8,64}$")
    who: str | None = Field(default=None, max_length=200)


class AliasRequest(BaseModel):
    """Body of ``PUT /v1/aliases/{name}``: where to point it, who, and an optional
    compare-and-swap (``only_if_at``: a version number, null for "not set yet", or "any")."""

    model_config = ConfigDict(extra="forbid")

    ref: str = Field(max_length=80)
    who: str | None = Field(default=None, max_length=200)
    only_if_at: Annotated[StrictInt, Field(ge=1, le=MAX_VERSION)] | Literal["any"] | None = "any"


class ModelList(BaseModel):
    """Body of ``GET /v1/models``."""

    models: list[ModelVersion]


class VerifyReport(BaseModel):
    """Body of ``GET /v1/verify``."""

    problems: list[str]


class ObjectReceipt(BaseModel):
    """Body of ``PUT /v1/objects/{sha256}``."""

    sha256: str
    size: int


class HttpError(Exception):
    """An error answered with ``status`` and one line."""

    def __init__(self, status: int, message: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.headers = headers or {}


# -- who may: the bearer token ----------------------------------------------------------


BEARER = HTTPBearer(auto_error=False, description="a named token (adt tokens add)")
"""The bearer scheme as OpenAPI shows it; the check itself reads the header (below)."""


def _require(role: Permission) -> Callable[..., Awaitable[TokenEntry | None]]:
    """A dependency: the token entry of the request if its role allows ``role``."""

    async def check(request: Request, _scheme: Annotated[
            HTTPAuthorizationCredentials | None, Security(BEARER)] = None) -> TokenEntry | None:
        tokens: TokenStore | None = request.app.state.tokens
        scheme, _, presented = request.headers.get("authorization", "").partition(" ")
        if tokens is None:
            if role != "read":
                raise HttpError(403, "this server is read-only (started without --tokens)")
            return None
        if scheme.lower() != "bearer" or not presented.strip():
            raise HttpError(401, "a bearer token is needed (Authorization: Bearer ...)",
                            {"WWW-Authenticate": "Bearer"})
        entry = tokens.authenticate(presented.strip())
        if entry is None:
            raise HttpError(401, "unknown token", {"WWW-Authenticate": "Bearer"})
        if entry.expired():
            raise HttpError(401, "token expired",
                            {"WWW-Authenticate": 'Bearer error="invalid_token"'})
        if not entry.may(role):
            raise HttpError(403, f"token '{entry.name}' ({entry.role}) may not {role}")
        return entry

    return check


Reader = Annotated[TokenEntry | None, Depends(_require("read"))]
Writer = Annotated[TokenEntry | None, Depends(_require("write"))]
#: A token that may report telemetry (``truck``, ``write``, ``admin``).
Reporter = Annotated[TokenEntry | None, Depends(_require("report"))]
#: An admin's token.
Admin = Annotated[TokenEntry | None, Depends(_require("admin"))]


# -- request bodies ---------------------------------------------------------------------


async def read_limited(request: Request, limit: int, what: str = "a request body") -> bytes:
    """The body of ``request``, at most ``limit`` bytes (declared or streamed): a 413 that
    names ``what`` beyond, never read whole."""
    declared = request.headers.get("content-length")
    if declared is not None and (not declared.isdigit() or int(declared) > limit):
        raise HttpError(413, f"{what} may have at most {limit} bytes")
    parts: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise HttpError(413, f"{what} may have at most {limit} bytes")
        parts.append(chunk)
    return b"".join(parts)


def _parse(cls: type[ModelT], raw: bytes) -> ModelT:
    try:
        return cls.model_validate_json(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "body"
        raise HttpError(422, f"bad request body at {where}: {err['msg']}") from None


async def read_body(request: Request, cls: type[ModelT], limit: int = MAX_JSON_BYTES) -> ModelT:
    """A JSON request body of at most ``limit`` bytes as ``cls`` (413 when larger, 422 naming
    the place when it does not fit): what every route with a body reads it with."""
    return _parse(cls, await read_limited(request, limit))


# -- the routers ------------------------------------------------------------------------


def health_router(*, read_only: bool) -> APIRouter:
    """``GET /v1/health``: liveness, no token needed."""
    router = APIRouter(prefix=API_PREFIX)

    @router.get("/health")
    def health() -> dict[str, Any]:
        """Liveness, and whether writes are possible at all."""
        return {"status": "ok", "read_only": read_only}

    return router


def models_router(registry: LocalRegistry) -> APIRouter:
    """The model versions: list, show one, register uploaded objects as the next one."""
    router = APIRouter(prefix=API_PREFIX)
    versions_json: dict[int, bytes] = {}  # versions are immutable: serialised once

    @router.get("/models", response_model=ModelList)
    def list_models(_: Reader) -> ModelList:
        """Every version, oldest first."""
        return ModelList(models=registry.list())

    @router.get("/models/{ref}", response_model=None,
                responses={200: {"model": ModelVersion, "description": "the version"}})
    def show(ref: str, request: Request, _: Reader,
             truck: Annotated[str | None, Query(pattern=f"^{TRUCK_PATTERN.pattern}$",
                                                max_length=64)] = None) -> Response:
        """The version ``ref`` names (``v3``, ``3`` or an alias); with ``truck``, the one
        that truck is to run (a training service answers a canary truck its canary). ETag
        names the version's description, so a truck's poll with ``If-None-Match`` is
        answered 304 until its version changes."""
        validate_ref(ref)
        for_truck = getattr(request.app.state, "truck_ref", None)
        if truck is not None and for_truck is not None:
            ref = for_truck(ref, truck) or ref
        number = parse_version_ref(ref)
        if number is None:
            number = registry.aliases().get(ref)
        body = None if number is None else versions_json.get(number)
        if body is None:
            version = registry.resolve(ref)
            body = versions_json[version.number] = version.model_dump_json().encode()
        return _conditional(request, body)

    @router.post("/models", status_code=201, response_model=ModelVersion)
    async def register(request: Request, entry: Writer) -> ModelVersion:
        """Register uploaded objects as the next version (every sha256 recomputed)."""
        body = _parse(RegisterRequest, await read_limited(request, MAX_JSON_BYTES))
        name = None if entry is None else entry.name
        who = body.who or name
        return await anyio.to_thread.run_sync(
            lambda: registry.register_objects(body.files, body.metadata,
                                              request_id=body.request_id, who=who, token=name))

    return router


def version_etag(body: bytes) -> str:
    """The ETag of a version's description: its sha256's first 32 hex digits, quoted."""
    return f'"{sha256_hex(body)[:32]}"'


def _conditional(request: Request, body: bytes) -> Response:
    """``body`` (a version's JSON) with its ETag, or 304 where the client has it already
    (``If-None-Match``); revalidated on every request (``Cache-Control: no-cache``)."""
    headers = {"Cache-Control": "no-cache", "ETag": version_etag(body)}
    if headers["ETag"] in request.headers.get("if-none-match", ""):
        return Response(status_code=304, headers=headers)
    return Response(body, media_type="application/json", headers=headers)


def aliases_router(registry: LocalRegistry) -> APIRouter:
    """The aliases: where each points, the history of one, moving one."""
    router = APIRouter(prefix=API_PREFIX)

    @router.get("/aliases")
    def aliases(_: Reader) -> dict[str, int]:
        """Every alias and the version number it points at."""
        return registry.aliases()

    @router.get("/aliases/{name}/history", response_model=list[AliasMove])
    def history(name: str, _: Reader) -> list[AliasMove]:
        """Every move of alias ``name``, oldest first."""
        return registry.alias_history(validate_alias(name))

    @router.put("/aliases/{name}", response_model=ModelVersion)
    async def move_alias(name: str, request: Request, entry: Writer) -> ModelVersion:
        """Point alias ``name`` at a version (``production`` needs an admin token)."""
        validate_alias(name)
        body = _parse(AliasRequest, await read_limited(request, MAX_JSON_BYTES))
        if name in PROTECTED_ALIASES and entry is not None and not entry.may("admin"):
            raise HttpError(403, f"token '{entry.name}' ({entry.role}) may not move '{name}' "
                            "(admin only)")
        token = None if entry is None else entry.name
        who = body.who or token

        def move() -> ModelVersion:
            registry.set_alias(body.ref, name, who=who, only_if_at=body.only_if_at, token=token)
            return registry.resolve(name)

        return await anyio.to_thread.run_sync(move)

    return router


def verify_router(registry: LocalRegistry) -> APIRouter:
    """``GET /v1/verify``: re-hash every artifact of every version."""
    router = APIRouter(prefix=API_PREFIX)

    @router.get("/verify", response_model=VerifyReport)
    def verify(_: Reader) -> VerifyReport:
        """Re-hash every artifact of every version."""
        return VerifyReport(problems=registry.verify())

    return router


class _ObjectResponse(FileResponse):
    """A file response in 1 MiB chunks (64 KiB chunks cost a thread hop each; each download
    holds about two chunks in memory)."""

    chunk_size = 1 << 20


class _VerifiedObjects:
    """Objects hashed once per (size, mtime, inode): a served artifact is checked before it
    goes out without re-hashing it for every download."""

    def __init__(self, registry: LocalRegistry) -> None:
        self._registry = registry
        self._ok: dict[str, tuple[int, int, int]] = {}
        self._lock = threading.Lock()

    def path(self, digest: str) -> tuple[Path, os.stat_result]:
        path = self._registry.objects.path(digest)
        try:
            st = path.stat()
        except FileNotFoundError:
            raise HttpError(404, f"no object {digest}") from None
        key = (st.st_size, st.st_mtime_ns, st.st_ino)
        with self._lock:
            if self._ok.get(digest) == key:
                return path, st
        if file_sha256(path) != digest:
            raise IntegrityError(f"object {digest} was changed on the server: sha256 mismatch")
        with self._lock:
            self._ok[digest] = key
        return path, st


def _check_digest(digest: str) -> None:
    if SHA256_PATTERN.fullmatch(digest) is None:
        raise HttpError(422, "an object is named by its sha256: 64 lower-case hex digits")


def objects_router(registry: LocalRegistry, *, max_object_bytes: int) -> APIRouter:
    """The artifact objects by sha256: download (verified, ETag, ranges) and upload (kept only
    if the bytes hash to the name; at most ``max_object_bytes``)."""
    router = APIRouter(prefix=API_PREFIX)
    verified = _VerifiedObjects(registry)

    @router.get("/objects/{digest}", response_model=None, operation_id="download_object")
    @router.head("/objects/{digest}", response_model=None, operation_id="head_object")
    def download(digest: str, request: Request, _: Reader) -> Response:
        """The bytes of one artifact; ETag is its sha256, cacheable forever, ranges served."""
        _check_digest(digest)
        path, st = verified.path(digest)
        etag = f'"{digest}"'
        headers = {"ETag": etag, "Cache-Control": f"public, max-age={IMMUTABLE_MAX_AGE_S}, "
                   "immutable"}
        if etag in request.headers.get("if-none-match", ""):
            return Response(status_code=304, headers=headers)
        return _ObjectResponse(path, stat_result=st, headers=headers,
                               media_type="application/octet-stream")

    @router.put("/objects/{digest}", status_code=201, response_model=ObjectReceipt)
    async def upload(digest: str, request: Request, _: Writer) -> ObjectReceipt:
        """Store uploaded bytes as object ``digest`` if they hash to it (else 422)."""
        _check_digest(digest)
        declared = request.headers.get("content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > max_object_bytes):
            raise HttpError(413, f"an artifact may have at most {max_object_bytes} bytes")
        if await anyio.to_thread.run_sync(registry.objects.intact, digest):
            async for _chunk in request.stream():  # drain: keeps the connection usable
                pass
            return ObjectReceipt(sha256=digest, size=registry.objects.path(digest).stat().st_size)
        pending = await anyio.to_thread.run_sync(registry.objects.begin, digest)
        try:
            async for chunk in request.stream():
                if pending.size + len(chunk) > max_object_bytes:
                    raise HttpError(413, f"an artifact may have at most {max_object_bytes} bytes")
                pending.write(chunk)
        except BaseException:
            pending.abort()
            raise
        if not await anyio.to_thread.run_sync(pending.commit):
            raise HttpError(422, f"the uploaded bytes do not hash to {digest}")
        return ObjectReceipt(sha256=digest, size=pending.size)

    return router
