"""SQLite as the registry's index and the service's tables use it: connections with the
pragmas (WAL readers, a busy timeout so writers queue, foreign keys, full sync), explicit
transactions, and a full disk turned into an ``OSError`` (ENOSPC) that names the file."""

from __future__ import annotations

import contextlib
import errno
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: How long a writer waits for the lock before giving up [s].
BUSY_TIMEOUT_S = 30.0


def connect(path: Path) -> sqlite3.Connection:
    """A connection in autocommit mode (transactions are begun explicitly) with the pragmas."""
    conn = sqlite3.connect(path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
    conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA synchronous = FULL")
    return conn


@contextmanager
def transaction(conn: sqlite3.Connection, *, write: bool) -> Iterator[sqlite3.Connection]:
    """``BEGIN IMMEDIATE`` (``write``: take the write lock now) or ``BEGIN``; then commit.

    Rolls back on any exception, which is re-raised.
    """
    try:
        conn.execute("BEGIN IMMEDIATE" if write else "BEGIN")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
    except sqlite3.OperationalError as exc:
        full = disk_full_error(conn, exc)
        if full is None:
            raise
        raise full from exc


def disk_full_error(conn: sqlite3.Connection, exc: sqlite3.OperationalError) -> OSError | None:
    """The OSError (ENOSPC, naming the database file) that a full disk is, when ``exc`` says
    SQLite could not write ("database or disk is full", "disk I/O error"); else None."""
    text = str(exc).lower()
    if "disk is full" not in text and "disk i/o error" not in text:
        return None
    name = "the SQLite file"
    with contextlib.suppress(sqlite3.Error, TypeError, IndexError):
        name = str(conn.execute("PRAGMA database_list").fetchone()[2]) or name
    return OSError(errno.ENOSPC, f"disk full or not writable (SQLite: {exc})", name)


@contextmanager
def opened(path: Path) -> Iterator[sqlite3.Connection]:
    """A connection to the database at ``path`` (:func:`connect`), closed afterwards."""
    conn = connect(path)
    try:
        yield conn
    finally:
        conn.close()
