"""The closed loop as an MCAP file for Foxglove (``adt evaluate --mcap``).

Channels use Foxglove's published protobuf schemas (``foxglove-schemas-protobuf``, written
with mcap-protobuf-support's descriptor sets): ``/reference`` (``foxglove.SceneUpdate``, the
track as a line), and per controller ``/<name>/pose`` (``foxglove.PoseInFrame``, the front
axle), ``/<name>/path`` (``foxglove.SceneUpdate``, the path driven so far, 1 Hz) and
``/<name>/horizon`` (``foxglove.PosesInFrame``, the MPC's predicted states). Foxglove has no
scalar schema, so ``/<name>/errors`` is JSON (``adt.TrackingErrors``: lateral error [m],
heading error [rad], arc length [m]) for the Plot panel. All in frame ``map`` (local ENU [m]);
log times start at 2026-01-01T00:00:00Z plus the simulated time.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from adt.atomic import atomic_output
from adt.controller import TrackLike
from adt.evaluation.comparison import EvaluationResult

START_NS = 1_767_225_600 * 1_000_000_000
FRAME = "map"
_ERRORS_SCHEMA = {
    "title": "adt.TrackingErrors", "type": "object",
    "properties": {
        "lateral_error": {"type": "number", "description": "front axle, left positive [m]"},
        "heading_error": {"type": "number", "description": "yaw minus path heading [rad]"},
        "s": {"type": "number", "description": "arc length along the track [m]"},
    },
}
_COLORS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16)]


def _ns(t: float) -> int:
    return START_NS + round(t * 1e9)


def _quat(msg: Any, yaw: float) -> None:
    msg.x, msg.y, msg.z, msg.w = 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def _line(entity_id: str, t_ns: int, xs: np.ndarray, ys: np.ndarray,
          rgb: tuple[float, float, float], width: float) -> Any:
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    up = SceneUpdate()
    ent = up.entities.add()
    ent.timestamp.FromNanoseconds(t_ns)
    ent.frame_id = FRAME
    ent.id = entity_id
    line = ent.lines.add()
    line.type = LinePrimitive.LINE_STRIP
    line.thickness = width
    line.scale_invariant = False
    line.pose.orientation.w = 1.0
    line.color.r, line.color.g, line.color.b, line.color.a = (*rgb, 1.0)
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        p = line.points.add()
        p.x, p.y = x, y
    return up


def write_closed_loop_mcap(result: EvaluationResult, track: TrackLike, path: str | Path,
                           pose_hz: float = 10.0) -> int:
    """Write the runs of ``result`` on ``track`` to ``path`` (atomically); poses at
    ``pose_hz`` [Hz]. Returns the number of messages."""
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import register_schema

    out = Path(path)
    count = 0
    with atomic_output(out) as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library="adt")
        sid = {c: register_schema(w, c) for c in (SceneUpdate, PoseInFrame, PosesInFrame)}
        err_sid = w.register_schema(name="adt.TrackingErrors", encoding="jsonschema",
                                    data=json.dumps(_ERRORS_SCHEMA).encode())

        def channel(topic: str, schema: int, enc: str = "protobuf") -> int:
            return w.register_channel(topic=topic, message_encoding=enc, schema_id=schema)

        entries: list[tuple[int, int, bytes]] = []
        ref = channel("/reference", sid[SceneUpdate])
        s = np.arange(0.0, track.length, 1.0)
        rx, ry, *_ = track.at(s)
        entries.append((_ns(0.0), ref, _line("reference", _ns(0.0), np.asarray(rx),
                                             np.asarray(ry), (0.6, 0.6, 0.6),
                                             0.4).SerializeToString()))
        for k, (name, log) in enumerate(result.logs.items()):
            rgb = _COLORS[k % len(_COLORS)]
            c_pose = channel(f"/{name}/pose", sid[PoseInFrame])
            c_path = channel(f"/{name}/path", sid[SceneUpdate])
            c_hz = channel(f"/{name}/horizon", sid[PosesInFrame])
            c_err = channel(f"/{name}/errors", err_sid, "json")
            t = np.asarray(log.t, dtype=float)
            st = np.asarray(log.state, dtype=float).reshape(-1, 6)
            last_pose, last_path = -math.inf, -math.inf
            for i in range(t.size):
                ti = float(t[i])
                t_ns = _ns(ti)
                he = log.heading_error[i] if i < len(log.heading_error) else 0.0
                entries.append((t_ns, c_err, json.dumps(
                    {"lateral_error": log.lateral_error[i], "heading_error": he,
                     "s": log.s[i]}, separators=(",", ":")).encode()))
                if ti - last_pose >= 1.0 / pose_hz - 1e-9:
                    last_pose = ti
                    msg = PoseInFrame(frame_id=FRAME)
                    msg.timestamp.FromNanoseconds(t_ns)
                    msg.pose.position.x, msg.pose.position.y = st[i, 0], st[i, 1]
                    _quat(msg.pose.orientation, float(st[i, 2]))
                    entries.append((t_ns, c_pose, msg.SerializeToString()))
                if ti - last_path >= 1.0 or i == t.size - 1:
                    last_path = ti
                    entries.append((t_ns, c_path, _line(
                        f"{name}-path", t_ns, st[: i + 1, 0], st[: i + 1, 1], rgb,
                        0.25).SerializeToString()))
            for tm, X in zip(log.t_mpc, log.horizon, strict=False):
                t_ns = _ns(float(tm))
                poses = PosesInFrame(frame_id=FRAME)
                poses.timestamp.FromNanoseconds(t_ns)
                for row in np.asarray(X).tolist():
                    p = poses.poses.add()
                    p.position.x, p.position.y = row[0], row[1]
                    _quat(p.orientation, row[2])
                entries.append((t_ns, c_hz, poses.SerializeToString()))
        entries.sort(key=lambda e: (e[0], e[1]))
        for t_ns, cid, data in entries:
            w.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, data=data)
        count = len(entries)
        w.finish()
    return count
