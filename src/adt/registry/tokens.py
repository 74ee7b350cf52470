"""Named bearer tokens of ``adt serve``, each with a role, stored hashed.

The tokens file is JSON: ``{"tokens": [{"name": "truck-17", "role": "read", "sha256": ...}]}``.
Only the sha256 of each token is kept (tokens are 256-bit random strings, so a plain hash is
enough); the token itself is shown once, when it is made. Roles:

- ``read``: list, show, resolve, history, download (trucks);
- ``write``: also upload and register versions and move aliases other than the protected
  ones (training);
- ``admin``: also move the protected aliases (``production``).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import re
import secrets
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from adt.atomic import write_atomic
from adt.errors import ConfigError

Role = Literal["read", "write", "admin"]
#: Each role's rank: a role may do what every lower one may.
RANK: dict[str, int] = {"read": 0, "write": 1, "admin": 2}
#: Aliases whose moves need the ``admin`` role.
PROTECTED_ALIASES = frozenset({"production"})
#: A token's name: printable, safe in a log line and in the alias history.
TOKEN_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9\-_.@]{0,63}")
#: Largest tokens file read [bytes].
MAX_TOKENS_FILE_BYTES = 1 << 20


def hash_token(token: str) -> str:
    """The sha256 (hex) of a token, as the tokens file stores it."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


class TokenEntry(BaseModel):
    """One named token: its role and the sha256 of the token string."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=TOKEN_NAME_PATTERN.pattern)
    role: Role
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")

    def may(self, role: Role) -> bool:
        """True if this token's role includes ``role``."""
        return RANK[self.role] >= RANK[role]


class TokenFile(BaseModel):
    """The tokens file's content."""

    model_config = ConfigDict(extra="forbid")

    tokens: list[TokenEntry] = Field(default_factory=list)


class TokenStore:
    """The tokens a server accepts, looked up by the hash of the presented token."""

    def __init__(self, entries: list[TokenEntry]) -> None:
        self.entries = list(entries)

    def authenticate(self, token: str) -> TokenEntry | None:
        """The entry of ``token``, or None if it is no known token."""
        digest = hash_token(token)
        found = None
        for entry in self.entries:  # compare every entry in constant time
            if hmac.compare_digest(entry.sha256, digest):
                found = entry
        return found


def read_token_file(path: Path) -> TokenFile:
    """The tokens file at ``path`` (absent: no tokens); a bad file is a one-line ConfigError."""
    try:
        if path.stat().st_size > MAX_TOKENS_FILE_BYTES:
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


def load_tokens(path: Path) -> TokenStore:
    """The :class:`TokenStore` of a tokens file (which must exist)."""
    if not path.is_file():
        raise ConfigError(f"{path}: no tokens file (make one with `adt tokens add`)")
    return TokenStore(read_token_file(path).tokens)


def add_token(path: Path, name: str, role: Role) -> str:
    """Make a token ``name`` with ``role``, store its hash in ``path`` (atomically, mode
    0600) and return the token (shown once; it cannot be read back)."""
    if TOKEN_NAME_PATTERN.fullmatch(name) is None:
        raise ConfigError(f"invalid token name {name!r}: use 1-64 of A-Z a-z 0-9 - _ . @")
    if role not in RANK:
        raise ConfigError(f"invalid role {role!r}: use read, write or admin")
    current = read_token_file(path)
    if any(t.name == name for t in current.tokens):
        raise ConfigError(f"{path}: a token named {name!r} exists already")
    token = "adt_" + secrets.token_urlsafe(32)
    current.tokens.append(TokenEntry(name=name, role=role, sha256=hash_token(token)))
    write_atomic(path, json.dumps(current.model_dump(), indent=2).encode() + b"\n", 0o600)
    return token
