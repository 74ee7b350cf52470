"""The truck's fetch against servers that misbehave on purpose: real sockets in a thread that
trickle an answer a byte at a time, answer as a captive portal does, or send a version
description of the wrong types. A warm cache is then used, with the warning; without one the
error is one line; never a hang past the deadline, never a version named ``vTrue``."""

from __future__ import annotations

import json
import socket
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from adt.errors import RegistryError
from adt.registry import LocalRegistry, ModelMetadata
from adt.registry.server import BackgroundServer
from adt.sideslip.fetch import OfflineModelWarning, fetch_kernel
from adt.sideslip.kernel_format import JSON_NAME, NPZ_NAME

from .test_from_registry import _kernel

NAMES = (NPZ_NAME, JSON_NAME)
Reply = Callable[[socket.socket, bytes], None]


class HostileServer:
    """A TCP server on 127.0.0.1 (a given port, or a free one) whose every connection gets
    ``reply(connection, request head)``, each in a thread of its own."""

    def __init__(self, reply: Reply, port: int = 0) -> None:
        self._reply = reply
        self._sock = socket.socket()
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind(("127.0.0.1", port))
        self._sock.listen(16)
        self.url = f"http://127.0.0.1:{self._sock.getsockname()[1]}"
        self._stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return  # closed: stop serving
            threading.Thread(target=self._one, args=(conn,), daemon=True).start()

    def _one(self, conn: socket.socket) -> None:
        with conn:
            head = b""
            while b"\r\n\r\n" not in head:
                chunk = conn.recv(4096)
                if not chunk:
                    return
                head += chunk
            try:
                self._reply(conn, head)
            except OSError:
                return  # the client hung up: what the tests want of it

    def stop(self) -> None:
        self._stop.set()
        self._sock.close()


def trickle(prefix: bytes, every_s: float = 2.0) -> Reply:
    """Send ``prefix`` at once, then one byte every ``every_s`` seconds, forever."""
    def reply(conn: socket.socket, head: bytes) -> None:
        conn.sendall(prefix)
        while True:
            time.sleep(every_s)
            conn.sendall(b"x")
    return reply


def answer(status: str, content_type: str, body: bytes) -> Reply:
    def reply(conn: socket.socket, head: bytes) -> None:
        conn.sendall(f"HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: "
                     f"{len(body)}\r\nConnection: close\r\n\r\n".encode() + body)
    return reply


@pytest.fixture
def warm(tmp_path: Path) -> Iterator[tuple[str, Path, int]]:
    """A cache that holds v1 of ``production`` from a real server whose port is then free
    for a hostile one: (its URL, the cache, its port)."""
    local = LocalRegistry(tmp_path / "registry")
    local.register(_kernel(10, 1), ModelMetadata(method="exact", labels="truth",
                                                 git_commit=None))
    local.set_alias("v1", "production")
    server = BackgroundServer(local)
    cache = tmp_path / "cache"
    fetch_kernel(server.url, "production", NAMES, cache=cache)
    server.stop()
    yield server.url, cache, int(server.url.rsplit(":", 1)[1])


HOSTILE = {
    "headers trickle": trickle(b"HTTP/1.1 200 OK\r\n"),
    "body trickles": trickle(b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                             b"Content-Length: 100000\r\n\r\n{"),
    "captive portal": answer("200 OK", "text/html", b"<html>Log in to Mine-WiFi</html>"),
    "portal redirect": answer("302 Found", "text/html", b"<a href='http://portal'>"),
    "proxy login": answer("407 Proxy Authentication Required", "text/html", b"login"),
    "number true": answer("200 OK", "application/json", json.dumps(
        {"number": True, "files": {}, "sizes": {}}).encode()),
    "number as text": answer("200 OK", "application/json", json.dumps(
        {"number": "1", "files": {}, "sizes": {}}).encode()),
    "size true": answer("200 OK", "application/json", json.dumps(
        {"number": 1, "files": {NPZ_NAME: "a" * 64}, "sizes": {NPZ_NAME: True}}).encode()),
    "a list": answer("200 OK", "application/json", b"[1, 2]"),
}


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_a_hostile_server_falls_back_on_the_warm_cache(warm: tuple[str, Path, int],
                                                       kind: str) -> None:
    url, cache, port = warm
    hostile = HostileServer(HOSTILE[kind], port)
    try:
        started = time.monotonic()
        with pytest.warns(OfflineModelWarning, match=r"using the cached v1 for 'production'"):
            got = fetch_kernel(url, "production", NAMES, cache=cache, timeout_s=3.0)
        elapsed = time.monotonic() - started
    finally:
        hostile.stop()
    assert got.offline and got.version == "v1"
    assert elapsed < 3.0 + 1.0, elapsed


