"""Named bearer tokens of ``adt serve``, each with a role and an optional expiry, stored hashed.

The tokens file is JSON: ``{"tokens": [{"name": "truck-17", "role": "read", "sha256": ...,
"expires_at": "2027-01-31T00:00:00Z"}]}`` (``expires_at`` is optional: files without it load,
and such a token never expires). Only the sha256 of each token is kept (tokens are 256-bit
random strings, so a plain hash is enough); the token itself is shown once, when it is made.
Roles:

- ``read``: list, show, resolve, history, download;
- ``truck``: what ``read`` may, and report telemetry (``POST /v1/telemetry``), for its own
  name only: a truck's token may read models and report, nothing else;
- ``write``: also upload and register versions and move aliases other than the protected
  ones (training);
- ``admin``: also move the protected aliases (``production``).

Changes (add, revoke) hold an exclusive lock on ``<tokens file>.lock`` while they read and
atomically replace the file, so concurrent changes lose none. A tokens file that group or
others may write is refused: whoever can write it can let themselves in. A server reads the
file again when it changes (:class:`TokenStore` of :func:`load_tokens`), so a revoked token
stops working without a restart. When each token was last used is written beside the file,
in batches (:mod:`adt.registry.token_use`).
"""

from __future__ import annotations

import fcntl
import hashlib
import hmac
import json
import os
import re
import secrets
import stat
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from adt.atomic import write_atomic
from adt.errors import ConfigError
from adt.registry.token_use import UseLog

Role = Literal["read", "truck", "write", "admin"]
#: What a route may ask of a token: a role's name, or ``report`` (telemetry).
Permission = Literal["read", "report", "write", "admin"]
#: What each role may: ``truck`` reads and reports, ``write`` and ``admin`` may all that
#: ``read`` and ``truck`` may.
GRANTS: dict[str, frozenset[str]] = {
    "read": frozenset({"read"}),
    "truck": frozenset({"read", "report"}),
    "write": frozenset({"read", "report", "write"}),
    "admin": frozenset({"read", "report", "write", "admin"}),
}
#: Each role's rank (``truck`` ranks with ``read``: it may not write).
RANK: dict[str, int] = {"read": 0, "truck": 0, "write": 1, "admin": 2}
#: Aliases whose moves need the ``admin`` role.
PROTECTED_ALIASES = frozenset({"production"})
#: A token's name: printable, safe in a log line and in the alias history.
TOKEN_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9\-_.@]{0,63}")
#: Largest tokens file read [bytes].
MAX_TOKENS_FILE_BYTES = 1 << 20
#: How often a server looks whether its tokens file changed, at most [s].
RECHECK_S = 1.0
#: A duration of ``--expires``: a number of days, hours, minutes or seconds.
_DURATION = re.compile(r"([1-9][0-9]{0,5})([dhms])")
_UNIT_S = {"d": 86_400, "h": 3_600, "m": 60, "s": 1}


def hash_token(token: str) -> str:
    """The sha256 (hex) of a token, as the tokens file stores it."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


class TokenEntry(BaseModel):
    """One named token: its role, the sha256 of the token string, when it expires (UTC;
    None: never)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=TOKEN_NAME_PATTERN.pattern)
    role: Role
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    expires_at: datetime | None = None

    @field_validator("expires_at")
    @classmethod
    def _aware(cls, value: datetime | None) -> datetime | None:
        if value is not None and value.tzinfo is None:
            return value.replace(tzinfo=UTC)  # a naive time is UTC
        return value

    def may(self, what: Permission) -> bool:
        """True if this token's role allows ``what`` (:data:`GRANTS`)."""
        return what in GRANTS[self.role]

    def expired(self, now: datetime | None = None) -> bool:
        """True if the token has an expiry and ``now`` (default: the current time) is past it."""
        return self.expires_at is not None and (now or datetime.now(UTC)) >= self.expires_at


class TokenFile(BaseModel):
    """The tokens file's content."""

    model_config = ConfigDict(extra="forbid")

    tokens: list[TokenEntry] = Field(default_factory=list)


def parse_expiry(text: str, now: datetime | None = None) -> datetime:
    """When a token given ``--expires text`` expires (UTC): a duration from ``now`` (``30d``,
    ``12h``, ``90m``, ``3600s``), an ISO date (``2027-01-31``: its start, 00:00 UTC) or an ISO
    time (``2027-01-31T12:00:00Z``; without a zone: UTC). A time already past is refused."""
    now = now or datetime.now(UTC)
    duration = _DURATION.fullmatch(text.strip())
    if duration is not None:
        when = now + timedelta(seconds=int(duration.group(1)) * _UNIT_S[duration.group(2)])
    else:
        try:
            when = datetime.fromisoformat(text.strip())
        except ValueError:
            raise ConfigError(f"invalid expiry {text!r}: give a date (2027-01-31), a time "
                              "(2027-01-31T12:00:00Z) or a duration (30d, 12h, 90m)") from None
        if when.tzinfo is None:
            when = when.replace(tzinfo=UTC)
    if when <= now:
        raise ConfigError(f"expiry {text!r} is not in the future")
    return when.astimezone(UTC)


def _check_permissions(path: Path, st: os.stat_result) -> None:
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise ConfigError(f"{path}: tokens file is writable by group or others (mode "
                          f"{stat.S_IMODE(st.st_mode):o}); refusing it: chmod 600 {path}")


