"""What ``adt serve`` says about itself: its OpenAPI description, OPTIONS and 405 answers.

FastAPI derives the description from the routes' signatures, which do not show what the
routes do by hand: they read their bodies themselves (to bound them), check names against
patterns, and answer errors as ``{"error": one line, "type": ...}``. :func:`describe` makes
the description say so, for every route of the app, those mounted after it included (the
description is made at its first request):

- the bearer scheme, and 401 and 403 on every operation that needs a token (FastAPI lists
  the token's dependency, :data:`adt.registry.routes.BEARER`, as its security);
- the request body of each route that reads one (:data:`BODIES`, and an app's own in
  ``app.state.request_bodies``), and 413 with it;
- the statuses each operation answers beyond those (:data:`STATUSES`, and
  ``app.state.statuses``), every error with the one error schema; the connection bounds'
  statuses (408, 414, 431, 503) on every operation;
- the patterns of path parameters (:data:`PATTERNS`, and ``app.state.path_patterns``);

OPTIONS on a described path is answered 204 with ``Allow`` (every method of the path), and a
method a path does not have 405 with the same ``Allow``.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException

from adt.registry.layout import ALIAS_PATTERN, SHA256_PATTERN, VERSION_PATTERN
from adt.registry.routes import AliasRequest, RegisterRequest

ERROR_SCHEMA = {
    "type": "object", "title": "Error", "required": ["error", "type"],
    "properties": {"error": {"type": "string", "description": "what went wrong, one line"},
                   "type": {"type": "string", "description": "the error's class"}},
}

_ALIAS = f"^{ALIAS_PATTERN.pattern}$"
_DIGEST = f"^{SHA256_PATTERN.pattern}$"
#: Path parameters by (path, name): the pattern a value must match (else 422); an app adds
#: those of its own routes to ``app.state.path_patterns``.
PATTERNS: dict[tuple[str, str], str] = {
    ("/v1/models/{ref}", "ref"): f"^(?:{VERSION_PATTERN.pattern}|{ALIAS_PATTERN.pattern})$",
    ("/v1/aliases/{name}", "name"): _ALIAS,
    ("/v1/aliases/{name}/history", "name"): _ALIAS,
    ("/v1/objects/{digest}", "digest"): _DIGEST,
}

Body = type[BaseModel] | str
"""A request body: a pydantic model (JSON) or "binary" (the raw bytes)."""

#: The request bodies the registry's routes read themselves, by (method, path); an app adds
#: those of its own routes to ``app.state.request_bodies``.
BODIES: dict[tuple[str, str], Body] = {
    ("post", "/v1/models"): RegisterRequest,
    ("put", "/v1/aliases/{name}"): AliasRequest,
    ("put", "/v1/objects/{digest}"): "binary",
}

#: Statuses an operation answers beyond 200/201, 401/403 (a token) and 413 (a body), with
#: why; an app adds those of its own routes to ``app.state.statuses``.
STATUSES: dict[tuple[str, str], dict[int, str]] = {
    ("get", "/v1/models/{ref}"): {304: "If-None-Match: the client has this description",
                                  404: "no such version or alias",
                                  422: "ref is neither a version nor an alias"},
    ("post", "/v1/models"): {
        404: "the parent version does not exist",
        409: "an object was not uploaded or does not match its sha256, or the request id "
             "was used for another registration",
        422: "the body or the kernel data is invalid (every field checked as the local "
             "store checks it)",
        507: "the server's disk is full"},
    ("get", "/v1/aliases/{name}/history"): {404: "the alias was never set",
                                            422: "name is no alias"},
    ("put", "/v1/aliases/{name}"): {
        403: "production needs an admin token", 404: "no such version",
        409: "only_if_at: the alias moved meanwhile", 422: "name is no alias, or a bad body"},
    ("get", "/v1/objects/{digest}"): {
        206: "a range of the bytes", 304: "If-None-Match: the client has these bytes",
        404: "no such object", 409: "the stored object no longer matches its sha256",
        422: "digest is not a sha256"},
    ("head", "/v1/objects/{digest}"): {
        304: "If-None-Match: the client has these bytes", 404: "no such object",
        409: "the stored object no longer matches its sha256", 422: "digest is not a sha256"},
    ("put", "/v1/objects/{digest}"): {
        422: "digest is not a sha256, or the bytes do not hash to it",
        507: "the server's disk is full"},
}

#: Statuses answered in plain text (Starlette's range handling), not the error object.
PLAIN_STATUSES: dict[tuple[str, str], dict[int, str]] = {
    ("get", "/v1/objects/{digest}"): {400: "a malformed Range header",
                                      416: "the range lies outside the object"},
}

#: What the connection's bounds answer (adt.registry.bounds), on every operation.
BOUND_STATUSES: dict[int, str] = {
    408: "the headers or a pause in the body took too long (then the connection is closed)",
    414: "the request line is too long", 431: "too many or too large headers",
    503: "too many connections at once",
}
#: Paths beside the API (served, not described).
OTHER_PATHS = {"/openapi.json": ("GET", "HEAD"), "/docs": ("GET",), "/redoc": ("GET",)}


def _error_response(why: str) -> dict[str, Any]:
    return {"description": why,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}


def _body_object(schema: Body, components: dict[str, Any]) -> dict[str, Any]:
    if schema == "binary":
        return {"required": True, "content": {"application/octet-stream": {
            "schema": {"type": "string", "format": "binary"}}}}
    assert not isinstance(schema, str)
    full = schema.model_json_schema(ref_template="#/components/schemas/{model}")
    components.update(full.pop("$defs", {}))
    components[schema.__name__] = full
    return {"required": True, "content": {"application/json": {
        "schema": {"$ref": f"#/components/schemas/{schema.__name__}"}}}}


def _describe_operation(app: FastAPI, method: str, path: str, op: dict[str, Any],
                        schemas: dict[str, Any]) -> None:
    responses: dict[str, Any] = op.setdefault("responses", {})
    statuses = dict(app.state.statuses.get((method, path), {}))
    if op.get("security") and app.state.tokens is None:  # read-only and open
        op["security"] = []
        if method not in ("get", "head"):
            statuses[403] = "this server is read-only (started without tokens)"
    elif op.get("security"):
        op["security"] = [{"bearer": []}]
        statuses.setdefault(401, "no bearer token, or an unknown or expired one")
        statuses.setdefault(403, "the token's role does not allow this")
    declared = app.state.request_bodies.get((method, path))
    if declared is not None:
        op["requestBody"] = _body_object(declared, schemas)
        statuses.setdefault(413, "the body is larger than this route accepts")
    if "422" in responses:  # FastAPI's parameter checks: answered in the one error shape
        statuses.setdefault(422, "a parameter does not fit")
    statuses.update(BOUND_STATUSES)
    for status, why in sorted(statuses.items()):
        if status < 400:
            responses[str(status)] = {"description": why}
        else:
            responses[str(status)] = _error_response(why)
    for status, why in PLAIN_STATUSES.get((method, path), {}).items():
        responses[str(status)] = {"description": why,
                                  "content": {"text/plain": {"schema": {"type": "string"}}}}
    for param in op.get("parameters", []):
        pattern = app.state.path_patterns.get((path, param.get("name", "")))
        if param.get("in") == "path" and pattern is not None:
            param["schema"] = {**param.get("schema", {}), "pattern": pattern}


def openapi_document(app: FastAPI) -> dict[str, Any]:
    """The app's OpenAPI description, as :func:`describe` makes it truthful."""
    spec = get_openapi(title=app.title, version=app.version, description=app.description,
                       routes=app.routes)
    components = spec.setdefault("components", {})
    schemas = components.setdefault("schemas", {})
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    schemas["Error"] = ERROR_SCHEMA
    components.pop("securitySchemes", None)
    components["securitySchemes"] = {"bearer": {
        "type": "http", "scheme": "bearer",
        "description": "a named token of the server's tokens file (adt tokens add)"}}
    for path, ops in spec.get("paths", {}).items():
        for method, op in ops.items():
            _describe_operation(app, method, path, op, schemas)
    return spec


