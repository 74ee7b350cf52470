"""The simulated fleet's days against a running training service.

Day 0: each site's first model (one recording pushed, ingested, retrained by hand, in the
order of the sites). Then each day: the ground changes that fall on it (the site's file
rewritten), ``drives_per_day`` rounds in which every truck drives once (in parallel on the
executor) and then reports its telemetry (in truck order, so the service sees the same
sequence for the same seed), and at the end of the day every truck's recording pushed and
the service's jobs waited for. After every step the service's new events go into the
timeline, stamped with the simulated day and round: what the service did is what the
timeline shows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from adt.errors import ConfigError, ServiceError
from adt.fleetsim.settings import FleetSettings
from adt.fleetsim.sites import write_site
from adt.fleetsim.truck import DriveOutcome, DriveTask, RecordTask, drive, record
from adt.parallel import Executor, Outcome
from adt.service import FINAL_STATES, Event, ServiceClient
from adt.sideslip import TelemetryBuffer, TelemetrySender

T = TypeVar("T")
R = TypeVar("R")

#: Longest wait for the service's jobs after a step [s].
JOBS_TIMEOUT_S = 1800.0
#: Event kinds that go into the timeline.
TIMELINE_KINDS = frozenset({
    "drift.detected", "site.waiting", "retrain.triggered", "retrain.decided",
    "rollout.started", "rollout.promoted", "rollout.rolled_back", "rollout.stopped",
    "alias.moved", "job.failed", "recording.rejected"})


class TimelineEntry(BaseModel):
    """Something that happened, when in the simulated days (``round`` 0: the morning,
    before the first drive; None: the night, after the recordings)."""

    model_config = ConfigDict(frozen=True)

    day: int
    round: int | None
    site: str | None
    kind: str
    text: str
    subject: dict[str, Any] = Field(default_factory=dict)


class DayRow(BaseModel):
    """One site's day: its drives, the models they ran, the tracking error."""

    model_config = ConfigDict(frozen=True)

    site: str
    day: int
    ground: str
    drives: int
    versions: dict[str, int]
    """model version -> drives on it"""
    lat_err_rms_m: float | None
    """mean over the drives of each drive's lateral RMS error"""
    lat_err_mean_m: float | None
    """mean over the drives of each drive's mean |lateral error|"""
    discrepancy_rms_rad: float | None
    """mean over the drives of each drive's label-minus-model discrepancy RMS"""
    completed: int


class FleetResult(BaseModel):
    """What the simulated fleet did and saw."""

    model_config = ConfigDict(frozen=True)

    settings: FleetSettings
    trucks: dict[str, str]
    """truck -> site"""
    canary_trucks: dict[str, list[str]]
    timeline: list[TimelineEntry]
    table: list[DayRow]
    drives: list[DriveOutcome]
    aliases: dict[str, int]
    """the service's aliases of the simulated sites at the end"""
    worse_version: str | None = None
    wall_s: float = 0.0


def _describe(ev: Event) -> str:
    s = ev.subject
    site = ev.site or "-"
    match ev.kind:
        case "drift.detected":
            return f"drift at {site} on {s.get('version')}: {s.get('why')}"
        case "site.waiting":
            return (f"{site} waits for recordings made since the drift ({s.get('minutes')} of "
                    f"{s.get('min_minutes')} min)")
        case "retrain.triggered":
            why = s.get("trigger") or "policy"
            return (f"retrain of {site} (job {s.get('job')}, {why}) on "
                    f"{s.get('datasets', '?')} dataset(s), {s.get('new_minutes')} min")
        case "retrain.decided":
            return f"gate of {site}: {s.get('version')}: {s.get('reason')}"
        case "rollout.started":
            return (f"canary at {site}: {s.get('candidate')} for "
                    f"{', '.join(s.get('trucks', []))} against {s.get('incumbent')} "
                    f"(rollout {s.get('rollout')}, {s.get('drives')} drives, "
                    f"{s.get('metric')}, margin {s.get('margin_pct')} %)")
        case "rollout.promoted" | "rollout.rolled_back" | "rollout.stopped":
            return str(s.get("why"))
        case "alias.moved":
            return f"{s.get('alias')}: {s.get('from')} -> {s.get('to')}"
        case _:
            return f"{ev.kind}: {s}"


