"""Registration through a real server is checked as the local store checks it: kernel data
that does not decode, non-finite metrics, out-of-range or mistyped numbers are refused with
422 (an unknown parent with 404), never a 500, and nothing is registered or moved."""

from __future__ import annotations

import hashlib
import http.client
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import pytest

from adt.errors import InvalidModelError
from adt.registry import LocalRegistry, ModelMetadata
from adt.registry.server import BackgroundServer
from adt.sideslip.kernel_format import encode

from .conftest import TOKENS, token_store

AUTH = {"Authorization": f"Bearer {TOKENS['admin']}"}


def _kernel() -> dict[str, bytes]:
    n = 4
    rng = np.random.default_rng(0)
    arrays = {"support": rng.normal(size=(n, 3)), "weights": rng.normal(size=n),
              "mean": np.array(0.0), "length_scales": np.ones(3),
              "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
              "input_offset": np.zeros(3), "input_scale": np.ones(3), "var_neg": np.eye(n),
              "var_pos": np.zeros((0, n)), "box_min": -np.ones(3), "box_max": np.ones(3)}
    return encode(arrays, {"sideslip_lag_s": 0.3})


def _request(url: str, method: str, path: str, body: bytes | None = None
             ) -> tuple[int, dict[str, Any]]:
    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=10)
    try:
        conn.request(method, path, body=body, headers=AUTH)
        answer = conn.getresponse()
        return answer.status, json.loads(answer.read() or b"{}")
    finally:
        conn.close()


def _upload(url: str, files: dict[str, bytes]) -> dict[str, str]:
    digests = {}
    for name, data in files.items():
        digests[name] = hashlib.sha256(data).hexdigest()
        status, _ = _request(url, "PUT", f"/v1/objects/{digests[name]}", data)
        assert status == 201
    return digests


def _register_body(digests: dict[str, str], **metadata: Any) -> bytes:
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None).model_dump(mode="json")
    return json.dumps({"files": digests, "metadata": {**meta, **metadata}}).encode()


@pytest.fixture
def server(tmp_path: Path, served: Callable[..., BackgroundServer]
           ) -> tuple[BackgroundServer, LocalRegistry]:
    local = LocalRegistry(tmp_path / "registry")
    return served(local, token_store()), local


@pytest.mark.parametrize("junk", [
    {"kernel.npz": b"junk bytes", "kernel.json": b"junk"},
    {"kernel.npz": b"PK\x03\x04 not a zip", "kernel.json": b'{"format": "x"}'},
    "npz only", "json only", "broken json"])
def test_kernel_data_that_does_not_decode_is_422(
        server: tuple[BackgroundServer, LocalRegistry], junk: Any) -> None:
    srv, local = server
    good = _kernel()
    files = {
        "npz only": {"kernel.npz": good["kernel.npz"]},
        "json only": {"kernel.json": good["kernel.json"]},
        "broken json": {"kernel.npz": good["kernel.npz"], "kernel.json": b"{"},
    }.get(junk, junk) if isinstance(junk, str) else junk
    status, answer = _request(srv.url, "POST", "/v1/models", _register_body(_upload(srv.url,
                                                                                     files)))
    assert status == 422 and answer["type"] == "InvalidModelError", answer
    assert "kernel" in answer["error"] and "\n" not in answer["error"]
    assert local.list() == []
    with pytest.raises(InvalidModelError):  # the local store refuses the same bytes
        local.register(files, ModelMetadata(method="exact", labels="truth", git_commit=None))


def test_real_kernel_data_registers(server: tuple[BackgroundServer, LocalRegistry]) -> None:
    srv, local = server
    files = {**_kernel(), "notes.txt": b"anything else is not checked"}
    status, answer = _request(srv.url, "POST", "/v1/models", _register_body(_upload(srv.url,
                                                                                     files)))
    assert status == 201 and answer["name"] == "v1"
    assert local.read(local.resolve("v1"), "notes.txt") == files["notes.txt"]


def test_non_finite_metric_is_422(server: tuple[BackgroundServer, LocalRegistry]) -> None:
    srv, local = server
    digests = _upload(srv.url, {"notes.txt": b"x"})
    body = _register_body(digests, validation_metrics={"alpha_mae_deg": 1.0, "big": 7.0})
    for raw in ("1e999", "-1e999", "NaN", "Infinity"):
        status, answer = _request(srv.url, "POST", "/v1/models",
                                  body.replace(b"7.0", raw.encode()))
        assert status == 422, (raw, answer)
        assert "big" in answer["error"]
    assert local.list() == []


@pytest.mark.parametrize(("parent", "expected"), [
    (10**30, 422), (10**18, 422), (0, 422), (-1, 422), (True, 422), ("1", 422), (1.0, 422),
    (99, 404)])
def test_bad_or_unknown_parent_version(server: tuple[BackgroundServer, LocalRegistry],
                                       parent: Any, expected: int) -> None:
    srv, local = server
    local.register({"notes.txt": b"v1"},
                   ModelMetadata(method="exact", labels="truth", git_commit=None))
    digests = _upload(srv.url, {"notes.txt": b"child"})
    status, answer = _request(srv.url, "POST", "/v1/models",
                              _register_body(digests, parent_version=parent))
    assert status == expected, answer
    assert [v.name for v in local.list()] == ["v1"]
    status, answer = _request(srv.url, "POST", "/v1/models",
                              _register_body(digests, parent_version=1))
    assert status == 201 and answer["metadata"]["parent_version"] == 1


@pytest.mark.parametrize("only_if_at", [True, False, 1.0, "1", "v1", "anything", 10**30, 0])
def test_only_if_at_of_the_wrong_type_is_422(server: tuple[BackgroundServer, LocalRegistry],
                                             only_if_at: Any) -> None:
    srv, local = server
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None)
    for i in range(2):
        local.register({"notes.txt": bytes([i])}, meta)
    local.set_alias("v1", "production")
    body = json.dumps({"ref": "v2", "only_if_at": only_if_at}).encode()
    status, answer = _request(srv.url, "PUT", "/v1/aliases/production", body)
    assert status == 422, answer
    assert local.aliases() == {"production": 1}
    for fine in (1, "any"):
        status, _ = _request(srv.url, "PUT", "/v1/aliases/production",
                             json.dumps({"ref": "v2", "only_if_at": fine}).encode())
        assert status == 200
        local.set_alias("v1", "production")
