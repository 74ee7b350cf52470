"""Talking to the training service: over HTTP (:class:`ServiceClient`, what ``adt push``,
``adt jobs`` and ``adt sites`` use with a URL) or in a workspace's own database
(:class:`LocalService`, the same calls without a server). Both answer the same records."""

from __future__ import annotations

import json
import os
import tarfile
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, Protocol
from urllib.parse import quote, urlencode

from pydantic import BaseModel

from adt.errors import (
    ConfigError,
    IntegrityError,
    JobNotFoundError,
    RegistryError,
    RegistryUnreachableError,
    ServiceError,
)
from adt.http_transport import Transport
from adt.pipeline import BAG_METADATA, bag_sha256, bag_split_files, file_sha256, is_rosbag2
from adt.service.recordings import check_name
from adt.service.records import Event, Job, Recording, SiteStatus
from adt.service.rollouts import Rollout
from adt.service.telemetry import DriveFigures

#: Largest JSON answer read [bytes].
MAX_ANSWER_BYTES = 64 << 20
#: Upload block size [bytes].
UPLOAD_BLOCK = 1 << 20


class PushReceipt(BaseModel):
    """What the service answered to one push."""

    recording: Recording
    created: bool
    job: int | None = None


class Service(Protocol):
    """What ``adt jobs`` and ``adt sites`` need of a service, remote or local."""

    def jobs(self, *, state: str | None = None, site: str | None = None,
             kind: str | None = None, limit: int = 1000) -> list[Job]: ...
    def job(self, job_id: int) -> Job: ...
    def logs(self, job_id: int) -> list[str]: ...
    def cancel(self, job_id: int) -> Job: ...
    def retry(self, job_id: int) -> Job: ...
    def submit_retrain(self, site: str, *, who: str | None = None) -> Job: ...
    def sites(self) -> list[SiteStatus]: ...
    def site(self, name: str) -> SiteStatus: ...
    def events(self, since: int = 0, limit: int = 1000) -> list[Event]: ...


@contextmanager
def _bag_tar(folder: Path) -> Iterator[IO[bytes]]:
    """A temporary tar of a bag folder's metadata.yaml and split files, open for reading."""
    with tempfile.TemporaryFile() as tmp:
        with tarfile.open(fileobj=tmp, mode="w:") as tar:
            for f in [folder / BAG_METADATA, *bag_split_files(folder)]:
                tar.add(f, arcname=f.relative_to(folder).as_posix(), recursive=False)
        tmp.seek(0)
        yield tmp


def identify(path: Path) -> tuple[str, str]:
    """(sha256, kind) of a file or bag folder as the service names it."""
    if path.is_dir():
        if not is_rosbag2(path):
            raise ConfigError(f"{path}: a folder is pushed only as a rosbag2 bag (no "
                              f"{BAG_METADATA})")
        return bag_sha256(path)[0], "rosbag2"
    if not path.is_file():
        raise ConfigError(f"{path}: no such file or folder")
    return file_sha256(path), "file"


def _query(**params: str | int | None) -> str:
    """A query string of the ``params`` that are given (not None), in their order."""
    return urlencode({k: v for k, v in params.items() if v is not None})