def round_label(round_: int | None) -> str:
    """``drive 3``, ``morning`` (0: before the first drive) or ``night`` (None)."""
    return "night" if round_ is None else ("morning" if round_ == 0 else f"drive {round_}")


class _Fleet:
    """One run's state: the service, the trucks' folders, what was seen."""

    def __init__(self, settings: FleetSettings, url: str, home: Path, token: str | None,
                 executor: Executor, work: Path, progress: Callable[[str], None]) -> None:
        self.s, self.url, self.home, self.token = settings, url, home, token
        self.executor, self.work, self.progress = executor, work, progress
        self.client = ServiceClient(url, token)
        self.sites_dir = home / "sites"
        self.trucks = settings.site_of()
        self.timeline: list[TimelineEntry] = []
        self.drives: list[DriveOutcome] = []
        self.last_event = self._newest_event()
        self.first_event = self.last_event
        self.worse: str | None = None

    def _newest_event(self) -> int:
        got = self.client.events(0, limit=10_000)
        last = got[-1].id if got else 0
        while len(got) == 10_000:
            got = self.client.events(last, limit=10_000)
            last = got[-1].id if got else last
        return last

    def note(self, day: int, round_: int | None, site: str | None, kind: str, text: str,
             subject: dict[str, Any] | None = None) -> None:
        entry = TimelineEntry(day=day, round=round_, site=site, kind=kind, text=text,
                              subject=subject or {})
        self.timeline.append(entry)
        when = f"day {day} {round_label(round_)}"
        self.progress(f"{when}: {text}")

    def collect(self, day: int, round_: int | None) -> list[Event]:
        """The service's events since the last look, into the timeline."""
        out: list[Event] = []
        while True:
            got = self.client.events(self.last_event, limit=1000)
            if not got:
                return out
            for ev in got:
                self.last_event = ev.id
                if ev.site in self.s.sites and ev.kind in TIMELINE_KINDS:
                    self.note(day, round_, ev.site, ev.kind, _describe(ev), ev.subject)
                out.append(ev)

    def settle(self) -> None:
        """Wait until no job of the service is queued or running (looked at twice)."""
        deadline = time.monotonic() + JOBS_TIMEOUT_S
        quiet = 0
        while quiet < 2:
            open_ = [j for j in self.client.jobs(limit=200) if j.state not in FINAL_STATES]
            quiet = quiet + 1 if not open_ else 0
            if time.monotonic() > deadline:
                raise ServiceError(f"the service's jobs did not end within {JOBS_TIMEOUT_S:g} "
                                   f"s: {', '.join(str(j.id) for j in open_)}")
            time.sleep(0.3 if open_ else 0.15)

    def push(self, paths: Sequence[tuple[str, Path]]) -> None:
        for site, path in paths:
            self.client.push(path, site)

    # -- the days ----------------------------------------------------------------------

    def seed(self, *parts: int) -> int:
        """A seed for one task from the run's seed and the task's numbers."""
        return task_seed(self.s.seed, *parts)

    def bootstrap(self) -> None:
        s = self.s
        for site in s.sites:
            write_site(self.sites_dir, s, site, s.ground_on(site, 0))
        for k, site in enumerate(s.sites):
            t0 = time.perf_counter()
            out = self.work / "bootstrap" / f"{site}-day0.mcap"
            task = RecordTask(truck="depot", site=site, day=0, ground=s.ground_on(site, 0),
                              sites_dir=str(self.sites_dir), track=s.track,
                              duration_s=s.bootstrap_s, seed=self.seed(0, k, 7), out=str(out))
            record(task)
            self.push([(site, out)])
            self.settle()
            job = self.client.submit_retrain(site, who="adt fleet simulate (day 0)")
            self.settle()
            done = self.client.job(job.id)
            if done.state != "succeeded" or not done.outputs.get("promoted"):
                raise ServiceError(f"site {site}'s first model was not made: job {job.id} "
                                   f"{done.state}: {done.error or done.outputs.get('reason')}")
            self.progress(f"day 0: {site}'s first model made in {time.perf_counter() - t0:.1f} s")
            self.collect(0, None)
        if s.worse_candidate:  # the drifting site's candidates stay where the gate puts them
            for site in {c.site for c in s.changes}:
                write_site(self.sites_dir, s, site, s.ground_on(site, 0), promote=False)

    def day(self, day: int) -> None:
        s = self.s
        for c in s.changes:
            if c.day == day:
                write_site(self.sites_dir, s, c.site, c.ground,
                           promote=not s.worse_candidate)
                self.note(day, 0, c.site, "ground.changed",
                          f"the ground at {c.site} is {c.ground}'s from today")
        for r in range(1, s.drives_per_day + 1):
            self.round(day, r)
        recs = []
        tasks = []
        for i, (truck, site) in enumerate(self.trucks.items()):
            out = self.work / truck / "recordings" / f"{truck}-day{day}.mcap"
            tasks.append(RecordTask(truck=truck, site=site, day=day,
                                    ground=s.ground_on(site, day),
                                    sites_dir=str(self.sites_dir), track=s.track,
                                    duration_s=s.record_s, seed=self.seed(day, i, 11),
                                    out=str(out)))
        t0 = time.perf_counter()
        for task, o in zip(tasks, _map(self.executor, record, tasks), strict=True):
            if o.failure is not None:
                raise ConfigError(f"{task.truck}'s recording of day {day}: {o.failure.reason}")
            recs.append((task.site, Path(str(o.value))))
        t1 = time.perf_counter()
        self.push(recs)
        self.settle()
        self.progress(f"day {day} night: {len(recs)} recordings made in {t1 - t0:.1f} s, "
                      f"pushed and the service's jobs done in {time.perf_counter() - t1:.1f} s")
        events = self.collect(day, None)
        if s.worse_candidate and self.worse is None:
            self.inject_worse(day, events)

    def round(self, day: int, r: int) -> None:
        s = self.s
        tasks = [DriveTask(truck=t, site=site, day=day, round=r, ground=s.ground_on(site, day),
                           sites_dir=str(self.sites_dir), url=self.url, token=self.token,
                           folder=str(self.work / t), settings=s, seed=self.seed(day, r, i))
                 for i, (t, site) in enumerate(self.trucks.items())]
        t0 = time.perf_counter()
        for task, o in zip(tasks, _map(self.executor, drive, tasks), strict=True):
            if o.failure is not None:
                raise ConfigError(f"{task.truck}'s drive {r} of day {day}: {o.failure.reason}")
            assert o.value is not None
            self.drives.append(o.value)
        self.progress(f"day {day} drive {r}: {len(tasks)} trucks drove in "
                      f"{time.perf_counter() - t0:.1f} s")
        for t in self.trucks:  # each truck reports, in truck order
            sender = TelemetrySender(TelemetryBuffer(self.work / t / "telemetry", t),
                                     self.url, self.token)
            got = sender.flush()
            sender.close()
            if got.error is not None or got.refused:
                raise ServiceError(f"{t}'s telemetry: {got.error or f'{got.refused} refused'}")
            self.collect(day, r)

    def inject_worse(self, day: int, events: list[Event]) -> None:
        """After a drift retrain's decision: that candidate with its alpha multiplied by
        ``worse_factor``, registered and put on the site's canary by an admin's act."""
        decided = [e for e in events if e.kind == "retrain.decided" and e.site in self.s.sites]
        if not decided:
            return
        ev = decided[-1]
        from adt.registry import ModelMetadata, open_registry
        from adt.sideslip import JSON_NAME, NPZ_NAME, decode, encode

        reg = open_registry(self.url, token=self.token)
        base = reg.resolve(str(ev.subject["version"]))
        arrays, meta = decode(reg.read(base, NPZ_NAME), reg.read(base, JSON_NAME))
        f = self.s.worse_factor
        arrays = {**arrays, "weights": arrays["weights"] * f, "mean": arrays["mean"] * f}
        meta = {k: v for k, v in meta.items() if k not in ("format", "format_version")}
        worse = reg.register(
            encode(arrays, meta),
            ModelMetadata(method=base.metadata.method, labels=base.metadata.labels,
                          site=ev.site, dataset_ids=base.metadata.dataset_ids,
                          parent_version=base.number,
                          description=f"{base.name} with its alpha x{f:g}: made worse on "
                          "purpose by adt fleet simulate --worse-candidate",
                          tags={"worse-on-purpose": "true"}),
            who="adt fleet simulate")
        self.worse = worse.name
        self.note(day, None, ev.site, "worse.registered",
                  f"{worse.name} registered: {base.name}'s alpha x{f:g} (worse on purpose)")
        assert ev.site is not None
        self.client.start_rollout(ev.site, worse.name, who="adt fleet simulate (admin)")
        self.collect(day, None)


