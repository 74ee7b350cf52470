"""Signed webhooks: the service's events POSTed as JSON to the URLs of the server's config.

Each POST carries ``X-Adt-Signature-256: sha256=<hex HMAC-SHA256 of the body>`` keyed with
the hook's secret (GitHub's ``X-Hub-Signature-256`` scheme); a receiver checks it with
:func:`verify_signature` over the raw body before it parses it. :class:`WebhookDispatcher`
delivers on one thread per hook, so a hook that hangs or fails never holds up another hook
or the caller; failed attempts are retried with capped exponential back-off and jitter.
"""

from __future__ import annotations

import hashlib
import hmac
import http.client
import logging
import math
import os
import random
import ssl
import threading
import time
import tomllib
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from adt.errors import ConfigError, one_line

__all__ = [
    "DeliveryResult",
    "HookStats",
    "WebhookConfig",
    "WebhookDispatcher",
    "load_webhooks",
    "sign",
    "verify_signature",
]

_log = logging.getLogger(__name__)

SIGNATURE_PREFIX = "sha256="
MAX_WEBHOOKS_FILE_BYTES = 1 << 20
"""Largest webhooks file read [bytes]."""
MAX_SECRET_FILE_BYTES = 4096
"""Largest secret file read [bytes]."""
MAX_ANSWER_BYTES = 64 * 1024
"""Most of a receiver's answer body read (and thrown away) per attempt [bytes]."""
_EXTRA_CHECKS = ConfigDict(frozen=True, extra="forbid", hide_input_in_errors=True)


class WebhookConfig(BaseModel):
    """One webhook: where events go, the key they are signed with, which kinds it wants.

    >>> hook = WebhookConfig(url="https://ci.example.com/adt", secret="0123456789abcdef")
    >>> hook.timeout_s, hook.max_attempts, hook.events is None
    (5.0, 6, True)
    >>> "0123456789abcdef" in repr(hook)
    False
    """

    model_config = _EXTRA_CHECKS

    url: str = Field(max_length=2048, description="http(s)://host[:port][/path][?query]")
    secret: str = Field(min_length=16, max_length=1024, repr=False,
                        description="HMAC-SHA256 key of the signature (never printed)")
    events: list[str] | None = Field(
        None, min_length=1, max_length=64,
        description="event kinds to send (None: every kind)")
    timeout_s: float = Field(5.0, gt=0.0, le=60.0,
                             description="socket timeout of each connect, send and read [s]")
    max_attempts: int = Field(6, ge=1, le=20, description="attempts per delivery, first included")

    @field_validator("url")
    @classmethod
    def _http_url(cls, url: str) -> str:
        parts = urlsplit(url)
        if parts.scheme.lower() not in ("http", "https") or not parts.hostname:
            raise ValueError("use an http:// or https:// URL with a host")
        if parts.username is not None or parts.fragment:
            raise ValueError("no user:password and no #fragment in the URL")
        return url

    @field_validator("events")
    @classmethod
    def _event_names(cls, events: list[str] | None) -> list[str] | None:
        if events is not None and any(not e or len(e) > 128 for e in events):
            raise ValueError("each event kind is a name of 1 to 128 characters")
        return events

    def wants(self, kind: str) -> bool:
        """Whether events of ``kind`` go to this hook."""
        return self.events is None or kind in self.events


class _WebhookEntry(BaseModel):
    """One ``[[webhooks]]`` table as written: the secret given inline, by file or by
    environment variable."""

    model_config = _EXTRA_CHECKS

    url: str
    secret: str | None = None
    secret_file: str | None = Field(None, min_length=1, max_length=4096)
    secret_env: str | None = Field(None, min_length=1, max_length=256)
    events: list[str] | None = None
    timeout_s: float = 5.0
    max_attempts: int = 6

    @model_validator(mode="after")
    def _one_secret(self) -> _WebhookEntry:
        given = [k for k in ("secret", "secret_file", "secret_env") if getattr(self, k) is not None]
        if len(given) != 1:
            got = f" (got {' and '.join(given)})" if given else ""
            raise ValueError(f"give exactly one of secret, secret_file, secret_env{got}")
        return self

    def secret_source(self) -> str:
        """The key the secret was given with."""
        return next(k for k in ("secret", "secret_file", "secret_env")
                    if getattr(self, k) is not None)


