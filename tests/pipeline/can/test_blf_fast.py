"""The vectorised BLF reader gives exactly python-can's frames."""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import can
import numpy as np
import pytest

from adt.errors import InputFileError
from adt.pipeline.can import frames_from_messages, read_blf_fast

CORPUS = Path(__file__).resolve().parents[2] / "data" / "corpus" / "python-can"
CORPUS_BLF = sorted(CORPUS.glob("*.blf"))


def _reference(path: Path) -> can.Message:
    with can.BLFReader(path) as reader:
        return frames_from_messages(reader)


@pytest.mark.parametrize("path", CORPUS_BLF, ids=lambda p: p.name)
def test_corpus_blf_equals_python_can(path: Path) -> None:
    assert read_blf_fast(path).same_as(_reference(path))


def test_written_log_equals_python_can(mixed_blf: Path) -> None:
    ours = read_blf_fast(mixed_blf)
    assert len(ours) > 25_000
    assert ours.same_as(_reference(mixed_blf))


def _write(path: Path, messages: list[can.Message], **kwargs: object) -> None:
    writer = can.BLFWriter(path, **kwargs)
    for msg in messages:
        writer.on_message_received(msg)
    writer.stop()


def _mix(n: int) -> list[can.Message]:
    """Classic, FD, remote and error frames; some payloads spell 'LOBJ'."""
    out = []
    for i in range(n):
        t = 1767225600.0 + i * 0.001
        kind = i % 5
        if kind == 0:
            out.append(
                can.Message(
                    timestamp=t, arbitration_id=0x18FEF100 + i % 7, data=b"LOBJ\x01\x02\x03\x04"
                )
            )
        elif kind == 1:
            out.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=0x123,
                    is_extended_id=False,
                    data=bytes(range(i % 9)),
                    is_rx=False,
                )
            )
        elif kind == 2:
            out.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=0x1ABCDE,
                    is_fd=True,
                    bitrate_switch=True,
                    data=bytes(range(i % 64, i % 64 + 48)) + b"LOBJ" * 4,
                    channel=2,
                )
            )
        elif kind == 3:
            out.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=0x200,
                    is_extended_id=False,
                    is_remote_frame=True,
                    dlc=4,
                )
            )
        else:
            out.append(can.Message(timestamp=t, arbitration_id=0x0, is_error_frame=True, dlc=0))
    return out


def test_objects_spanning_containers_and_lobj_in_payload(tmp_path: Path) -> None:
    path = tmp_path / "mix.blf"
    _write(path, _mix(3000), max_container_size=1000)
    ours = read_blf_fast(path)
    assert len(ours) == 3000
    assert ours.same_as(_reference(path))


def test_uncompressed_containers(tmp_path: Path) -> None:
    path = tmp_path / "plain.blf"
    _write(path, _mix(500), compression_level=0)
    assert read_blf_fast(path).same_as(_reference(path))


def test_other_object_types_are_skipped(tmp_path: Path) -> None:
    path = tmp_path / "marker.blf"
    writer = can.BLFWriter(path)
    for k, msg in enumerate(_mix(40)):
        writer.on_message_received(msg)
        if k % 10 == 0:
            writer.log_event(f"marker {k}", msg.timestamp)
    writer.stop()
    ours = read_blf_fast(path)
    assert len(ours) == 40
    assert ours.same_as(_reference(path))


def test_gzipped_blf(tmp_path: Path, mixed_blf: Path) -> None:
    path = tmp_path / "mixed.blf.gz"
    path.write_bytes(gzip.compress(mixed_blf.read_bytes()))
    assert read_blf_fast(path).same_as(_reference(mixed_blf))


def test_not_a_blf(tmp_path: Path) -> None:
    path = tmp_path / "x.blf"
    path.write_bytes(b"NOPE" + bytes(200))
    with pytest.raises(InputFileError, match="not a BLF file"):
        read_blf_fast(path)


def test_corrupt_container_names_object(tmp_path: Path, mixed_blf: Path) -> None:
    raw = bytearray(mixed_blf.read_bytes())
    raw[144 + 32 + 40 : 144 + 32 + 60] = bytes(20)  # inside the first container's zlib data
    path = tmp_path / "corrupt.blf"
    path.write_bytes(bytes(raw))
    warnings: list[str] = []
    ours = read_blf_fast(path, warnings=warnings)  # salvaged: the containers after it kept
    full = read_blf_fast(mixed_blf)
    assert re.match(r"damaged container \(object 0, byte 144, \d+ bytes\): .*zlib", warnings[0])
    assert 0.8 * len(full) < len(ours) < len(full)
    assert np.array_equal(ours.timestamp, full.timestamp[len(full) - len(ours):])


def test_truncated_blf_reads_what_it_holds(tmp_path: Path, mixed_blf: Path) -> None:
    raw = mixed_blf.read_bytes()
    path = tmp_path / "cut.blf"
    path.write_bytes(raw[: len(raw) // 2])
    ours = read_blf_fast(path)
    ref = _reference(path)
    assert 0 < len(ours) == len(ref)
    assert ours.same_as(ref)


def test_record_layouts_match_python_can_structs() -> None:
    from can.io import blf

    from adt.pipeline.can import blf_fast

    assert blf_fast._CAN_MSG.itemsize == blf.CAN_MSG_STRUCT.size
    assert blf_fast._CAN_FD_MSG.itemsize == blf.CAN_FD_MSG_STRUCT.size
    assert blf_fast._CAN_ERROR_EXT.itemsize == blf.CAN_ERROR_EXT_STRUCT.size
    assert blf_fast._HEADER.itemsize == 32