class ServiceClient:
    """The service at ``url`` (an ``adt serve --service``), with a bearer ``token``."""

    def __init__(self, url: str, token: str | None = None, *, timeout_s: float = 60.0) -> None:
        self._t = Transport(url, token=token, timeout_s=timeout_s, retries=2)
        self.url = self._t.url

    def _call(self, method: str, path: str, payload: dict[str, Any] | None = None) -> Any:
        body = None if payload is None else json.dumps(payload).encode()
        headers = {"Content-Type": "application/json"} if body is not None else {}
        ans = self._t.request(method, path, body, headers, limit=MAX_ANSWER_BYTES)
        return self._answer(ans.status, ans.data, path)

    def _answer(self, status: int, data: bytes, path: str) -> Any:
        try:
            doc = json.loads(data) if data else None
        except ValueError:
            raise RegistryError(f"{self.url}{path}: answer {status} is not JSON") from None
        if status >= 400:
            msg = doc.get("error") if isinstance(doc, dict) else None
            text = f"{self.url}: {msg or f'HTTP {status}'}"
            if status == 404:
                raise JobNotFoundError(text)
            if status == 422 and "hash" in str(msg):
                raise IntegrityError(text)
            raise ServiceError(text)
        return doc

    def push(self, path: Path, site: str) -> PushReceipt:
        """Upload a file or bag folder as a recording of ``site`` (its sha256 computed here
        and again by the server; a held one is recognised and not sent twice)."""
        name = check_name(path.name)
        sha256, kind = identify(path)
        query = urlencode({"site": site, "name": name, "sha256": sha256, "kind": kind})
        route = f"/v1/recordings?{query}"
        for attempt in range(3):
            try:
                with (_bag_tar(path) if kind == "rosbag2" else open(path, "rb")) as fh:
                    size = os.fstat(fh.fileno()).st_size
                    ans = self._t.request(
                        "PUT", route, fh,  # type: ignore[arg-type]  # streamed by http.client
                        {"Content-Type": "application/octet-stream",
                         "Content-Length": str(size)}, limit=MAX_ANSWER_BYTES)
                return PushReceipt.model_validate(self._answer(ans.status, ans.data, route))
            except RegistryUnreachableError:
                if attempt == 2:
                    raise
                time.sleep(0.5 * (attempt + 1))
        raise AssertionError("unreachable")  # pragma: no cover

    def jobs(self, *, state: str | None = None, site: str | None = None,
             kind: str | None = None, limit: int = 1000) -> list[Job]:
        """Jobs, oldest first."""
        q = _query(state=state, site=site, kind=kind, limit=limit)
        return [Job.model_validate(j) for j in self._call("GET", f"/v1/jobs?{q}")["jobs"]]

    def job(self, job_id: int) -> Job:
        """One job."""
        return Job.model_validate(self._call("GET", f"/v1/jobs/{int(job_id)}"))

    def logs(self, job_id: int) -> list[str]:
        """A job's log lines."""
        return list(self._call("GET", f"/v1/jobs/{int(job_id)}/log")["lines"])

    def cancel(self, job_id: int) -> Job:
        """Cancel a queued or running job."""
        return Job.model_validate(self._call("POST", f"/v1/jobs/{int(job_id)}/cancel"))

    def retry(self, job_id: int) -> Job:
        """Queue a failed or cancelled job again."""
        return Job.model_validate(self._call("POST", f"/v1/jobs/{int(job_id)}/retry"))

    def submit_retrain(self, site: str, *, who: str | None = None) -> Job:
        """Queue a retrain of ``site``."""
        return Job.model_validate(self._call("POST", "/v1/jobs", {
            "kind": "retrain", "site": site, **({"who": who} if who else {})}))

    def sites(self) -> list[SiteStatus]:
        """Every site."""
        return [SiteStatus.model_validate(s) for s in self._call("GET", "/v1/sites")]

    def site(self, name: str) -> SiteStatus:
        """One site."""
        return SiteStatus.model_validate(self._call("GET", f"/v1/sites/{quote(name, safe='')}"))

    def events(self, since: int = 0, limit: int = 1000) -> list[Event]:
        """Events after ``since``."""
        doc = self._call("GET", f"/v1/events?{urlencode({'since': since, 'limit': limit})}")
        return [Event.model_validate(e) for e in doc["events"]]

    def rollouts(self, *, site: str | None = None, state: str | None = None,
                 limit: int = 1000) -> list[Rollout]:
        """Rollouts, oldest first."""
        q = _query(site=site, state=state, limit=limit)
        return [Rollout.model_validate(r) for r in
                self._call("GET", f"/v1/rollouts?{q}")["rollouts"]]

    def rollout(self, rollout_id: int) -> Rollout:
        """One rollout."""
        return Rollout.model_validate(self._call("GET", f"/v1/rollouts/{int(rollout_id)}"))

    def start_rollout(self, site: str, version: str, trucks: list[str] | None = None, *,
                      who: str | None = None) -> Rollout:
        """Put a registered version on a site's canary (an admin's token)."""
        body: dict[str, Any] = {"site": site, "version": version}
        if trucks:
            body["trucks"] = trucks
        if who:
            body["who"] = who
        return Rollout.model_validate(self._call("POST", "/v1/rollouts", body))

    def stop_rollout(self, rollout_id: int, *, who: str | None = None) -> Rollout:
        """End a rollout: its canary trucks go back (an admin's token)."""
        return Rollout.model_validate(self._call(
            "POST", f"/v1/rollouts/{int(rollout_id)}/stop", {"who": who} if who else None))

    def promote_rollout(self, rollout_id: int, *, who: str | None = None) -> Rollout:
        """End a rollout by moving site-NAME to its candidate now (an admin's token)."""
        return Rollout.model_validate(self._call(
            "POST", f"/v1/rollouts/{int(rollout_id)}/promote", {"who": who} if who else None))

    def drives(self, *, site: str | None = None, truck: str | None = None,
               limit: int = 1000) -> list[DriveFigures]:
        """Drives' figures from the trucks' telemetry, oldest first."""
        q = _query(site=site, truck=truck, limit=limit)
        return [DriveFigures.model_validate(d) for d in
                self._call("GET", f"/v1/telemetry/drives?{q}")["drives"]]


