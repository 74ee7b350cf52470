"""The server's routers, one job each: what each one routes, that the app is exactly their
union, and that a router mounted alone serves its job over real HTTP and nothing else."""

from __future__ import annotations

import http.client
import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import APIRouter, FastAPI

from adt.registry import LocalRegistry, ModelMetadata
from adt.registry.routes import (
    aliases_router,
    health_router,
    models_router,
    objects_router,
    verify_router,
)
from adt.registry.server import bind_socket, create_app, uvicorn_server

from .conftest import token_store


def _routes(app: FastAPI) -> set[tuple[str, str]]:
    """(method, path) of every endpoint of ``app``'s API, as its OpenAPI document lists it."""
    return {(method.upper(), path) for path, ops in app.openapi()["paths"].items()
            for method in ops}


def _alone(router: APIRouter) -> FastAPI:
    app = FastAPI()
    app.include_router(router)
    return app


def _routers(registry: LocalRegistry) -> dict[str, APIRouter]:
    return {
        "health": health_router(read_only=False),
        "models": models_router(registry),
        "aliases": aliases_router(registry),
        "verify": verify_router(registry),
        "objects": objects_router(registry, max_object_bytes=1 << 20),
    }


def test_each_router_routes_its_job_and_the_app_is_their_union(tmp_path: Path) -> None:
    registry = LocalRegistry(tmp_path / "registry")
    routed = {name: _routes(_alone(router)) for name, router in _routers(registry).items()}
    assert routed == {
        "health": {("GET", "/v1/health")},
        "models": {("GET", "/v1/models"), ("GET", "/v1/models/{ref}"), ("POST", "/v1/models")},
        "aliases": {("GET", "/v1/aliases"), ("GET", "/v1/aliases/{name}/history"),
                    ("PUT", "/v1/aliases/{name}")},
        "verify": {("GET", "/v1/verify")},
        "objects": {("GET", "/v1/objects/{digest}"), ("HEAD", "/v1/objects/{digest}"),
                    ("PUT", "/v1/objects/{digest}")},
    }
    api = _routes(create_app(registry, token_store()))
    assert api == set().union(*routed.values())
    assert sum(len(r) for r in routed.values()) == len(api)  # no endpoint in two routers


@pytest.fixture
def models_only(tmp_path: Path) -> Iterator[tuple[str, LocalRegistry]]:
    """A real server of an app with the models router alone (read-only, open)."""
    registry = LocalRegistry(tmp_path / "registry")
    app = FastAPI()
    app.state.tokens = None
    app.include_router(models_router(registry))
    sock = bind_socket("127.0.0.1", 0)
    server = uvicorn_server(app)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10.0
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline
        time.sleep(0.005)
    yield f"127.0.0.1:{sock.getsockname()[1]}", registry
    server.should_exit = True
    thread.join(10.0)
    sock.close()


def _get(address: str, path: str) -> tuple[int, bytes]:
    host, port = address.split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=10)
    try:
        conn.request("GET", path)
        response = conn.getresponse()
        return response.status, response.read()
    finally:
        conn.close()


def test_the_models_router_alone_serves_versions_and_nothing_else(
    models_only: tuple[str, LocalRegistry]
) -> None:
    address, registry = models_only
    version = registry.register({"notes.json": b"{}"},
                                ModelMetadata(method="exact", labels="truth"))
    registry.set_alias("v1", "production")
    status, body = _get(address, "/v1/models/production")
    assert status == 200 and json.loads(body)["files"] == version.files
    status, body = _get(address, "/v1/models")
    assert status == 200 and [m["number"] for m in json.loads(body)["models"]] == [1]
    for other in ("/v1/health", "/v1/aliases", "/v1/verify", f"/v1/objects/{'0' * 64}"):
        assert _get(address, other)[0] == 404, other
