"""The fleet loop in the service: telemetry in, drift noticed, a canary first.

:class:`FleetControl` belongs to a :class:`~adt.service.runner.TrainingService`. It takes
the trucks' telemetry (:mod:`adt.service.telemetry`) and, after each batch that ended a
drive, applies the site's ``[retraining]`` policy to it, one decision at a time (a lock):

- no rollout active: the telemetry rules (:func:`adt.service.fleet_rules.drift`) over the
  site's last drives on its model; when one holds, a drift is recorded (a
  ``drift.detected`` event with why) and a retrain queued on the recordings received since
  (trigger ``drift``), or, with fewer than ``drift_min_minutes`` of them accepted, the site
  waits for recordings (``site.waiting``) and the retrain is queued when they are in.
- a rollout active: once its canary trucks have ended ``canary_drives`` drives on the
  candidate, their figures are compared with the incumbent's trucks'
  (:func:`adt.service.fleet_rules.canary_verdict`): better moves ``site-NAME`` to the
  candidate, worse moves ``site-NAME-canary`` back to the incumbent; both are alias moves
  whose ``who`` carries the deciding figures, and ``rollout.promoted`` or
  ``rollout.rolled_back`` events.

A candidate that passes the gate of a site whose policy names ``canary_trucks`` starts a
rollout (:meth:`FleetControl.start_rollout`) instead of moving ``site-NAME``. While one is
active, :meth:`FleetControl.ref_for_truck` answers a canary truck's resolve of
``site-NAME`` with the candidate (the served registry asks it for ``?truck=``); every other
truck gets ``site-NAME`` as it is.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from pathlib import Path
from typing import Any, Protocol

from pydantic import ValidationError

from adt.errors import AdtError, ConfigError, ModelNotFoundError, RegistryError, one_line
from adt.pipeline import RetrainingPolicy, known_sites
from adt.registry import LocalRegistry
from adt.service.db import ServiceDb, utc_iso
from adt.service.fleet_rules import CanaryVerdict, canary_verdict, drift, median
from adt.service.records import FINAL_STATES
from adt.service.rollouts import Drift, Rollout, RolloutStore
from adt.service.telemetry import (
    DriveFigures,
    ReportResult,
    TelemetryReport,
    TelemetryStore,
    parse_report,
    refusal,
)
from adt.workflows import site_alias

log = logging.getLogger(__name__)

#: Most drives a rule or comparison reads at once.
MAX_DRIVES = 10_000


def canary_alias(site: str) -> str:
    """The alias a site's canary runs: ``site-<name>-canary``."""
    return f"{site_alias(site)}-canary"


class _Paths(Protocol):
    @property
    def db(self) -> Path: ...
    @property
    def sites(self) -> Path: ...


class FleetHost(Protocol):
    """What the fleet needs of its :class:`~adt.service.runner.TrainingService`."""

    registry: LocalRegistry
    db: ServiceDb

    @property
    def paths(self) -> _Paths: ...

    def _policy(self, site: str) -> RetrainingPolicy | None: ...
    def _accepted(self, site: str) -> dict[str, float]: ...
    @staticmethod
    def _retrain_inputs(site: str, policy: RetrainingPolicy, datasets: dict[str, float],
                        trigger: str) -> dict[str, Any]: ...
    def record_event(self, kind: str, site: str | None, subject: dict[str, Any]) -> None: ...
    def wake(self) -> None: ...
    def check_site(self, site: str) -> None: ...


