"""ROS 2 bags the way trucks log them: standard messages in a rosbag2 folder of
split .mcap files, field paths with indices, joint lookups by name and quaternion headings,
header-stamp timing, CAN frames inside the bag, protobuf channels. All files are real: written
with mcap-ros2-support / mcap-protobuf-support and a real metadata.yaml."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from adt.errors import ConfigError, InputFileError, SignalMissingError
from adt.pipeline.ingestion import ingest, read_source
from adt.pipeline.site import SignalMap, SiteConfig, load_site, parse_site
from adt.pipeline.state_estimation import estimate
from adt.simulator.recording import Recording
from adt.vehicle.params import KinematicParams
from cli_runner import run
from ros2_bags import MSGDEFS, ros2_site_text, write_rosbag2

EPOCH_S = 1_767_225_600.0


def _rmse_deg(cols: dict[str, np.ndarray], rec: Recording, name: str) -> float:
    t_rel = cols["t"] - EPOCH_S
    truth = np.interp(t_rel, rec.truth.t, rec.truth.fields[name])
    return math.degrees(math.sqrt(float(np.mean((cols[name] - truth) ** 2))))


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory, haul_recording: Recording) -> Path:
    return write_rosbag2(tmp_path_factory.mktemp("bags") / "haul", haul_recording, splits=3)


@pytest.mark.parametrize("articulation", ["position[name=articulation_joint]", "position[1]",
                                          "position.1"])
def test_rosbag2_folder_meets_the_accuracy_targets(
    bag: Path, haul_recording: Recording, tmp_path: Path, articulation: str
) -> None:
    site = parse_site(ros2_site_text(articulation), "ros2.toml")
    res = ingest([bag], site, out=tmp_path / "ds")
    assert res.rejected == [] and res.segments == 1
    q = res.metadata.quality.files[0] if res.metadata else None
    assert q is not None and q.kind == "rosbag2" and q.malformed == 0
    src = read_source(str(bag), site, None)
    cols, _ = estimate(src, site, KinematicParams())
    assert _rmse_deg(cols, haul_recording, "alpha") <= 0.5
    assert _rmse_deg(cols, haul_recording, "phi") <= 0.2


def test_header_stamps_time_the_messages(bag: Path) -> None:
    site = parse_site(ros2_site_text(), "ros2.toml")
    stamped = read_source(str(bag), site, None).signals["yaw_rate"]
    log_site = parse_site(ros2_site_text().replace(
        'field = "angular_velocity.z", unit = "rad/s"',
        'field = "angular_velocity.z", unit = "rad/s", time = "log"'), "ros2.toml")
    logged = read_source(str(bag), log_site, None).signals["yaw_rate"]
    delay = logged.t - stamped.t  # the bag's log times trail the stamps by 20-40 ms
    assert float(delay.min()) >= 0.019 and float(delay.max()) <= 0.2
    assert stamped.t[1] - stamped.t[0] == pytest.approx(0.01, abs=1e-6)


def test_bag_with_gnss_and_can_frames(
    tmp_path: Path, haul_recording: Recording
) -> None:
    from adt.pipeline.can import read_can_file
    from adt.simulator.can_writer import write_can_log

    blf = tmp_path / "bus.blf"
    write_can_log(blf, haul_recording.streams, seed=1)
    fr = read_can_file(blf)
    frames = [(float(t) - EPOCH_S, int(i), bytes(d[:n])) for t, i, d, n in
              zip(fr.timestamp, fr.arbitration_id, fr.data, fr.length, strict=True)]
    folder = write_rosbag2(tmp_path / "can_bag", haul_recording, splits=2, can_frames=frames,
                           sensors=False)
    site = load_site()  # its MCAP topics other than /gnss/fix are absent: the DBC decodes
    src = read_source(str(folder), site, None)
    assert set(src.signals) == set(site.signals)
    assert src.signals["latitude"].rate_hz == pytest.approx(10.0, rel=0.01)
    cols, rep = estimate(src, site, KinematicParams())
    assert rep.segments == 1
    assert _rmse_deg(cols, haul_recording, "alpha") <= 0.5
    assert _rmse_deg(cols, haul_recording, "phi") <= 0.2


# -- field paths on real CDR messages ------------------------------------------------------
def _joint_bag(tmp_path: Path, rows: list[tuple[list[str], list[float]]],
               imu: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)) -> Path:
    from mcap_ros2.writer import Writer as Ros2Writer

    p = tmp_path / "joints.mcap"
    with open(p, "wb") as fh:
        w = Ros2Writer(fh)
        js = w.register_msgdef("sensor_msgs/msg/JointState", MSGDEFS["sensor_msgs/msg/JointState"])
        im = w.register_msgdef("sensor_msgs/msg/Imu", MSGDEFS["sensor_msgs/msg/Imu"])
        for k, (names, pos) in enumerate(rows):
            t = 10**18 + k * 20_000_000
            hdr = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": ""}
            w.write_message("/joint_states", js, {"header": hdr, "name": names, "position": pos,
                                                  "velocity": [], "effort": []}, log_time=t)
            z3 = {"x": 0.0, "y": 0.0, "z": 0.0}
            w.write_message("/imu", im, {
                "header": hdr, "orientation": dict(zip("xyzw", imu, strict=True)),
                "orientation_covariance": [0.0] * 9, "angular_velocity": z3,
                "angular_velocity_covariance": [0.0] * 9, "linear_acceleration": z3,
                "linear_acceleration_covariance": [0.0] * 9}, log_time=t)
        w.finish()
    return p


def _only(mapping: dict[str, dict[str, Any]]) -> SiteConfig:
    base = load_site()
    sig = {q: SignalMap.model_validate({"mcap": mapping[q]}) if q in mapping
           else SignalMap(required=False) for q in base.signals}
    return base.model_copy(update={"signals": sig})


def test_joint_by_name_follows_reordering(tmp_path: Path) -> None:
    rows = [(["a", "articulation_joint"], [9.0, 0.1]), (["articulation_joint", "a"], [0.2, 9.0]),
            (["b", "a", "articulation_joint"], [8.0, 9.0, 0.3])]
    p = _joint_bag(tmp_path, rows * 4)
    site = _only({"articulation": {"topic": "/joint_states",
                                   "field": "position[name=articulation_joint]",
                                   "unit": "rad"}})
    art = read_source(str(p), site, None).signals["articulation"]
    np.testing.assert_allclose(art.values[:3], [0.1, 0.2, 0.3])
    rows[1] = (["a", "b"], [1.0, 2.0])  # a message without the joint: named, never NaN
    p = _joint_bag(tmp_path, rows)
    with pytest.raises(InputFileError, match=r"1 value\(s\) NaN, infinite or absent"):
        read_source(str(p), site, None)


def test_quaternion_yaw_is_the_heading(tmp_path: Path) -> None:
    yaw = math.radians(120.0)
    q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    p = _joint_bag(tmp_path, [(["j"], [0.0])] * 5, imu=q)
    site = _only({"heading": {"topic": "/imu", "field": "orientation", "unit": "rad"}})
    assert read_source(str(p), site, None).signals["heading"].values == pytest.approx([yaw] * 5)
    bad = _only({"articulation": {"topic": "/imu", "field": "orientation", "unit": "rad"}})
    with pytest.raises(InputFileError, match="'orientation' is a quaternion; only heading"):
        read_source(str(p), bad, None)
    deg = _only({"heading": {"topic": "/imu", "field": "orientation", "unit": "deg"}})
    with pytest.raises(InputFileError, match='set unit = "rad"'):
        read_source(str(p), deg, None)


@pytest.mark.parametrize(("field", "message"), [
    ("position[name=nope]", r"'name' holds no 'nope' \(holds: j\)"),
    ("position[4]", "has 1 element"),
    ("positions", "no field 'positions'"),
])
def test_path_that_matches_nothing_names_topic_path_and_fields(
    tmp_path: Path, field: str, message: str
) -> None:
    p = _joint_bag(tmp_path, [(["j"], [0.0])] * 5)
    site = _only({"articulation": {"topic": "/joint_states", "field": field, "unit": "rad"}})
    with pytest.raises(SignalMissingError, match=message) as info:
        read_source(str(p), site, None)
    text = str(info.value)
    assert f"field '{field}' of topic '/joint_states'" in text
    assert "the message has: header, name, position, velocity, effort" in text


@pytest.mark.parametrize("field", ["position[", "position[x]", "a..b", "[0]", "a.", "a[name=]x"])
def test_bad_field_path_is_a_config_error(field: str) -> None:
    text = ros2_site_text().replace("position[name=articulation_joint]", field)
    with pytest.raises(ConfigError, match="field"):
        parse_site(text, "ros2.toml")


def test_stamps_running_backwards_are_reported(tmp_path: Path) -> None:
    from mcap_ros2.writer import Writer as Ros2Writer

    p = tmp_path / "back.mcap"
    with open(p, "wb") as fh:
        w = Ros2Writer(fh)
        js = w.register_msgdef("sensor_msgs/msg/JointState", MSGDEFS["sensor_msgs/msg/JointState"])
        stamps = [0, 1, 2, 3, 2, 5, 6, 90, 91, 92]  # one step back, one 84 s jump
        for k, s in enumerate(stamps):
            t = 10**18 + s * 10**9
            w.write_message("/joint_states", js, {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": 0}, "frame_id": ""},
                "name": ["j"], "position": [float(k)], "velocity": [], "effort": []},
                log_time=10**18 + k * 10**9)
        w.finish()
    site = _only({"articulation": {"topic": "/joint_states", "field": "position[0]",
                                   "unit": "rad"}})
    src = read_source(str(p), site, None)
    assert any("runs backwards 1 time(s)" in w for w in src.counts.warnings)
    assert any("jumps 1 time(s)" in w for w in src.counts.warnings)
    assert (np.diff(src.signals["articulation"].t) >= 0).all()
    forced = _only({"articulation": {"topic": "/joint_states", "field": "position[0]",
                                     "unit": "rad", "time": "log"}})
    assert read_source(str(p), forced, None).signals["articulation"].t[-1] == 10**9 + 9.0


# -- protobuf channels ---------------------------------------------------------------------
def test_protobuf_channels_with_the_same_paths(tmp_path: Path) -> None:
    from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from mcap_protobuf.writer import Writer as PbWriter

    p = tmp_path / "pb.mcap"
    yaw = math.radians(-35.0)
    with open(p, "wb") as fh, PbWriter(fh) as w:
        for k in range(10):
            t = 10**18 + k * 100_000_000
            fix = LocationFix(latitude=-23.36 + 1e-6 * k, longitude=119.73, altitude=520.0,
                              position_covariance=[1e-4] * 9)
            fix.timestamp.FromNanoseconds(t)
            w.write_message("/fix", fix, log_time=t, publish_time=t)
            pose = PoseInFrame(frame_id="enu")
            pose.pose.orientation.z, pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            w.write_message("/pose", pose, log_time=t, publish_time=t)
    site = _only({"latitude": {"topic": "/fix", "field": "latitude", "unit": "deg"},
                  "heading": {"topic": "/pose", "field": "pose.orientation", "unit": "rad"},
                  "yaw_rate": {"topic": "/fix", "field": "position_covariance[8]",
                               "unit": "rad/s"}})
    src = read_source(str(p), site, None)
    assert src.signals["latitude"].values[3] == pytest.approx(-23.36 + 3e-6)
    assert src.signals["heading"].values == pytest.approx([yaw] * 10)
    assert src.signals["yaw_rate"].values[0] == pytest.approx(1e-4)


# -- rosbag2 folders that cannot be read ---------------------------------------------------
def _meta(folder: Path) -> dict[str, Any]:
    return yaml.safe_load((folder / "metadata.yaml").read_text())


def _copy(bag: Path, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(bag, out)
    return out


@pytest.mark.parametrize(("edit", "message"), [
    (lambda m: m["rosbag2_bagfile_information"].update(storage_identifier="rosbag_v1"),
     r"storage 'rosbag_v1' is not read \(known: mcap, sqlite3\)"),
    (lambda m: m["rosbag2_bagfile_information"]["relative_file_paths"].append("gone.mcap"),
     r"relative_file_paths\[3\]\).*'gone.mcap' is listed but not in the folder"),
    (lambda m: m["rosbag2_bagfile_information"]["relative_file_paths"].append("../x.mcap"),
     "is not a file inside the bag folder"),
    (lambda m: m["rosbag2_bagfile_information"].pop("relative_file_paths"),
     r"relative_file_paths\): Field required"),
    (lambda m: m["rosbag2_bagfile_information"].update(compression_mode="FILE"),
     "'FILE'-compressed bags are not read"),
    (lambda m: m.clear(), "no 'rosbag2_bagfile_information' mapping"),
])
def test_bad_bag_folders_one_line(bag: Path, tmp_path: Path, edit: Any, message: str) -> None:
    folder = _copy(bag, tmp_path)
    meta = _meta(folder)
    edit(meta)
    (folder / "metadata.yaml").write_text(yaml.safe_dump(meta))
    site = parse_site(ros2_site_text(), "ros2.toml")
    with pytest.raises(InputFileError, match=message) as info:
        read_source(str(folder), site, None)
    assert "metadata.yaml" in str(info.value) and "\n" not in str(info.value)


def test_folder_without_metadata_and_cli(bag: Path, tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    site_file = tmp_path / "ros2.toml"
    site_file.write_text(ros2_site_text())

    code, out, _ = run("ingest", str(bag), "--site-file", str(site_file), "--home",
                       str(tmp_path / "h"), "--json")
    assert code == 0, out
    doc = json.loads(out)
    assert doc["files"] == [str(bag)] and doc["segments"] == 1
    code, _, err = run("ingest", str(tmp_path / "empty"), "--site-file", str(site_file),
                       "--home", str(tmp_path / "h"))
    assert code == 2 and "not a rosbag2 bag (no metadata.yaml)" in err
