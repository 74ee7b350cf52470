"""No input hangs: special files are refused before anything reads them,
and a rosbag2 metadata.yaml's file list is checked before any split file is opened."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest
import yaml

import cli_runner
from adt.errors import InputFileError
from adt.pipeline.ingestion import ingest
from adt.pipeline.inputs import check_regular
from adt.pipeline.mcap.rosbag2 import bag_sha256, bag_split_files
from adt.pipeline.site import load_site


def _bag(folder: Path, files: list[str], make: tuple[str, ...] = ("a.mcap",)) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name in make:
        (folder / name).write_bytes(b"\x89MCAP0\r\n" + bytes(64))
    doc = {"rosbag2_bagfile_information": {"version": 5, "storage_identifier": "mcap",
                                           "relative_file_paths": files}}
    (folder / "metadata.yaml").write_text(yaml.safe_dump(doc))
    return folder


def test_dev_zero_and_a_fifo_are_rejected_at_once(tmp_path: Path) -> None:
    fifo = tmp_path / "nobody_writes.mcap"
    os.mkfifo(fifo)
    start = time.monotonic()
    res = ingest(["/dev/zero", str(fifo)], load_site("default"), datasets_root=tmp_path / "d")
    assert time.monotonic() - start < 10
    assert res.dataset is None
    reasons = [r.reason for r in res.rejected]
    assert reasons[0].startswith("/dev/zero: a character device, not a regular file")
    assert reasons[1].startswith(f"{fifo}: a FIFO (named pipe), not a regular file")


def test_a_socket_and_a_symlink_to_a_device(tmp_path: Path) -> None:
    sock_path = tmp_path / "s.mcap"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(sock_path))
        with pytest.raises(InputFileError, match="a socket, not a regular file"):
            check_regular(sock_path)
    link = tmp_path / "zero.blf"
    link.symlink_to("/dev/zero")
    with pytest.raises(InputFileError, match=r"zero.blf: a character device"):
        check_regular(link)
    check_regular(tmp_path)  # a folder (a rosbag2 bag) passes
    check_regular(tmp_path / "missing.mcap")  # the reader says it cannot open it


def test_cli_refuses_dev_zero_with_exit_2(tmp_path: Path) -> None:
    # a process: a hang must end in the timeout, not take the test run with it
    done = cli_runner.run("ingest", "/dev/zero", "--home", str(tmp_path / "h"), "--quiet",
                          process=True, timeout=60, expect=2)
    assert "rejected: /dev/zero: a character device" in done.stderr


def test_one_split_listed_3000_times_is_refused_before_opening(tmp_path: Path) -> None:
    folder = _bag(tmp_path / "bag", ["a.mcap"] * 3000)
    start = time.monotonic()
    with pytest.raises(InputFileError, match=r"relative_file_paths\[1\]\): 'a.mcap' is listed "
                       r"twice \(first as relative_file_paths\[0\]\)"):
        bag_sha256(folder)
    res = ingest([str(folder)], load_site("default"), datasets_root=tmp_path / "d")
    assert time.monotonic() - start < 10
    assert res.dataset is None and "listed twice" in res.rejected[0].reason


@pytest.mark.parametrize(("files", "message"), [
    (["a.mcap", "./a.mcap"], "listed twice"),
    (["x/../a.mcap"], "is not a file inside the bag folder"),
    (["/etc/passwd"], "is not a file inside the bag folder"),
    (["out.mcap"], "leads out of the bag folder"),
    (["fifo.mcap"], r"is a FIFO \(named pipe\), not a regular file"),
    (["sub"], "is a folder, not a regular file"),
    (["a.mcap"] * 10_001, "at most 10000 items"),
])
def test_file_list_checks(tmp_path: Path, files: list[str], message: str) -> None:
    folder = _bag(tmp_path / "bag", files)
    os.mkfifo(folder / "fifo.mcap")
    (folder / "sub").mkdir()
    (tmp_path / "outside.mcap").write_bytes(b"x")
    (folder / "out.mcap").symlink_to(tmp_path / "outside.mcap")
    with pytest.raises(InputFileError, match=message) as info:
        bag_split_files(folder)
    assert "metadata.yaml" in str(info.value) and "\n" not in str(info.value)


def test_a_good_list_passes(tmp_path: Path) -> None:
    folder = _bag(tmp_path / "bag", ["a.mcap", "b.mcap"], make=("a.mcap", "b.mcap"))
    assert [p.name for p in bag_split_files(folder)] == ["a.mcap", "b.mcap"]
