"""Adapter for uvicorn's httptools protocol: the bounds of ``adt serve`` on what a client may
send and how slowly.

uvicorn bounds neither the size nor the number of a request's headers (httptools keeps a
header line of any length in memory), nor the time a client takes to send them: a client
sending one header line every 5 s holds its connection forever, and enough of them hold the
server. :func:`bounded_protocol` is uvicorn's ``HttpToolsProtocol`` with those bounds
(:class:`ServerLimits`): the request line (414), the header bytes and count (431), the time
from the first byte of a request (or the connection's start) to the end of its headers, the
idle time between body chunks (408, then the connection is closed), and the connections at
once (503). Its callbacks (``on_url``, ``on_header``, ...) are not uvicorn's public API, so
this module is the only place that reaches them and names the uvicorn versions it is known
to work with (``pyproject.toml`` bounds uvicorn to them; a test fails on any other).
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass
from typing import Any

import uvicorn
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

KNOWN_VERSIONS = ((0, 58),)
LINGER_S = 2.0
"""How long a refused connection's further bytes are read and dropped before it closes [s]."""
"""uvicorn minor versions whose ``HttpToolsProtocol`` has the callbacks used here (tested)."""


@dataclass(frozen=True)
class ServerLimits:
    """What ``adt serve`` accepts of one client, per connection (sizes in bytes, times in s)."""

    max_request_line: int = 8 * 1024
    """the request target's length (414 beyond)"""
    max_header_bytes: int = 64 * 1024
    """all header lines of one request together (431 beyond)"""
    max_headers: int = 100
    """header lines of one request (431 beyond)"""
    header_timeout_s: float = 10.0
    """from a connection's start, or a request's first byte, to the end of its headers"""
    body_idle_timeout_s: float = 30.0
    """the longest pause between two chunks of a request body (while the server reads it)"""
    max_connections: int = 1000
    """open connections at once; the next is answered 503 and closed"""


def uvicorn_version() -> tuple[int, int]:
    """The installed uvicorn's (major, minor)."""
    major, minor = (int(p) for p in uvicorn.__version__.split(".")[:2])
    return major, minor


def _answer(status: int, phrase: str, message: str) -> bytes:
    body = json.dumps({"error": message, "type": "HttpLimit"}).encode()
    return (f"HTTP/1.1 {status} {phrase}\r\ncontent-type: application/json\r\n"
            f"content-length: {len(body)}\r\nconnection: close\r\n\r\n").encode() + body


class _Bounded(HttpToolsProtocol):
    """uvicorn's httptools protocol with :class:`ServerLimits` (``limits`` set by
    :func:`bounded_protocol`)."""

    limits = ServerLimits()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._in_head = True  # waiting for (the rest of) a request's headers
        self._head_bytes = 0
        self._header_count = 0
        self._refused: tuple[int, str, str] | None = None
        self._head_timer: asyncio.TimerHandle | None = None
        self._body_timer: asyncio.TimerHandle | None = None
        self._discarding = False

    # -- the connection -------------------------------------------------------------------
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        if len(self.connections) > self.limits.max_connections:
            self._refuse(503, "Service Unavailable",
                         f"more than {self.limits.max_connections} connections at once")
            return
        self._arm_head_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_timers()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self.transport.is_closing() or self._discarding:
            return  # after a refusal: what the client still sends is dropped
        if self._in_head:
            self._head_bytes += len(data)
        super().data_received(data)
        if self._refused is None and self._in_head and (
                self._head_bytes > self.limits.max_header_bytes + self.limits.max_request_line):
            self._refused = (431, "Request Header Fields Too Large",
                             f"the headers may have at most {self.limits.max_header_bytes} bytes")
        if self._refused is not None and not self.transport.is_closing():
            self._refuse(*self._refused)

    def _refuse(self, status: int, phrase: str, message: str) -> None:
        """Answer ``status`` with the one-line JSON error and close the connection: our side
        first, then, after what the client still sends is read and dropped for at most
        :data:`LINGER_S`, the whole (closing at once would reset the connection, and the
        client could lose the answer)."""
        self._cancel_timers()
        self.transport.write(_answer(status, phrase, message))
        if not self.transport.can_write_eof():
            self.transport.close()
            return
        self.transport.write_eof()
        self._discarding = True
        self.flow.resume_reading()
        self.loop.call_later(LINGER_S, self.transport.close)

    # -- the parser's callbacks -----------------------------------------------------------
    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._in_head = True
        self._header_count = 0
        if self._head_timer is None:
            self._arm_head_timer()

    def on_url(self, url: bytes) -> None:
        super().on_url(url)
        if len(self.url) > self.limits.max_request_line and self._refused is None:
            self._refused = (414, "URI Too Long", "the request target may have at most "
                             f"{self.limits.max_request_line} bytes")

    def on_header(self, name: bytes, value: bytes) -> None:
        self._header_count += 1
        if self._header_count > self.limits.max_headers and self._refused is None:
            self._refused = (431, "Request Header Fields Too Large",
                             f"a request may have at most {self.limits.max_headers} headers")
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._in_head = False
        self._head_bytes = 0
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None
        if self._refused is not None:
            return  # never reaches the app: data_received answers and closes
        super().on_headers_complete()
        self._arm_body_timer()

    def on_body(self, body: bytes) -> None:
        super().on_body(body)
        self._arm_body_timer()

    def on_message_complete(self) -> None:
        if self._body_timer is not None:
            self._body_timer.cancel()
            self._body_timer = None
        if self._refused is None:
            super().on_message_complete()

    # -- the timers -----------------------------------------------------------------------
    def _arm_head_timer(self) -> None:
        self._head_timer = self.loop.call_later(self.limits.header_timeout_s, self._head_late)

    def _arm_body_timer(self) -> None:
        if self._body_timer is not None:
            self._body_timer.cancel()
        self._body_timer = self.loop.call_later(self.limits.body_idle_timeout_s,
                                                self._body_late)

    def _cancel_timers(self) -> None:
        for timer in (self._head_timer, self._body_timer):
            if timer is not None:
                timer.cancel()
        self._head_timer = self._body_timer = None

    def _head_late(self) -> None:
        self._head_timer = None
        if self.transport.is_closing():
            return
        if self._head_bytes == 0 and (self.cycle is None or self.cycle.response_complete):
            self.transport.close()  # an idle connection that never sent a request
            return
        self._refuse(408, "Request Timeout", "the request's headers took longer than "
                     f"{self.limits.header_timeout_s:g} s")

    def _body_late(self) -> None:
        self._body_timer = None
        if self.transport.is_closing() or self.cycle is None or not self.cycle.more_body:
            return
        if self.flow.read_paused:  # the app is not reading: not the client's pause
            self._arm_body_timer()
            return
        if self.cycle.response_started:
            self.transport.close()
            return
        self._refuse(408, "Request Timeout", "the request's body paused longer than "
                     f"{self.limits.body_idle_timeout_s:g} s")


def bounded_protocol(limits: ServerLimits) -> type[asyncio.Protocol]:
    """uvicorn's httptools protocol class with ``limits`` (``uvicorn.Config(http=...)``)."""
    return type("BoundedHttpToolsProtocol", (_Bounded,), {"limits": limits})
