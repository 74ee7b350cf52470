"""A file that lacks several of the site's signals is refused once, naming every one of them
with why (no such topic and its close match, text or an array where a number is wanted),
and the file's topics with their types: in the library, in the CLI line and in ``--json``.
The bag is a real ROS 2 MCAP (mcap-ros2-support) with a nav2 TurtleBot's topics."""

from __future__ import annotations

from pathlib import Path

import pytest

from adt.errors import SignalMissingError, SignalsMissingError
from adt.pipeline.ingestion import read_source
from adt.pipeline.site import parse_site
from cli_runner import run
from ros2_bags import MSGDEFS

TOPICS = {
    "/odom": "nav_msgs/msg/Odometry",
    "/imu": "sensor_msgs/msg/Imu",
    "/chatter": "std_msgs/msg/String",
    "/joint_states": "sensor_msgs/msg/JointState",
}

SITE = """
name = "turtlebot"
extends = "default"
[signals.articulation]
mcap = { topic = "/joint_states", field = "position", unit = "rad" }
[signals.wheel_speed]
mcap = { topic = "odom", field = "twist.twist.linear.x", unit = "m/s" }
[signals.yaw_rate]
mcap = { topic = "/imu", field = "angular_velocity.z", unit = "rad/s" }
[signals.latitude]
mcap = { topic = "/gps/fix", field = "latitude", unit = "deg" }
[signals.longitude]
mcap = { topic = "/gps/fix", field = "longitude", unit = "deg" }
[signals.vel_east]
mcap = { topic = "/odom", field = "twist.twist.linear.x", unit = "m/s" }
[signals.vel_north]
mcap = { topic = "/odom", field = "twist.twist.linear.y", unit = "m/s" }
[signals.heading]
mcap = { topic = "/chatter", field = "data", unit = "rad" }
"""

#: What each unusable signal is refused for, in the site's order.
EXPECTED = [
    ("articulation", "/joint_states.position",
     "field 'position' of topic '/joint_states' (sensor_msgs/msg/JointState) is an array of "
     "2, not a number (pick an element: position[0])"),
    ("wheel_speed", "odom.twist.twist.linear.x",
     "no topic 'odom' in the file (did you mean '/odom'?)"),
    ("latitude", "/gps/fix.latitude", "no topic '/gps/fix' in the file"),
    ("longitude", "/gps/fix.longitude", "no topic '/gps/fix' in the file"),
    ("heading", "/chatter.data",
     "field 'data' of topic '/chatter' (std_msgs/msg/String) is text, not a number"),
]


def _turtlebot_bag(path: Path) -> Path:
    from mcap_ros2.writer import Writer as Ros2Writer

    defs = {**MSGDEFS, "std_msgs/msg/String": "string data\n"}
    z3 = {"x": 0.0, "y": 0.0, "z": 0.0}
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        ids = {typ: w.register_msgdef(typ, defs[typ]) for typ in TOPICS.values()}
        for k in range(20):
            t = 10**18 + k * 50_000_000
            hdr = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": ""}
            twist = {"twist": {"linear": {"x": 0.2, "y": 0.0, "z": 0.0}, "angular": z3},
                     "covariance": [0.0] * 36}
            pose = {"pose": {"position": z3, "orientation": {**z3, "w": 1.0}},
                    "covariance": [0.0] * 36}
            msgs = {
                "/odom": {"header": hdr, "child_frame_id": "base_footprint", "pose": pose,
                          "twist": twist},
                "/imu": {"header": hdr, "orientation": {**z3, "w": 1.0},
                         "orientation_covariance": [0.0] * 9, "angular_velocity": z3,
                         "angular_velocity_covariance": [0.0] * 9, "linear_acceleration": z3,
                         "linear_acceleration_covariance": [0.0] * 9},
                "/chatter": {"data": "hello"},
                "/joint_states": {"header": hdr, "name": ["wheel_left", "wheel_right"],
                                  "position": [0.1 * k, 0.1 * k], "velocity": [], "effort": []},
            }
            for topic, msg in msgs.items():
                w.write_message(topic, ids[TOPICS[topic]], msg, log_time=t)
        w.finish()
    return path


def test_every_unusable_signal_at_once(tmp_path: Path) -> None:
    bag = _turtlebot_bag(tmp_path / "turtlebot.mcap")
    site = parse_site(SITE, "turtlebot.toml")
    with pytest.raises(SignalsMissingError) as info:
        read_source(str(bag), site, None)
    err = info.value
    assert isinstance(err, SignalMissingError) and isinstance(err, KeyError)
    assert err.missing == EXPECTED
    assert err.topics == TOPICS
    text = str(err)
    assert "\n" not in text
    assert text.startswith(f"{bag}: 5 of the site's signals cannot be read: "
                           "'/joint_states.position' (articulation): field 'position'")
    assert text.endswith("; the file's 4 topics: /odom (nav_msgs/msg/Odometry), /imu "
                         "(sensor_msgs/msg/Imu), /chatter (std_msgs/msg/String), "
                         "/joint_states (sensor_msgs/msg/JointState)")
    for _, source, why in EXPECTED:
        assert f"'{source}'" in text and why in text


def test_the_cli_names_them_in_one_line_and_in_json(tmp_path: Path) -> None:
    bag = _turtlebot_bag(tmp_path / "turtlebot.mcap")
    site = tmp_path / "turtlebot.toml"
    site.write_text(SITE)
    # every file rejected: exit 2, as without --json
    out = run("ingest", str(bag), "--site-file", str(site), "--home", str(tmp_path), "--json",
              expect=2)
    doc = out.json()  # one object: the error, with each rejected file and why
    assert doc["exit_code"] == 2 and doc["error"].startswith("every input file was rejected (1)")
    [rej] = doc["rejected"]
    assert rej["path"] == str(bag) and rej["reason"].startswith(f"{bag}: 5 of the site's")
    assert [(m["quantity"], m["source"], m["reason"]) for m in rej["details"]["missing"]] \
        == EXPECTED
    assert rej["details"]["topics"] == TOPICS
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 2 and lines[0] == f"rejected: {rej['reason']}"
    assert lines[1].startswith("error: every input file was rejected (1)")


def test_every_rejected_file_is_in_the_json(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    doc = run("ingest", str(empty), str(junk), "--home", str(tmp_path), "--json",
              expect=2).json()
    assert doc["exit_code"] == 2
    assert [(r["path"], r["reason"]) for r in doc["rejected"]] == [
        (str(empty), f"{empty} (byte 0): empty file"),
        (str(junk), f"{junk} (byte 0): not an MCAP file (bad magic)")]
    assert not (tmp_path / "datasets").exists() or not any((tmp_path / "datasets").iterdir())
