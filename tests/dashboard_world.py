"""The dashboard tests' world (fixtures in tests/dashboard/conftest.py): a served workspace
with recordings ingested by the training service, two trained versions (one a site's, one its
canary), a retrain job's gate decision, a rejected recording, two trucks' telemetry sent
through the API and a rollout of the canary to one of them; an idle service whose jobs wait;
headless Chromium (Debian's ``chromium``, driven by Playwright) that records every request.

The world is built once per session (about 20 s: two short drives, the service's ingests
and retrain in a worker process, two small GP fits here) and served on 127.0.0.1 and a free
port.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest

import service_home
from adt.parallel import LocalExecutor
from adt.registry import LocalRegistry
from adt.registry.server import BackgroundServer
from adt.registry.tokens import TokenEntry, TokenStore, hash_token
from adt.service.client import ServiceClient
from adt.service.runner import TrainingService
from adt.sideslip.telemetry import DriveTelemetry
from adt.sideslip.telemetry_buffer import TelemetryBuffer, TelemetrySender

ROOT = Path(__file__).resolve().parents[1]
#: Where each page's screenshot goes (a test artifact; ``runs/`` is not committed).
SHOTS = Path(os.environ.get("ADT_DASHBOARD_SHOTS", ROOT / "runs" / "dashboard-screenshots"))
WAIT_S = 300.0

TOKENS = {"lead": "adt_test-dashboard-admin", "depot": "adt_test-dashboard-write",
          "truck-07": "adt_test-dashboard-read", "truck-12": "adt_test-dashboard-truck-12",
          "truck-14": "adt_test-dashboard-truck-14"}
ROLES = {"lead": "admin", "depot": "write", "truck-07": "read", "truck-12": "truck",
         "truck-14": "truck"}
#: The canary truck of the world's rollout (v2 on site-quarry-canary), and the other truck.
CANARY, OTHER = "truck-12", "truck-14"

#: quarry: retrained only when asked (the policy's threshold is far), its gate short;
#: badunits declares the wheel speed in km/h although the MCAP carries m/s (rejected).
SITE_FILES = {
    "quarry": 'extends = "default"\nname = "quarry"\n'
              "[retraining]\nmin_new_minutes = 1000\nlaps = 0.1\npromote = true\n",
    "badunits": 'extends = "default"\nname = "badunits"\n'
                '[signals.wheel_speed]\nmcap = { topic = "/wheel_speed", field = "speed", '
                'unit = "km/h" }\n',
}


def token_store() -> TokenStore:
    return TokenStore([TokenEntry(name=n, role=ROLES[n], sha256=hash_token(t))  # type: ignore[arg-type]
                       for n, t in TOKENS.items()])


def chromium_path() -> str:
    """Debian's chromium (``.ci/run`` installs it); its absence skips the browser tests
    outside CI and fails them in CI."""
    found = os.environ.get("ADT_CHROMIUM") or shutil.which("chromium")
    if found is None:
        message = "no chromium: apt-get install -y chromium (the browser tests drive it)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return found


@dataclass
class World:
    """The served workspace: its service, server, registry and what was made in it."""

    home: Path
    service: TrainingService
    server: BackgroundServer
    executor: LocalExecutor
    dataset: str
    jobs: dict[str, int] = field(default_factory=dict)

    @property
    def url(self) -> str:
        return self.server.url

    @property
    def registry(self) -> LocalRegistry:
        return self.service.registry

    def client(self, who: str = "depot") -> ServiceClient:
        return ServiceClient(self.url, TOKENS[who])


def make_home(root: Path) -> Path:
    """A workspace with this world's :data:`SITE_FILES`."""
    return service_home.make_home(root, SITE_FILES)


def train_versions(world: World) -> None:
    """v1 (production, site-quarry) and v2 (site-quarry-canary), fitted here on the dataset
    the service's ingest made."""
    from adt.gp_training import GpSettings
    from adt.pipeline.dataset import load_dataset
    from adt.workflows.registration import train_and_register

    data = [load_dataset(world.home / "datasets" / world.dataset)]
    reg = world.registry
    v1, _ = train_and_register(reg, data, GpSettings(max_points=120), site="quarry",
                               alias="production", description="quarry baseline",
                               tags={"stage": "ci"})
    reg.set_alias(v1.name, "site-quarry", who="lead")
    v2, _ = train_and_register(reg, data, GpSettings(max_points=200), site="quarry",
                               description="more support points", tags={"stage": "canary"})
    reg.set_alias(v2.name, "site-quarry-canary", who="lead")


