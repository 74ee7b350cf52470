"""When each token was last used, kept beside the tokens file without slowing a request.

A server notes each authenticated use in memory (a dict assignment); at most every
:data:`FLUSH_S` seconds a background thread merges the notes into ``<tokens file>.last-used``
(JSON ``{"last_used": {"truck-17": "2027-01-31T12:00:00Z"}}``, mode 0600, replaced
atomically under the tokens file's lock, the later time of each name kept, so servers
sharing one file lose none), and once more when the server stops. No request waits for the
file: a flush that is slow or blocked by ``adt tokens add`` holding the lock delays only the
next flush. ``adt tokens list`` reads it.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from datetime import UTC, datetime
from pathlib import Path

from adt.atomic import write_atomic
from adt.errors import ConfigError

FLUSH_S = 30.0
"""How often, at most, noted uses are written [s]."""
SUFFIX = ".last-used"
MAX_FILE_BYTES = 1 << 20


def last_used_path(tokens_path: Path) -> Path:
    """Where the last-used times of the tokens file ``tokens_path`` are kept."""
    return tokens_path.with_name(tokens_path.name + SUFFIX)


def _utc(seconds: float) -> str:
    return datetime.fromtimestamp(seconds, tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def read_last_used(tokens_path: Path) -> dict[str, datetime]:
    """Each token name's last use (UTC) as stored beside ``tokens_path`` (absent: none); an
    unreadable or malformed file is a one-line ConfigError naming it."""
    path = last_used_path(tokens_path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: larger than {MAX_FILE_BYTES} bytes")
        doc = json.loads(path.read_bytes())
    except FileNotFoundError:
        return {}
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read it: {exc.strerror}") from None
    except ValueError as exc:
        raise ConfigError(f"{path}: not JSON ({exc})") from None
    table = doc.get("last_used") if isinstance(doc, dict) else None
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: expected {{\"last_used\": {{name: time}}}}")
    out: dict[str, datetime] = {}
    for name, when in table.items():
        try:
            out[str(name)] = datetime.fromisoformat(str(when)).astimezone(UTC)
        except ValueError:
            raise ConfigError(f"{path}: {name!r} has no ISO time: {when!r}") from None
    return out


class UseLog:
    """Uses noted in memory, written in batches beside the tokens file ``tokens_path`` (None:
    kept in memory only), under ``lock`` (the tokens file's)."""

    def __init__(self, tokens_path: Path | None,
                 lock: Callable[[Path], AbstractContextManager[None]]) -> None:
        self._path = tokens_path
        self._lock = lock
        self._pending: dict[str, float] = {}
        self._pending_lock = threading.Lock()
        self._flushed_at = time.monotonic()
        self._flushing = threading.Lock()
        #: The last flush's error (None: it wrote fine).
        self.error: str | None = None

    def note(self, name: str) -> None:
        """Token ``name`` was used now (the request's path: a dict assignment, and at most
        every :data:`FLUSH_S` the start of a background flush)."""
        with self._pending_lock:
            self._pending[name] = time.time()
        if (self._path is not None and time.monotonic() - self._flushed_at >= FLUSH_S
                and not self._flushing.locked()):
            self._flushed_at = time.monotonic()
            threading.Thread(target=self.flush, name="adt-token-use", daemon=True).start()

    def flush(self) -> None:
        """Merge the noted uses into the file now (a concurrent flush: skipped)."""
        if self._path is None or not self._flushing.acquire(blocking=False):
            return
        try:
            with self._pending_lock:
                pending, self._pending = self._pending, {}
            if not pending:
                return
            try:
                with self._lock(self._path):
                    stored = {n: t.timestamp() for n, t in read_last_used(self._path).items()}
                    for name, when in pending.items():
                        stored[name] = max(when, stored.get(name, 0.0))
                    doc = {"last_used": {n: _utc(t) for n, t in sorted(stored.items())}}
                    write_atomic(last_used_path(self._path),
                                 json.dumps(doc, indent=2).encode() + b"\n", 0o600)
                self.error = None
            except (ConfigError, OSError) as exc:
                with self._pending_lock:  # kept for the next flush
                    for name, when in pending.items():
                        self._pending[name] = max(when, self._pending.get(name, 0.0))
                self.error = str(exc)
        finally:
            self._flushing.release()
