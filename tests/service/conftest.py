"""The training service's fixtures: short simulated drives of two sites, and a service
started on a fresh workspace."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from adt.parallel import Executor, LocalExecutor
from service_home import Running, make_home, running_service


@pytest.fixture(scope="session")
def service_drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """40 s drives: ``quarry`` (haul-road, default ground), ``mud`` (soft ground), both MCAP."""
    from adt.pipeline.site import load_site
    from adt.simulator.mcap_writer import write_recording_mcap
    from adt.simulator.recording import simulate_drive
    from adt.tracks.files import load_track

    root = tmp_path_factory.mktemp("service-drives")
    out = {}
    for name, site, seed in (("quarry", "default", 1), ("mud", "soft-ground", 5)):
        rec = simulate_drive(load_track("haul-road", seed=seed, length=400.0), 40.0,
                             seed=seed, params=load_site(site).vehicle_params())
        write_recording_mcap(rec, root / f"{name}.mcap", site=site)
        out[name] = root / f"{name}.mcap"
    return out


@pytest.fixture
def start_service(tmp_path: Path) -> Iterator[Callable[..., Running]]:
    """Start a service on a fresh home (``executor`` default: a pool of 2 local workers)."""
    stack: list[tuple[object, LocalExecutor | None]] = []

    def start(executor: Executor | None = None) -> Running:
        own = LocalExecutor(2) if executor is None else None
        ctx = running_service(make_home(tmp_path), executor or own)  # type: ignore[arg-type]
        stack.append((ctx, own))
        return ctx.__enter__()

    yield start
    for ctx, own in reversed(stack):
        ctx.__exit__(None, None, None)  # type: ignore[attr-defined]
        if own is not None:
            own.close()
