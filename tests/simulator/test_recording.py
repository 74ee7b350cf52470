"""Simulated recordings: calibration, determinism, and the MCAP file they become."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from adt.simulator.mcap_writer import write_recording_mcap
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track

TOPICS = {
    "/gnss/fix": ("foxglove.LocationFix", 10.0),
    "/gnss/velocity": ("adt.GnssVelocity", 10.0),
    "/gnss/heading": ("adt.GnssHeading", 10.0),
    "/imu/yaw_rate": ("adt.YawRate", 100.0),
    "/articulation": ("adt.Articulation", 50.0),
    "/wheel_speed": ("adt.WheelSpeed", 50.0),
    "/truth/state": ("adt.TruthState", 50.0),
    "/truth/pose": ("foxglove.PoseInFrame", 10.0),
}


def test_mcap_reads_back_and_validates(tmp_path: Path) -> None:
    rec = simulate_drive(load_track("haul-road"), 12.0, seed=3)
    out = tmp_path / "sim.mcap"
    n = write_recording_mcap(rec, out)
    counts: dict[str, int] = {}
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    with out.open("rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and channel.message_encoding == "json"
            assert schema.name == TOPICS[channel.topic][0]
            if schema.id not in validators:
                validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            validators[schema.id].validate(json.loads(message.data))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert sum(counts.values()) == n
    for topic, (_, rate) in TOPICS.items():
        assert abs(counts[topic] - rate * 12.0) <= 1, topic
    assert float(meta["adt.recording"]["origin_latitude"]) == rec.origin[0]


def test_same_seed_gives_identical_files(tmp_path: Path) -> None:
    paths = []
    for i in range(2):
        rec = simulate_drive(load_track("test", seed=2, length=200.0), 8.0, seed=2)
        paths.append(tmp_path / f"run{i}.mcap")
        write_recording_mcap(rec, paths[-1])
    assert paths[0].read_bytes() == paths[1].read_bytes()
    other = simulate_drive(load_track("test", seed=2, length=200.0), 8.0, seed=3)
    assert not np.array_equal(other.streams[0].fields["latitude"],
                              rec.streams[0].fields["latitude"])


def test_sensor_noise_is_what_the_settings_say() -> None:
    rec = simulate_drive(load_track("haul-road"), 30.0, seed=1)
    art = next(s for s in rec.streams if s.topic == "/articulation")
    truth_phi = np.interp(art.t, rec.trace.t, rec.trace.phi)
    assert np.std(art.fields["angle"] - truth_phi) == pytest.approx(
        rec.sensors.articulation_std, rel=0.15
    )


def test_haul_road_sideslip_calibration() -> None:
    """The paper's training data peaked at 7.5 deg: a lap of haul-road reaches 5-10 deg."""
    rec = simulate_drive(load_track("haul-road"), 100.0, seed=0)
    assert 5.0 <= math.degrees(rec.alpha_max) <= 10.0