@pytest.mark.parametrize("kind", ["headers trickle", "captive portal", "number true"])
def test_without_a_cache_the_error_is_one_line(kind: str) -> None:
    hostile = HostileServer(HOSTILE[kind])
    try:
        started = time.monotonic()
        with pytest.raises(RegistryError, match="no cache was given") as info:
            fetch_kernel(hostile.url, "production", NAMES, timeout_s=3.0)
        elapsed = time.monotonic() - started
    finally:
        hostile.stop()
    assert "\n" not in str(info.value) and elapsed < 4.0
    assert "vTrue" not in str(info.value)


def test_the_default_deadline_cuts_a_two_second_trickle_at_ten_seconds() -> None:
    hostile = HostileServer(trickle(b"HTTP/1.1 200 OK\r\n", every_s=2.0))
    try:
        started = time.monotonic()
        with pytest.raises(RegistryError, match=r"no complete answer within 10 s"):
            fetch_kernel(hostile.url, "production", NAMES)
        elapsed = time.monotonic() - started
    finally:
        hostile.stop()
    assert 9.5 < elapsed < 11.5, elapsed


def test_a_download_that_trickles_is_cut_at_the_deadline(tmp_path: Path) -> None:
    """The resolution is answered at once; the object then trickles."""
    digest = "ab" * 32
    version = json.dumps({"number": 1, "files": {NPZ_NAME: digest, JSON_NAME: digest},
                          "sizes": {NPZ_NAME: 10, JSON_NAME: 10}}).encode()
    slow_object = trickle(b"HTTP/1.1 200 OK\r\nContent-Length: 10\r\n\r\n", every_s=1.0)

    def reply(conn: socket.socket, head: bytes) -> None:
        if b" /v1/objects/" in head.split(b"\r\n")[0]:
            slow_object(conn, head)
        else:
            answer("200 OK", "application/json", version)(conn, head)

    hostile = HostileServer(reply)
    try:
        started = time.monotonic()
        with pytest.raises(RegistryError, match=r"within 2 s"):
            fetch_kernel(hostile.url, "production", NAMES, timeout_s=2.0)
        elapsed = time.monotonic() - started
    finally:
        hostile.stop()
    assert 1.9 < elapsed < 3.5, elapsed


def test_a_cache_folder_that_cannot_be_made_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    for cache in (blocker / "cache", blocker):
        with pytest.raises(RegistryError, match=str(blocker)) as info:
            fetch_kernel("http://127.0.0.1:9", "production", NAMES, cache=cache)
        assert "\n" not in str(info.value)


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), True, "10"])
def test_a_bad_deadline_is_refused(bad: object) -> None:
    with pytest.raises(RegistryError, match="invalid timeout_s"):
        fetch_kernel("http://127.0.0.1:9", "production", NAMES, timeout_s=bad)  # type: ignore[arg-type]


def test_an_online_fetch_still_gives_no_warning(warm: tuple[str, Path, int],
                                                tmp_path: Path) -> None:
    local = LocalRegistry(tmp_path / "registry")
    server = BackgroundServer(local)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            got = fetch_kernel(server.url, "production", NAMES, cache=warm[1])
        assert got.version == "v1" and not got.offline
    finally:
        server.stop()
