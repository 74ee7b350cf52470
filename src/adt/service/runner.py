"""The training service: recordings in, jobs out to the executor, each site's policy applied.

One dispatcher thread claims queued jobs from the database and submits them to the executor
(:meth:`adt.parallel.Executor.submit`: worker processes or Ray, never this process's HTTP
threads), at most ``executor.workers`` at a time; it also applies what comes back, in this
process: the recording's state, a retrain's registration and alias move
(:func:`adt.workflows.retrain.finish_retrain`), the events, and the site's policy, which may
queue a retrain. Dataset ids and training keys come from content, so a job run twice (the
service was killed while it ran) gives back the same dataset and version.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adt.atomic import remove_stale_temp_folders
from adt.errors import AdtError, ConfigError, ModelNotFoundError, one_line
from adt.parallel import Executor, Outcome
from adt.pipeline import RetrainingPolicy, known_sites, load_site
from adt.registry import LocalRegistry
from adt.service.db import ServiceDb
from adt.service.recordings import RecordingStore, recording_id
from adt.service.records import Event, Job, Recording, RecordingKind, SiteStatus
from adt.service.tasks import IngestOutcome, IngestTask, ingest_recording
from adt.workflows import site_alias

log = logging.getLogger(__name__)

#: Starts of one job before it is failed for good. A job's worker that dies fails the job at
#: once (a worker's death is its own outcome); this bounds a job that the service itself
#: never survives, while a service killed now and then from outside (a power cut, an
#: operator) still finishes its jobs.
MAX_ATTEMPTS = 12
#: Age [s] past which the registry's unreferenced objects and temporary files are removed at
#: start (a registration takes well under a second; another writer's in progress is younger).
REGISTRY_GC_AGE_S = 300.0
#: How often the dispatcher looks for queued jobs when nothing woke it [s].
POLL_S = 0.5


@dataclass(frozen=True)
class ServiceHome:
    """Where the service keeps its things, below a workspace ``home``."""

    home: Path

    @property
    def folder(self) -> Path:
        """``<home>/service``: the database and the recordings."""
        return self.home / "service"

    @property
    def db(self) -> Path:
        """The jobs, recordings and events database."""
        return self.folder / "service.sqlite3"

    @property
    def recordings(self) -> Path:
        """The recordings, read-only, one folder per content."""
        return self.folder / "recordings"

    @property
    def datasets(self) -> Path:
        """The workspace's datasets (``adt ingest``'s default)."""
        return self.home / "datasets"

    @property
    def sites(self) -> Path:
        """The workspace's site files."""
        return self.home / "sites"


