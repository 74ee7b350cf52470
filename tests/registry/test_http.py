"""The served registry: tokens and roles, the download contract (ETag, ranges), bounds on
requests, and a server killed with SIGKILL in the middle of an upload."""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import signal
import socket
import sqlite3
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest

import cli_runner
from adt.registry import (
    PAUSE_ENV,
    HttpRegistry,
    LocalRegistry,
    ModelMetadata,
    ModelVersion,
    RegistryAccessError,
    RegistryUnreachableError,
)
from adt.registry.server import BackgroundServer
from adt.registry.tokens import add_token, load_tokens

from .conftest import TOKENS, token_store

FILES = {"weights.bin": b"weights " * 100, "notes.json": b'{"format": 1}'}


def _meta() -> ModelMetadata:
    return ModelMetadata(method="exact", labels="truth", git_commit=None)


def _raw(url: str, method: str, path: str, body: bytes | None = None,
         headers: dict[str, str] | None = None) -> tuple[int, bytes, dict[str, str]]:
    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=10)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        response = conn.getresponse()
        return response.status, response.read(), {k.lower(): v for k, v in response.getheaders()}
    finally:
        conn.close()


@pytest.fixture
def secured(tmp_path: Path, served: Callable[..., BackgroundServer]
            ) -> tuple[BackgroundServer, LocalRegistry]:
    local = LocalRegistry(tmp_path / "registry")
    local.register(FILES, _meta())
    return served(local, token_store()), local


def test_roles(secured: tuple[BackgroundServer, LocalRegistry]) -> None:
    server, local = secured
    truck = HttpRegistry(server.url, token=TOKENS["truck-1"])
    training = HttpRegistry(server.url, token=TOKENS["training"])
    admin = HttpRegistry(server.url, token=TOKENS["admin"])
    assert truck.resolve("v1").files == local.resolve("v1").files
    with pytest.raises(RegistryAccessError, match="may not write"):
        truck.register({"a.bin": b"a"}, _meta())
    with pytest.raises(RegistryAccessError, match="may not write"):
        truck.set_alias("v1", "site-north")
    v2 = training.register({"weights.bin": b"two"}, _meta())
    assert v2.number == 2 and local.registered_by(local.resolve("v2")) == ("training", "training")
    training.set_alias("v2", "site-north")
    with pytest.raises(RegistryAccessError, match="admin only"):
        training.set_alias("v2", "production")
    assert local.aliases() == {"site-north": 2}
    admin.set_alias("v2", "production", who="alice")
    [move] = truck.alias_history("production")
    assert (move.who, move.token, move.to_version) == ("alice", "admin", 2)
    assert [m.token for m in local.alias_history("site-north")] == ["training"]


@pytest.mark.parametrize("token", [None, "not-a-token"])
def test_missing_or_wrong_token_is_401(secured: tuple[BackgroundServer, LocalRegistry],
                                       token: str | None) -> None:
    server, local = secured
    with pytest.raises(RegistryAccessError):
        HttpRegistry(server.url, token=token).list()
    status, _, headers = _raw(server.url, "PUT", "/v1/aliases/production",
                                 json.dumps({"ref": "v1"}).encode(),
                                 {} if token is None else {"Authorization": f"Bearer {token}"})
    assert status == 401 and headers["www-authenticate"] == "Bearer"
    assert local.aliases() == {}


def test_without_tokens_read_only_and_open(tmp_path: Path,
                                           served: Callable[..., BackgroundServer]) -> None:
    local = LocalRegistry(tmp_path / "registry")
    local.register(FILES, _meta())
    server = served(local)
    client = HttpRegistry(server.url)
    assert [v.number for v in client.list()] == [1]
    assert client.read(client.resolve("1"), "notes.json") == FILES["notes.json"]
    with pytest.raises(RegistryAccessError, match="read-only"):
        client.register({"a.bin": b"a"}, _meta())
    with pytest.raises(RegistryAccessError, match="read-only"):
        client.set_alias("v1", "production")
    assert [v.number for v in local.list()] == [1] and local.aliases() == {}


