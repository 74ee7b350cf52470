"""The served registry describes itself truthfully: every status a real probe gets is declared
for its operation, the bearer scheme and the request bodies are there (a client built from
the description registers a model), the path patterns are the server's, OPTIONS and 405
name the path's methods."""

from __future__ import annotations

import hashlib
import http.client
import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import jsonschema
import pytest

from adt.registry import LocalRegistry, ModelMetadata
from adt.registry.server import BackgroundServer

from .conftest import TOKENS, token_store


def _call(url: str, method: str, path: str, body: bytes | None = None,
          token: str | None = "admin", **headers: str) -> tuple[int, bytes, dict[str, str]]:
    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=10)
    send = dict(headers)
    if token is not None:
        send["Authorization"] = f"Bearer {TOKENS[token]}"
    try:
        conn.request(method, path, body=body, headers=send)
        r = conn.getresponse()
        return r.status, r.read(), {k.lower(): v for k, v in r.getheaders()}
    finally:
        conn.close()


def _operation(spec: dict[str, Any], method: str, path: str) -> tuple[str, dict[str, Any]]:
    """(path template, operation) of the described operation serving ``method path``."""
    for template, ops in spec["paths"].items():
        regex = "^" + re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template)) + "$"
        if re.match(regex, path) and method.lower() in ops:
            return template, ops[method.lower()]
    raise AssertionError(f"{method} {path} is not described")


@pytest.fixture
def server(tmp_path: Path, served: Callable[..., BackgroundServer]) -> BackgroundServer:
    local = LocalRegistry(tmp_path / "registry")
    local.register({"weights.bin": b"w" * 100}, ModelMetadata(method="exact", labels="truth",
                                                              git_commit=None))
    local.set_alias("v1", "production")
    return served(local, token_store(), max_object_bytes=10_000)


def test_every_status_a_probe_gets_is_declared(server: BackgroundServer) -> None:
    spec = json.loads(_call(server.url, "GET", "/openapi.json", token=None)[1])
    digest = hashlib.sha256(b"w" * 100).hexdigest()
    missing = hashlib.sha256(b"nothing").hexdigest()
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None).model_dump(mode="json")
    probes: list[tuple[int, str, str, bytes | None, str | None, dict[str, str]]] = [
        (200, "GET", "/v1/models/production", None, "truck-1", {}),
        (401, "GET", "/v1/models", None, None, {}),
        (403, "PUT", "/v1/aliases/production", b'{"ref": "v1"}', "training", {}),
        (404, "GET", "/v1/models/v9", None, "truck-1", {}),
        (422, "GET", "/v1/models/Bad!", None, "truck-1", {}),
        (404, "GET", "/v1/aliases/nowhere/history", None, "truck-1", {}),
        (409, "PUT", "/v1/aliases/staging", b'{"ref": "v1", "only_if_at": 5}', "admin", {}),
        (304, "GET", f"/v1/objects/{digest}", None, "truck-1", {"If-None-Match": f'"{digest}"'}),
        (206, "GET", f"/v1/objects/{digest}", None, "truck-1", {"Range": "bytes=0-9"}),
        (416, "GET", f"/v1/objects/{digest}", None, "truck-1", {"Range": "bytes=500-600"}),
        (404, "GET", f"/v1/objects/{missing}", None, "truck-1", {}),
        (422, "GET", "/v1/objects/xyz", None, "truck-1", {}),
        (413, "PUT", f"/v1/objects/{missing}", b"x" * 20_000, "training", {}),
        (422, "PUT", f"/v1/objects/{missing}", b"not it", "training", {}),
        (409, "POST", "/v1/models", json.dumps({"files": {"a.bin": missing},
                                                "metadata": meta}).encode(), "training", {}),
        (422, "POST", "/v1/models", b'{"files": 3}', "training", {}),
        (413, "POST", "/v1/models", b" " * (2 << 20), "training", {}),
        (404, "POST", "/v1/models", json.dumps({"files": {"w.bin": digest}, "metadata": {
            **meta, "parent_version": 7}}).encode(), "training", {}),
    ]
    ranged = spec["paths"]["/v1/objects/{digest}"]["get"]["responses"]
    assert "text/plain" in ranged["416"]["content"] and "text/plain" in ranged["400"]["content"]
    for want, method, path, body, token, headers in probes:
        status, answer, _ = _call(server.url, method, path, body, token, **headers)
        assert status == want, (method, path, status, answer)
        template, op = _operation(spec, method, path)
        assert str(status) in op["responses"], f"{method} {template} answers {status} undeclared"
        if status >= 400 and status != 416:  # 416: Starlette's, in plain text (declared)
            schema = op["responses"][str(status)]["content"]["application/json"]["schema"]
            assert schema == {"$ref": "#/components/schemas/Error"}
            assert set(json.loads(answer)) == {"error", "type"}


