"""The one HTTP transport to a served registry: the registry's HTTP backend and the truck's
fetch (:mod:`adt.sideslip.fetch`) both send their requests through it.

Standard library only (``http.client``) plus :mod:`adt.errors`, so the truck side can use it.
One keep-alive connection per thread; every socket operation has the timeout ``timeout_s``;
with ``deadline_s`` a whole request (connect, send, the answer's last byte, retries included)
has that total bound too, so a server trickling a byte at a time cannot hold a caller longer
(a watchdog shuts the socket down at the deadline); every answer is bounded (``limit``
bytes: a larger declared length is refused before reading, and no more than ``limit + 1``
bytes are ever read); connection failures are retried ``retries`` times with back-off
(0.25 s doubling, at most 2 s), then raise :class:`~adt.errors.RegistryUnreachableError`.
"""

from __future__ import annotations

import contextlib
import http.client
import socket
import ssl
import threading
import time
from typing import NamedTuple
from urllib.parse import urlsplit

from adt.errors import RegistryError, RegistryUnreachableError

__all__ = ["Answer", "RegistryUnreachableError", "Transport", "check_url"]

#: Bytes read from a streamed request body per send (http.client's default, 8 KiB, caps a
#: loopback upload near 100 MB/s).
SEND_BLOCK_BYTES = 1 << 20


class Answer(NamedTuple):
    """One answer: HTTP status, body, headers (names in lower case)."""

    status: int
    data: bytes
    headers: dict[str, str]


def check_url(url: str) -> None:
    """Raise :class:`RegistryError` unless ``url`` is ``http(s)://host[:port][/prefix]``."""
    parts = urlsplit(url)
    if parts.scheme.lower() not in ("http", "https") or not parts.hostname:
        raise RegistryError(f"invalid registry URL {url!r}: use http(s)://host[:port]")
    if parts.query or parts.fragment or parts.username:
        raise RegistryError(f"invalid registry URL {url!r}: no query, fragment or user")


class _Watchdog:
    """Shuts a connection's socket down at a deadline, unless cancelled first; whether it
    did is :attr:`fired` (final once :meth:`cancel` returned)."""

    def __init__(self, conn: http.client.HTTPConnection, after_s: float) -> None:
        self._conn = conn
        self._lock = threading.Lock()
        self._done = False
        self.fired = False
        self._timer = threading.Timer(max(after_s, 0.0), self._fire)
        self._timer.daemon = True
        self._timer.start()

    def _fire(self) -> None:
        with self._lock:
            if self._done:
                return
            self._done = self.fired = True
            sock = self._conn.sock
            if sock is not None:
                # a socket closed meanwhile has nothing left to interrupt
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)

    def cancel(self) -> None:
        with self._lock:
            self._done = True
        self._timer.cancel()


class Transport:
    """Requests to the served registry at ``url``.

    Parameters
    ----------
    url : the server's base URL, ``http(s)://host[:port][/prefix]``.
    token : bearer token sent with every request (None: none).
    timeout_s : socket timeout of each connect, send and read [s].
    retries : how often a failed connection is retried (0: fail at once).
    deadline_s : total time of one :meth:`request`, retries included [s]; None: only the
        per-operation ``timeout_s``.
    """

    def __init__(
        self, url: str, *, token: str | None = None, timeout_s: float = 30.0, retries: int = 0,
        deadline_s: float | None = None,
    ) -> None:
        check_url(url)
        parts = urlsplit(url)
        self.url = url.rstrip("/")
        self.token = token
        self.timeout_s = timeout_s
        self.retries = retries
        self.deadline_s = deadline_s
        self._https = parts.scheme.lower() == "https"
        self._host = parts.hostname or ""
        self._port = parts.port
        self._prefix = parts.path.rstrip("/")
        self._local = threading.local()

    def _connection(self) -> http.client.HTTPConnection:
        conn: http.client.HTTPConnection | None = getattr(self._local, "conn", None)
        if conn is None:
            if self._https:
                conn = http.client.HTTPSConnection(
                    self._host, self._port, timeout=self.timeout_s,
                    context=ssl.create_default_context(), blocksize=SEND_BLOCK_BYTES)
            else:
                conn = http.client.HTTPConnection(self._host, self._port, timeout=self.timeout_s,
                                                  blocksize=SEND_BLOCK_BYTES)
            self._local.conn = conn
        return conn

    def _drop_connection(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
        self._local.conn = None

    def close(self) -> None:
        """Close this thread's connection."""
        self._drop_connection()

    def _late(self, path: str) -> RegistryUnreachableError:
        reason = f"no complete answer within {self.deadline_s:g} s"
        return RegistryUnreachableError(f"{self.url}{path}: {reason}", reason)

    def _exchange(self, conn: http.client.HTTPConnection, method: str, path: str,
                  body: bytes | None, send: dict[str, str], limit: int) -> Answer:
        """One request and its answer on ``conn`` (at most ``limit`` bytes of body)."""
        conn.request(method, self._prefix + path, body=body, headers=send)
        response = conn.getresponse()
        length = response.getheader("content-length")
        if length is not None and length.isdigit() and int(length) > limit:
            self._drop_connection()
            raise RegistryError(f"{self.url}{path}: answer of {length} bytes is "
                                f"larger than {limit} bytes")
        data = response.read(limit + 1)
        if len(data) > limit:
            self._drop_connection()
            raise RegistryError(f"{self.url}{path}: answer larger than {limit} bytes")
        if response.getheader("connection", "").lower() == "close":
            self._drop_connection()
        return Answer(response.status, data, {k.lower(): v for k, v in response.getheaders()})

    def request(
        self,
        method: str,
        path: str,
        body: bytes | None = None,
        headers: dict[str, str] | None = None,
        *,
        limit: int,
    ) -> Answer:
        """The answer to one request for ``path`` (below the URL's prefix), its body at most
        ``limit`` bytes (larger: :class:`RegistryError`); connection failures retried."""
        send = {"Accept": "application/json", **(headers or {})}
        if self.token:
            send["Authorization"] = f"Bearer {self.token}"
        deadline = None if self.deadline_s is None else time.monotonic() + self.deadline_s
        delay = 0.25
        for attempt in range(self.retries + 1):
            conn = self._connection()
            watchdog = None
            if deadline is not None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise self._late(path)
                conn.timeout = min(self.timeout_s, remaining)  # bounds the connect
                if conn.sock is not None:
                    conn.sock.settimeout(conn.timeout)
                watchdog = _Watchdog(conn, remaining)
            try:
                answer = self._exchange(conn, method, path, body, send, limit)
            except (OSError, http.client.HTTPException) as exc:
                self._drop_connection()
                if watchdog is not None:
                    watchdog.cancel()
                    if watchdog.fired:
                        raise self._late(path) from None
                if attempt == self.retries:
                    reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
                    raise RegistryUnreachableError(
                        f"cannot reach the registry at {self.url}: {reason}", reason
                    ) from None
                pause = delay if deadline is None else min(delay, deadline - time.monotonic())
                time.sleep(max(pause, 0.0))
                delay = min(2.0 * delay, 2.0)
                continue
            finally:
                if watchdog is not None:
                    watchdog.cancel()
            if watchdog is not None and watchdog.fired:  # cut off: the answer may be partial
                self._drop_connection()
                raise self._late(path)
            return answer
        raise AssertionError("unreachable")  # pragma: no cover