class _WebhooksFile(BaseModel):
    model_config = _EXTRA_CHECKS

    webhooks: list[_WebhookEntry] = Field(default_factory=list, max_length=256)


def _where(loc: Sequence[int | str]) -> str:
    """A pydantic location as a TOML reader names it: ``webhooks[1].url``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _first_error(exc: ValidationError) -> tuple[str, str]:
    err = exc.errors()[0]
    return _where(err["loc"]), str(err["msg"]).removeprefix("Value error, ")


def _resolve_secret(entry: _WebhookEntry, folder: Path, origin: str, where: str) -> str:
    """The secret of ``entry``: inline, read from ``secret_file`` (relative to ``folder``,
    surrounding whitespace stripped) or from the environment variable ``secret_env``."""
    if entry.secret is not None:
        return entry.secret
    if entry.secret_file is not None:
        path = folder / entry.secret_file
        try:
            if path.stat().st_size > MAX_SECRET_FILE_BYTES:
                raise ConfigError(f"{origin}: {where}.secret_file: {path} is larger than "
                                  f"{MAX_SECRET_FILE_BYTES} bytes")
            return path.read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise ConfigError(f"{origin}: {where}.secret_file: cannot read {path}: "
                              f"{exc.strerror or type(exc).__name__}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{origin}: {where}.secret_file: {path} is not UTF-8 "
                              "text") from None
    name = entry.secret_env or ""
    value = os.environ.get(name)
    if value is None:
        raise ConfigError(f"{origin}: {where}.secret_env: the environment variable {name} "
                          "is not set")
    return value.strip()


def load_webhooks(path: Path) -> list[WebhookConfig]:
    """The webhooks of a TOML file of ``[[webhooks]]`` tables.

    Each table takes ``url``, exactly one of ``secret``, ``secret_file`` (a path relative to
    the file's folder) and ``secret_env`` (an environment variable's name), and optionally
    ``events``, ``timeout_s`` [s] and ``max_attempts``. A bad file raises a one-line
    :class:`~adt.errors.ConfigError` naming the file and the place, ``webhooks[0].url: ...``
    (tables counted from 0); no message shows a secret.
    """
    origin = str(path)
    try:
        if path.stat().st_size > MAX_WEBHOOKS_FILE_BYTES:
            raise ConfigError(f"{origin}: webhooks file larger than {MAX_WEBHOOKS_FILE_BYTES} "
                              "bytes")
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{origin}: cannot read the webhooks file: "
                          f"{exc.strerror or type(exc).__name__}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{origin}: the webhooks file is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{origin}: not valid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses on nested inline arrays and tables
        raise ConfigError(f"{origin}: not valid TOML: nested deeper than Python can "
                          "parse") from None
    try:
        parsed = _WebhooksFile.model_validate(raw)
    except ValidationError as exc:
        where, msg = _first_error(exc)
        raise ConfigError(f"{origin}: {where}: {msg}" if where else f"{origin}: {msg}") from None
    hooks = []
    for i, entry in enumerate(parsed.webhooks):
        where = f"webhooks[{i}]"
        secret = _resolve_secret(entry, path.parent, origin, where)
        try:
            hooks.append(WebhookConfig(
                url=entry.url, secret=secret, events=entry.events, timeout_s=entry.timeout_s,
                max_attempts=entry.max_attempts))
        except ValidationError as exc:
            field, msg = _first_error(exc)
            field = entry.secret_source() if field == "secret" else field
            raise ConfigError(f"{origin}: {where}.{field}: {msg}") from None
    return hooks


def sign(body: bytes, secret: str) -> str:
    """The signature header's value of ``body``: ``"sha256="`` and the hex HMAC-SHA256 of
    the body keyed with ``secret`` (UTF-8).

    >>> sign(b'{"kind": "dataset.created"}', "0123456789abcdef")[:15]
    'sha256=937a7192'
    """
    digest = hmac.new(secret.encode("utf-8"), body, hashlib.sha256).hexdigest()
    return SIGNATURE_PREFIX + digest


def verify_signature(body: bytes, secret: str, header: str | None) -> bool:
    """Whether ``header`` (the ``X-Adt-Signature-256`` value a receiver got) signs ``body``
    with ``secret``; compared in constant time (:func:`hmac.compare_digest`). A receiver calls
    it on the raw body, before parsing it, and refuses the request when it is False.

    >>> body = b'{"kind": "dataset.created"}'
    >>> verify_signature(body, "0123456789abcdef", sign(body, "0123456789abcdef"))
    True
    >>> verify_signature(body + b" ", "0123456789abcdef", sign(body, "0123456789abcdef"))
    False
    """
    if header is None or not header.isascii():
        return False
    return hmac.compare_digest(sign(body, secret).encode("ascii"), header.encode("ascii"))


@dataclass(frozen=True)
class DeliveryResult:
    """How one delivery to one hook ended.

    ``status`` is the last HTTP status received (None: no answer), ``error`` one line saying
    why it was not delivered (None when delivered).
    """

    url: str
    delivery_id: str
    kind: str
    delivered: bool
    attempts: int
    status: int | None
    error: str | None


@dataclass(frozen=True)
class HookStats:
    """One hook's counts since the dispatcher was made.

    ``dropped`` counts deliveries never delivered because the hook's queue was full (the
    oldest goes) or because :meth:`WebhookDispatcher.stop` came first (still queued, or
    between retries); ``queued`` is the queue's length now.
    """

    url: str
    delivered: int
    failed: int
    dropped: int
    queued: int


@dataclass(frozen=True)
class _Delivery:
    kind: str
    delivery_id: str
    body: bytes


@dataclass(frozen=True)
class _Attempt:
    """One POST's outcome: ``retry_after_s`` is the answer's numeric Retry-After [s]."""

    status: int | None
    error: str | None
    retryable: bool
    retry_after_s: float | None = None


def _post(hook: WebhookConfig, delivery: _Delivery) -> _Attempt:
    """One POST of ``delivery`` to ``hook`` (a fresh connection, no redirects followed)."""
    parts = urlsplit(hook.url)
    target = (parts.path or "/") + (f"?{parts.query}" if parts.query else "")
    conn: http.client.HTTPConnection
    if parts.scheme.lower() == "https":
        conn = http.client.HTTPSConnection(parts.hostname or "", parts.port,
                                           timeout=hook.timeout_s,
                                           context=ssl.create_default_context())
    else:
        conn = http.client.HTTPConnection(parts.hostname or "", parts.port,
                                          timeout=hook.timeout_s)
    headers = {
        "Content-Type": "application/json",
        "User-Agent": "adt-webhook",
        "X-Adt-Event": delivery.kind,
        "X-Adt-Delivery": delivery.delivery_id,
        "X-Adt-Signature-256": sign(delivery.body, hook.secret),
    }
    try:
        conn.request("POST", target, body=delivery.body, headers=headers)
        answer = conn.getresponse()
        answer.read(MAX_ANSWER_BYTES)
        status = answer.status
        retry_after = answer.getheader("Retry-After")
    except (OSError, http.client.HTTPException) as exc:  # refused, reset, timed out, bad answer
        return _Attempt(None, one_line(exc), retryable=True)
    except ValueError as exc:  # a kind or delivery id that is no valid header value
        return _Attempt(None, one_line(exc), retryable=False)
    finally:
        conn.close()
    if 200 <= status < 300:
        return _Attempt(status, None, retryable=False)
    retryable = status == 429 or status >= 500
    error = f"HTTP {status}" + ("" if retryable or status >= 400 else " (redirects are not "
                                "followed)")
    return _Attempt(status, error, retryable, _seconds(retry_after) if retryable else None)


def _seconds(header: str | None) -> float | None:
    """A numeric Retry-After [s] (an HTTP date or anything else: None)."""
    try:
        value = float(header) if header is not None else math.nan
    except ValueError:
        return None
    return value if math.isfinite(value) and value >= 0 else None


class _HookWorker:
    """One hook's queue, its delivery thread and its counts."""

    def __init__(self, hook: WebhookConfig, index: int, dispatcher: WebhookDispatcher) -> None:
        self.hook = hook
        self._dispatcher = dispatcher
        self._queue: deque[_Delivery] = deque()
        self._ready = threading.Condition(threading.Lock())
        self._stopping = threading.Event()
        self.delivered = self.failed = self.dropped = 0
        self.thread = threading.Thread(target=self._run, name=f"adt-webhook-{index}", daemon=True)

    def put(self, delivery: _Delivery) -> None:
        with self._ready:
            if self._stopping.is_set():
                self.dropped += 1
                return
            if len(self._queue) >= self._dispatcher.queue_size:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append(delivery)
            self._ready.notify()

    def stop(self) -> None:
        """Give up what is queued (counted as dropped) and wake the thread to end."""
        with self._ready:
            self._stopping.set()
            self.dropped += len(self._queue)
            self._queue.clear()
            self._ready.notify_all()

    def stats(self) -> HookStats:
        with self._ready:
            return HookStats(self.hook.url, self.delivered, self.failed, self.dropped,
                             len(self._queue))

    def _next(self) -> _Delivery | None:
        with self._ready:
            while not self._queue and not self._stopping.is_set():
                self._ready.wait()
            return self._queue.popleft() if self._queue else None

    def _run(self) -> None:
        while (delivery := self._next()) is not None:
            result, given_up = self._deliver(delivery)
            with self._ready:
                if result.delivered:
                    self.delivered += 1
                elif given_up:
                    self.dropped += 1
                else:
                    self.failed += 1
            self._dispatcher._report(result)

    def _deliver(self, delivery: _Delivery) -> tuple[DeliveryResult, bool]:
        """Attempts until delivered, a final failure, ``max_attempts`` or stop; the result
        and whether stop gave it up between retries."""
        attempt = _Attempt(None, "not tried", retryable=True)
        tries = 0
        for tries in range(1, self.hook.max_attempts + 1):
            attempt = _post(self.hook, delivery)
            if not attempt.retryable or tries == self.hook.max_attempts:
                break
            if self._stopping.is_set() or self._stopping.wait(
                    self._dispatcher._delay_s(tries, attempt.retry_after_s)):
                why = f"given up at stop after {tries} attempts: {attempt.error}"
                return self._result(delivery, tries, attempt, why), True
        error = attempt.error
        if error is not None and attempt.retryable:
            error = f"{error} (after {tries} attempts)"
        return self._result(delivery, tries, attempt, error), False

    def _result(self, delivery: _Delivery, tries: int, attempt: _Attempt,
                error: str | None) -> DeliveryResult:
        return DeliveryResult(self.hook.url, delivery.delivery_id, delivery.kind,
                              delivered=error is None, attempts=tries, status=attempt.status,
                              error=error)


