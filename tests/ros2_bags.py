"""Write a simulated drive as a rosbag2 folder the way a truck logs it: standard ROS 2
messages (CDR, mcap-ros2-support), header stamps from the sensors, log times later by a
transport delay, split into several .mcap files with a real ``metadata.yaml``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap_ros2.writer import Writer as Ros2Writer

from adt.simulator.recording import Recording

EPOCH_NS = 1_767_225_600 * 10**9
SEP = "=" * 80 + "\n"

_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_VEC3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
_QUAT = "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
_POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
_POSE = "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\n" \
        "geometry_msgs/Quaternion orientation\n"
_TWIST = "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
_TWIST_COV = "MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\n" \
             "float64[36] covariance\n"
_POSE_COV = "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\n" \
            "float64[36] covariance\n"
_NAVSTATUS = "MSG: sensor_msgs/NavSatStatus\nint8 status\nuint16 service\n"


def _def(body: str, *deps: str) -> str:
    return body + "".join(SEP + d for d in (_HEADER, _TIME, *deps))


MSGDEFS = {
    "sensor_msgs/msg/NavSatFix": _def(
        "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\n"
        "float64 longitude\nfloat64 altitude\nfloat64[9] position_covariance\n"
        "uint8 position_covariance_type\n", _NAVSTATUS),
    "geometry_msgs/msg/TwistWithCovarianceStamped": _def(
        "std_msgs/Header header\ngeometry_msgs/TwistWithCovariance twist\n",
        _TWIST_COV, _TWIST, _VEC3),
    "sensor_msgs/msg/Imu": _def(
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
        "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
        "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
        "float64[9] linear_acceleration_covariance\n", _QUAT, _VEC3),
    "nav_msgs/msg/Odometry": _def(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist\n",
        _POSE_COV, _POSE, _POINT, _QUAT, _TWIST_COV, _TWIST, _VEC3),
    "sensor_msgs/msg/JointState": _def(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n"),
    "can_msgs/msg/Frame": _def(
        "std_msgs/Header header\nuint32 id\nbool is_rtr\nbool is_extended\nbool is_error\n"
        "uint8 dlc\nuint8[8] data\n"),
}

#: The site of such a bag (ENU origin and lever arm of ``adt simulate``).
ROS2_SITE = """
name = "ros2-truck"
extends = "default"

[signals.latitude]
mcap = { topic = "/gnss/fix", field = "latitude", unit = "deg" }
[signals.longitude]
mcap = { topic = "/gnss/fix", field = "longitude", unit = "deg" }
[signals.vel_east]
mcap = { topic = "/gnss/vel", field = "twist.twist.linear.x", unit = "m/s" }
[signals.vel_north]
mcap = { topic = "/gnss/vel", field = "twist.twist.linear.y", unit = "m/s" }
[signals.heading]
mcap = { topic = "/gnss/heading", field = "orientation", unit = "rad" }
[signals.yaw_rate]
mcap = { topic = "/imu/data", field = "angular_velocity.z", unit = "rad/s" }
[signals.wheel_speed]
mcap = { topic = "/odom/wheel", field = "twist.twist.linear.x", unit = "m/s" }
[signals.articulation]
mcap = { topic = "/joint_states", field = "ARTICULATION", unit = "rad" }
"""


def ros2_site_text(articulation: str = "position[name=articulation_joint]") -> str:
    """The bag's site TOML, the articulation picked by ``articulation``."""
    return ROS2_SITE.replace("ARTICULATION", articulation)