class TrainingService:
    """The service over a workspace ``home`` and a local ``registry``, running jobs on
    ``executor`` (None: only reads and queues, for the CLI on the home); ``on_event`` gets
    every event as it is recorded (webhooks)."""

    def __init__(self, home: Path, registry: LocalRegistry, executor: Executor | None, *,
                 on_event: Callable[[Event], None] | None = None,
                 max_attempts: int = MAX_ATTEMPTS) -> None:
        self.paths = ServiceHome(home.resolve())
        self.registry = registry
        self.executor = executor
        self.db = ServiceDb(self.paths.db)
        self.store = RecordingStore(self.paths.recordings)
        self.max_attempts = max_attempts
        self._on_event = on_event
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._done: queue.Queue[tuple[Job, Outcome[Any]]] = queue.Queue()
        self._running: dict[int, Future[Outcome[Any]]] = {}
        self._thread: threading.Thread | None = None
        self._last_event = 0
        self._event_lock = threading.Lock()
        from adt.service.fleet import FleetControl

        self.fleet = FleetControl(self)
        """the trucks' telemetry, drift and rollouts (:mod:`adt.service.fleet`)"""

    # -- life --------------------------------------------------------------------------

    def start(self) -> None:
        """Clean what a stopped service left, queue its interrupted jobs again, and start
        dispatching."""
        if self.executor is None:
            raise ConfigError("the training service needs an executor to run its jobs")
        removed = self.store.cleanup(self.db.stored_paths())
        if self.paths.datasets.is_dir():  # a killed ingest's half dataset folder
            removed += remove_stale_temp_folders(self.paths.datasets)
        removed += self.registry.gc(older_than_s=REGISTRY_GC_AGE_S)
        for path in removed:
            log.info("removed %s (left by a stopped service)", path)
        again = self.db.requeue_interrupted(self.max_attempts)
        if again:
            log.info("jobs %s were interrupted: queued again", again)
        events = self.db.events_since(0, limit=1 << 30)
        self._last_event = events[-1].id if events else 0
        self.fleet.resume()
        self._thread = threading.Thread(target=self._dispatch, name="adt-service", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop dispatching; jobs still running stay ``running`` in the database and run
        again at the next start."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def wake(self) -> None:
        """Look for queued jobs now."""
        self._wake.set()

    # -- recordings and jobs in --------------------------------------------------------

    def check_site(self, site: str) -> None:
        """A ConfigError unless ``site`` is a site file of the home or built in."""
        if site not in known_sites(self.paths.sites):
            raise ConfigError(f"unknown site '{site}': no {self.paths.sites / site}.toml and "
                              "no built-in site of that name")

    def held(self, sha256: str) -> Recording | None:
        """The recording of this content, if it is held."""
        got = self.db.recording(recording_id(sha256))
        return got if got is not None and got.sha256 == sha256 else None

    def keep(self, path: Path, *, site: str, name: str, kind: RecordingKind, sha256: str,
             size: int, source: str, who: str | None) -> tuple[Recording, bool]:
        """Record a recording kept at ``path`` and queue its ingest (one transaction); the
        one held already for this content and False when it is not new."""
        from adt.service.db import utc_iso

        rec = Recording(id=recording_id(sha256), site=site, name=name, kind=kind,
                        sha256=sha256, size=size, source=source,
                        state="received", received_at=utc_iso(), who=who)
        got, created = self.db.add_recording(rec, path)
        if created:
            self._emit()
            self.wake()
        return got, created

    def submit_retrain(self, site: str, *, who: str | None) -> Job:
        """Queue a retrain of ``site`` on its accepted datasets, by its policy (defaults
        where the site file has none)."""
        self.check_site(site)
        policy = self._policy(site) or RetrainingPolicy()
        accepted = self._accepted(site)
        if not accepted:
            raise ConfigError(f"site '{site}' has no accepted recording to train on")
        job = self.db.submit("retrain", site, self._retrain_inputs(site, policy, accepted,
                                                                   "manual"), who=who)
        assert job is not None
        self.wake()
        return job

    # -- the dispatcher ----------------------------------------------------------------

    def _dispatch(self) -> None:
        while not self._stop.is_set():
            self._apply_finished()
            started = self._start_queued()
            if not started:
                self._wake.wait(POLL_S)
                self._wake.clear()

    def _start_queued(self) -> bool:
        assert self.executor is not None  # start() checked
        if len(self._running) >= self.executor.workers:
            return False
        job = self.db.claim()
        if job is None:
            return False
        try:
            fn, task = self._task(job)
        except AdtError as exc:
            self._fail(job, one_line(exc))
            return True
        self.db.log(job.id, f"attempt {job.attempts}: started on the {self.executor.name} "
                    "executor")
        fut = self.executor.submit(fn, task)
        self._running[job.id] = fut

        def finished(f: Future[Outcome[Any]], j: Job = job) -> None:
            self._done.put((j, f.result()))
            self._wake.set()

        fut.add_done_callback(finished)
        return True

    def _apply_finished(self) -> None:
        while True:
            try:
                job, outcome = self._done.get_nowait()
            except queue.Empty:
                return
            self._running.pop(job.id, None)
            if self.db.job(job.id).state != "running":
                self.db.log(job.id, "cancelled while it ran: its result is dropped")
                continue
            try:
                if outcome.failure is not None:
                    self._fail(job, outcome.failure.reason)
                elif job.kind == "ingest":
                    self._ingested(job, IngestOutcome.model_validate(outcome.value))
                else:
                    self._retrained(job, outcome.value)
            except Exception as exc:  # applying it failed (the registry, the disk): the job's
                log.exception("job %s", job.id)
                self._fail(job, one_line(exc))
            self._emit()

    def _task(self, job: Job) -> tuple[Callable[[Any], Any], Any]:
        p = self.paths
        if job.kind == "ingest":
            path = self.db.recording_path(job.inputs["recording"])
            return ingest_recording, IngestTask(path=str(path), site=job.site,
                                                sites_dir=str(p.sites),
                                                datasets_dir=str(p.datasets))
        from adt.workflows import SiteRetrainTask, retrain_site

        pol = RetrainingPolicy(**job.inputs["policy"])
        task = SiteRetrainTask(
            site=job.site, data=[str(p.datasets / d) for d in job.inputs["datasets"]],
            registry=str(self.registry.root), sites_dir=str(p.sites),
            datasets_dir=str(p.datasets), margin_pct=pol.margin_pct, track=pol.track,
            laps=pol.laps)
        return retrain_site, task

    def _fail(self, job: Job, reason: str) -> None:
        self.db.log(job.id, f"failed: {reason}")
        events: list[tuple[str, str | None, dict[str, Any]]] = [
            ("job.failed", job.site, {"job": job.id, "kind": job.kind, "error": reason})]
        if job.kind == "ingest":
            rec = job.inputs["recording"]
            self.db.set_recording_result(rec, "rejected", None, reason)
            events.insert(0, ("recording.rejected", job.site,
                              {"recording": rec, "job": job.id, "reason": reason}))
        if self.db.finish(job.id, "failed", error=reason, events=events) \
                and job.kind == "retrain":
            self.fleet.retrain_ended(job.site, job.inputs, "failed", {}, reason)
            self.fleet.kick(job.site)

    def _ingested(self, job: Job, out: IngestOutcome) -> None:
        rec = job.inputs["recording"]
        if out.dataset is None or out.quality == "fail":
            why = out.reason or "rejected"
            if out.dataset is not None:
                why = f"dataset {out.dataset} failed its quality checks: {why}"
            self._fail(job, why)
            return
        self.db.set_recording_result(rec, "accepted", out.dataset, None)
        self.db.log(job.id, f"dataset {out.dataset}: {out.rows} rows, {out.minutes:.1f} min")
        events: list[tuple[str, str | None, dict[str, Any]]] = [
            ("recording.accepted", job.site, {"recording": rec, "dataset": out.dataset})]
        if out.created:
            events.append(("dataset.created", job.site,
                           {"dataset": out.dataset, "rows": out.rows, "recording": rec}))
        if self.db.finish(job.id, "succeeded", outputs=out.model_dump(), events=events):
            self._apply_policy(job.site)
            self.fleet.kick(job.site)

    def _retrained(self, job: Job, plan: Any) -> None:
        from adt.workflows import finish_retrain

        pol = RetrainingPolicy(**job.inputs["policy"])
        before = self.registry.aliases().get(plan.alias)
        known = {v.number for v in self.registry.list()}
        canary = self.fleet.wants_canary(pol, job.site)
        result = finish_retrain(self.registry, plan, move_alias=pol.promote and not canary,
                                who=f"adt service (job {job.id})")
        version = self.registry.resolve(result.version)
        rollout = None
        if canary and plan.promoted and version.number != plan.baseline_number:
            rollout = self.fleet.start_rollout(
                job.site, version.number, list(pol.canary_trucks), pol, job=job.id,
                who=f"adt service (job {job.id}: passed the gate)")
            result = result.model_copy(update={"reason": (
                f"{plan.reason}; on canary first: {rollout.canary_alias} for "
                f"{', '.join(rollout.trucks)} (rollout {rollout.id})")})
        events: list[tuple[str, str | None, dict[str, Any]]] = []
        if version.number not in known:
            events.append(("version.registered", job.site,
                           {"version": version.name, "job": job.id}))
        after = self.registry.aliases().get(plan.alias)
        if after != before:
            events.append(("alias.moved", job.site, {
                "alias": plan.alias, "from": None if before is None else f"v{before}",
                "to": version.name, "job": job.id}))
        decision = {"version": result.version, "promoted": result.promoted,
                    "reason": result.reason, "baseline": result.baseline,
                    "rollout": None if rollout is None else rollout.id}
        events.append(("retrain.decided", job.site, {**decision, "job": job.id}))
        self.db.log(job.id, f"{result.version}: {result.reason}")
        outputs = {**result.model_dump(mode="json"),
                   "rollout": None if rollout is None else rollout.id}
        if self.db.finish(job.id, "succeeded", outputs=outputs, events=events):
            self.fleet.retrain_ended(job.site, job.inputs, "succeeded", outputs, None)
            self._apply_policy(job.site)
            self.fleet.kick(job.site)

    # -- the policy --------------------------------------------------------------------

    def _policy(self, site: str) -> RetrainingPolicy | None:
        return load_site(site, self.paths.sites).retraining

    def _accepted(self, site: str) -> dict[str, float]:
        """The site's accepted datasets and their driving [min], in the order ingested."""
        return self.db.accepted_datasets(site)

    def _used(self, site: str) -> set[str]:
        """Datasets the site's model was trained on, or a retrain of it was given."""
        used: set[str] = set()
        with contextlib.suppress(ModelNotFoundError):  # no model yet: nothing used
            used |= set(self.registry.resolve(site_alias(site)).metadata.dataset_ids)
        return used | self.db.retrain_datasets(site)

    def new_minutes(self, site: str) -> float:
        """Accepted driving of ``site`` that no model or retrain of it has used [min]."""
        used = self._used(site)
        return sum(m for d, m in self._accepted(site).items() if d not in used)

    def _apply_policy(self, site: str) -> None:
        try:
            policy = self._policy(site)
        except AdtError as exc:
            self.record_event("job.failed", site, {"error": f"site file: {one_line(exc)}"})
            return
        if policy is None:
            return
        minutes = self.new_minutes(site)
        if minutes < policy.min_new_minutes:
            return
        accepted = self._accepted(site)
        used = self._used(site)
        chosen = (accepted if policy.datasets == "all"
                  else {d: m for d, m in accepted.items() if d not in used})
        job = self.db.submit("retrain", site, self._retrain_inputs(site, policy, chosen,
                                                                   "policy"),
                             who="adt service (policy)", unless_active=True)
        if job is not None:
            self.db.event("retrain.triggered", site, {
                "job": job.id, "new_minutes": round(minutes, 3),
                "min_new_minutes": policy.min_new_minutes})
            self.wake()

    @staticmethod
    def _retrain_inputs(site: str, policy: RetrainingPolicy, datasets: dict[str, float],
                        trigger: str) -> dict[str, Any]:
        return {"datasets": sorted(datasets), "policy": policy.model_dump(),
                "trigger": trigger, "minutes": round(sum(datasets.values()), 3)}

    # -- events and reading --------------------------------------------------------------

    def record_event(self, kind: str, site: str | None, subject: dict[str, Any]) -> None:
        """Record an event and hand it on."""
        self.db.event(kind, site, subject)
        self._emit()

    def _emit(self) -> None:
        """Hand the events recorded since the last call to ``on_event``."""
        with self._event_lock:
            for ev in self.db.events_since(self._last_event, limit=10_000):
                self._last_event = ev.id
                if self._on_event is not None:
                    try:
                        self._on_event(ev)
                    except Exception:  # a listener's bug never stops the jobs
                        log.exception("event listener failed on event %s", ev.id)

    def site_status(self, site: str) -> SiteStatus:
        """What the service knows of ``site``."""
        counts = self.db.recording_counts(site)
        error = None
        policy = None
        try:
            pol = self._policy(site)
            policy = None if pol is None else pol.model_dump()
        except AdtError as exc:
            error = one_line(exc)
        try:
            version: str | None = self.registry.resolve(site_alias(site)).name
        except ModelNotFoundError:
            version = None
        last = self.db.jobs(kind="retrain", site=site, state="succeeded", limit=1)
        accepted, used = self._accepted(site), self._used(site)
        decision = None
        if last:
            o = last[-1].outputs
            decision = {"job": last[-1].id, "version": o.get("version"),
                        "promoted": o.get("promoted"), "reason": o.get("reason"),
                        "metrics": o.get("metrics"), "at": last[-1].finished_at,
                        "rollout": o.get("rollout")}
        return SiteStatus(
            name=site, policy=policy, recordings=sum(counts.values()),
            accepted=counts.get("accepted", 0), rejected=counts.get("rejected", 0),
            datasets=list(accepted), new_minutes=round(sum(
                m for d, m in accepted.items() if d not in used), 3),
            alias=site_alias(site), version=version, last_decision=decision, error=error,
            fleet=self.fleet.site_fleet(site))

    def sites(self) -> list[SiteStatus]:
        """Every known site (files of the home, built in, and any a recording names)."""
        names = set(known_sites(self.paths.sites)) | self.db.recording_sites()
        return [self.site_status(n) for n in sorted(names)]
