"""``adt evaluate --mcap``: the closed loop on an out-and-back GPX route recorded for Foxglove
with Foxglove's published schemas, read back with mcap's own readers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from cli_runner import run_json
from route_files import racket, write_gpx


def test_evaluate_writes_a_foxglove_mcap(tmp_path: Path) -> None:
    gpx = write_gpx(tmp_path / "haul.gpx", racket(straight=40.0))
    out = tmp_path / "run.mcap"
    doc = run_json("evaluate", "--track", str(gpx), "--controllers", "kinematic", "--out",
                   str(tmp_path / "rep"), "--home", str(tmp_path / "h"), "--mcap", str(out))
    assert doc["mcap"] == str(out) and doc["controllers"]["kinematic"]["completed"]
    schemas: dict[str, str] = {}
    counts: dict[str, int] = {}
    errors: list[float] = []
    with open(out, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            schemas[channel.topic] = schema.name
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding == "json":
                errors.append(json.loads(message.data)["lateral_error"])
        fh.seek(0)
        for _, _channel, _, decoded in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                    topics=["/kinematic/horizon"]):
            assert len(decoded.poses) > 5 and decoded.frame_id == "map"
            break
    assert schemas == {"/reference": "foxglove.SceneUpdate",
                       "/kinematic/pose": "foxglove.PoseInFrame",
                       "/kinematic/path": "foxglove.SceneUpdate",
                       "/kinematic/horizon": "foxglove.PosesInFrame",
                       "/kinematic/errors": "adt.TrackingErrors"}
    assert counts["/kinematic/horizon"] > 100 and counts["/kinematic/pose"] > 100
    assert max(abs(e) for e in errors) == pytest.approx(
        doc["controllers"]["kinematic"]["lat_err_max_m"], rel=1e-6)