def task_seed(seed: int, *parts: int) -> int:
    """The seed of one task (a drive: day, round, truck index) from the run's ``seed``."""
    h = seed
    for p in parts:
        h = (h * 1_000_003 + p) % (2**31 - 1)
    return h


def _map(executor: Executor, fn: Callable[[T], R], items: Sequence[T]) -> list[Outcome[R]]:
    """``fn`` of every item on the executor's long-lived workers (``submit``: their imports
    and compiled code stay warm from one round to the next), outcomes in input order."""
    futures = [executor.submit(fn, item) for item in items]
    return [f.result() for f in futures]


def _table(settings: FleetSettings, drives: Sequence[DriveOutcome]) -> list[DayRow]:
    rows = []
    for site in settings.sites:
        for day in range(1, settings.days + 1):
            ds = [d for d in drives if d.site == site and d.day == day]
            versions: dict[str, int] = {}
            for d in ds:
                versions[d.version] = versions.get(d.version, 0) + 1

            def mean(values: list[float | None]) -> float | None:
                v = [x for x in values if x is not None and math.isfinite(x)]
                return round(sum(v) / len(v), 6) if v else None

            rows.append(DayRow(
                site=site, day=day, ground=settings.ground_on(site, day), drives=len(ds),
                versions=dict(sorted(versions.items())),
                lat_err_rms_m=mean([d.lat_err_rms_m for d in ds]),
                lat_err_mean_m=mean([d.lat_err_mean_m for d in ds]),
                discrepancy_rms_rad=mean([d.discrepancy_rms_rad for d in ds]),
                completed=sum(d.completed for d in ds)))
    return rows


