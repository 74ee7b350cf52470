"""The jobs and events pages' data, from the training service's database."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from adt.dashboard.formatting import duration, seconds_between, when
from adt.service import FINAL_STATES, Event, Job

if TYPE_CHECKING:
    from adt.service import ServiceDb

#: Jobs or events on one page of the list.
PAGE_SIZE = 100
#: Log lines a job's page shows (the last ones).
LOG_TAIL = 200
#: How the service names itself in an alias move (``adt service (job 12)``).
SERVICE_MOVE = re.compile(r"\(job ([0-9]{1,18})\)")


@dataclass(frozen=True)
class JobPage:
    """One page of the jobs list: the jobs, newest first, and where the next page starts."""

    jobs: list[Job]
    older: int | None
    """``before`` of the next page (None: this is the last)"""
    counts: dict[str, int]


def job_list(db: ServiceDb, *, state: str | None, site: str | None, kind: str | None,
             before: int | None) -> JobPage:
    """The newest :data:`PAGE_SIZE` jobs numbered below ``before`` that pass the filters."""
    got = db.jobs(state=state, site=site, kind=kind, limit=PAGE_SIZE + 1, before=before)
    jobs = got[-PAGE_SIZE:][::-1]  # got: oldest first
    older = jobs[-1].id if len(got) > PAGE_SIZE else None
    return JobPage(jobs=jobs, older=older, counts=db.job_counts())


def job_state(db: ServiceDb, job_id: int) -> dict[str, Any]:
    """A job as its page shows it (the page polls this while the job runs): the job, its
    times, its log's last :data:`LOG_TAIL` lines, whether it is final."""
    job = db.job(job_id)
    lines = db.logs(job_id)
    return {
        "job": job.model_dump(mode="json"),
        "final": job.state in FINAL_STATES,
        "created": when(job.created_at), "started": when(job.started_at),
        "finished": when(job.finished_at),
        "waited": duration(seconds_between(job.created_at, job.started_at)
                           if job.started_at else seconds_between(job.created_at)
                           if job.state == "queued" else None),
        "ran": duration(seconds_between(job.started_at, job.finished_at)
                        if job.started_at and job.state != "queued" else None),
        "log": lines[-LOG_TAIL:], "log_lines": len(lines),
    }


def event_list(db: ServiceDb, *, kind: str | None, before: int | None
               ) -> tuple[list[Event], int | None]:
    """The newest :data:`PAGE_SIZE` events numbered below ``before`` (of ``kind``), and the
    ``before`` of the next page."""
    got = db.latest_events(PAGE_SIZE + 1, before=before, kind=kind)
    more = len(got) > PAGE_SIZE
    got = got[:PAGE_SIZE]
    return got, got[-1].id if more and got else None


def service_job(who: str) -> int | None:
    """The job that made an alias move, when the service made it (its ``who``)."""
    m = SERVICE_MOVE.search(who)
    return int(m.group(1)) if m and who.startswith("adt service") else None
