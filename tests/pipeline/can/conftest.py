"""Shared fixture: a small mixed J1939 log."""

from __future__ import annotations

from pathlib import Path

import pytest
from tests.can_streams import make_streams

from adt.simulator.can_writer import write_can_log


@pytest.fixture(scope="session")
def mixed_blf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 s, every DBC message, background to 1500 frames/s, several source addresses
    (CCVS1 and VDC2 sent from addresses the DBC does not list)."""
    path = tmp_path_factory.mktemp("can") / "mixed.blf"
    write_can_log(
        path,
        make_streams(20.0),
        bus_load=1500.0,
        seed=7,
        source_addresses={"CCVS1": 0x17, "VDC2": 0x0C},
    )
    return path
