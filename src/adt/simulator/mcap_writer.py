"""Write a simulated :class:`~adt.simulator.recording.Recording` as an MCAP file.

JSON-encoded messages with a JSON Schema per channel (topics and fields in
docs/interfaces.md). ``/gnss/fix`` uses Foxglove's ``foxglove.LocationFix`` and
``/truth/pose`` ``foxglove.PoseInFrame``, so the file opens meaningfully in Foxglove.
Deterministic: the same recording gives the same bytes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from adt.atomic import atomic_output
from adt.simulator.recording import Recording
from adt.simulator.sensors import SensorStream

#: Simulated recordings start here (2026-01-01T00:00:00Z), so files are deterministic.
START_EPOCH_NS = 1_767_225_600 * 1_000_000_000

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0},
                   "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
    "required": ["sec", "nsec"],
}


def _schema(title: str, fields: dict[str, str]) -> dict[str, Any]:
    props: dict[str, Any] = {"timestamp": _TIME}
    for name, desc in fields.items():
        props[name] = {"type": "number", "description": desc}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": ["timestamp", *fields],
    }


LOCATION_FIX_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {"type": "number", "description": "Altitude in meters"},
        "position_covariance": {
            "type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9,
            "description": "Position covariance (m^2) defined relative to a tangential plane "
            "through the reported position, ENU, row-major",
        },
        "position_covariance_type": {"type": "integer", "enum": [0, 1, 2, 3]},
    },
    "required": ["timestamp", "frame_id", "latitude", "longitude", "altitude",
                 "position_covariance", "position_covariance_type"],
}

_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"},
         "required": ["x", "y", "z"]}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"},
         "required": ["x", "y", "z", "w"]}
POSE_IN_FRAME_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT},
                 "required": ["position", "orientation"]},
    },
    "required": ["timestamp", "frame_id", "pose"],
}

SENSOR_SCHEMAS: dict[str, tuple[str, dict[str, str]]] = {
    "/gnss/velocity": ("adt.GnssVelocity", {"v_east": "east velocity [m/s]",
                                            "v_north": "north velocity [m/s]"}),
    "/gnss/heading": ("adt.GnssHeading", {"heading": "ENU yaw of the front unit, counter-"
                                          "clockwise from east [rad]"}),
    "/imu/yaw_rate": ("adt.YawRate", {"yaw_rate": "front unit yaw rate [rad/s]"}),
    "/articulation": ("adt.Articulation", {"angle": "articulation angle, left positive [rad]"}),
    "/wheel_speed": ("adt.WheelSpeed", {"speed": "front axle wheel speed [m/s]"}),
    "/truth/state": ("adt.TruthState", {
        "x1": "front axle east [m]", "y1": "front axle north [m]", "psi1": "yaw [rad]",
        "phi": "articulation [rad]", "omega": "articulation rate [rad/s]",
        "vx": "front axle longitudinal velocity [m/s]",
        "vy": "front axle lateral velocity [m/s]", "alpha": "front sideslip [rad]",
        "yaw_rate": "front unit yaw rate [rad/s]"}),
}


def schema_for(topic: str) -> tuple[str, dict[str, Any]]:
    """(schema name, JSON Schema) of a topic that ``adt simulate`` writes."""
    if topic == "/gnss/fix":
        return "foxglove.LocationFix", LOCATION_FIX_SCHEMA
    if topic == "/truth/pose":
        return "foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA
    title, fields = SENSOR_SCHEMAS[topic]
    return title, _schema(title, fields)


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _messages(stream: SensorStream) -> Iterator[tuple[int, dict[str, Any] | str]]:
    times = START_EPOCH_NS + np.round(stream.t * 1e9).astype(np.int64)
    names = list(stream.fields)
    cols = [stream.fields[n].tolist() for n in names]
    if stream.topic == "/gnss/fix":
        lat, lon, alt, var = (stream.fields[k].tolist() for k in
                              ("latitude", "longitude", "altitude", "position_variance"))
        for i, t in enumerate(times.tolist()):
            v = var[i]
            yield t, {"timestamp": _stamp(t), "frame_id": "gnss", "latitude": lat[i],
                      "longitude": lon[i], "altitude": alt[i],
                      "position_covariance": [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, 4 * v],
                      "position_covariance_type": 2}
        return
    schema_fields = SENSOR_SCHEMAS[stream.topic][1]
    keep = [j for j, n in enumerate(names) if n in schema_fields]
    # a format template per topic: the same text json.dumps gives, several times faster
    template = '{"timestamp":{"sec":%d,"nsec":%d}' + "".join(
        f',"{names[j]}":%r' for j in keep
    ) + "}"
    kept = [cols[j] for j in keep]
    for i, t in enumerate(times.tolist()):
        sec, nsec = divmod(t, 1_000_000_000)
        yield t, template % (sec, nsec, *(c[i] for c in kept))


def _poses(truth: SensorStream, rate: float = 10.0) -> Iterator[tuple[int, dict[str, Any]]]:
    dt = float(truth.t[1] - truth.t[0]) if truth.t.size > 1 else 1.0
    step = max(1, round(1.0 / (rate * dt)))
    times = START_EPOCH_NS + np.round(truth.t * 1e9).astype(np.int64)
    x, y, psi = truth.fields["x1"], truth.fields["y1"], truth.fields["psi1"]
    for i in range(0, truth.t.size, step):
        t = int(times[i])
        half = 0.5 * float(psi[i])
        yield t, {"timestamp": _stamp(t), "frame_id": "local_enu",
                  "pose": {"position": {"x": float(x[i]), "y": float(y[i]), "z": 0.0},
                           "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half),
                                           "w": math.cos(half)}}}


def write_recording_mcap(recording: Recording, path: Path, site: str = "default") -> int:
    """Write ``recording`` to ``path`` atomically; returns the number of messages."""
    path = Path(path)
    count = 0
    with atomic_output(path) as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD)
        writer.start(profile="", library="adt")
        streams = [*recording.streams, recording.truth]
        channel_ids: dict[str, int] = {}
        for topic in [s.topic for s in streams] + ["/truth/pose"]:
            name, schema = schema_for(topic)
            sid = writer.register_schema(
                name=name, encoding="jsonschema",
                data=json.dumps(schema, sort_keys=True).encode(),
            )
            channel_ids[topic] = writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        lever = recording.lever_arm
        origin = recording.origin
        writer.add_metadata("adt.recording", {
            "origin_latitude": repr(origin[0]), "origin_longitude": repr(origin[1]),
            "origin_altitude": repr(origin[2]), "gnss_lever_arm_x": repr(lever[0]),
            "gnss_lever_arm_y": repr(lever[1]), "track": recording.track,
            "seed": str(recording.seed), "site": site,
            "driver": "steady" if recording.variation.is_steady else "wander",
            "driver_line": repr(recording.variation.line),
            "driver_speed": repr(recording.variation.speed),
            "driver_briskness": repr(recording.variation.briskness),
        })
        # merge all streams in time order (ties: by topic order) for a well-formed log
        entries: list[tuple[int, int, dict[str, Any] | str]] = []
        for s in streams:
            cid = channel_ids[s.topic]
            entries.extend((t, cid, m) for t, m in _messages(s))
        cid = channel_ids["/truth/pose"]
        entries.extend((t, cid, m) for t, m in _poses(recording.truth))
        entries.sort(key=lambda e: (e[0], e[1]))
        seq: dict[int, int] = {}
        for t, cid, msg in entries:
            n = seq.get(cid, 0)
            seq[cid] = n + 1
            text = msg if isinstance(msg, str) else json.dumps(msg, separators=(",", ":"))
            writer.add_message(channel_id=cid, log_time=t, publish_time=t, sequence=n,
                               data=text.encode())
        count = len(entries)
        writer.finish()
    return count