def test_the_bearer_scheme_and_the_bodies_are_declared(server: BackgroundServer) -> None:
    spec = json.loads(_call(server.url, "GET", "/openapi.json", token=None)[1])
    assert spec["components"]["securitySchemes"]["bearer"] == {
        "type": "http", "scheme": "bearer", "description": spec["components"][
            "securitySchemes"]["bearer"]["description"]}
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            needs = path != "/v1/health"
            assert (op.get("security") == [{"bearer": []}]) is needs, (method, path)
            if needs:
                assert {"401", "403"} <= set(op["responses"])
    upload = spec["paths"]["/v1/objects/{digest}"]["put"]["requestBody"]
    assert upload["content"]["application/octet-stream"]["schema"]["format"] == "binary"
    # a client built from the description: the register body it would send validates
    # against the declared schema and the server registers it
    register = spec["paths"]["/v1/models"]["post"]["requestBody"]["content"]["application/json"]
    digest = hashlib.sha256(b"w" * 100).hexdigest()
    body = {"files": {"weights.bin": digest},
            "metadata": {"method": "exact", "labels": "truth", "git_commit": None}}
    resolver_spec = {**register["schema"], "components": spec["components"]}
    jsonschema.validate(body, resolver_spec)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"files": {}}, resolver_spec)
    status, answer, _ = _call(server.url, "POST", "/v1/models", json.dumps(body).encode(),
                              "training")
    assert status == 201 and json.loads(answer)["number"] == 2
    alias = spec["paths"]["/v1/aliases/{name}"]["put"]["requestBody"]["content"]
    jsonschema.validate({"ref": "v2", "only_if_at": 1},
                        {**alias["application/json"]["schema"], "components": spec["components"]})


def test_the_path_patterns_are_the_servers(server: BackgroundServer) -> None:
    spec = json.loads(_call(server.url, "GET", "/openapi.json", token=None)[1])
    ref = spec["paths"]["/v1/models/{ref}"]["get"]["parameters"][0]["schema"]["pattern"]
    for value in ("v1", "1", "production", "site-north", "Bad!", "a" * 65, "-x"):
        status = _call(server.url, "GET", f"/v1/models/{value}", token="truck-1")[0]
        assert (status != 422) is bool(re.fullmatch(ref, value)), (value, status)
    digest = spec["paths"]["/v1/objects/{digest}"]["get"]["parameters"][0]["schema"]["pattern"]
    for value in ("a" * 64, "A" * 64, "a" * 63, "g" * 64):
        status = _call(server.url, "GET", f"/v1/objects/{value}", token="truck-1")[0]
        assert (status != 422) is bool(re.fullmatch(digest, value)), (value, status)


def test_options_and_405_name_every_method_of_the_path(server: BackgroundServer) -> None:
    digest = hashlib.sha256(b"w" * 100).hexdigest()
    status, _, headers = _call(server.url, "OPTIONS", f"/v1/objects/{digest}", token=None)
    assert status == 204 and headers["allow"] == "GET, HEAD, OPTIONS, PUT"
    status, body, headers = _call(server.url, "DELETE", f"/v1/objects/{digest}")
    assert status == 405 and headers["allow"] == "GET, HEAD, OPTIONS, PUT"
    assert set(json.loads(body)) == {"error", "type"}
    status, _, headers = _call(server.url, "OPTIONS", "/v1/models", token=None)
    assert status == 204 and headers["allow"] == "GET, HEAD, OPTIONS, POST"
    assert _call(server.url, "OPTIONS", "/v1/nothing-here", token=None)[0] == 404


def test_an_open_server_needs_no_token_to_read(tmp_path: Path,
                                               served: Callable[..., BackgroundServer]) -> None:
    server = served(LocalRegistry(tmp_path / "registry"))
    spec = json.loads(_call(server.url, "GET", "/openapi.json", token=None)[1])
    assert spec["paths"]["/v1/models"]["get"]["security"] == []
    assert "401" not in spec["paths"]["/v1/models"]["get"]["responses"]
    assert "403" in spec["paths"]["/v1/models"]["post"]["responses"]
    assert _call(server.url, "GET", "/v1/models", token=None)[0] == 200
    assert _call(server.url, "POST", "/v1/models", b"{}", token=None)[0] == 403
