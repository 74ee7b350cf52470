"""``adt serve``: the registry as an HTTP API (FastAPI on uvicorn), over the local store.

Every write goes through :class:`~adt.registry.store.LocalRegistry`, so the server keeps its
guarantees: consecutive numbers under concurrent writers, no half version after a crash.

API (JSON unless said; OpenAPI at ``/openapi.json``; Swagger UI at ``/docs`` and ReDoc at
``/redoc``, their scripts served from the installed ``fastapi-offline`` package, so they work
on a site without internet; every endpoint with its errors: ``docs/http-api.md``):

======  ===============================  =====  ==========================================
method  path                             role   does
======  ===============================  =====  ==========================================
GET     /v1/health                       -      ``{"status": "ok", "read_only": ...}``
GET     /v1/models                       read   every version, oldest first
GET     /v1/models/{ref}                 read   one version (``v3``, ``3`` or an alias)
GET     /v1/aliases                      read   alias -> version number
GET     /v1/aliases/{name}/history       read   every move of an alias (who, token, when)
GET     /v1/verify                       read   re-hash every artifact: the problems
GET     /v1/objects/{sha256}             read   artifact bytes: ETag = sha256, immutable,
                                                range requests
PUT     /v1/objects/{sha256}             write  upload bytes; kept only if they hash to it
POST    /v1/models                       write  register uploaded objects as the next version
PUT     /v1/aliases/{name}               write  move an alias (``production``: admin)
======  ===============================  =====  ==========================================

Without tokens the server is read-only and open; with tokens every call but health needs a
bearer token of a sufficient role (401: none or unknown; 403: the role does not allow it).
The endpoints are in :mod:`adt.registry.routes`, one router per job; this module makes the
app (error answers, the routers) and serves it.
"""

from __future__ import annotations

import errno
import threading
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, Response

from adt.errors import (
    AdtError,
    ArtifactNotFoundError,
    IntegrityError,
    InvalidModelError,
    InvalidNameError,
    JobNotFoundError,
    ModelNotFoundError,
    RegistryError,
    first_line,
)
from adt.registry.layout import MAX_OBJECT_BYTES, SERVED_NAME
from adt.registry.openapi import describe
from adt.registry.routes import (
    HttpError,
    aliases_router,
    health_router,
    models_router,
    objects_router,
    verify_router,
)
from adt.registry.store import LocalRegistry
from adt.registry.tokens import TokenStore

if TYPE_CHECKING:
    from adt.registry.bounds import ServerLimits

#: Where the Swagger UI and ReDoc scripts and styles are served (from ``fastapi-offline``).
DOCS_ASSETS_URL = "/docs-assets"

#: The HTTP status of each error (the first class that matches).
_STATUS: tuple[tuple[type[AdtError], int], ...] = (
    (ModelNotFoundError, 404),
    (ArtifactNotFoundError, 404),
    (JobNotFoundError, 404),
    (InvalidNameError, 422),
    (InvalidModelError, 422),
    (IntegrityError, 409),
    (RegistryError, 409),
    (AdtError, 400),
)


def _error(status: int, message: str, kind: str, headers: dict[str, str] | None = None) -> Any:
    return JSONResponse({"error": message, "type": kind}, status_code=status, headers=headers)


def _answer_errors(app: FastAPI) -> None:
    """Every error as ``{"error": one line, "type": its class}``: :class:`HttpError` with its
    status, an :class:`AdtError` by :data:`_STATUS`, a full disk 507 (other OS errors: 500)."""

    @app.exception_handler(HttpError)
    async def _http_error(request: Request, exc: HttpError) -> Response:
        result: Response = _error(exc.status, str(exc), "HttpError", exc.headers)
        return result

    @app.exception_handler(AdtError)
    async def _adt_error(request: Request, exc: AdtError) -> Response:
        status = next(code for cls, code in _STATUS if isinstance(exc, cls))
        result: Response = _error(status, first_line(exc, 1000), type(exc).__name__)
        return result

    @app.exception_handler(OSError)
    async def _disk_error(request: Request, exc: OSError) -> Response:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise exc  # not a full disk: the server's 500
        where = f"{exc.filename}: " if exc.filename else ""
        result: Response = _error(507, f"{where}{exc.strerror or exc}", "InsufficientStorage")
        return result


