"""The fleet's records in the service's database: drifts (a site's telemetry rule that held,
and the retrain it led to) and rollouts (a candidate on ``site-NAME-canary`` for named
trucks, and how it ended). At most one rollout of a site is active (a unique index), and
a rollout ends once: every change of state is compare-and-set on the active row."""

from __future__ import annotations

import json
import sqlite3
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from adt.errors import ConfigError, JobNotFoundError
from adt.service.db import ServiceTables, utc_iso
from adt.sqlite import transaction

RolloutState = Literal["active", "promoted", "rolled_back", "stopped"]
DriftState = Literal["waiting", "retraining", "closed"]

_SCHEMA = (
    """CREATE TABLE IF NOT EXISTS rollouts (
        id INTEGER PRIMARY KEY AUTOINCREMENT, site TEXT NOT NULL, alias TEXT NOT NULL,
        canary_alias TEXT NOT NULL, candidate INTEGER NOT NULL, incumbent INTEGER,
        trucks TEXT NOT NULL, drives INTEGER NOT NULL, metric TEXT NOT NULL,
        margin_pct REAL NOT NULL, state TEXT NOT NULL, started_at TEXT NOT NULL,
        start_telemetry INTEGER NOT NULL, ended_at TEXT, end_telemetry INTEGER, job INTEGER,
        who TEXT, figures TEXT NOT NULL DEFAULT '{}', reason TEXT)""",
    "CREATE UNIQUE INDEX IF NOT EXISTS one_active_rollout ON rollouts(site) "
    "WHERE state = 'active'",
    "CREATE INDEX IF NOT EXISTS active_rollout_by_alias ON rollouts(alias, state)",
    """CREATE TABLE IF NOT EXISTS drifts (
        id INTEGER PRIMARY KEY AUTOINCREMENT, site TEXT NOT NULL, state TEXT NOT NULL,
        detected_at TEXT NOT NULL, at_telemetry INTEGER NOT NULL,
        after_recording INTEGER NOT NULL, model INTEGER, rule TEXT NOT NULL,
        figures TEXT NOT NULL, job INTEGER, closed_at TEXT, end_telemetry INTEGER,
        outcome TEXT)""",
    "CREATE INDEX IF NOT EXISTS drifts_by_site ON drifts(site, state)",
)


class Rollout(BaseModel):
    """A candidate on ``canary_alias`` for ``trucks`` of ``site``, against the incumbent."""

    model_config = ConfigDict(frozen=True)

    id: int
    site: str
    alias: str
    """``site-NAME``: where the candidate goes when it is better"""
    canary_alias: str
    """``site-NAME-canary``: what the canary trucks run meanwhile"""
    candidate: str
    incumbent: str | None
    trucks: list[str]
    drives: int
    """ended canary drives the comparison waits for"""
    metric: str
    margin_pct: float
    state: RolloutState
    started_at: str
    ended_at: str | None = None
    job: int | None = None
    """the retrain job whose candidate it is (None: started by an admin)"""
    who: str | None = None
    figures: dict[str, Any] = Field(default_factory=dict)
    """the comparison that decided (medians, change, drives)"""
    reason: str | None = None
    start_telemetry: int = 0
    end_telemetry: int | None = None


class Drift(BaseModel):
    """A telemetry rule that held at a site, and what came of it."""

    model_config = ConfigDict(frozen=True)

    id: int
    site: str
    state: DriftState
    """``waiting`` for recordings, ``retraining``, ``closed``"""
    detected_at: str
    model: str | None
    """the site's model the drives ran"""
    rule: str
    figures: dict[str, Any]
    job: int | None = None
    closed_at: str | None = None
    outcome: str | None = None
    at_telemetry: int = 0
    after_recording: int = 0
    """recordings received after this one (their rowid) are the drift's"""
    end_telemetry: int | None = None


def _rollout(r: sqlite3.Row) -> Rollout:
    return Rollout(id=r["id"], site=r["site"], alias=r["alias"],
                   canary_alias=r["canary_alias"], candidate=f"v{r['candidate']}",
                   incumbent=None if r["incumbent"] is None else f"v{r['incumbent']}",
                   trucks=json.loads(r["trucks"]), drives=r["drives"], metric=r["metric"],
                   margin_pct=r["margin_pct"], state=r["state"], started_at=r["started_at"],
                   ended_at=r["ended_at"], job=r["job"], who=r["who"],
                   figures=json.loads(r["figures"]), reason=r["reason"],
                   start_telemetry=r["start_telemetry"], end_telemetry=r["end_telemetry"])


