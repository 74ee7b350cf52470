"""rosbag2 SQLite bags (``.db3``), read directly through rosbags: a real bag written with
``rosbags.rosbag2.Writer`` from the same CDR messages as the MCAP bag of the same drive gives
the same dataset, row for row and bit for bit; a ``.db3`` alone, one inside its folder, an
older bag without message definitions, and files that are no bag."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from adt.errors import InputFileError
from adt.pipeline.ingestion import ingest, read_source
from adt.pipeline.site import parse_site
from adt.simulator.recording import Recording
from cli_runner import run
from ros2_bags import mcap_to_sqlite, ros2_site_text, write_rosbag2

SITE = parse_site(ros2_site_text(), "ros2.toml")


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory, haul_recording: Recording
         ) -> tuple[Path, Path]:
    """(MCAP bag folder, SQLite bag folder) of the same drive."""
    root = tmp_path_factory.mktemp("sqlite")
    mcap_bag = write_rosbag2(root / "haul_mcap", haul_recording, splits=1)
    return mcap_bag, mcap_to_sqlite(mcap_bag, root / "haul_db3")


def _columns(folder: Path) -> dict[str, np.ndarray]:
    table = pq.read_table(folder / "data.parquet")
    return {n: table.column(n).to_numpy() for n in table.column_names
            if n not in ("source", "dataset")}


def test_sqlite_bag_gives_the_mcap_bags_dataset_exactly(
    bags: tuple[Path, Path], tmp_path: Path
) -> None:
    mcap_bag, db3_bag = bags
    assert "storage_identifier: sqlite3" in (db3_bag / "metadata.yaml").read_text()
    a = ingest([mcap_bag], SITE, out=tmp_path / "a")
    b = ingest([db3_bag], SITE, out=tmp_path / "b")
    assert a.rejected == [] and b.rejected == [], b.rejected
    assert b.rows == a.rows > 400 and b.segments == a.segments == 1
    qa, qb = a.metadata.quality.files[0], b.metadata.quality.files[0]  # type: ignore[union-attr]
    assert qb.kind == "rosbag2"
    assert (qb.read, qb.decoded, qb.unknown, qb.malformed) == (
        qa.read, qa.decoded, qa.unknown, qa.malformed)
    assert qb.signal_rates_hz == qa.signal_rates_hz
    ca, cb = _columns(tmp_path / "a"), _columns(tmp_path / "b")
    assert ca.keys() == cb.keys()
    for name in ca:  # the same CDR bytes decoded by rosbags and by mcap-ros2-support
        np.testing.assert_array_equal(cb[name], ca[name], err_msg=name)


def test_a_db3_alone_and_inside_its_folder(
    bags: tuple[Path, Path], tmp_path: Path
) -> None:
    _, db3_bag = bags
    [db3] = sorted(db3_bag.glob("*.db3"))
    folder = read_source(str(db3_bag), SITE, None)
    inside = read_source(str(db3), SITE, None)  # its folder's metadata.yaml lists it
    assert inside.path == str(db3_bag) and inside.kind == "rosbag2"
    alone_file = tmp_path / "loose.db3"
    shutil.copy(db3, alone_file)
    alone = read_source(str(alone_file), SITE, None)  # no metadata.yaml: the file itself
    assert alone.path == str(alone_file) and alone.kind == "rosbag2"
    for src in (inside, alone):
        assert src.signals.keys() == folder.signals.keys()
        for q, series in folder.signals.items():
            np.testing.assert_array_equal(src.signals[q].t, series.t)
            np.testing.assert_array_equal(src.signals[q].values, series.values)
    site = tmp_path / "ros2.toml"
    site.write_text(ros2_site_text())
    doc = run("ingest", str(db3), str(db3_bag), "--site-file", str(site), "--home",  # the
              str(tmp_path), "--json", expect=0).json()  # same bag twice: once as its file
    assert doc["files"] == [str(db3_bag)] and doc["rejected"] == []
    assert doc["warnings"] == [f"{db3_bag}: same content (sha256) as {db3}; ingested once"]


def test_bag_without_definitions_uses_the_standard_types(
    bags: tuple[Path, Path], tmp_path: Path
) -> None:
    """rosbag2 before Iron wrote no message definitions: the distro's standard types."""
    _, db3_bag = bags
    old = tmp_path / "humble.db3"
    shutil.copy(next(db3_bag.glob("*.db3")), old)
    with sqlite3.connect(old) as db:
        db.execute("DELETE FROM message_definitions")
    got = read_source(str(old), SITE, None)
    want = read_source(str(db3_bag), SITE, None)
    for q, series in want.signals.items():
        np.testing.assert_array_equal(got.signals[q].values, series.values)


def test_unknown_type_without_definition_is_named(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg("float64 angle\n", "truck_msgs/msg/Angle"))
    bag = tmp_path / "custom"
    with Writer(bag, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conn = w.add_connection("/articulation", "truck_msgs/msg/Angle", typestore=store)
        msg = store.types["truck_msgs/msg/Angle"](angle=0.1)
        w.write(conn, 10**18, store.serialize_cdr(msg, "truck_msgs/msg/Angle"))
    [db3] = bag.glob("*.db3")
    with sqlite3.connect(db3) as db:
        db.execute("DELETE FROM message_definitions")
    site = parse_site(ros2_site_text().replace(
        '"/joint_states", field = "position[name=articulation_joint]"',
        '"/articulation", field = "angle"'), "custom.toml")
    with pytest.raises(InputFileError, match=r"custom \(topic '/articulation'\): type "
                       r"'truck_msgs/msg/Angle' has no definition in the bag and is not a "
                       r"standard ROS 2 type of "):
        read_source(str(bag), site, None)


def test_files_that_are_no_sqlite_bag_are_rejected_in_one_line(
    tmp_path: Path
) -> None:
    junk = tmp_path / "junk.db3"
    junk.write_bytes(b"SQLite format 3\x00" + b"\x07" * 200)
    empty_db = tmp_path / "empty.db3"
    sqlite3.connect(empty_db).close()
    out = run("ingest", str(junk), str(empty_db), "--home", str(tmp_path), "--json", expect=2)
    reasons = {r["path"]: r["reason"] for r in out.json()["rejected"]}
    assert reasons[str(junk)] == (f"{junk}: not a readable rosbag2 SQLite bag: Cannot open "
                                  "database: file is not a database")
    assert reasons[str(empty_db)] == (f"{empty_db}: not a readable rosbag2 SQLite bag: Cannot "
                                      "open database or database missing tables.")
    assert all("\n" not in r for r in reasons.values())


def test_folder_that_says_sqlite3_but_holds_mcap(bags: tuple[Path, Path], tmp_path: Path) -> None:
    mcap_bag, _ = bags
    folder = tmp_path / "liar"
    shutil.copytree(mcap_bag, folder)
    meta = folder / "metadata.yaml"
    meta.write_text(meta.read_text().replace("storage_identifier: mcap",
                                             "storage_identifier: sqlite3"))
    with pytest.raises(InputFileError, match=r"liar: not a readable rosbag2 SQLite bag: "
                       r"Cannot open database haul_mcap_0.mcap: file is not a database$") as info:
        read_source(str(folder), SITE, None)
    assert "\n" not in str(info.value)
