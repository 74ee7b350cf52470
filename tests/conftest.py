"""Fixtures shared across the test packages: two short simulated drives, and the command
line's workspaces (simulated, ingested, trained through the CLI)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

import cli_runner
from adt.simulator.recording import Recording, simulate_drive
from adt.tracks.files import load_track

#: the tracks and sideslip models the MPC and closed-loop tests share
pytest_plugins = ["mpc_fixtures"]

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


# The command line's workspaces (tests/cli): built once per session (per xdist worker) through
# the CLI itself; a test that writes to one works on its own copy (`cli_runner.copy_home`),
# so that no test sees what another did, whatever the order or the worker.

#: The drives the CLI tests simulate: haul-road (training data), the same road on soft ground
#: (a new site) and a 20 s drive there (too little to retrain on).
CLI_DRIVES = {
    "haul": ("--track", "haul-road", "--duration", "150", "--seed", "0"),
    "soft": ("--track", "haul-road", "--duration", "150", "--seed", "5", "--site", "soft-ground"),
    "tiny": ("--track", "haul-road", "--duration", "20", "--seed", "6", "--site", "soft-ground"),
}


@pytest.fixture(scope="session")
def cli_drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """:data:`CLI_DRIVES` simulated and ingested by the CLI into one workspace: ``home``,
    ``args`` (simulate's arguments of each), ``sims`` and ``ingests`` (each command's JSON),
    ``ids`` (the datasets' ids)."""
    home = tmp_path_factory.mktemp("adt-drives")
    sims, ings = {}, {}
    for name, args in CLI_DRIVES.items():
        out = home / f"{name}.mcap"
        sims[name] = cli_runner.run_json("simulate", *args, "--out", str(out), home=home)
        ings[name] = cli_runner.run_json("ingest", str(out), home=home)
    return {"home": home, "args": CLI_DRIVES, "sims": sims, "ingests": ings,
            "ids": {name: ing["id"] for name, ing in ings.items()}}


@pytest.fixture(scope="session")
def cli_trained(cli_drives: dict[str, Any], tmp_path_factory: pytest.TempPathFactory
                ) -> dict[str, Any]:
    """:func:`cli_drives`' workspace (copied) with v1 trained on the haul-road drive, alias
    ``production``: ``home``, ``ids``, ``train`` (train's JSON)."""
    home = cli_runner.copy_home(cli_drives["home"], tmp_path_factory.mktemp("adt-trained") / "home")
    train = cli_runner.run_json(
        "train", "--data", cli_drives["ids"]["haul"], "--max-points", "500", "--alias",
        "production", "--description", "haul-road baseline", "--tag", "stage=ci", home=home)
    return {"home": home, "ids": cli_drives["ids"], "train": train}


@pytest.fixture(scope="session")
def ray_session() -> Iterator[None]:
    """A local Ray with 2 CPUs for the session (Ray's start costs seconds: started once)."""
    import logging

    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING)
    try:
        yield
    finally:
        ray.shutdown()