class FleetControl:
    """The telemetry, drifts and rollouts of ``service``."""

    def __init__(self, service: FleetHost) -> None:
        self.svc = service
        self.telemetry = TelemetryStore(service.paths.db)
        self.store = RolloutStore(service.paths.db)
        self._lock = threading.RLock()

    # -- telemetry in --------------------------------------------------------------------

    def report(self, items: list[Any], *, who: str | None, truck_only: str | None = None
               ) -> list[ReportResult]:
        """Take a batch of reports (each validated on its own; a bad one is refused with
        its reason, the others are kept). ``truck_only``: the token may report for this
        truck only (a ``truck`` token's name). Then the policy of each site whose drive
        ended is applied."""
        results: list[ReportResult | None] = [None] * len(items)
        valid: list[tuple[int, TelemetryReport]] = []
        sites = set(known_sites(self.svc.paths.sites))
        for i, item in enumerate(items):
            try:
                r = parse_report(item)
            except (ValidationError, ValueError, RecursionError) as exc:
                why = refusal(exc) if not isinstance(exc, RecursionError) else \
                    "bad report: nested too deeply"
                results[i] = ReportResult(key=None, status="refused", reason=why)
                continue
            if truck_only is not None and r.truck != truck_only:
                results[i] = ReportResult(key=r.key, status="refused", reason=(
                    f"token '{truck_only}' may report for truck '{truck_only}' only"))
            elif r.site not in sites:
                results[i] = ReportResult(key=r.key, status="refused",
                                          reason=f"unknown site '{r.site}'")
            else:
                valid.append((i, r))
        stored = self.telemetry.add([r for _, r in valid], who=who, received_at=utc_iso())
        ended = set()
        for (i, r), res in zip(valid, stored, strict=True):
            results[i] = res
            if res.status == "accepted" and r.final:
                ended.add(r.site)
        for site in sorted(ended):
            self.evaluate(site)
        return [r for r in results if r is not None]

    # -- the decisions -------------------------------------------------------------------

    def _policy(self, site: str) -> RetrainingPolicy | None:
        try:
            return self.svc._policy(site)
        except AdtError as exc:
            log.warning("site %s: %s", site, one_line(exc))
            return None

    def _model(self, site: str) -> int | None:
        return self.svc.registry.aliases().get(site_alias(site))

    def evaluate(self, site: str) -> None:
        """Apply the site's policy to its telemetry: judge its active rollout, else look
        for drift."""
        with self._lock:
            policy = self._policy(site)
            rollout = self.store.active(site)
            if rollout is not None:
                self._judge(rollout)
            elif policy is not None:
                self._check_drift(site, policy)

    def kick(self, site: str) -> None:
        """A recording was ingested or a retrain ended: a drift waiting for recordings may
        get its retrain now."""
        with self._lock:
            d = self.store.open_drift(site)
            policy = self._policy(site)
            if d is not None and d.state == "waiting" and policy is not None:
                self._retrain_for(d, policy, first=False)

    def resume(self) -> None:
        """At the service's start: close the drifts whose retrain ended while it was
        stopped, and apply every site's policy once."""
        with self._lock:
            for d in self.store.drifts(limit=MAX_DRIVES):
                if d.state == "retraining" and d.job is not None:
                    with contextlib.suppress(AdtError):
                        job = self.svc.db.job(d.job)
                        if job.state in FINAL_STATES:
                            self.retrain_ended(job.site, job.inputs, job.state,
                                               job.outputs, job.error)
            sites = ({r.site for r in self.store.rollouts(state="active")}
                     | {d.site for d in self.store.drifts(limit=MAX_DRIVES)
                        if d.state != "closed"})
        for site in sorted(sites):
            self.evaluate(site)
            self.kick(site)

    def _check_drift(self, site: str, policy: RetrainingPolicy) -> None:
        if policy.drift_drives == 0 or self.store.open_drift(site) is not None:
            return
        model = self._model(site)
        if model is None:
            return
        drives = [d for d in self.telemetry.drives(
            site=site, model=model, after=self.store.last_mark(site), final=True,
            limit=max(50, 4 * policy.drift_drives)) if not d.canary]
        found = drift(policy, drives)
        if found is None:
            return
        d = self.store.add_drift(site=site, model=model, rule=found.rule,
                                 figures=found.model_dump(), at_telemetry=self.telemetry.last_id())
        if d is None:
            return
        self.svc.record_event("drift.detected", site, {
            "drift": d.id, "version": f"v{model}", "rule": found.rule, "why": found.summary(),
            "median": round(found.median, 6), "threshold": found.threshold,
            "drives": found.drives})
        self._retrain_for(d, policy, first=True)

    def _drift_datasets(self, d: Drift) -> dict[str, float]:
        """The accepted datasets of the recordings received since the drift, and their
        driving [min]."""
        accepted = self.svc._accepted(d.site)
        out: dict[str, float] = {}
        for rec_id in self.store.recordings_after(d.site, d.after_recording):
            rec = self.svc.db.recording(rec_id)
            if rec is not None and rec.state == "accepted" and rec.dataset in accepted:
                out[rec.dataset] = accepted[rec.dataset]
        return out

    def _retrain_for(self, d: Drift, policy: RetrainingPolicy, *, first: bool) -> None:
        chosen = self._drift_datasets(d)
        minutes = sum(chosen.values())
        if not chosen or minutes < policy.drift_min_minutes:
            if first:
                self.svc.record_event("site.waiting", d.site, {
                    "drift": d.id, "minutes": round(minutes, 3),
                    "min_minutes": policy.drift_min_minutes,
                    "why": "waiting for recordings made since the drift"})
            return
        inputs = {**self.svc._retrain_inputs(d.site, policy, chosen, "drift"), "drift": d.id}
        job = self.svc.db.submit("retrain", d.site, inputs, who="adt service (drift)",
                                 unless_active=True)
        if job is None:  # a retrain of the site runs: this one is queued when it ends
            return
        self.store.drift_retraining(d.id, job.id)
        self.svc.record_event("retrain.triggered", d.site, {
            "job": job.id, "drift": d.id, "trigger": "drift", "new_minutes": round(minutes, 3),
            "datasets": len(chosen)})
        self.svc.wake()

    def retrain_ended(self, site: str, inputs: dict[str, Any], state: str,
                      outputs: dict[str, Any], error: str | None) -> None:
        """A retrain job ended: close its drift (the outcome in one line)."""
        drift_id = inputs.get("drift")
        if not isinstance(drift_id, int):
            return
        if state == "succeeded":
            outcome = (f"{outputs.get('version')}: "
                       f"{'on canary' if outputs.get('rollout') else outputs.get('reason')}")
            if outputs.get("rollout"):
                outcome += f" (rollout {outputs['rollout']})"
        else:
            outcome = f"retrain {state}: {error or 'no reason given'}"
        with self._lock:
            self.store.close_drift(drift_id, outcome, self.telemetry.last_id())

    # -- rollouts ------------------------------------------------------------------------

    def wants_canary(self, policy: RetrainingPolicy, site: str) -> bool:
        """Whether a passing candidate of ``site`` goes to a canary first: the policy
        promotes, names canary trucks, and the site has a model to compare with."""
        return bool(policy.promote and policy.canary_trucks and self._model(site) is not None)

    def start_rollout(self, site: str, candidate: int, trucks: list[str],
                      policy: RetrainingPolicy, *, job: int | None, who: str,
                      token: str | None = None) -> Rollout:
        """Put ``candidate`` on ``site-NAME-canary`` for ``trucks`` against the site's
        model now (the rollout row first, then the alias: a restart that reruns the job
        finds the rollout and moves the alias again, which changes nothing)."""
        if not trucks:
            raise ConfigError(f"a rollout of site '{site}' needs canary trucks (the policy's "
                              "canary_trucks, or give them)")
        with self._lock:
            incumbent = self._model(site)
            if incumbent == candidate:
                raise ConfigError(f"v{candidate} is site-{site}'s model already")
            self.svc.registry.resolve(f"v{candidate}")
            rollout, created = self.store.start(
                site=site, alias=site_alias(site), canary_alias=canary_alias(site),
                candidate=candidate, incumbent=incumbent, trucks=list(trucks),
                drives=policy.canary_drives, metric=policy.canary_metric,
                margin_pct=policy.canary_margin_pct, start_telemetry=self.telemetry.last_id(),
                job=job, who=who)
            before = self.svc.registry.aliases().get(rollout.canary_alias)
            self.svc.registry.set_alias(
                f"v{candidate}", rollout.canary_alias,
                who=f"{who}: rollout {rollout.id}, canary for {', '.join(trucks)}",
                token=token)
            if before != candidate:
                self.svc.record_event("alias.moved", site, {
                    "alias": rollout.canary_alias,
                    "from": None if before is None else f"v{before}",
                    "to": f"v{candidate}", "rollout": rollout.id, "job": job})
            if created:
                self.svc.record_event("rollout.started", site, {
                    "rollout": rollout.id, "candidate": f"v{candidate}",
                    "incumbent": None if incumbent is None else f"v{incumbent}",
                    "trucks": list(trucks), "drives": rollout.drives,
                    "metric": rollout.metric, "margin_pct": rollout.margin_pct, "job": job})
        return rollout

    def _sides(self, r: Rollout) -> tuple[list[DriveFigures], list[DriveFigures]]:
        """The canary's first ``drives`` ended drives on the candidate, and as many of the
        incumbent's latest by other trucks since the start (topped up with the latest
        before it)."""
        cand = int(r.candidate[1:])
        canary = [d for d in self.telemetry.drives(site=r.site, model=cand,
                                                   after=r.start_telemetry, limit=MAX_DRIVES)
                  if d.truck in r.trucks][: r.drives]
        if r.incumbent is None:
            return canary, []
        inc = int(r.incumbent[1:])
        during = [d for d in self.telemetry.drives(site=r.site, model=inc,
                                                   after=r.start_telemetry, limit=MAX_DRIVES)
                  if d.truck not in r.trucks][-r.drives:]
        if len(during) < r.drives:
            before = self.telemetry.drives(site=r.site, model=inc, before=r.start_telemetry,
                                           limit=r.drives - len(during))
            during = before + during
        return canary, during

    def _judge(self, r: Rollout) -> None:
        canary, incumbent = self._sides(r)
        progress = {"canary_drives": len(canary), "needed": r.drives,
                    "incumbent_drives": len(incumbent)}
        if len(canary) < r.drives:
            self.store.note(r.id, progress)
            return
        verdict = canary_verdict(r.metric, r.margin_pct, canary, incumbent)
        if verdict is None:
            self.store.note(r.id, {**progress, "waiting": f"no drive gives {r.metric}"})
            return
        if verdict.better:
            self._promote(r, verdict, who="adt service")
        else:
            self._roll_back(r, verdict, state="rolled_back", who="adt service")

    def _figures(self, r: Rollout, verdict: CanaryVerdict | None) -> dict[str, Any]:
        canary, incumbent = self._sides(r)
        out: dict[str, Any] = {
            "canary_drive_ids": [f"{d.truck}/{d.drive}" for d in canary],
            "incumbent_drive_ids": [f"{d.truck}/{d.drive}" for d in incumbent]}
        if verdict is not None:
            out.update(verdict.figures())
        return out

    def _promote(self, r: Rollout, verdict: CanaryVerdict | None, *, who: str,
                 forced: bool = False, token: str | None = None) -> Rollout:
        cand = int(r.candidate[1:])
        inc = None if r.incumbent is None else int(r.incumbent[1:])
        why = verdict.summary() if verdict is not None else "no comparison yet"
        text = f"{who}: rollout {r.id} {'forced' if forced else 'promoted'}: {why}"
        now = self._model(r.site)
        try:
            if now != cand:
                self.svc.registry.set_alias(r.candidate, r.alias, who=text, only_if_at=inc,
                                            token=token)
        except RegistryError as exc:  # site-NAME moved meanwhile (an admin): not ours now
            return self._end(r, "stopped", f"{r.alias} moved meanwhile: {one_line(exc)}",
                             self._figures(r, verdict), who)
        ended = self._end(r, "promoted", text, self._figures(r, verdict), who)
        if now != cand:
            self.svc.record_event("alias.moved", r.site, {
                "alias": r.alias, "from": None if now is None else f"v{now}",
                "to": r.candidate, "rollout": r.id, "why": why})
        return ended

    def _roll_back(self, r: Rollout, verdict: CanaryVerdict | None, *, state: str,
                   who: str, token: str | None = None) -> Rollout:
        why = verdict.summary() if verdict is not None else "stopped by an admin"
        verb = "rolled back" if state == "rolled_back" else "stopped"
        text = f"{who}: rollout {r.id} {verb}: {why}"
        if r.incumbent is not None:
            before = self.svc.registry.aliases().get(r.canary_alias)
            self.svc.registry.set_alias(r.incumbent, r.canary_alias, who=text, token=token)
            if before != int(r.incumbent[1:]):
                self.svc.record_event("alias.moved", r.site, {
                    "alias": r.canary_alias, "from": None if before is None else f"v{before}",
                    "to": r.incumbent, "rollout": r.id, "why": why})
        return self._end(r, state, text, self._figures(r, verdict), who)

    def _end(self, r: Rollout, state: str, reason: str, figures: dict[str, Any],
             who: str) -> Rollout:
        ended = self.store.end(r.id, state, reason=reason, figures=figures,  # type: ignore[arg-type]
                               end_telemetry=self.telemetry.last_id())
        if ended is None:
            return self.store.rollout(r.id)
        self.svc.record_event(f"rollout.{state}", r.site, {
            "rollout": r.id, "candidate": r.candidate, "incumbent": r.incumbent,
            "why": reason, "who": who, "metric": figures.get("metric"),
            "canary_value": figures.get("canary"), "incumbent_value": figures.get("incumbent"),
            "change_pct": figures.get("change_pct")})
        return ended

    # -- an admin's acts -----------------------------------------------------------------

    def start(self, site: str, version: str, trucks: list[str] | None, *, who: str,
              token: str | None = None) -> Rollout:
        """Put a registered version on the site's canary by hand (no gate): the policy's
        canary trucks unless ``trucks`` are given, judged as the policy says; ``token``: the
        name of the token that authorised it, kept in the alias history."""
        self.svc.check_site(site)
        policy = self._policy(site) or RetrainingPolicy()
        number = self.svc.registry.resolve(version).number
        if self._model(site) is None:
            raise ConfigError(f"site '{site}' has no model (site-{site}) to compare a canary "
                              "with: move the alias instead")
        return self.start_rollout(site, number, list(trucks or policy.canary_trucks), policy,
                                  job=None, who=who, token=token)

    def stop(self, rollout_id: int, *, who: str, token: str | None = None) -> Rollout:
        """End an active rollout: the canary trucks go back to the incumbent (``token`` as
        in :meth:`start`)."""
        with self._lock:
            r = self.store.rollout(rollout_id)
            if r.state != "active":
                raise ConfigError(f"rollout {rollout_id} is {r.state} already")
            return self._roll_back(r, None, state="stopped", who=who, token=token)

    def promote(self, rollout_id: int, *, who: str, token: str | None = None) -> Rollout:
        """End an active rollout by moving ``site-NAME`` to its candidate now, whatever
        the figures say (they are kept with it; ``token`` as in :meth:`start`)."""
        with self._lock:
            r = self.store.rollout(rollout_id)
            if r.state != "active":
                raise ConfigError(f"rollout {rollout_id} is {r.state} already")
            canary, incumbent = self._sides(r)
            verdict = canary_verdict(r.metric, r.margin_pct, canary, incumbent)
            return self._promote(r, verdict, who=who, forced=True, token=token)

    # -- reading -------------------------------------------------------------------------

    def ref_for_truck(self, ref: str, truck: str) -> str | None:
        """What ``truck`` resolving ``ref`` gets instead: the candidate of the active
        rollout of alias ``ref`` when the truck is one of its canary trucks, else None."""
        if not ref.startswith("site-"):
            return None
        got = self.store.active_for_alias(ref)
        if got is None or truck not in got[1]:
            return None
        return f"v{got[0]}"

    def site_fleet(self, site: str) -> dict[str, Any]:
        """The site's telemetry, drift and rollout as ``adt sites show`` reports them."""
        model = self._model(site)
        policy = self._policy(site)
        k = policy.drift_drives if policy is not None and policy.drift_drives else 10
        drives = [] if model is None else [
            d for d in self.telemetry.drives(site=site, model=model, limit=k) if not d.canary]
        figures: dict[str, Any] = {"drives": len(drives)}
        for name in ("discrepancy_rms_rad", "outside_share", "lat_err_rms_m"):
            values = [v for d in drives if (v := d.metric(name)) is not None]
            figures[f"median_{name}"] = round(median(values), 6) if values else None
        rollouts = self.store.rollouts(site=site, limit=1)
        drifts = self.store.drifts(site, limit=1)
        return {"telemetry": figures,
                "rollout": rollouts[-1].model_dump() if rollouts else None,
                "drift": drifts[-1].model_dump() if drifts else None}

    def version_of(self, ref: str) -> int | None:
        """The number ``ref`` names now, or None."""
        try:
            return self.svc.registry.resolve(ref).number
        except ModelNotFoundError:
            return None
