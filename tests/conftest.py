"""Fixtures shared across the test packages: two short simulated drives."""

from __future__ import annotations

import pytest

from adt.simulator.recording import Recording, simulate_drive
from adt.tracks.files import load_track

SIM_SECONDS = 50.0


def _drive(track: str, seed: int) -> Recording:
    return simulate_drive(load_track(track, seed=seed, length=SIM_SECONDS * 5.5 + 100.0),
                          SIM_SECONDS, seed=seed)


@pytest.fixture(scope="session")
def haul_recording() -> Recording:
    """50 s of haul-road, seed 1."""
    return _drive("haul-road", 1)


@pytest.fixture(scope="session")
def test_recording() -> Recording:
    """50 s of the test track, seed 2."""
    return _drive("test", 2)
