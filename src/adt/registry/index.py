"""The registry's SQLite index: schema, migrations and initialisation (connections and
transactions: :mod:`adt.sqlite`).

The index is one SQLite file in WAL mode (readers never wait for the writer) with a busy
timeout (writers queue instead of failing). Versions, their artifacts and every alias move are
append-only: triggers refuse UPDATE and DELETE on them, so a written version cannot change.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

from adt.errors import RegistryError
from adt.sqlite import BUSY_TIMEOUT_S, opened, transaction

#: Bumped when the schema changes; stored in ``PRAGMA user_version``.
SCHEMA_VERSION = 2

_SCHEMA: tuple[str, ...] = (
    """
CREATE TABLE IF NOT EXISTS versions (
    number     INTEGER PRIMARY KEY CHECK (number >= 1),
    created_at TEXT NOT NULL,
    metadata   TEXT NOT NULL
)
""",
    """
CREATE TABLE IF NOT EXISTS artifacts (
    version INTEGER NOT NULL REFERENCES versions(number),
    name    TEXT NOT NULL,
    sha256  TEXT NOT NULL,
    size    INTEGER NOT NULL CHECK (size >= 0),
    PRIMARY KEY (version, name)
)
""",
    """
CREATE TABLE IF NOT EXISTS aliases (
    name    TEXT PRIMARY KEY,
    version INTEGER NOT NULL REFERENCES versions(number)
)
""",
    """
CREATE TABLE IF NOT EXISTS alias_moves (
    id           INTEGER PRIMARY KEY AUTOINCREMENT,
    name         TEXT NOT NULL,
    from_version INTEGER REFERENCES versions(number),
    to_version   INTEGER NOT NULL REFERENCES versions(number),
    who          TEXT NOT NULL,
    at_us        INTEGER NOT NULL,
    token        TEXT
)
""",
    "CREATE INDEX IF NOT EXISTS alias_moves_by_name ON alias_moves(name, at_us)",
    """
CREATE TABLE IF NOT EXISTS registrations (
    version    INTEGER PRIMARY KEY REFERENCES versions(number),
    request_id TEXT UNIQUE,
    who        TEXT NOT NULL,
    token      TEXT,
    at_us      INTEGER NOT NULL
)
""",
)
#: What may never change once written: (table, trigger name part, the refusal).
_FROZEN = (
    ("versions", "immutable", "registry versions are immutable"),
    ("artifacts", "immutable", "registry artifacts are immutable"),
    ("alias_moves", "append_only", "alias history is append-only"),
    ("registrations", "append_only", "registrations are append-only"),
)
_SCHEMA += tuple(
    f"""
CREATE TRIGGER IF NOT EXISTS {table}_{kind}_{op.lower()} BEFORE {op} ON {table}
    BEGIN SELECT RAISE(ABORT, '{why}'); END
"""
    for table, kind, why in _FROZEN for op in ("UPDATE", "DELETE"))
#: Schema 1 -> 2: the token (server-side identity) of each alias move; new tables above.
_MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: ("ALTER TABLE alias_moves ADD COLUMN token TEXT",),
}


def initialise(path: Path) -> None:
    """Create the schema and switch to WAL mode; safe when many processes do it at once.

    Switching the journal mode needs a moment of exclusive access, which SQLite does not wait
    for through the busy timeout; it is retried here until the timeout instead.
    """
    deadline = time.monotonic() + BUSY_TIMEOUT_S
    while True:
        try:
            with opened(path) as conn:
                _initialise_once(conn)
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) and "busy" not in str(exc):
                raise RegistryError(f"cannot open the registry index {path}: {exc}") from exc
            if time.monotonic() > deadline:
                raise RegistryError(f"registry index {path} stayed locked: {exc}") from exc
            time.sleep(0.05)
        except sqlite3.DatabaseError as exc:
            raise RegistryError(f"cannot open the registry index {path}: {exc}") from exc


def create_schema(conn: sqlite3.Connection) -> None:
    """Create the current schema on a fresh connection (e.g. an empty in-memory index)."""
    _initialise_once(conn)


def _initialise_once(conn: sqlite3.Connection) -> None:
    mode = conn.execute("PRAGMA journal_mode").fetchone()[0]
    if str(mode).lower() != "wal":
        conn.execute("PRAGMA journal_mode = WAL")
    (current,) = conn.execute("PRAGMA user_version").fetchone()
    if current == SCHEMA_VERSION:
        return
    if current > SCHEMA_VERSION:
        raise RegistryError(
            f"registry index schema {current} is newer than this adt understands "
            f"({SCHEMA_VERSION}); upgrade adt"
        )
    with transaction(conn, write=True):
        (current,) = conn.execute("PRAGMA user_version").fetchone()  # under the write lock
        if current == SCHEMA_VERSION:
            return
        fresh = conn.execute(
            "SELECT COUNT(*) FROM sqlite_master WHERE name = 'versions'"
        ).fetchone()[0] == 0
        if not fresh:
            for step in range(int(current), SCHEMA_VERSION):
                for statement in _MIGRATIONS.get(step, ()):
                    conn.execute(statement)
        for statement in _SCHEMA:
            conn.execute(statement)
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
