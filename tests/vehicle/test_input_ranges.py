"""Every site value and simulation option has a range that keeps the physics defined and the
work bounded; beyond it, one line naming the file and place."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from adt.errors import ConfigError, TrackError
from adt.pipeline.site import load_site_file
from adt.simulator.can_writer import write_can_log
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track
from adt.tracks.track import MAX_SPEED, haul_road, track_from_points
from adt.vehicle.params import GroundParams, VehicleParams


def _site(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "site.toml"
    path.write_text('name = "x"\nextends = "default"\n' + body)
    return path


@pytest.mark.parametrize(("body", "where"), [
    ("[vehicle]\nm2 = 1e30\n", "vehicle.m2"),
    ("[vehicle]\nm1 = 10.0\n", "vehicle.m1"),
    ("[ground]\nmu = 0.01\n", "ground.mu"),
    ("[ground]\nc_front = 1e-300\n", "ground.c_front"),
    ("[ground]\nc_rear = 1e300\n", "ground.c_rear"),
])
def test_a_site_beyond_the_physical_ranges_is_refused(tmp_path: Path, body: str,
                                                      where: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_site_file(_site(tmp_path, body))
    msg = str(err.value)
    assert "site.toml" in msg and where in msg and "\n" not in msg


def test_the_ranges_admit_real_trucks_and_grounds() -> None:
    VehicleParams(m1=25000.0, m2=85000.0)  # a 60-t-class ADT, loaded
    GroundParams(mu=0.12, c_front=1.0, c_rear=4.0)  # ice


def test_a_route_faster_than_a_truck_is_refused(tmp_path: Path) -> None:
    csv = tmp_path / "fast.csv"
    csv.write_text("x,y,v\n0,0,4\n100,0,1e6\n200,50,4\n")
    with pytest.raises(TrackError, match=r"fast\.csv \(line 3\): speed must be in"):
        load_track(str(csv))
    a = np.linspace(0.0, 1.5 * np.pi, 40)
    v = np.full(40, 4.5)
    v[5] = MAX_SPEED * 1.01
    with pytest.raises(TrackError, match="point 6"):
        track_from_points("fast", 50.0 * np.cos(a), 50.0 * np.sin(a), v, False, "fast")
    v[5] = MAX_SPEED
    track_from_points("fast", 50.0 * np.cos(a), 50.0 * np.sin(a), v, False, "fast")


def test_negative_seeds_are_refused() -> None:
    with pytest.raises(TrackError, match="seed"):
        load_track("test", seed=-1)
    with pytest.raises(ConfigError, match="seed"):
        simulate_drive(haul_road(), 1.0, seed=-1)


def test_a_bus_load_beyond_a_bus_is_refused_before_writing(tmp_path: Path) -> None:
    out = tmp_path / "x.blf"
    with pytest.raises(ConfigError, match=r"x\.blf: a bus load"):
        write_can_log(out, [], bus_load=1e9)
    assert not out.exists()
