"""write_can_log: every suffix decodes back within one step; runs are byte-identical."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from adt.errors import ConfigError
from adt.pipeline.can import decode_can_log, read_can_file
from adt.simulator.can_writer import SIM_START_TIME, write_can_log

SIGNALS = {
    "speed": "WheelBasedVehicleSpeed",
    "yaw": "YawRate",
    "angle": "ArticulationAngle",
    "rate": "ArticulationRate",
    "lat": "Latitude",
    "lon": "Longitude",
    "heading": "Heading",
    "ve": "VelEast",
    "vn": "VelNorth",
}


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc", ".csv"])
def test_round_trip_within_one_step(
    tmp_path: Path, suffix: str, streams_factory: Callable[[float], list]
) -> None:
    streams = {s.topic: s for s in streams_factory(4.0)}
    path = tmp_path / f"rt{suffix}"
    write_can_log(path, list(streams.values()), bus_load=600.0, seed=2)
    got = decode_can_log(path, None, SIGNALS)
    t0 = read_can_file(path).timestamp[0]
    ws = streams["/wheel_speed"]
    np.testing.assert_allclose(got["speed"].values / 3.6, ws.fields["speed"], atol=1 / 256 / 3.6)
    np.testing.assert_allclose(got["speed"].t - t0, ws.t - ws.t[0], atol=2e-4)
    yaw = streams["/imu/yaw_rate"].fields["yaw_rate"]
    np.testing.assert_allclose(got["yaw"].values, yaw, atol=1 / 8192)
    art = streams["/articulation"].fields["angle"]
    np.testing.assert_allclose(np.radians(got["angle"].values), art, atol=np.radians(0.01))
    rate = np.degrees(np.gradient(art, streams["/articulation"].t))
    np.testing.assert_allclose(got["rate"].values, rate, atol=0.01)
    fix = streams["/gnss/fix"].fields
    np.testing.assert_allclose(got["lat"].values, fix["latitude"], atol=1e-7)
    np.testing.assert_allclose(got["lon"].values, fix["longitude"], atol=1e-7)
    heading = streams["/gnss/heading"].fields["heading"]
    compass = np.mod(90.0 - np.degrees(heading), 360.0)
    diff = np.mod(got["heading"].values - compass + 180.0, 360.0) - 180.0
    assert np.max(np.abs(diff)) <= 0.01
    vel = streams["/gnss/velocity"].fields
    np.testing.assert_allclose(got["ve"].values, vel["v_east"], atol=0.001)
    np.testing.assert_allclose(got["vn"].values, vel["v_north"], atol=0.001)


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc", ".csv"])
def test_two_runs_are_byte_identical(
    tmp_path: Path, suffix: str, streams_factory: Callable[[float], list]
) -> None:
    path = tmp_path / f"same{suffix}"
    write_can_log(path, streams_factory(2.0), bus_load=900.0, seed=11)
    first = path.read_bytes()
    write_can_log(path, streams_factory(2.0), bus_load=900.0, seed=11)
    assert path.read_bytes() == first
    write_can_log(path, streams_factory(2.0), bus_load=900.0, seed=12)
    assert path.read_bytes() != first


def test_blf_starts_at_start_time(tmp_path: Path, streams_factory: Callable[[float], list]) -> None:
    path = tmp_path / "t.blf"
    write_can_log(path, streams_factory(1.0))
    assert read_can_file(path).timestamp[0] == pytest.approx(SIM_START_TIME, abs=1e-6)


def test_bus_load_and_order(tmp_path: Path, streams_factory: Callable[[float], list]) -> None:
    path = tmp_path / "load.blf"
    n = write_can_log(path, streams_factory(10.0), bus_load=1500.0, seed=3)
    frames = read_can_file(path)
    assert len(frames) == n
    assert 1400 <= n / 10.0 <= 1600
    assert bool(np.all(np.diff(frames.timestamp) >= 0))
    assert bool(frames.is_extended.all())


def test_source_addresses(tmp_path: Path, streams_factory: Callable[[float], list]) -> None:
    path = tmp_path / "sa.log"
    write_can_log(path, streams_factory(1.0)[:1], source_addresses={"CCVS1": 0x17})
    assert set(read_can_file(path).arbitration_id.tolist()) == {0x18FEF117}


def test_bad_suffix_and_nan(tmp_path: Path, streams_factory: Callable[[float], list]) -> None:
    with pytest.raises(ConfigError, match="suffix"):
        write_can_log(tmp_path / "x.mf4", streams_factory(1.0))
    streams = streams_factory(1.0)
    streams[0].fields["speed"][3] = np.nan
    with pytest.raises(ConfigError, match=r"/wheel_speed.*not finite at 3"):
        write_can_log(tmp_path / "x.blf", streams)