def simulate_fleet(settings: FleetSettings, url: str, home: Path, executor: Executor, *,
                   token: str | None = None, work: Path | None = None,
                   progress: Callable[[str], None] | None = None) -> FleetResult:
    """Run the simulated fleet against the service at ``url`` whose workspace is ``home``
    (its ``sites/`` gets the simulated sites' files; start it on a fresh workspace for a
    run that a seed repeats exactly). ``token``: the service's token for pushes, the
    trucks' resolves and reports (and, with ``worse_candidate``, an admin's rollout);
    ``work``: the trucks' folders (caches, telemetry buffers, recordings; default
    ``<home>/fleetsim``)."""
    t0 = time.perf_counter()
    work = work or home / "fleetsim"
    for site in settings.sites:
        if (home / "sites" / f"{site}.toml").exists() and not _ours(home, site):
            raise ConfigError(f"{home / 'sites' / site}.toml is not a simulated site's file: "
                              "choose other --sites or another --home")
    fleet = _Fleet(settings, url, home, token, executor, work, progress or (lambda _m: None))
    fleet.bootstrap()
    for day in range(1, settings.days + 1):
        fleet.day(day)
    aliases = _aliases(url, token, settings)
    return FleetResult(
        settings=settings, trucks=fleet.trucks,
        canary_trucks={s: settings.canary_trucks(s) for s in settings.sites},
        timeline=fleet.timeline, table=_table(settings, fleet.drives), drives=fleet.drives,
        aliases=aliases, worse_version=fleet.worse, wall_s=round(time.perf_counter() - t0, 1))


def _ours(home: Path, site: str) -> bool:
    text = (home / "sites" / f"{site}.toml").read_text(encoding="utf-8", errors="replace")
    return "simulated by adt fleet simulate" in text


def _aliases(url: str, token: str | None, settings: FleetSettings) -> dict[str, int]:
    from adt.registry import open_registry

    got = open_registry(url, token=token).aliases()
    names = {f"site-{s}" for s in settings.sites} | {f"site-{s}-canary" for s in settings.sites}
    return {k: v for k, v in sorted(got.items()) if k in names}
