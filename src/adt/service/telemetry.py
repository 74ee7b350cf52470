"""The trucks' telemetry as the service keeps it: each report validated strictly, stored once
per (truck, drive, seq), and summed per drive.

A report (:class:`TelemetryReport`, what :class:`adt.sideslip.telemetry.DriveTelemetry`
writes) is one segment of one drive; every figure is bounded (a share in [0, 1], an angle
within pi, a segment at most a day), so that no report, however made, can carry a
non-finite or absurd number into the figures. The segments of a drive are summed in the
``drives`` table (sums of squares, so a drive's RMS is exact whatever its segments), which
is what the drift rules and the canary's comparison read: one drive counts once, however
many reports it sent. The tables live in the service's database file beside the jobs.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple

from pydantic import AwareDatetime, BaseModel, ConfigDict, Field, ValidationError

from adt.registry import TRUCK_PATTERN
from adt.service.db import ServiceTables
from adt.sqlite import transaction

#: Most reports in one ``POST /v1/telemetry``, and its largest body [bytes].
MAX_BATCH_REPORTS = 500
MAX_BATCH_BYTES = 1 << 20
#: Longest segment one report may cover [s], longest distance [m] (50 m/s for a day).
MAX_SEGMENT_S = 86_400.0
MAX_SEGMENT_M = 50.0 * 86_400.0
#: Most samples or labels one report may count.
MAX_COUNT = 10**8

_ID = f"^{TRUCK_PATTERN.pattern}$"
_SITE = r"^[A-Za-z0-9][A-Za-z0-9_\-]{0,63}$"
_Rad = Field(ge=0.0, le=math.pi)
_Count = Field(ge=0, le=MAX_COUNT)

#: A drive's figures, as :meth:`TelemetryStore.drives` answers them.
METRICS = ("discrepancy_rms_rad", "prequential_rms_rad", "outside_share", "lat_err_rms_m",
           "lat_err_mean_m")

_SCHEMA = (
    """CREATE TABLE IF NOT EXISTS telemetry (
        id INTEGER PRIMARY KEY AUTOINCREMENT, truck TEXT NOT NULL, drive TEXT NOT NULL,
        seq INTEGER NOT NULL, site TEXT NOT NULL, model INTEGER NOT NULL,
        final INTEGER NOT NULL, received_at TEXT NOT NULL, who TEXT, report TEXT NOT NULL,
        UNIQUE (truck, drive, seq))""",
    """CREATE TABLE IF NOT EXISTS drives (
        truck TEXT NOT NULL, drive TEXT NOT NULL, site TEXT NOT NULL,
        model INTEGER NOT NULL, canary INTEGER NOT NULL, segments INTEGER NOT NULL,
        final INTEGER NOT NULL, last_id INTEGER NOT NULL, started_at TEXT NOT NULL,
        ended_at TEXT NOT NULL, time_s REAL NOT NULL, distance_m REAL NOT NULL,
        samples INTEGER NOT NULL, outside REAL NOT NULL, labels INTEGER NOT NULL,
        disc_s2 REAL NOT NULL, preq_n INTEGER NOT NULL, preq_s2 REAL NOT NULL,
        refused INTEGER NOT NULL, learnable INTEGER NOT NULL, trend_sum REAL NOT NULL,
        trend_n INTEGER NOT NULL, lat_n INTEGER NOT NULL, lat_s2 REAL NOT NULL,
        lat_abs REAL NOT NULL, lat_max REAL NOT NULL, PRIMARY KEY (truck, drive))""",
    "CREATE INDEX IF NOT EXISTS drives_by_site ON drives(site, final, last_id)",
)


class TelemetryReport(BaseModel):
    """One segment of one drive, as a truck reports it (strict: exact types, finite and
    bounded numbers, no other keys)."""

    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)

    format: Literal["adt.telemetry"]
    format_version: Literal[1]
    truck: str = Field(pattern=_ID)
    drive: str = Field(pattern=_ID)
    seq: int = Field(ge=0, le=10**9)
    final: bool
    site: str = Field(pattern=_SITE)
    model_version: str = Field(pattern=r"^v[1-9][0-9]{0,17}$")
    model_ref: str | None = Field(None, pattern=r"^[a-z][a-z0-9\-_.]{0,63}$")
    canary: bool = False
    started_at: AwareDatetime
    ended_at: AwareDatetime
    time_s: float = Field(ge=0.0, le=MAX_SEGMENT_S)
    """driven in this segment [s]"""
    distance_m: float = Field(ge=0.0, le=MAX_SEGMENT_M)
    samples: int = _Count
    outside_share: float | None = Field(None, ge=0.0, le=1.0)
    labels: int = _Count
    labels_refused: int = _Count
    labels_learnable: int = _Count
    discrepancy_rms_rad: float | None = _Rad
    """RMS of label minus the registered model [rad]"""
    discrepancy_trend_rad: float | None = Field(None, ge=-math.pi, le=math.pi)
    prequential_rms_rad: float | None = _Rad
    lateral_samples: int = _Count
    lat_err_rms_m: float | None = Field(None, ge=0.0, le=1000.0)
    lat_err_mean_m: float | None = Field(None, ge=0.0, le=1000.0)
    lat_err_max_m: float | None = Field(None, ge=0.0, le=1000.0)

    @property
    def key(self) -> str:
        """``truck/drive/seq``."""
        return f"{self.truck}/{self.drive}/{self.seq}"

    @property
    def model(self) -> int:
        """The version number."""
        return int(self.model_version[1:])


class ReportResult(BaseModel):
    """What became of one report of a batch."""

    model_config = ConfigDict(frozen=True)

    key: str | None
    status: Literal["accepted", "duplicate", "refused"]
    reason: str | None = None


class DriveFigures(BaseModel):
    """One drive, its segments summed: where, on what, how much, and its figures (None
    where it had nothing to measure them by)."""

    model_config = ConfigDict(frozen=True)

    truck: str
    drive: str
    site: str
    model_version: str
    canary: bool
    segments: int
    final: bool
    last_id: int
    """the telemetry row that completed it (ordering: later drives have higher ids)"""
    started_at: str
    ended_at: str
    time_s: float
    distance_m: float
    labels: int
    labels_refused: int
    labels_learnable: int
    discrepancy_rms_rad: float | None
    discrepancy_trend_rad: float | None
    prequential_rms_rad: float | None
    outside_share: float | None
    lat_err_rms_m: float | None
    lat_err_mean_m: float | None
    lat_err_max_m: float | None

    def metric(self, name: str) -> float | None:
        """One of :data:`METRICS`."""
        value = getattr(self, name)
        return None if value is None else float(value)


class TruckSummary(BaseModel):
    """A truck as its telemetry tells: where and on what its newest report was, when it
    came, and how many drives it reported."""

    model_config = ConfigDict(frozen=True)

    truck: str
    site: str
    model_version: str
    canary: bool
    """its newest report ran a canary"""
    last_report_at: str
    """when the server received its newest report (UTC, ISO 8601)"""
    drives: int
    ended_drives: int


class DrivePoint(NamedTuple):
    """A drive as a plot draws it: whose, where, on what, when it ended and three of its
    figures (as :class:`DriveFigures` has them)."""

    truck: str
    drive: str
    site: str
    model_version: str
    canary: bool
    ended_at: str
    discrepancy_rms_rad: float | None
    lat_err_rms_m: float | None
    outside_share: float | None


def parse_report(item: Any) -> TelemetryReport:
    """One report of a batch, validated strictly (a ValidationError otherwise; a
    non-finite number is refused there, naming its field)."""
    return TelemetryReport.model_validate_json(json.dumps(item))


def refusal(exc: ValidationError | ValueError) -> str:
    """One line naming where a report failed its validation."""
    if isinstance(exc, ValidationError):
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "report"
        return f"bad report at {where}: {err['msg']}"
    return f"bad report: {exc}"


def _figures(row: sqlite3.Row) -> DriveFigures:
    labels, lat_n, samples = row["labels"], row["lat_n"], row["samples"]
    return DriveFigures(
        truck=row["truck"], drive=row["drive"], site=row["site"],
        model_version=f"v{row['model']}", canary=bool(row["canary"]),
        segments=row["segments"], final=bool(row["final"]), last_id=row["last_id"],
        started_at=row["started_at"], ended_at=row["ended_at"], time_s=row["time_s"],
        distance_m=row["distance_m"], labels=labels, labels_refused=row["refused"],
        labels_learnable=row["learnable"],
        discrepancy_rms_rad=math.sqrt(row["disc_s2"] / labels) if labels else None,
        discrepancy_trend_rad=(row["trend_sum"] / row["trend_n"]) if row["trend_n"] else None,
        prequential_rms_rad=(math.sqrt(row["preq_s2"] / row["preq_n"]) if row["preq_n"]
                             else None),
        outside_share=row["outside"] / samples if samples else None,
        lat_err_rms_m=math.sqrt(row["lat_s2"] / lat_n) if lat_n else None,
        lat_err_mean_m=row["lat_abs"] / lat_n if lat_n else None,
        lat_err_max_m=row["lat_max"] if lat_n else None)


class TelemetryStore(ServiceTables):
    """The telemetry tables in the service's database file ``path``."""

    SCHEMA = _SCHEMA

    def add(self, reports: Sequence[TelemetryReport], *, who: str | None,
            received_at: str) -> list[ReportResult]:
        """Store each report unless one of the same (truck, drive, seq) is held (a
        duplicate), all in one transaction; a report whose drive ran another model or
        site, or that follows its drive's final one, is refused."""
        out: list[ReportResult] = []
        with self._conn() as conn, transaction(conn, write=True):
            for r in reports:
                out.append(self._add_one(conn, r, who, received_at))
        return out

    @staticmethod
    def _add_one(conn: sqlite3.Connection, r: TelemetryReport, who: str | None,
                 received_at: str) -> ReportResult:
        if conn.execute("SELECT 1 FROM telemetry WHERE truck = ? AND drive = ? AND seq = ?",
                        (r.truck, r.drive, r.seq)).fetchone():
            return ReportResult(key=r.key, status="duplicate")
        drive = conn.execute("SELECT site, model, final FROM drives WHERE truck = ? AND "
                             "drive = ?", (r.truck, r.drive)).fetchone()
        if drive is not None and (drive["site"] != r.site or drive["model"] != r.model):
            return ReportResult(key=r.key, status="refused", reason=(
                f"drive {r.drive} of {r.truck} ran v{drive['model']} at {drive['site']}: a "
                "drive runs one model at one site (start a new drive)"))
        if drive is not None and drive["final"]:
            return ReportResult(key=r.key, status="refused",
                                reason=f"drive {r.drive} of {r.truck} has ended already")
        cur = conn.execute(
            "INSERT INTO telemetry (truck, drive, seq, site, model, final, received_at, who, "
            "report) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (r.truck, r.drive, r.seq, r.site, r.model, int(r.final), received_at, who,
             r.model_dump_json()))
        row_id = int(cur.lastrowid or 0)
        disc_s2 = (r.discrepancy_rms_rad or 0.0) ** 2 * r.labels
        preq_n = r.labels if r.prequential_rms_rad is not None else 0
        preq_s2 = (r.prequential_rms_rad or 0.0) ** 2 * preq_n
        lat_n = r.lateral_samples if r.lat_err_rms_m is not None else 0
        lat_s2 = (r.lat_err_rms_m or 0.0) ** 2 * lat_n
        lat_abs = (r.lat_err_mean_m or 0.0) * lat_n
        outside = (r.outside_share or 0.0) * r.samples
        trend_n = int(r.discrepancy_trend_rad is not None)
        values = (r.truck, r.drive, r.site, r.model, int(r.canary), int(r.final), row_id,
                  r.started_at.isoformat(), r.ended_at.isoformat(), r.time_s, r.distance_m,
                  r.samples, outside, r.labels, disc_s2, preq_n, preq_s2, r.labels_refused,
                  r.labels_learnable, r.discrepancy_trend_rad or 0.0, trend_n, lat_n, lat_s2,
                  lat_abs, r.lat_err_max_m or 0.0)
        conn.execute(
            "INSERT INTO drives (truck, drive, site, model, canary, segments, final, last_id, "
            "started_at, ended_at, time_s, distance_m, samples, outside, labels, disc_s2, "
            "preq_n, preq_s2, refused, learnable, trend_sum, trend_n, lat_n, lat_s2, lat_abs,"
            " lat_max) VALUES (?, ?, ?, ?, ?, 1, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?,"
            " ?, ?, ?, ?, ?) ON CONFLICT (truck, drive) DO UPDATE SET "
            "segments = segments + 1, final = MAX(final, excluded.final), "
            "last_id = excluded.last_id, started_at = MIN(started_at, excluded.started_at), "
            "ended_at = MAX(ended_at, excluded.ended_at), "
            "time_s = time_s + excluded.time_s, distance_m = distance_m + excluded.distance_m,"
            " samples = samples + excluded.samples, outside = outside + excluded.outside, "
            "labels = labels + excluded.labels, disc_s2 = disc_s2 + excluded.disc_s2, "
            "preq_n = preq_n + excluded.preq_n, preq_s2 = preq_s2 + excluded.preq_s2, "
            "refused = refused + excluded.refused, "
            "learnable = learnable + excluded.learnable, "
            "trend_sum = trend_sum + excluded.trend_sum, trend_n = trend_n + excluded.trend_n,"
            " lat_n = lat_n + excluded.lat_n, lat_s2 = lat_s2 + excluded.lat_s2, "
            "lat_abs = lat_abs + excluded.lat_abs, lat_max = MAX(lat_max, excluded.lat_max), "
            "canary = MAX(canary, excluded.canary)", values)
        return ReportResult(key=r.key, status="accepted")

    def last_id(self) -> int:
        """The newest telemetry row's id (0: none yet)."""
        with self._conn() as conn:
            (n,) = conn.execute("SELECT COALESCE(MAX(id), 0) FROM telemetry").fetchone()
        return int(n)

    def drives(self, *, site: str | None = None, truck: str | None = None,
               model: int | None = None, after: int = 0, before: int | None = None,
               final: bool | None = True, limit: int = 1000) -> list[DriveFigures]:
        """Drives, the newest ``limit`` (completed after telemetry row ``after`` and, with
        ``before``, at or before that one), oldest first, filtered by site, truck, model
        version number and whether they have ended."""
        with self._conn() as conn:
            rows = conn.execute(
                "SELECT * FROM (SELECT * FROM drives WHERE (? IS NULL OR site = ?) AND "
                "(? IS NULL OR truck = ?) AND (? IS NULL OR model = ?) AND last_id > ? AND "
                "(? IS NULL OR last_id <= ?) AND (? IS NULL OR final = ?) "
                "ORDER BY last_id DESC LIMIT ?) ORDER BY last_id",
                (site, site, truck, truck, model, model, after, before, before,
                 None if final is None else int(final), None if final is None else int(final),
                 limit)).fetchall()
        return [_figures(r) for r in rows]

    def trucks(self, *, site: str | None = None, limit: int = 1000) -> list[TruckSummary]:
        """The trucks that reported (at ``site``, if given), the ``limit`` last heard from
        first: each one's site and version of its newest report, when that came, and its
        drives (ended ones)."""
        with self._conn() as conn:
            rows = conn.execute(
                "SELECT d.truck, d.site, d.model, d.canary, t.received_at, a.n, a.ended FROM "
                "(SELECT truck, MAX(last_id) AS newest, COUNT(*) AS n, SUM(final) AS ended "
                "FROM drives WHERE ? IS NULL OR site = ? GROUP BY truck) AS a "
                "JOIN drives AS d ON d.truck = a.truck AND d.last_id = a.newest "
                "JOIN telemetry AS t ON t.id = a.newest "
                "ORDER BY a.newest DESC LIMIT ?", (site, site, limit)).fetchall()
        return [TruckSummary(truck=r["truck"], site=r["site"], model_version=f"v{r['model']}",
                             canary=bool(r["canary"]), last_report_at=r["received_at"],
                             drives=int(r["n"]), ended_drives=int(r["ended"] or 0))
                for r in rows]

    def points(self, *, site: str | None = None, limit: int = 5000) -> list[DrivePoint]:
        """The newest ``limit`` drives (ended or not) as plot points, oldest first: the
        figures of :meth:`drives` a plot draws, read without the rest (thousands at once)."""
        with self._conn() as conn:
            rows = conn.execute(
                "SELECT * FROM (SELECT truck, drive, site, model, canary, ended_at, labels, "
                "disc_s2, lat_n, lat_s2, samples, outside, last_id FROM drives "
                "WHERE ? IS NULL OR site = ? ORDER BY last_id DESC LIMIT ?) ORDER BY last_id",
                (site, site, limit)).fetchall()
        return [DrivePoint(r[0], r[1], r[2], f"v{r[3]}", bool(r[4]), r[5],
                           math.sqrt(r[7] / r[6]) if r[6] else None,
                           math.sqrt(r[9] / r[8]) if r[8] else None,
                           r[11] / r[10] if r[10] else None) for r in rows]

    def counts(self) -> dict[str, int]:
        """Reports and drives held."""
        with self._conn() as conn:
            (reports,) = conn.execute("SELECT COUNT(*) FROM telemetry").fetchone()
            (drives,) = conn.execute("SELECT COUNT(*) FROM drives").fetchone()
        return {"reports": int(reports), "drives": int(drives)}