def test_download_is_immutable_with_ranges(secured: tuple[BackgroundServer, LocalRegistry]
                                           ) -> None:
    server, local = secured
    digest = local.resolve("v1").files["weights.bin"]
    auth = {"Authorization": f"Bearer {TOKENS['truck-1']}"}
    status, body, headers = _raw(server.url, "GET", f"/v1/objects/{digest}", headers=auth)
    assert status == 200 and body == FILES["weights.bin"]
    assert headers["etag"] == f'"{digest}"' and "immutable" in headers["cache-control"]
    status, body, _ = _raw(server.url, "GET", f"/v1/objects/{digest}",
                           headers={**auth, "If-None-Match": f'"{digest}"'})
    assert status == 304 and body == b""
    status, body, headers = _raw(server.url, "GET", f"/v1/objects/{digest}",
                                 headers={**auth, "Range": "bytes=8-15"})
    assert status == 206 and body == FILES["weights.bin"][8:16]
    assert headers["content-range"] == f"bytes 8-15/{len(FILES['weights.bin'])}"


@pytest.mark.parametrize("path", [
    "/v1/objects/..%2F..%2Findex.sqlite3", "/v1/objects/" + "A" * 64,
    "/v1/objects/../index.sqlite3", "/v1/models/..%2Fv1", "/v1/aliases/..%2Fx/history",
])
def test_no_request_path_reaches_the_file_system(
    secured: tuple[BackgroundServer, LocalRegistry], path: str
) -> None:
    server, _ = secured
    status, body, _ = _raw(server.url, "GET", path,
                           headers={"Authorization": f"Bearer {TOKENS['admin']}"})
    assert status in (404, 422) and b"SQLite" not in body


def test_uploads_are_checked_and_bounded(tmp_path: Path,
                                         served: Callable[..., BackgroundServer]) -> None:
    local = LocalRegistry(tmp_path / "registry")
    server = served(local, token_store(), max_object_bytes=1000)
    auth = {"Authorization": f"Bearer {TOKENS['training']}"}
    digest = hashlib.sha256(b"right").hexdigest()
    status, _, _ = _raw(server.url, "PUT", f"/v1/objects/{digest}", b"wrong", auth)
    assert status == 422 and not local.objects.path(digest).exists()
    big = b"x" * 1001
    status, _, _ = _raw(server.url, "PUT", f"/v1/objects/{hashlib.sha256(big).hexdigest()}",
                        big, auth)
    assert status == 413
    status, _, _ = _raw(server.url, "POST", "/v1/models", b"{" + b" " * (1 << 20) + b"}", auth)
    assert status == 413
    status, body, _ = _raw(server.url, "POST", "/v1/models", json.dumps(
        {"files": {"weights.bin": digest}, "metadata": _meta().model_dump(mode="json")}
    ).encode(), auth)
    assert status == 409 and b"not uploaded" in body
    assert local.list() == [] and list(local.objects.digests()) == []
    status, body, _ = _raw(server.url, "GET", "/openapi.json")
    assert status == 200 and "/v1/objects/{digest}" in json.loads(body)["paths"]


def test_retried_registration_registers_once(
    secured: tuple[BackgroundServer, LocalRegistry]
) -> None:
    server, local = secured
    client = HttpRegistry(server.url, token=TOKENS["training"])
    a = client.register({"weights.bin": b"once"}, _meta(), request_id="retry-1234")
    b = client.register({"weights.bin": b"once"}, _meta(), request_id="retry-1234")
    assert a == b and [v.number for v in local.list()] == [1, 2]


def test_unreachable_server_is_one_line(tmp_path: Path) -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    client = HttpRegistry(f"http://127.0.0.1:{port}", retries=1)
    with pytest.raises(RegistryUnreachableError, match="cannot reach the registry") as info:
        client.resolve("production")
    assert "\n" not in str(info.value)