def _allowed(app: FastAPI, path: str) -> list[str] | None:
    """The methods of ``path`` (OPTIONS included), or None where no route serves it."""
    table: list[tuple[re.Pattern[str], list[str]]] | None = getattr(
        app.state, "allow_table", None)
    if table is None:
        table = []
        paths = {p: tuple(m.upper() for m in ops) for p, ops in app.openapi()["paths"].items()}
        for p, methods in {**paths, **OTHER_PATHS}.items():
            regex = re.compile("^" + re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(p)) + "$")
            table.append((regex, sorted({*methods, *(("HEAD",) if "GET" in methods else ()),
                                         "OPTIONS"})))
        app.state.allow_table = table
    found = [m for regex, methods in table if regex.match(path) for m in methods]
    return sorted(set(found)) if found else None


def describe(app: FastAPI) -> None:
    """Make ``app``'s OpenAPI description truthful, answer OPTIONS, and give 405 the right
    ``Allow`` header; errors of FastAPI's own parameter checks in the one error shape."""

    app.state.request_bodies = dict(BODIES)
    app.state.statuses = {k: dict(v) for k, v in STATUSES.items()}
    app.state.path_patterns = dict(PATTERNS)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = openapi_document(app)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    @app.middleware("http")
    async def _options(request: Request, call_next: Any) -> Response:
        if request.method != "OPTIONS":
            result: Response = await call_next(request)
            return result
        allowed = _allowed(app, request.url.path)
        if allowed is None:
            return JSONResponse({"error": f"no such path {request.url.path}",
                                 "type": "HttpError"}, status_code=404)
        return Response(status_code=204, headers={"Allow": ", ".join(allowed)})

    @app.exception_handler(StarletteHTTPException)
    async def _http_exception(request: Request, exc: StarletteHTTPException) -> Response:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(_allowed(app, request.url.path) or [])
        return JSONResponse({"error": str(exc.detail), "type": "HttpError"},
                            status_code=exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> Response:
        err = exc.errors()[0] if exc.errors() else {"loc": (), "msg": "invalid request"}
        where = ".".join(str(p) for p in err.get("loc", ())) or "request"
        return JSONResponse({"error": f"bad request at {where}: {err.get('msg')}",
                             "type": "RequestValidationError"}, status_code=422)
