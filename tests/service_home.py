"""The training service under test: a workspace with site files and policies, and a service
with its server on 127.0.0.1 and a free port (fixtures in tests/service/conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from adt.parallel import Executor
from adt.registry import LocalRegistry
from adt.registry.server import BackgroundServer
from adt.registry.tokens import TokenEntry, TokenStore, hash_token
from adt.service.app import create_service_app
from adt.service.client import ServiceClient
from adt.service.runner import TrainingService

WRITE_TOKEN = "adt_test-depot-write-token"
READ_TOKEN = "adt_test-truck-read-token"
#: The ``truck`` role's token of truck T01 (reads models, reports its own telemetry).
TRUCK_TOKEN = "adt_test-truck-T01-token"
ADMIN_TOKEN = "adt_test-lead-admin-token"

#: Two sites with policies: quarry (default's truck and ground) moves its alias by itself,
#: mud (soft ground) leaves it to an admin; badunits declares the wheel speed in km/h
#: although the MCAP carries m/s (its recordings fail the plausibility checks).
SITE_FILES = {
    "quarry": 'extends = "default"\nname = "quarry"\n'
              "[retraining]\nmin_new_minutes = 0.5\nlaps = 0.2\n",
    "mud": 'extends = "soft-ground"\nname = "mud"\n'
           "[retraining]\nmin_new_minutes = 0.5\nlaps = 0.2\npromote = false\n",
    "badunits": 'extends = "default"\nname = "badunits"\n'
                '[signals.wheel_speed]\nmcap = { topic = "/wheel_speed", field = "speed", '
                'unit = "km/h" }\n',
}


def make_home(root: Path, site_files: dict[str, str] | None = None) -> Path:
    """A workspace under ``root`` with ``site_files`` (name -> TOML; default
    :data:`SITE_FILES`) in its ``sites`` folder."""
    home = root / "home"
    (home / "sites").mkdir(parents=True)
    for name, text in (SITE_FILES if site_files is None else site_files).items():
        (home / "sites" / f"{name}.toml").write_text(text)
    return home


@dataclass
class Running:
    """A started service and its server."""

    home: Path
    service: TrainingService
    server: BackgroundServer
    client: ServiceClient

    @property
    def url(self) -> str:
        return self.server.url


TOKENS = TokenStore([TokenEntry(name="depot", role="write", sha256=hash_token(WRITE_TOKEN)),
                     TokenEntry(name="truck-07", role="read", sha256=hash_token(READ_TOKEN)),
                     TokenEntry(name="T01", role="truck", sha256=hash_token(TRUCK_TOKEN)),
                     TokenEntry(name="lead", role="admin", sha256=hash_token(ADMIN_TOKEN))])


@contextmanager
def running_service(home: Path, executor: Executor) -> Iterator[Running]:
    """The service on ``home`` with ``executor``, served with :data:`TOKENS`."""
    service = TrainingService(home, LocalRegistry(home / "registry"), executor)
    service.start()
    server = BackgroundServer(service.registry, app=create_service_app(service, TOKENS))
    try:
        yield Running(home, service, server, ServiceClient(server.url, WRITE_TOKEN))
    finally:
        server.stop()
        service.stop()
