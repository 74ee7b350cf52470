"""Shared fixtures of the fleet tests: short simulated drives of two sites (the local Ray is
the session's, ``ray_session`` in tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def site_drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """40 s of haul-road on the default site and on soft ground, and a test-track drive."""
    from adt.pipeline.site import load_site
    from adt.simulator.mcap_writer import write_recording_mcap
    from adt.simulator.recording import simulate_drive
    from adt.tracks.files import load_track

    root = tmp_path_factory.mktemp("drives")
    out = {}
    for name, site, track, seed in (("default", "default", "haul-road", 1),
                                    ("soft", "soft-ground", "haul-road", 5),
                                    ("test", "default", "test", 2)):
        rec = simulate_drive(load_track(track, seed=seed, length=400.0), 40.0, seed=seed,
                             params=load_site(site).vehicle_params())
        write_recording_mcap(rec, root / f"{name}.mcap", site=site)
        out[name] = root / f"{name}.mcap"
    return out