def _header(t_ns: int, frame: str) -> dict[str, Any]:
    return {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": frame}


def _v3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def _imu(t: int, q: tuple[float, float, float, float], wz: float) -> dict[str, Any]:
    return {"header": _header(t, "imu"),
            "orientation": dict(zip("xyzw", q, strict=True)),
            "orientation_covariance": [0.0] * 9, "angular_velocity": _v3(z=wz),
            "angular_velocity_covariance": [0.0] * 9, "linear_acceleration": _v3(),
            "linear_acceleration_covariance": [0.0] * 9}


def _twist_cov(vx: float, vy: float) -> dict[str, Any]:
    return {"twist": {"linear": _v3(vx, vy), "angular": _v3()}, "covariance": [0.0] * 36}


def bag_messages(rec: Recording, *, can_frames: list[tuple[float, int, bytes]] | None = None,
                 sensors: bool = True) -> list[tuple[int, int, str, str, dict[str, Any]]]:
    """(log time, stamp [ns], topic, type, message) of a drive, in log-time order."""
    out: list[tuple[int, int, str, str, dict[str, Any]]] = []
    rng = np.random.default_rng(7)
    streams = {s.topic: s for s in rec.streams}

    def stamps(t: np.ndarray) -> list[int]:
        return (EPOCH_NS + np.round(t * 1e9).astype(np.int64)).tolist()

    def add(topic: str, typ: str, t: np.ndarray, msgs: list[dict[str, Any]]) -> None:
        st = stamps(t)
        delay = np.maximum.accumulate(np.asarray(st) + rng.integers(20_000_000, 40_000_000,
                                                                    len(st)))
        out.extend((int(d), s, topic, typ, m) for d, s, m in zip(delay, st, msgs, strict=True))

    fix = streams["/gnss/fix"]
    if sensors or can_frames is not None:
        add("/gnss/fix", "sensor_msgs/msg/NavSatFix", fix.t, [
            {"header": _header(s, "gnss"), "status": {"status": 2, "service": 1},
             "latitude": la, "longitude": lo, "altitude": al,
             "position_covariance": [4e-4, 0, 0, 0, 4e-4, 0, 0, 0, 1.6e-3],
             "position_covariance_type": 2}
            for s, la, lo, al in zip(stamps(fix.t), fix.fields["latitude"].tolist(),
                                     fix.fields["longitude"].tolist(),
                                     fix.fields["altitude"].tolist(), strict=True)])
    if sensors:
        vel = streams["/gnss/velocity"]
        add("/gnss/vel", "geometry_msgs/msg/TwistWithCovarianceStamped", vel.t, [
            {"header": _header(s, "enu"), "twist": _twist_cov(ve, vn)}
            for s, ve, vn in zip(stamps(vel.t), vel.fields["v_east"].tolist(),
                                 vel.fields["v_north"].tolist(), strict=True)])
        hdg = streams["/gnss/heading"]
        add("/gnss/heading", "sensor_msgs/msg/Imu", hdg.t, [
            _imu(s, (0.0, 0.0, math.sin(h / 2), math.cos(h / 2)), 0.0)
            for s, h in zip(stamps(hdg.t), hdg.fields["heading"].tolist(), strict=True)])
        imu = streams["/imu/yaw_rate"]
        add("/imu/data", "sensor_msgs/msg/Imu", imu.t, [
            _imu(s, (0.0, 0.0, 0.0, 1.0), w)
            for s, w in zip(stamps(imu.t), imu.fields["yaw_rate"].tolist(), strict=True)])
        ws = streams["/wheel_speed"]
        add("/odom/wheel", "nav_msgs/msg/Odometry", ws.t, [
            {"header": _header(s, "odom"), "child_frame_id": "base_link",
             "pose": {"pose": {"position": _v3(), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0,
                                                                  "w": 1.0}},
                      "covariance": [0.0] * 36},
             "twist": _twist_cov(v, 0.0)}
            for s, v in zip(stamps(ws.t), ws.fields["speed"].tolist(), strict=True)])
        art = streams["/articulation"]
        add("/joint_states", "sensor_msgs/msg/JointState", art.t, [
            {"header": _header(s, ""), "name": ["dump_body_joint", "articulation_joint"],
             "position": [0.0, a], "velocity": [0.0, r], "effort": []}
            for s, a, r in zip(stamps(art.t), art.fields["angle"].tolist(),
                               art.fields["rate"].tolist(), strict=True)])
    if can_frames is not None:
        t = np.array([f[0] for f in can_frames])
        add("/can/from_can_bus", "can_msgs/msg/Frame", t, [
            {"header": _header(s, "can0"), "id": fid, "is_rtr": False,
             "is_extended": fid > 0x7FF, "is_error": False, "dlc": len(data),
             "data": list(data.ljust(8, b"\0"))}
            for s, (_, fid, data) in zip(stamps(t), can_frames, strict=True)])
    out.sort(key=lambda r: (r[0], r[2]))
    return out


def write_rosbag2(folder: Path, rec: Recording, *, splits: int = 2,
                  can_frames: list[tuple[float, int, bytes]] | None = None,
                  sensors: bool = True) -> Path:
    """The drive as a rosbag2 folder (MCAP storage, ``splits`` files, metadata.yaml)."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = bag_messages(rec, can_frames=can_frames, sensors=sensors)
    names = [f"{folder.name}_{k}.mcap" for k in range(splits)]
    per = math.ceil(len(rows) / splits)
    counts: dict[tuple[str, str], int] = {}
    for k, name in enumerate(names):
        with open(folder / name, "wb") as fh:
            w = Ros2Writer(fh)
            schemas = {}
            for log, _, topic, typ, msg in rows[k * per:(k + 1) * per]:
                if typ not in schemas:
                    schemas[typ] = w.register_msgdef(typ, MSGDEFS[typ])
                w.write_message(topic, schemas[typ], msg, log_time=log, publish_time=log)
                counts[(topic, typ)] = counts.get((topic, typ), 0) + 1
            w.finish()
    start, end = rows[0][0], rows[-1][0]
    meta = {"rosbag2_bagfile_information": {
        "version": 8, "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": len(rows),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t, "type": typ, "serialization_format": "cdr",
                                "offered_qos_profiles": "", "type_description_hash": ""},
             "message_count": n} for (t, typ), n in sorted(counts.items())],
        "compression_format": "", "compression_mode": "",
        "relative_file_paths": names,
        "files": [{"path": n, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": end - start}, "message_count": per}
                  for n in names],
        "custom_data": {}, "ros_distro": "jazzy",
    }}
    (folder / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return folder


def mcap_to_sqlite(mcap_bag: Path, out: Path) -> Path:
    """The bag's messages, CDR bytes unchanged, into a rosbag2 SQLite bag (what
    ``rosbags-convert --dst-storage sqlite3`` does), definitions from the MCAP schemas."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    with Writer(out, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {}
        for f in sorted(mcap_bag.glob("*.mcap")):
            with open(f, "rb") as fh:
                for schema, channel, message in make_reader(fh).iter_messages():
                    assert schema is not None
                    if channel.topic not in conns:
                        if schema.name not in store.types:
                            store.register(get_types_from_msg(schema.data.decode(),
                                                              schema.name))
                        conns[channel.topic] = w.add_connection(channel.topic, schema.name,
                                                                typestore=store)
                    w.write(conns[channel.topic], message.log_time, message.data)
    return out
