"""The training service's database: recordings, jobs with their logs, events (SQLite in WAL
mode, one file in the service's folder; connections and transactions of :mod:`adt.sqlite`).

Every change that belongs together is one transaction: a recording and its ingest job, a
job's end and the events it caused. A job is claimed by one runner (``queued`` to
``running`` under the write lock); after a crash :meth:`ServiceDb.requeue_interrupted` puts
the jobs that were running back in the queue.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from adt.errors import ConfigError, JobNotFoundError, ServiceError
from adt.service.records import FINAL_STATES, Event, Job, JobKind, JobState, Recording
from adt.sqlite import opened, transaction

#: Stored in ``PRAGMA user_version``.
SCHEMA_VERSION = 1
#: Most lines kept of one job's log (the first ones and the last ones).
MAX_LOG_LINES = 2000
#: Longest log line kept [characters].
MAX_LOG_LINE = 1000

#: A site's jobs and recordings without a scan of every one (the sites' pages and policies);
#: made also in a database made before them.
_SITE_INDEXES = {
    "jobs_by_site": "CREATE INDEX IF NOT EXISTS jobs_by_site ON jobs(site, kind, state, id)",
    "recordings_by_site": "CREATE INDEX IF NOT EXISTS recordings_by_site ON recordings(site, "
                          "state)",
}
_SCHEMA = (
    """CREATE TABLE IF NOT EXISTS recordings (
        id TEXT PRIMARY KEY, sha256 TEXT NOT NULL UNIQUE, site TEXT NOT NULL,
        name TEXT NOT NULL, kind TEXT NOT NULL, size INTEGER NOT NULL, source TEXT NOT NULL,
        state TEXT NOT NULL, received_at TEXT NOT NULL, who TEXT, dataset TEXT, reason TEXT,
        path TEXT NOT NULL)""",
    """CREATE TABLE IF NOT EXISTS jobs (
        id INTEGER PRIMARY KEY AUTOINCREMENT, kind TEXT NOT NULL, site TEXT NOT NULL,
        state TEXT NOT NULL, attempts INTEGER NOT NULL DEFAULT 0, inputs TEXT NOT NULL,
        outputs TEXT NOT NULL DEFAULT '{}', error TEXT, created_at TEXT NOT NULL,
        started_at TEXT, finished_at TEXT, who TEXT, key TEXT UNIQUE)""",
    "CREATE INDEX IF NOT EXISTS jobs_by_state ON jobs(state, id)",
    *_SITE_INDEXES.values(),
    """CREATE TABLE IF NOT EXISTS job_log (
        job INTEGER NOT NULL REFERENCES jobs(id), n INTEGER NOT NULL, at TEXT NOT NULL,
        line TEXT NOT NULL, PRIMARY KEY (job, n))""",
    """CREATE TABLE IF NOT EXISTS events (
        id INTEGER PRIMARY KEY AUTOINCREMENT, kind TEXT NOT NULL, at TEXT NOT NULL,
        site TEXT, subject TEXT NOT NULL)""",
)


def utc_iso() -> str:
    """Now, ISO 8601 in UTC with microseconds."""
    return datetime.now(UTC).isoformat()


def _job(row: sqlite3.Row) -> Job:
    return Job(id=row["id"], kind=row["kind"], site=row["site"], state=row["state"],
               attempts=row["attempts"], inputs=json.loads(row["inputs"]),
               outputs=json.loads(row["outputs"]), error=row["error"],
               created_at=row["created_at"], started_at=row["started_at"],
               finished_at=row["finished_at"], who=row["who"])


def _recording(row: sqlite3.Row) -> Recording:
    return Recording(**{k: row[k] for k in row.keys() if k not in ("path", "r")})  # noqa: SIM118


def _event(row: sqlite3.Row) -> Event:
    return Event(id=row["id"], kind=row["kind"], at=row["at"], site=row["site"],
                 subject=json.loads(row["subject"]))



@contextmanager
def service_connection(path: Path) -> Iterator[sqlite3.Connection]:
    """A connection to the service's database file ``path`` with rows by name; a database
    error as a ServiceError naming the file. Every table of the service opens it so."""
    try:
        with opened(path) as conn:
            conn.row_factory = sqlite3.Row
            yield conn
    except sqlite3.DatabaseError as exc:
        raise ServiceError(f"{path}: service database: {exc}") from exc


class ServiceTables:
    """Tables of the service's database file ``path``: ``SCHEMA`` (statements that may run
    again) is applied on opening; each call connects through :func:`service_connection`."""

    SCHEMA: tuple[str, ...] = ()

    def __init__(self, path: Path) -> None:
        self.path = path
        with self._conn() as conn, transaction(conn, write=True):
            for statement in self.SCHEMA:
                conn.execute(statement)

    def _conn(self) -> contextlib.AbstractContextManager[sqlite3.Connection]:
        return service_connection(self.path)


class ServiceDb:
    """The database file at ``path`` (created with its schema on first use)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        #: Each site's accepted datasets with the (count, last id) of its succeeded ingests
        #: they were read at: a succeeded job never changes, so an equal key is the same set.
        self._accepted: dict[str, tuple[tuple[int, int], dict[str, float]]] = {}
        self._accepted_lock = threading.Lock()
        path.parent.mkdir(parents=True, exist_ok=True)
        with self._conn() as conn:
            if str(conn.execute("PRAGMA journal_mode").fetchone()[0]).lower() != "wal":
                conn.execute("PRAGMA journal_mode = WAL")
            (current,) = conn.execute("PRAGMA user_version").fetchone()
            if current > SCHEMA_VERSION:
                raise ServiceError(f"{path}: service database schema {current} is newer than "
                                   f"this adt understands ({SCHEMA_VERSION}); upgrade adt")
            if current < SCHEMA_VERSION:
                with transaction(conn, write=True):
                    for statement in _SCHEMA:
                        conn.execute(statement)
                    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            have = {r[0] for r in conn.execute("SELECT name FROM sqlite_master")}
            if set(_SITE_INDEXES) - have:  # a database made before these indexes
                with transaction(conn, write=True):
                    for statement in _SITE_INDEXES.values():
                        conn.execute(statement)

    def _conn(self) -> contextlib.AbstractContextManager[sqlite3.Connection]:
        return service_connection(self.path)

    # -- recordings --------------------------------------------------------------------

    def add_recording(self, rec: Recording, path: Path) -> tuple[Recording, bool]:
        """Keep ``rec`` (stored at ``path``) and queue its ingest job, in one transaction;
        a recording of the same sha256 held already is returned instead (False)."""
        with self._conn() as conn, transaction(conn, write=True):
            row = conn.execute("SELECT * FROM recordings WHERE sha256 = ?",
                               (rec.sha256,)).fetchone()
            if row is not None:
                return _recording(row), False
            fields = {**rec.model_dump(), "path": str(path)}
            conn.execute(f"INSERT INTO recordings ({', '.join(fields)}) VALUES "
                         f"({', '.join('?' * len(fields))})", tuple(fields.values()))
            self._insert_job(conn, "ingest", rec.site, {"recording": rec.id}, who=rec.who,
                             key=f"ingest:{rec.id}")
        return rec, True

    def recording(self, rec_id: str) -> Recording | None:
        """The recording ``rec_id``, or None."""
        with self._conn() as conn:
            row = conn.execute("SELECT * FROM recordings WHERE id = ?", (rec_id,)).fetchone()
        return None if row is None else _recording(row)

    def recording_path(self, rec_id: str) -> Path:
        """Where the recording's file or bag folder is kept."""
        with self._conn() as conn:
            row = conn.execute("SELECT path FROM recordings WHERE id = ?", (rec_id,)).fetchone()
        if row is None:
            raise JobNotFoundError(f"no recording {rec_id}")
        return Path(row["path"])

    def recordings(self, site: str | None = None, *, newest: int | None = None
                   ) -> list[Recording]:
        """Every recording (of ``site``; only the ``newest`` ones, if given), in the order
        received."""
        with self._conn() as conn:
            rows = conn.execute(
                "SELECT * FROM (SELECT rowid AS r, * FROM recordings WHERE ? IS NULL OR "
                "site = ? ORDER BY rowid DESC LIMIT ?) ORDER BY r",
                (site, site, -1 if newest is None else newest)).fetchall()
        return [_recording(r) for r in rows]

    def recording_counts(self, site: str) -> dict[str, int]:
        """How many recordings of ``site`` are in each state (states without any left out)."""
        with self._conn() as conn:
            rows = conn.execute("SELECT state, COUNT(*) FROM recordings WHERE site = ? "
                                "GROUP BY state", (site,)).fetchall()
        return {str(state): int(n) for state, n in rows}

    def recording_sites(self) -> set[str]:
        """The sites any recording names."""
        with self._conn() as conn:
            return {str(r[0]) for r in conn.execute("SELECT DISTINCT site FROM recordings")}

    def stored_paths(self) -> set[str]:
        """The paths of every recording held (what the store must keep)."""
        with self._conn() as conn:
            return {r["path"] for r in conn.execute("SELECT path FROM recordings")}

    # -- jobs ----------------------------------------------------------------------------

    @staticmethod
    def _insert_job(conn: sqlite3.Connection, kind: JobKind, site: str,
                    inputs: dict[str, Any], *, who: str | None, key: str | None) -> int:
        cur = conn.execute(
            "INSERT INTO jobs (kind, site, state, inputs, created_at, who, key) "
            "VALUES (?, ?, 'queued', ?, ?, ?, ?)",
            (kind, site, json.dumps(inputs, sort_keys=True), utc_iso(), who, key))
        return int(cur.lastrowid or 0)

    def submit(self, kind: JobKind, site: str, inputs: dict[str, Any], *,
               who: str | None = None, unless_active: bool = False) -> Job | None:
        """Queue a job; with ``unless_active`` none when a job of this kind and site is
        queued or running already (None then)."""
        with self._conn() as conn, transaction(conn, write=True):
            if unless_active and conn.execute(
                    "SELECT 1 FROM jobs WHERE kind = ? AND site = ? AND state IN "
                    "('queued', 'running')", (kind, site)).fetchone():
                return None
            job_id = self._insert_job(conn, kind, site, inputs, who=who, key=None)
            row = conn.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _job(row)

    def claim(self) -> Job | None:
        """The oldest queued job, now ``running`` with one attempt more; None if none."""
        with self._conn() as conn, transaction(conn, write=True):
            row = conn.execute("SELECT id FROM jobs WHERE state = 'queued' ORDER BY id "
                               "LIMIT 1").fetchone()
            if row is None:
                return None
            conn.execute("UPDATE jobs SET state = 'running', attempts = attempts + 1, "
                         "started_at = ?, finished_at = NULL WHERE id = ?",
                         (utc_iso(), row["id"]))
            got = conn.execute("SELECT * FROM jobs WHERE id = ?", (row["id"],)).fetchone()
        return _job(got)

    def finish(self, job_id: int, state: JobState, *, outputs: dict[str, Any] | None = None,
               error: str | None = None, events: list[tuple[str, str | None, dict[str, Any]]]
               = ()) -> bool:  # type: ignore[assignment]
        """End a running job (``succeeded`` or ``failed``) with its outputs or error, and
        record ``events`` (kind, site, subject) with it; False (nothing written) when the
        job is no longer running (cancelled meanwhile)."""
        with self._conn() as conn, transaction(conn, write=True):
            cur = conn.execute(
                "UPDATE jobs SET state = ?, outputs = ?, error = ?, finished_at = ? "
                "WHERE id = ? AND state = 'running'",
                (state, json.dumps(outputs or {}, sort_keys=True), error, utc_iso(), job_id))
            if cur.rowcount == 0:
                return False
            for kind, site, subject in events:
                self._insert_event(conn, kind, site, subject)
        return True

    def requeue_interrupted(self, max_attempts: int) -> list[int]:
        """Jobs left ``running`` by a stopped service: queued again, or failed once they
        have had ``max_attempts``; the ids requeued."""
        with self._conn() as conn, transaction(conn, write=True):
            rows = conn.execute("SELECT id, attempts, site FROM jobs "
                                "WHERE state = 'running'").fetchall()
            again = []
            for r in rows:
                if r["attempts"] >= max_attempts:
                    why = f"interrupted {r['attempts']} times (the service stopped)"
                    conn.execute("UPDATE jobs SET state = 'failed', error = ?, finished_at = ?"
                                 " WHERE id = ?", (why, utc_iso(), r["id"]))
                    self._insert_event(conn, "job.failed", r["site"],
                                       {"job": r["id"], "error": why})
                else:
                    conn.execute("UPDATE jobs SET state = 'queued' WHERE id = ?", (r["id"],))
                    again.append(int(r["id"]))
        return again

    def cancel(self, job_id: int) -> Job:
        """Cancel a queued or running job (a running one's result is dropped when it ends)."""
        return self._move(job_id, ("queued", "running"), "cancelled")

    def retry(self, job_id: int) -> Job:
        """Queue a failed or cancelled job again."""
        return self._move(job_id, ("failed", "cancelled"), "queued")

    def _move(self, job_id: int, allowed: tuple[str, ...], to: str) -> Job:
        with self._conn() as conn, transaction(conn, write=True):
            row = conn.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if row is None:
                raise JobNotFoundError(f"no job {job_id}")
            if row["state"] not in allowed:
                raise ConfigError(f"job {job_id} is {row['state']}: only a "
                                  f"{' or '.join(allowed)} job can be made {to}")
            final = to in FINAL_STATES
            conn.execute("UPDATE jobs SET state = ?, finished_at = ?, error = ? WHERE id = ?",
                         (to, utc_iso() if final else None,
                          f"cancelled while {row['state']}" if to == "cancelled" else None,
                          job_id))
            got = conn.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _job(got)

    def job(self, job_id: int) -> Job:
        """The job ``job_id`` (a ServiceError if there is none)."""
        with self._conn() as conn:
            row = conn.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if row is None:
            raise JobNotFoundError(f"no job {job_id}")
        return _job(row)

    def jobs(self, *, state: str | None = None, site: str | None = None,
             kind: str | None = None, limit: int = 1000, before: int | None = None
             ) -> list[Job]:
        """The newest ``limit`` jobs (numbered below ``before``, if given), newest last,
        filtered by state, site and kind."""
        with self._conn() as conn:
            rows = conn.execute(
                "SELECT * FROM (SELECT * FROM jobs WHERE (? IS NULL OR state = ?) AND "
                "(? IS NULL OR site = ?) AND (? IS NULL OR kind = ?) AND (? IS NULL OR id < ?)"
                " ORDER BY id DESC LIMIT ?) ORDER BY id",
                (state, state, site, site, kind, kind, before, before, limit)).fetchall()
        return [_job(r) for r in rows]

    def accepted_datasets(self, site: str) -> dict[str, float]:
        """The datasets the succeeded ingests of ``site`` made whose quality did not fail,
        in the order ingested, each with its driving [min] (read in SQL: a site's thousands
        of jobs are not parsed one by one; again only once another ingest succeeded)."""
        with self._conn() as conn:
            n, last = conn.execute(  # from the index alone
                "SELECT COUNT(*), COALESCE(MAX(id), 0) FROM jobs WHERE site = ? AND "
                "kind = 'ingest' AND state = 'succeeded'", (site,)).fetchone()
            with self._accepted_lock:
                known = self._accepted.get(site)
            if known is not None and known[0] == (n, last):
                return dict(known[1])
            rows = conn.execute(
                "SELECT d, m FROM (SELECT id, json_extract(outputs, '$.dataset') AS d, "
                "json_extract(outputs, '$.minutes') AS m, json_extract(outputs, '$.quality') "
                "AS q FROM jobs WHERE kind = 'ingest' AND site = ? AND state = 'succeeded') "
                "WHERE d IS NOT NULL AND d != '' AND q IS NOT 'fail' ORDER BY id",
                (site,)).fetchall()
        out: dict[str, float] = {}
        for dataset, minutes in rows:
            out.setdefault(str(dataset), float(minutes or 0.0))
        with self._accepted_lock:
            self._accepted[site] = ((int(n), int(last)), out)
        return dict(out)

    def retrain_datasets(self, site: str) -> set[str]:
        """The datasets any retrain of ``site`` not cancelled was given."""
        with self._conn() as conn:
            rows = conn.execute(
                "WITH j AS MATERIALIZED (SELECT inputs FROM jobs WHERE kind = 'retrain' AND "
                "site = ? AND state != 'cancelled') SELECT DISTINCT d.value FROM j, "
                "json_each(j.inputs, '$.datasets') AS d", (site,)).fetchall()
        return {str(r[0]) for r in rows}

    def job_counts(self) -> dict[str, int]:
        """How many jobs are in each state (states without jobs left out)."""
        with self._conn() as conn:
            rows = conn.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state").fetchall()
        return {str(state): int(n) for state, n in rows}

    def set_recording_result(self, rec_id: str, state: str, dataset: str | None,
                             reason: str | None) -> None:
        """What the recording's ingest made of it."""
        with self._conn() as conn, transaction(conn, write=True):
            conn.execute("UPDATE recordings SET state = ?, dataset = ?, reason = ? "
                         "WHERE id = ?", (state, dataset, reason, rec_id))

    # -- logs and events -----------------------------------------------------------------

    def log(self, job_id: int, line: str) -> None:
        """Append one line to a job's log (bounded: later lines replace the last kept)."""
        line = line.replace("\n", " ")[:MAX_LOG_LINE]
        with self._conn() as conn, transaction(conn, write=True):
            (n,) = conn.execute("SELECT COUNT(*) FROM job_log WHERE job = ?",
                                (job_id,)).fetchone()
            if n >= MAX_LOG_LINES:
                conn.execute("DELETE FROM job_log WHERE job = ? AND n = ?", (job_id, n - 1))
                n -= 1
            conn.execute("INSERT INTO job_log (job, n, at, line) VALUES (?, ?, ?, ?)",
                         (job_id, n, utc_iso(), line))

    def logs(self, job_id: int) -> list[str]:
        """A job's log lines, each ``<ISO time> <line>``."""
        self.job(job_id)
        with self._conn() as conn:
            rows = conn.execute("SELECT at, line FROM job_log WHERE job = ? ORDER BY n",
                                (job_id,)).fetchall()
        return [f"{r['at']} {r['line']}" for r in rows]

    @staticmethod
    def _insert_event(conn: sqlite3.Connection, kind: str, site: str | None,
                      subject: dict[str, Any]) -> None:
        conn.execute("INSERT INTO events (kind, at, site, subject) VALUES (?, ?, ?, ?)",
                     (kind, utc_iso(), site, json.dumps(subject, sort_keys=True)))

    def event(self, kind: str, site: str | None, subject: dict[str, Any]) -> None:
        """Record one event."""
        with self._conn() as conn, transaction(conn, write=True):
            self._insert_event(conn, kind, site, subject)

    def events_since(self, since: int = 0, limit: int = 1000) -> list[Event]:
        """Events numbered above ``since``, oldest first, at most ``limit``."""
        with self._conn() as conn:
            rows = conn.execute("SELECT * FROM events WHERE id > ? ORDER BY id LIMIT ?",
                                (since, limit)).fetchall()
        return [_event(r) for r in rows]

    def latest_events(self, limit: int = 100, *, before: int | None = None,
                      kind: str | None = None) -> list[Event]:
        """The newest ``limit`` events (numbered below ``before``, if given; of ``kind``),
        newest first."""
        with self._conn() as conn:
            rows = conn.execute(
                "SELECT * FROM events WHERE (? IS NULL OR id < ?) AND (? IS NULL OR kind = ?) "
                "ORDER BY id DESC LIMIT ?", (before, before, kind, kind, limit)).fetchall()
        return [_event(r) for r in rows]