def create_app(
    registry: LocalRegistry,
    tokens: TokenStore | None = None,
    *,
    max_object_bytes: int = MAX_OBJECT_BYTES,
) -> FastAPI:
    """The ASGI app serving ``registry``; ``tokens`` None: read-only and open."""
    registry.display_name = SERVED_NAME
    registry.keep_readers = True  # a poll's resolution: no connection opened per request
    from fastapi_offline import FastAPIOffline

    app = FastAPIOffline(  # /docs and /redoc with their scripts from the package, no CDN
        title="adt model registry",
        version="1",
        description="Immutable model versions, audited aliases, content-addressed artifacts.",
        static_url=DOCS_ASSETS_URL,
        swagger_ui_parameters={"validatorUrl": None},  # the online validator badge: none
    )
    app.state.tokens = tokens
    _answer_errors(app)
    app.include_router(health_router(read_only=tokens is None))
    app.include_router(models_router(registry))
    app.include_router(aliases_router(registry))
    app.include_router(verify_router(registry))
    app.include_router(objects_router(registry, max_object_bytes=max_object_bytes))
    describe(app)
    return app


def bind_socket(host: str, port: int) -> Any:
    """A listening TCP socket on ``host:port`` (port 0: a free one), address reusable."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise RegistryError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(2048)
    sock.set_inheritable(True)
    return sock


def uvicorn_server(app: FastAPI, limits: ServerLimits | None = None, **options: Any) -> Any:
    """A ``uvicorn.Server`` of ``app`` (quiet, no access log unless ``options`` say) whose
    connections keep ``limits`` (default :class:`~adt.registry.bounds.ServerLimits`)."""
    import uvicorn

    from adt.registry.bounds import ServerLimits, bounded_protocol

    settings: dict[str, Any] = {"log_level": "warning", "access_log": False,
                                "timeout_keep_alive": 30, "backlog": 2048,
                                "http": bounded_protocol(limits or ServerLimits())}
    settings.update(options)
    return uvicorn.Server(uvicorn.Config(app, **settings))


class BackgroundServer:
    """``adt serve`` in a thread of this process, on 127.0.0.1 and a free port (tests,
    benchmarks): ``app``, or the registry's app of ``registry`` and ``tokens``, with
    ``limits`` and ``server_options`` (uvicorn's: ``ssl_certfile``, ``ssl_keyfile`` make it
    https). ``url`` once started; :meth:`stop` ends it."""

    def __init__(self, registry: LocalRegistry, tokens: TokenStore | None = None,
                 host: str = "127.0.0.1", *, app: FastAPI | None = None,
                 limits: ServerLimits | None = None,
                 server_options: dict[str, Any] | None = None, **app_options: Any) -> None:
        self._sock = bind_socket(host, 0)
        port = self._sock.getsockname()[1]
        scheme = "https" if (server_options or {}).get("ssl_certfile") else "http"
        self.url = f"{scheme}://{host}:{port}"
        self._server = uvicorn_server(app or create_app(registry, tokens, **app_options),
                                      limits, **(server_options or {}))
        self._thread = threading.Thread(target=self._server.run,
                                        kwargs={"sockets": [self._sock]}, daemon=True)
        self._thread.start()
        import time

        deadline = time.monotonic() + 10.0
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RegistryError("the background registry server did not start")
            time.sleep(0.005)

    def stop(self) -> None:
        """Stop serving and wait for the thread; the tokens' last uses are written."""
        self._server.should_exit = True
        self._thread.join(10.0)
        self._sock.close()
        tokens = getattr(self._server.config.app.state, "tokens", None)
        if tokens is not None:
            tokens.uses.flush()