def read_token_file(path: Path) -> TokenFile:
    """The tokens file at ``path`` (absent: no tokens); a bad file, or one that group or
    others may write, is a one-line ConfigError."""
    try:
        st = path.stat()
        _check_permissions(path, st)
        if st.st_size > MAX_TOKENS_FILE_BYTES:
            raise ConfigError(f"{path}: tokens file larger than {MAX_TOKENS_FILE_BYTES} bytes")
        raw = path.read_bytes()
    except FileNotFoundError:
        return TokenFile()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the tokens file: {exc.strerror}") from None
    try:
        parsed = TokenFile.model_validate_json(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "file"
        raise ConfigError(f"{path}: bad tokens file at {where}: {err['msg']}") from None
    names = [t.name for t in parsed.tokens]
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: a token name appears twice")
    return parsed


def _file_key(path: Path) -> tuple[int, int, int] | None:
    """What tells a changed tokens file: (inode, size, mtime in ns); None if absent."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the tokens file: {exc.strerror}") from None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


class TokenStore:
    """The tokens a server accepts, looked up by the hash of the presented token.

    Made from a list of entries, it holds them; made by :func:`load_tokens`, it reads its
    file again when the file's inode, size or modification time changed, checked at most
    every :data:`RECHECK_S` seconds. A file that became unreadable or unsafe (writable by
    others) empties the store until it is fixed: every token is refused meanwhile.
    """

    def __init__(self, entries: list[TokenEntry], *, path: Path | None = None) -> None:
        self._entries = list(entries)
        self._path = path
        self._key = None if path is None else _file_key(path)
        self._checked_at = time.monotonic()
        self._lock = threading.Lock()
        #: The last error of rereading the file (None: it read fine).
        self.reload_error: str | None = None
        #: When each token was last used, written in batches beside the file.
        self.uses = UseLog(path, _locked)

    @property
    def entries(self) -> list[TokenEntry]:
        """The tokens accepted now (the file read again first if it changed)."""
        self._refresh()
        return list(self._entries)

    def _refresh(self) -> None:
        if self._path is None:
            return
        with self._lock:
            now = time.monotonic()
            if now - self._checked_at < RECHECK_S:
                return
            self._checked_at = now
            try:
                key = _file_key(self._path)
                if key == self._key:
                    return
                entries = read_token_file(self._path).tokens
            except ConfigError as exc:
                self._entries, self._key, self.reload_error = [], None, str(exc)
                return
            self._entries, self._key, self.reload_error = entries, key, None

    def authenticate(self, token: str) -> TokenEntry | None:
        """The entry of ``token`` (expired or not: see :meth:`TokenEntry.expired`), or None
        if it is no known token."""
        digest = hash_token(token)
        found = None
        for entry in self.entries:  # compare every entry in constant time
            if hmac.compare_digest(entry.sha256, digest):
                found = entry
        if found is not None and not found.expired():
            self.uses.note(found.name)
        return found


def load_tokens(path: Path) -> TokenStore:
    """The :class:`TokenStore` of a tokens file (which must exist), kept in step with it."""
    if not path.is_file():
        raise ConfigError(f"{path}: no tokens file (make one with `adt tokens add`)")
    return TokenStore(read_token_file(path).tokens, path=path)


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``<path>.lock`` (made beside it, mode 0600) while it lasts."""
    lock_path = path.with_name(path.name + ".lock")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError as exc:
        raise ConfigError(f"{lock_path}: cannot open the tokens lock: {exc.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _write(path: Path, content: TokenFile) -> None:
    doc = content.model_dump(mode="json", exclude_none=True)
    write_atomic(path, json.dumps(doc, indent=2).encode() + b"\n", 0o600)


def add_token(path: Path, name: str, role: Role, expires_at: datetime | None = None) -> str:
    """Make a token ``name`` with ``role`` (and an expiry, if given), store its hash in
    ``path`` (under the lock, atomically, mode 0600) and return the token (shown once; it
    cannot be read back)."""
    if TOKEN_NAME_PATTERN.fullmatch(name) is None:
        raise ConfigError(f"invalid token name {name!r}: use 1-64 of A-Z a-z 0-9 - _ . @")
    if role not in GRANTS:
        raise ConfigError(f"invalid role {role!r}: use read, truck, write or admin")
    token = "adt_" + secrets.token_urlsafe(32)
    with _locked(path):
        current = read_token_file(path)
        if any(t.name == name for t in current.tokens):
            raise ConfigError(f"{path}: a token named {name!r} exists already")
        current.tokens.append(TokenEntry(name=name, role=role, sha256=hash_token(token),
                                         expires_at=expires_at))
        _write(path, current)
    return token


def revoke_token(path: Path, name: str) -> TokenEntry:
    """Remove the token ``name`` from ``path`` (under the lock, atomically) and return its
    entry; a server using the file refuses it within :data:`RECHECK_S` seconds."""
    with _locked(path):
        current = read_token_file(path)
        found = [t for t in current.tokens if t.name == name]
        if not found:
            have = ", ".join(t.name for t in current.tokens) or "none"
            raise ConfigError(f"{path}: no token named {name!r} (have: {have})")
        current.tokens = [t for t in current.tokens if t.name != name]
        _write(path, current)
    return found[0]