# -- a real `adt serve` killed with SIGKILL ---------------------------------------------


def _start_serve(root: Path, tokens: Path, port: int, **env: str) -> subprocess.Popen[str]:
    proc = cli_runner.start("serve", "--registry", str(root), "--tokens", str(tokens), "--port",
                            str(port), "--quiet", env=env, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while True:
        try:
            if _raw(f"http://127.0.0.1:{port}", "GET", "/v1/health")[0] == 200:
                return proc
        except OSError:
            pass
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, "adt serve did not start"
        time.sleep(0.05)


def _write_locked(index_path: Path) -> bool:
    conn = sqlite3.connect(index_path, timeout=0, isolation_level=None)
    try:
        conn.execute("BEGIN IMMEDIATE")
    except sqlite3.OperationalError:
        return True
    else:
        conn.execute("ROLLBACK")
        return False
    finally:
        conn.close()


def _kill(proc: subprocess.Popen[str]) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(10) == -signal.SIGKILL


def test_server_killed_during_upload(tmp_path: Path) -> None:
    root = tmp_path / "registry"
    local = LocalRegistry(root)
    local.register(FILES, _meta())
    tokens = tmp_path / "tokens.json"
    token = add_token(tokens, "training", "write")
    assert load_tokens(tokens).authenticate(token) is not None
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    url = f"http://127.0.0.1:{port}"

    # 1. killed inside the commit (objects and rows written, not committed)
    proc = _start_serve(root, tokens, port, **{PAUSE_ENV: "30"})
    client = HttpRegistry(url, token=token, retries=60)
    done: dict[str, Any] = {}

    def upload() -> None:
        try:
            done["version"] = client.register({"weights.bin": b"uploaded"}, _meta())
        except Exception as exc:  # reported by the assertion below
            done["error"] = exc

    thread = threading.Thread(target=upload)
    thread.start()
    try:
        uploaded = local.objects.path(hashlib.sha256(b"uploaded").hexdigest())
        deadline = time.monotonic() + 20
        while not (uploaded.exists() and _write_locked(local.index_path)):
            assert time.monotonic() < deadline, "the server never reached the pause"
            time.sleep(0.02)
        _kill(proc)
        assert [v.number for v in LocalRegistry(root).list()] == [1]  # no half version

        # 2. killed in the middle of streaming an object
        proc = _start_serve(root, tokens, port)
        partial = hashlib.sha256(b"y" * 1_000_000).hexdigest()
        with socket.create_connection(("127.0.0.1", port)) as raw:
            raw.sendall(f"PUT /v1/objects/{partial} HTTP/1.1\r\nHost: x\r\nAuthorization: "
                        f"Bearer {token}\r\nContent-Length: 1000000\r\n\r\n".encode()
                        + b"y" * 300_000)
            deadline = time.monotonic() + 10
            while not list(local.objects.folder.glob(f"{partial[:2]}/.tmp-*")):
                assert time.monotonic() < deadline, "the partial upload never reached disk"
                time.sleep(0.02)
            _kill(proc)
        assert not local.objects.path(partial).exists()  # nothing that looks whole

        # 3. restarted: the client's retry of the first registration succeeds, once
        proc = _start_serve(root, tokens, port)
        thread.join(60)
        assert "error" not in done, done.get("error")
        version: ModelVersion = done["version"]
        assert version.number == 2
        assert client.read(client.resolve("v2"), "weights.bin") == b"uploaded"
        assert client.register({"weights.bin": b"next"}, _meta()).number == 3
        assert [v.number for v in local.list()] == [1, 2, 3] and local.verify() == []
        assert local.gc(older_than_s=0) != []  # the partial upload's temporary file
    finally:
        thread.join(1)
        if proc.poll() is None:
            proc.terminate()
            proc.wait(10)