def _drive_report(truck: str, drive: str, version: str, *, canary: bool, disc_rad: float,
                  lat_m: float, outside: int, ended: datetime, final: bool = True
                  ) -> dict[str, Any]:
    """One drive's report as the truck's :class:`DriveTelemetry` makes it, 10 min long and
    ending at ``ended`` (the world's drives spread over the last hours)."""
    t = DriveTelemetry(truck, drive, "quarry", version, model_ref="site-quarry",
                       canary=canary)
    t.add_motion(600.0, 4000.0)
    t.add_samples([k < outside for k in range(100)])
    for k in range(40):
        t.add_label(disc_rad * (1.0 if k % 2 else -1.0), prequential=0.8 * disc_rad)
    t.add_lateral_errors([lat_m, -lat_m])
    report = t.report(final=final)
    report.update(started_at=(ended - timedelta(minutes=10)).isoformat(),
                  ended_at=ended.isoformat())
    return report


def report_telemetry(world: World, root: Path) -> None:
    """The trucks' telemetry sent by their own buffers and tokens through the API: six
    drives of quarry's model (four of truck-14, two of truck-12), then a rollout of v2 to
    truck-12 started by the admin, two canary drives of truck-12 on v2 and one it is still
    on (not ended)."""
    site_model = f"v{world.registry.aliases()['site-quarry']}"
    now = datetime.now(UTC).replace(microsecond=0)
    buffers = {truck: TelemetryBuffer(root / truck, truck) for truck in (CANARY, OTHER)}

    def send(truck: str, version: str, hours_ago: float, disc: float, lat: float,
             outside: int, *, canary: bool = False, final: bool = True) -> None:
        buf = buffers[truck]
        buf.add(_drive_report(truck, buf.new_drive(), version, canary=canary, disc_rad=disc,
                              lat_m=lat, outside=outside, final=final,
                              ended=now - timedelta(hours=hours_ago)))
        got = TelemetrySender(buf, world.url, TOKENS[truck]).flush()
        assert (got.accepted, got.error) == (1, None), got

    for k, (disc, lat) in enumerate([(0.010, 0.12), (0.012, 0.15), (0.016, 0.18),
                                     (0.021, 0.22)]):
        send(OTHER, site_model, 8.0 - 2 * k, disc, lat, outside=2 + 2 * k)
    send(CANARY, site_model, 7.0, 0.011, 0.13, outside=3)
    send(CANARY, site_model, 5.0, 0.015, 0.17, outside=5)
    rollout = ServiceClient(world.url, TOKENS["lead"]).start_rollout(
        "quarry", "v2", [CANARY], who="lead: v2 to one truck first")
    world.jobs["rollout"] = rollout.id
    send(CANARY, "v2", 3.0, 0.008, 0.11, outside=1, canary=True)
    send(CANARY, "v2", 1.0, 0.007, 0.10, outside=1, canary=True)
    send(CANARY, "v2", 0.1, 0.006, 0.09, outside=0, canary=True, final=False)


@dataclass
class Idle:
    """A service on a fresh workspace that runs no job until :meth:`start` (its dispatcher
    is not started: what is pushed stays queued)."""

    home: Path
    service: TrainingService
    server: BackgroundServer
    started: bool = False

    @property
    def url(self) -> str:
        return self.server.url

    def start(self) -> None:
        self.service.start()
        self.started = True


class Browser:
    """A headless Chromium page that records the URL of every request it makes and every
    script error."""

    def __init__(self, page: Any) -> None:
        self.page = page
        self.requests: list[str] = []
        self.errors: list[str] = []
        page.on("request", lambda r: self.requests.append(r.url))
        page.on("pageerror", lambda e: self.errors.append(str(e)))

    def shot(self, name: str, *, full_page: bool = True) -> Path:
        """A screenshot (of the whole page, or of the viewport) into :data:`SHOTS`."""
        SHOTS.mkdir(parents=True, exist_ok=True)
        path = SHOTS / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=full_page)
        return path

    def use_token(self, url: str, who: str) -> None:
        """Type ``who``'s token (:data:`TOKENS`) into the page at ``url`` (kept for the tab)."""
        from playwright.sync_api import expect

        self.page.goto(url + "/")
        self.page.fill("#token-input", TOKENS[who])
        self.page.click("#token-form button[type=submit]")
        expect(self.page.locator("#token-state")).to_have_text("token set (this tab)")

    def outside_loopback(self) -> list[str]:
        """Every request that went elsewhere than 127.0.0.1."""
        return [u for u in self.requests
                if urlsplit(u).scheme not in ("data", "blob", "about")
                and urlsplit(u).hostname != "127.0.0.1"]