def _drift(r: sqlite3.Row) -> Drift:
    return Drift(id=r["id"], site=r["site"], state=r["state"], detected_at=r["detected_at"],
                 model=None if r["model"] is None else f"v{r['model']}", rule=r["rule"],
                 figures=json.loads(r["figures"]), job=r["job"], closed_at=r["closed_at"],
                 outcome=r["outcome"], at_telemetry=r["at_telemetry"],
                 after_recording=r["after_recording"], end_telemetry=r["end_telemetry"])


class RolloutStore(ServiceTables):
    """The rollouts and drifts tables in the service's database file ``path``."""

    SCHEMA = _SCHEMA

    # -- rollouts ------------------------------------------------------------------------

    def start(self, *, site: str, alias: str, canary_alias: str, candidate: int,
              incumbent: int | None, trucks: list[str], drives: int, metric: str,
              margin_pct: float, start_telemetry: int, job: int | None,
              who: str | None) -> tuple[Rollout, bool]:
        """A new active rollout, or the site's active one if it has the same candidate
        already (False); another active one of the site is a ServiceError."""
        with self._conn() as conn, transaction(conn, write=True):
            row = conn.execute("SELECT * FROM rollouts WHERE site = ? AND state = 'active'",
                               (site,)).fetchone()
            if row is not None:
                if row["candidate"] == candidate:
                    return _rollout(row), False
                raise ConfigError(f"site '{site}' has a rollout of v{row['candidate']} "
                                   f"active already (rollout {row['id']}): stop it first")
            cur = conn.execute(
                "INSERT INTO rollouts (site, alias, canary_alias, candidate, incumbent, "
                "trucks, drives, metric, margin_pct, state, started_at, start_telemetry, "
                "job, who) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, 'active', ?, ?, ?, ?)",
                (site, alias, canary_alias, candidate, incumbent, json.dumps(trucks), drives,
                 metric, margin_pct, utc_iso(), start_telemetry, job, who))
            got = conn.execute("SELECT * FROM rollouts WHERE id = ?",
                               (cur.lastrowid,)).fetchone()
        return _rollout(got), True

    def end(self, rollout_id: int, state: RolloutState, *, reason: str,
            figures: dict[str, Any], end_telemetry: int) -> Rollout | None:
        """End an active rollout (None when it is no longer active: ended meanwhile)."""
        with self._conn() as conn, transaction(conn, write=True):
            cur = conn.execute(
                "UPDATE rollouts SET state = ?, ended_at = ?, reason = ?, figures = ?, "
                "end_telemetry = ? WHERE id = ? AND state = 'active'",
                (state, utc_iso(), reason, json.dumps(figures, sort_keys=True), end_telemetry,
                 rollout_id))
            if cur.rowcount == 0:
                return None
            got = conn.execute("SELECT * FROM rollouts WHERE id = ?", (rollout_id,)).fetchone()
        return _rollout(got)

    def note(self, rollout_id: int, figures: dict[str, Any]) -> None:
        """Keep the latest figures of an active rollout (what it waits for)."""
        with self._conn() as conn, transaction(conn, write=True):
            conn.execute("UPDATE rollouts SET figures = ? WHERE id = ? AND state = 'active'",
                         (json.dumps(figures, sort_keys=True), rollout_id))

    def rollout(self, rollout_id: int) -> Rollout:
        """One rollout (JobNotFoundError if there is none)."""
        with self._conn() as conn:
            row = conn.execute("SELECT * FROM rollouts WHERE id = ?", (rollout_id,)).fetchone()
        if row is None:
            raise JobNotFoundError(f"no rollout {rollout_id}")
        return _rollout(row)

    def rollouts(self, *, site: str | None = None, state: str | None = None,
                 limit: int = 1000) -> list[Rollout]:
        """Rollouts, oldest first (the newest ``limit``)."""
        with self._conn() as conn:
            rows = conn.execute(
                "SELECT * FROM (SELECT * FROM rollouts WHERE (? IS NULL OR site = ?) AND "
                "(? IS NULL OR state = ?) ORDER BY id DESC LIMIT ?) ORDER BY id",
                (site, site, state, state, limit)).fetchall()
        return [_rollout(r) for r in rows]

    def active(self, site: str) -> Rollout | None:
        """The site's active rollout, if any."""
        got = self.rollouts(site=site, state="active", limit=1)
        return got[0] if got else None

    def active_for_alias(self, alias: str) -> tuple[int, list[str]] | None:
        """(candidate number, trucks) of the active rollout of ``alias`` (``site-NAME``)."""
        with self._conn() as conn:
            row = conn.execute("SELECT candidate, trucks FROM rollouts WHERE alias = ? AND "
                               "state = 'active'", (alias,)).fetchone()
        return None if row is None else (int(row["candidate"]), json.loads(row["trucks"]))

    # -- drifts --------------------------------------------------------------------------

    def open_drift(self, site: str) -> Drift | None:
        """The site's drift that is waiting or retraining, if any."""
        with self._conn() as conn:
            row = conn.execute("SELECT * FROM drifts WHERE site = ? AND state != 'closed' "
                               "ORDER BY id DESC LIMIT 1", (site,)).fetchone()
        return None if row is None else _drift(row)

    def drifts(self, site: str | None = None, limit: int = 1000) -> list[Drift]:
        """Drifts, oldest first (the newest ``limit``)."""
        with self._conn() as conn:
            rows = conn.execute("SELECT * FROM (SELECT * FROM drifts WHERE ? IS NULL OR "
                                "site = ? ORDER BY id DESC LIMIT ?) ORDER BY id",
                                (site, site, limit)).fetchall()
        return [_drift(r) for r in rows]

    def add_drift(self, *, site: str, model: int | None, rule: str, figures: dict[str, Any],
                  at_telemetry: int) -> Drift | None:
        """Record a drift (waiting for recordings) unless the site has one open (None)."""
        with self._conn() as conn, transaction(conn, write=True):
            if conn.execute("SELECT 1 FROM drifts WHERE site = ? AND state != 'closed'",
                            (site,)).fetchone():
                return None
            (after,) = conn.execute("SELECT COALESCE(MAX(rowid), 0) FROM recordings"
                                    ).fetchone()
            cur = conn.execute(
                "INSERT INTO drifts (site, state, detected_at, at_telemetry, after_recording, "
                "model, rule, figures) VALUES (?, 'waiting', ?, ?, ?, ?, ?, ?)",
                (site, utc_iso(), at_telemetry, after, model, rule,
                 json.dumps(figures, sort_keys=True)))
            got = conn.execute("SELECT * FROM drifts WHERE id = ?", (cur.lastrowid,)).fetchone()
        return _drift(got)

    def drift_retraining(self, drift_id: int, job: int) -> None:
        """The drift's retrain job was queued."""
        with self._conn() as conn, transaction(conn, write=True):
            conn.execute("UPDATE drifts SET state = 'retraining', job = ? WHERE id = ? AND "
                         "state = 'waiting'", (job, drift_id))

    def close_drift(self, drift_id: int, outcome: str, end_telemetry: int) -> bool:
        """The drift's retrain ended (or it was given up): False if it was closed already."""
        with self._conn() as conn, transaction(conn, write=True):
            cur = conn.execute("UPDATE drifts SET state = 'closed', closed_at = ?, outcome = ?,"
                               " end_telemetry = ? WHERE id = ? AND state != 'closed'",
                               (utc_iso(), outcome[:1000], end_telemetry, drift_id))
        return cur.rowcount > 0

    def recordings_after(self, site: str, after: int) -> list[str]:
        """The ids of ``site``'s recordings received after rowid ``after``, in order."""
        with self._conn() as conn:
            rows = conn.execute("SELECT id FROM recordings WHERE site = ? AND rowid > ? "
                                "ORDER BY rowid", (site, after)).fetchall()
        return [r["id"] for r in rows]

    def last_mark(self, site: str) -> int:
        """The telemetry row after which the site's drives count for its rules: the end of
        its last drift or rollout (0: all)."""
        with self._conn() as conn:
            (a,) = conn.execute("SELECT COALESCE(MAX(end_telemetry), 0) FROM drifts WHERE "
                                "site = ?", (site,)).fetchone()
            (b,) = conn.execute("SELECT COALESCE(MAX(end_telemetry), 0) FROM rollouts WHERE "
                                "site = ?", (site,)).fetchone()
        return max(int(a), int(b))
