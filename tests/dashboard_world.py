"""The dashboard tests' world (fixtures in tests/dashboard/conftest.py): a served workspace
with recordings ingested by the training service, two trained versions (one a site's, one its
canary), a retrain job's gate decision, a rejected recording; an idle service whose jobs wait;
headless Chromium (Debian's ``chromium``, driven by Playwright) that records every request.

The world is built once per session (about 20 s: two short drives, the service's ingests
and retrain in a worker process, two small GP fits here) and served on 127.0.0.1 and a free
port.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest

from adt.parallel import LocalExecutor
from adt.registry import LocalRegistry
from adt.registry.server import BackgroundServer
from adt.registry.tokens import TokenEntry, TokenStore, hash_token
from adt.service.client import ServiceClient
from adt.service.runner import TrainingService

ROOT = Path(__file__).resolve().parents[1]
#: Where each page's screenshot goes (a test artifact; ``runs/`` is not committed).
SHOTS = Path(os.environ.get("ADT_DASHBOARD_SHOTS", ROOT / "runs" / "dashboard-screenshots"))
WAIT_S = 300.0

TOKENS = {"lead": "adt_test-dashboard-admin", "depot": "adt_test-dashboard-write",
          "truck-07": "adt_test-dashboard-read"}
ROLES = {"lead": "admin", "depot": "write", "truck-07": "read"}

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
    home = root / "home"
    (home / "sites").mkdir(parents=True)
    for name, text in SITE_FILES.items():
        (home / "sites" / f"{name}.toml").write_text(text)
    return home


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

    def outside_loopback(self) -> list[str]:
        """Every request that went elsewhere than 127.0.0.1."""
        return [u for u in self.requests
                if urlsplit(u).scheme not in ("data", "blob", "about")
                and urlsplit(u).hostname != "127.0.0.1"]