class LocalService:
    """The service's database in workspace ``home`` (no server needed); a submitted job is
    run by the service when it runs on this home."""

    def __init__(self, home: Path, registry: Path) -> None:
        from adt.registry import LocalRegistry
        from adt.service.runner import ServiceHome, TrainingService

        if not ServiceHome(home).db.is_file():
            raise ServiceError(f"{home}: no training service there (no "
                               f"{ServiceHome(home).db.relative_to(home)}; start one with "
                               "adt serve --service)")
        self._svc = TrainingService(home, LocalRegistry(registry), executor=None)
        self.db = self._svc.db

    def jobs(self, *, state: str | None = None, site: str | None = None,
             kind: str | None = None, limit: int = 1000) -> list[Job]:
        """Jobs, oldest first."""
        return self.db.jobs(state=state, site=site, kind=kind, limit=limit)

    def job(self, job_id: int) -> Job:
        """One job."""
        return self.db.job(job_id)

    def logs(self, job_id: int) -> list[str]:
        """A job's log lines."""
        return self.db.logs(job_id)

    def cancel(self, job_id: int) -> Job:
        """Cancel a queued or running job."""
        return self.db.cancel(job_id)

    def retry(self, job_id: int) -> Job:
        """Queue a failed or cancelled job again."""
        return self.db.retry(job_id)

    def submit_retrain(self, site: str, *, who: str | None = None) -> Job:
        """Queue a retrain of ``site``."""
        return self._svc.submit_retrain(site, who=who)

    def sites(self) -> list[SiteStatus]:
        """Every site."""
        return self._svc.sites()

    def site(self, name: str) -> SiteStatus:
        """One site."""
        self._svc.check_site(name)
        return self._svc.site_status(name)

    def events(self, since: int = 0, limit: int = 1000) -> list[Event]:
        """Events after ``since``."""
        return self.db.events_since(since, limit)

    def rollouts(self, *, site: str | None = None, state: str | None = None,
                 limit: int = 1000) -> list[Rollout]:
        """Rollouts, oldest first."""
        return self._svc.fleet.store.rollouts(site=site, state=state, limit=limit)

    def rollout(self, rollout_id: int) -> Rollout:
        """One rollout."""
        return self._svc.fleet.store.rollout(rollout_id)

    def start_rollout(self, site: str, version: str, trucks: list[str] | None = None, *,
                      who: str | None = None) -> Rollout:
        """Put a registered version on a site's canary."""
        return self._svc.fleet.start(site, version, trucks, who=who or _login())

    def stop_rollout(self, rollout_id: int, *, who: str | None = None) -> Rollout:
        """End a rollout: its canary trucks go back."""
        return self._svc.fleet.stop(rollout_id, who=who or _login())

    def promote_rollout(self, rollout_id: int, *, who: str | None = None) -> Rollout:
        """End a rollout by moving site-NAME to its candidate now."""
        return self._svc.fleet.promote(rollout_id, who=who or _login())

    def drives(self, *, site: str | None = None, truck: str | None = None,
               limit: int = 1000) -> list[DriveFigures]:
        """Drives' figures from the trucks' telemetry, oldest first."""
        return self._svc.fleet.telemetry.drives(site=site, truck=truck, final=None,
                                                limit=limit)


def _login() -> str:
    """Who acts on the home's own database: the login name."""
    import getpass

    try:
        return getpass.getuser()
    except (KeyError, OSError):
        return "admin"


def wait_for(service: Service, job_ids: list[int], timeout_s: float,
             poll_s: float = 0.5) -> list[Job]:
    """The jobs once every one has ended (succeeded, failed or cancelled); a ServiceError
    naming those still open after ``timeout_s`` [s]."""
    from adt.service.records import FINAL_STATES

    deadline = time.monotonic() + timeout_s
    while True:
        jobs = [service.job(j) for j in job_ids]
        open_ = [j for j in jobs if j.state not in FINAL_STATES]
        if not open_:
            return jobs
        if time.monotonic() > deadline:
            raise ServiceError(f"timed out after {timeout_s:g} s waiting for job(s) "
                               + ", ".join(f"{j.id} ({j.state})" for j in open_))
        time.sleep(poll_s)

