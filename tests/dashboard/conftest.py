"""The dashboard's fixtures: the served world, an idle service, headless Chromium (the
helpers and what they build: tests/dashboard_world.py)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from adt.parallel import LocalExecutor
from adt.registry import LocalRegistry
from adt.registry.server import BackgroundServer
from adt.service.client import ServiceClient, wait_for
from adt.service.runner import TrainingService
from dashboard_world import (
    TOKENS,
    WAIT_S,
    Browser,
    Idle,
    World,
    chromium_path,
    make_home,
    report_telemetry,
    token_store,
    train_versions,
)


@pytest.fixture(scope="session")
def drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 40 s haul-road drive for quarry, a 20 s one for badunits (MCAP)."""
    from adt.pipeline.site import load_site
    from adt.simulator.mcap_writer import write_recording_mcap
    from adt.simulator.recording import simulate_drive
    from adt.tracks.files import load_track

    root = tmp_path_factory.mktemp("dashboard-drives")
    out = {}
    for name, seconds, seed in (("quarry", 40.0, 1), ("badunits", 20.0, 3)):
        rec = simulate_drive(load_track("haul-road", seed=seed, length=400.0), seconds,
                             seed=seed, params=load_site("default").vehicle_params())
        write_recording_mcap(rec, root / f"{name}.mcap", site="default")
        out[name] = root / f"{name}.mcap"
    return out


@pytest.fixture(scope="session")
def world(tmp_path_factory: pytest.TempPathFactory, drives: dict[str, Path]
          ) -> Iterator[World]:
    """The service on a fresh workspace, served with the dashboard and tokens; quarry's
    recording ingested, v1 and v2 trained, one retrain of quarry decided, badunits'
    recording rejected, two trucks' telemetry in and v2 rolled out to one of them."""
    from adt.dashboard import dashboard_app

    home = make_home(tmp_path_factory.mktemp("dashboard-world"))
    executor = LocalExecutor(1)
    service = TrainingService(home, LocalRegistry(home / "registry"), executor)
    service.start()
    server = BackgroundServer(service.registry, app=dashboard_app(
        service.registry, token_store(), service=service, datasets=home / "datasets"))
    try:
        client = ServiceClient(server.url, TOKENS["depot"])
        quarry = client.push(drives["quarry"], "quarry")
        bad = client.push(drives["badunits"], "badunits")
        assert quarry.job and bad.job
        done = {j.id: j for j in wait_for(client, [quarry.job, bad.job], WAIT_S)}
        assert done[quarry.job].state == "succeeded", done
        assert done[bad.job].state == "failed", done
        w = World(home, service, server, executor, str(done[quarry.job].outputs["dataset"]),
                  {"ingest": quarry.job, "rejected": bad.job})
        train_versions(w)
        retrain = client.submit_retrain("quarry", who="lead")
        (decided,) = wait_for(client, [retrain.id], WAIT_S)
        assert decided.state == "succeeded", decided
        w.jobs["retrain"] = retrain.id
        report_telemetry(w, home.parent / "trucks")
        yield w
    finally:
        server.stop()
        service.stop()
        executor.close()


@pytest.fixture
def idle_service(tmp_path: Path, world: World) -> Iterator[Idle]:
    """An :class:`Idle` service with the dashboard and tokens, on the world's (warm) worker
    pool."""
    from adt.dashboard import dashboard_app

    home = make_home(tmp_path)
    service = TrainingService(home, LocalRegistry(home / "registry"), world.executor)
    server = BackgroundServer(service.registry, app=dashboard_app(
        service.registry, token_store(), service=service, datasets=home / "datasets"))
    idle = Idle(home, service, server)
    try:
        yield idle
    finally:
        server.stop()
        if idle.started:
            service.stop()


@pytest.fixture(scope="session")
def chromium() -> Iterator[Any]:
    """Headless Chromium, once per session."""
    path = chromium_path()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # the dev extra installs it (make install)
        message = f"no playwright ({exc}): pip install -e '.[dev]'"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=path, headless=True,
                                     args=["--no-sandbox", "--disable-dev-shm-usage"])
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def open_browser(chromium: Any) -> Iterator[Callable[..., Browser]]:
    """New browser contexts (own session storage) at a size (default 1280x800)."""
    contexts = []

    def make(width: int = 1280, height: int = 800) -> Browser:
        ctx = chromium.new_context(viewport={"width": width, "height": height})
        contexts.append(ctx)
        page = ctx.new_page()
        page.set_default_timeout(20_000)
        return Browser(page)

    yield make
    for ctx in contexts:
        ctx.close()
