"""The service database's per-site reads in SQL (what the sites pages and the policies use):
accepted datasets in the order ingested, read again once another ingest succeeds; the
datasets of retrains not cancelled; recording counts and sites; the newest recordings."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from adt.service.db import ServiceDb
from adt.service.records import Recording


def _recording(db: ServiceDb, n: int, site: str) -> int:
    """A recording of ``site`` and its queued ingest job; the job's id."""
    sha = f"{n:016x}" + "0" * 48
    rec = Recording(id=f"rec-{sha[:16]}", site=site, name=f"drive-{n}.mcap", kind="file",
                    sha256=sha, size=1, source="push", state="received",
                    received_at="2026-12-01T00:00:00+00:00")
    db.add_recording(rec, Path("/nowhere") / sha)
    return max(j.id for j in db.jobs(kind="ingest", site=site, limit=1000))


def _ingested(db: ServiceDb, job_id: int, outputs: dict[str, Any]) -> None:
    """Claim ``job_id`` (the oldest queued) and end it succeeded with ``outputs``."""
    claimed = db.claim()
    assert claimed is not None and claimed.id == job_id
    assert db.finish(job_id, "succeeded", outputs=outputs)


def test_accepted_datasets_follow_each_succeeded_ingest(tmp_path: Path) -> None:
    db = ServiceDb(tmp_path / "service.sqlite3")
    assert db.accepted_datasets("quarry") == {}
    first = _recording(db, 1, "quarry")
    _ingested(db, first, {"dataset": "ds-a", "minutes": 12.5, "quality": "ok"})
    assert db.accepted_datasets("quarry") == {"ds-a": 12.5}
    # a failed quality, a second ingest of the same dataset and another site's are left out
    for n, site, out in ((2, "quarry", {"dataset": "ds-b", "minutes": 3.0, "quality": "fail"}),
                         (3, "quarry", {"dataset": "ds-a", "minutes": 99.0, "quality": "ok"}),
                         (4, "pit", {"dataset": "ds-p", "minutes": 1.0, "quality": "ok"}),
                         (5, "quarry", {"dataset": "ds-c", "minutes": 7.0, "quality": "warn"})):
        _ingested(db, _recording(db, n, site), out)
    got = db.accepted_datasets("quarry")
    assert got == {"ds-a": 12.5, "ds-c": 7.0} and list(got) == ["ds-a", "ds-c"]
    got["ds-x"] = 1.0  # the caller's copy: the next answer is unchanged
    assert db.accepted_datasets("quarry") == {"ds-a": 12.5, "ds-c": 7.0}
    assert db.accepted_datasets("pit") == {"ds-p": 1.0}
    # another database object on the same file sees an ingest that succeeded there
    other = ServiceDb(db.path)
    _ingested(other, _recording(other, 6, "quarry"),
              {"dataset": "ds-d", "minutes": 2.0, "quality": "ok"})
    assert list(db.accepted_datasets("quarry")) == ["ds-a", "ds-c", "ds-d"]


def test_retrain_datasets_leave_out_cancelled_retrains(tmp_path: Path) -> None:
    db = ServiceDb(tmp_path / "service.sqlite3")
    kept = db.submit("retrain", "quarry", {"datasets": ["ds-a", "ds-b"]})
    dropped = db.submit("retrain", "quarry", {"datasets": ["ds-z"]})
    db.submit("retrain", "pit", {"datasets": ["ds-p"]})
    assert kept is not None and dropped is not None
    assert db.retrain_datasets("quarry") == {"ds-a", "ds-b", "ds-z"}
    db.cancel(dropped.id)
    assert db.retrain_datasets("quarry") == {"ds-a", "ds-b"}
    db.retry(dropped.id)
    assert db.retrain_datasets("quarry") == {"ds-a", "ds-b", "ds-z"}


def test_recording_counts_sites_and_the_newest(tmp_path: Path) -> None:
    db = ServiceDb(tmp_path / "service.sqlite3")
    for n in range(1, 6):
        _recording(db, n, "quarry" if n != 3 else "pit")
    assert db.recording_counts("quarry") == {"received": 4}
    assert db.recording_sites() == {"quarry", "pit"}
    assert [r.name for r in db.recordings("quarry", newest=2)] == ["drive-4.mcap",
                                                                   "drive-5.mcap"]
    assert len(db.recordings()) == 5


def test_a_database_made_before_the_site_indexes_gets_them(tmp_path: Path) -> None:
    import sqlite3

    db = ServiceDb(tmp_path / "service.sqlite3")
    _recording(db, 1, "quarry")
    conn = sqlite3.connect(db.path)
    with conn:
        conn.execute("DROP INDEX jobs_by_site")
        conn.execute("DROP INDEX recordings_by_site")
    conn.close()
    reopened = ServiceDb(db.path)
    conn = sqlite3.connect(db.path)
    names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'index'")}
    plan = " ".join(str(r[-1]) for r in conn.execute(
        "EXPLAIN QUERY PLAN SELECT state, COUNT(*) FROM recordings WHERE site = 'quarry' "
        "GROUP BY state"))
    conn.close()
    assert {"jobs_by_site", "recordings_by_site"} <= names
    assert "recordings_by_site" in plan
    assert reopened.recording_counts("quarry") == {"received": 1}