class WebhookDispatcher:
    """Delivers events to webhooks, one queue and one thread per hook.

    Parameters
    ----------
    hooks : the webhooks.
    queue_size : deliveries each hook's queue holds; when full the oldest is dropped.
    backoff_s : delay after the first failed attempt [s]; it doubles per attempt, times a
        jitter factor drawn from [0.5, 1].
    max_backoff_s : cap of that delay, and of a receiver's numeric ``Retry-After`` [s].
    on_result : called on the hook's thread with each tried delivery's
        :class:`DeliveryResult` (delivered, failed, or given up at stop between retries);
        deliveries dropped untried are only counted. An exception it raises is logged.

    Connection errors, timeouts, 5xx and 429 are retried up to the hook's ``max_attempts``
    (a numeric ``Retry-After`` on such an answer is the wait, at most ``max_backoff_s``); a
    2xx is delivered; any other status (3xx included: redirects are not followed) fails at
    once.

    >>> dispatcher = WebhookDispatcher([])
    >>> dispatcher.start()
    >>> dispatcher.send("dataset.created", "d-1", b"{}")
    >>> dispatcher.stop()
    True
    """

    def __init__(
        self,
        hooks: Sequence[WebhookConfig],
        *,
        queue_size: int = 1000,
        backoff_s: float = 0.5,
        max_backoff_s: float = 30.0,
        on_result: Callable[[DeliveryResult], None] | None = None,
    ) -> None:
        if not 1 <= queue_size <= 1_000_000:
            raise ConfigError(f"queue_size {queue_size}: use 1 to 1000000")
        if not (math.isfinite(backoff_s) and math.isfinite(max_backoff_s)
                and 0 <= backoff_s <= max_backoff_s <= 3600):
            raise ConfigError(f"backoff_s {backoff_s}, max_backoff_s {max_backoff_s}: use "
                              "0 <= backoff_s <= max_backoff_s <= 3600")
        self.queue_size = queue_size
        self.backoff_s = backoff_s
        self.max_backoff_s = max_backoff_s
        self._on_result = on_result
        self._random = random.Random()
        self._workers = [_HookWorker(h, i, self) for i, h in enumerate(hooks)]
        self._started = self._stopped = False

    def start(self) -> None:
        """Start the delivery threads (again: nothing happens)."""
        if self._stopped:
            raise RuntimeError("a stopped WebhookDispatcher does not start again")
        if not self._started:
            self._started = True
            for worker in self._workers:
                worker.thread.start()

    def send(self, kind: str, delivery_id: str, body: bytes) -> None:
        """Queue ``body`` (JSON) for every hook that wants ``kind``; never blocks, never
        raises. After :meth:`stop` it only counts the delivery as dropped."""
        delivery = _Delivery(kind, delivery_id, body)
        for worker in self._workers:
            if worker.hook.wants(kind):
                worker.put(delivery)

    def stop(self, timeout_s: float = 5.0) -> bool:
        """Stop the threads, waiting at most ``timeout_s`` [s] in all; what is still queued is
        given up (counted as dropped). True when every thread ended in time (one inside a
        hanging POST ends at its hook's ``timeout_s``)."""
        self._stopped = True
        for worker in self._workers:
            worker.stop()
        deadline = time.monotonic() + timeout_s
        for worker in self._workers:
            if worker.thread.is_alive():
                worker.thread.join(max(deadline - time.monotonic(), 0.0))
        return not any(w.thread.is_alive() for w in self._workers)

    def stats(self) -> list[HookStats]:
        """Each hook's counts, in the order of ``hooks``."""
        return [worker.stats() for worker in self._workers]

    def _delay_s(self, failed_attempts: int, retry_after_s: float | None) -> float:
        """The wait before the next attempt [s]: the receiver's Retry-After when it gave one,
        else the doubled back-off with jitter; never above ``max_backoff_s``."""
        if retry_after_s is not None:
            return min(retry_after_s, self.max_backoff_s)
        base = min(self.backoff_s * 2.0 ** (failed_attempts - 1), self.max_backoff_s)
        return base * self._random.uniform(0.5, 1.0)

    def _report(self, result: DeliveryResult) -> None:
        if self._on_result is None:
            return
        try:
            self._on_result(result)
        except Exception as exc:  # a bad callback must not end the hook's thread
            _log.error("webhook on_result callback failed for delivery %s: %s",
                       result.delivery_id, one_line(exc))
