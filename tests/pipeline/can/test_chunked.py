"""Block-by-block reading and decoding (bounded memory) equals reading the whole file."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

from adt.errors import InputFileError
from adt.pipeline.can import (
    CanFrames,
    decode_all_signals,
    decode_can_log_report,
    decode_frames_report,
    frames_from_messages,
    iter_blf_fast,
    iter_can_file,
    load_dbc,
    read_blf_fast,
)
from adt.pipeline.can.decode import CanDecodeResult

SITE = [
    "WheelBasedVehicleSpeed",
    "YawRate",
    "ArticulationAngle",
    "ArticulationRate",
    "Latitude",
    "Longitude",
    "Heading",
    "VelEast",
    "VelNorth",
]
CHUNKS = [64, 1000, 4096, 50_000]


def _reference(path: Path) -> CanFrames:
    with can.BLFReader(path) as reader:
        return frames_from_messages(reader)


def _assert_same(a: CanDecodeResult, b: CanDecodeResult) -> None:
    """Exact: a chunk decodes its frames with the same operations as the whole file."""
    assert a.quality == b.quality
    assert set(a.signals) == set(b.signals)
    for key, s in a.signals.items():
        r = b.signals[key]
        np.testing.assert_array_equal(s.t, r.t, err_msg=key)
        np.testing.assert_array_equal(s.values, r.values, err_msg=key)
        np.testing.assert_array_equal(s.frame_index, r.frame_index, err_msg=key)
        assert (s.t.dtype, s.values.dtype, s.frame_index.dtype) == (
            r.t.dtype,
            r.values.dtype,
            r.frame_index.dtype,
        )


@pytest.mark.parametrize("chunk", CHUNKS)
def test_blocks_equal_python_can(mixed_blf: Path, chunk: int) -> None:
    blocks = list(iter_blf_fast(mixed_blf, chunk_bytes=chunk))
    assert len(blocks) > 1
    assert all(b.data.shape[1] == 8 for b in blocks)  # classic CAN stays (n, 8)
    assert read_blf_fast(mixed_blf, chunk_bytes=chunk).same_as(_reference(mixed_blf))


@pytest.mark.numerics
@pytest.mark.parametrize("chunk", CHUNKS)
def test_chunked_decode_equals_whole_file(mixed_blf: Path, chunk: int) -> None:
    db = load_dbc()
    whole = decode_all_signals(_reference(mixed_blf), db)
    names = list(whole.signals)
    _assert_same(decode_can_log_report(mixed_blf, db, names, chunk_bytes=chunk), whole)
    site = decode_frames_report(_reference(mixed_blf), db, SITE)
    _assert_same(decode_can_log_report(mixed_blf, db, SITE, chunk_bytes=chunk), site)


def _messy(n: int) -> list[can.Message]:
    """Site messages, unknown IDs, short (malformed) frames, error, remote and FD frames,
    spread over the log; some payloads spell 'LOBJ'."""
    full = bytes([0xFF, 0x00, 0x05, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])
    out = []
    for i in range(n):
        t = 1767225600.0 + i * 0.001
        k = i % 11
        if k in (0, 1, 2):
            out.append(can.Message(timestamp=t, arbitration_id=0x18FEF100 + i % 3, data=full))
        elif k == 3:
            out.append(can.Message(timestamp=t, arbitration_id=0x18FF0000 + i % 97, data=full))
        elif k == 4 and i % 3 == 0:
            out.append(can.Message(timestamp=t, arbitration_id=0x18FEF100, data=full[:3]))
        elif k == 5:
            out.append(can.Message(timestamp=t, arbitration_id=0, is_error_frame=True, dlc=0))
        elif k == 6:
            out.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=0x123,
                    is_extended_id=False,
                    is_remote_frame=True,
                    dlc=4,
                )
            )
        elif k == 7 and i > n // 2:
            out.append(
                can.Message(timestamp=t, arbitration_id=0x1ABCDE, is_fd=True, data=b"LOBJ" * 12)
            )
        else:
            yaw = int(i * 37 % 65536).to_bytes(2, "little")
            out.append(
                can.Message(timestamp=t, arbitration_id=0x18F0090B, data=b"LOBJ" + yaw + b"\0\0")
            )
    return out


def _write(path: Path, messages: list[can.Message], max_container_size: int) -> None:
    writer = can.BLFWriter(path, max_container_size=max_container_size)
    for msg in messages:
        writer.on_message_received(msg)
    writer.stop()


@pytest.mark.parametrize("chunk", [64, 700, 20_000])
def test_chunked_counts_exact_on_messy_log(tmp_path: Path, chunk: int) -> None:
    path = tmp_path / "messy.blf"
    _write(path, _messy(6000), max_container_size=900)
    ref = _reference(path)
    assert read_blf_fast(path, chunk_bytes=chunk).same_as(ref)
    blocks = list(iter_can_file(path, chunk_bytes=chunk))
    assert len(blocks) > 2 and {b.data.shape[1] for b in blocks} == {8, 64}
    db = load_dbc()
    names = ["WheelBasedVehicleSpeed", "YawRate"]
    got = decode_can_log_report(path, db, names, chunk_bytes=chunk)
    _assert_same(got, decode_frames_report(ref, db, names))
    q = got.quality
    assert q.frames_malformed > 0 and q.first_malformed_frame is not None
    assert q.frames_unknown > 0 and q.error_frames > 0 and q.remote_frames > 0
    assert q.frames_read == (
        q.frames_decoded + q.frames_unknown + q.frames_malformed + q.error_frames + q.remote_frames
    )


def test_time_backwards_across_blocks_names_file_frame(tmp_path: Path) -> None:
    messages = _messy(3000)
    messages[2500].timestamp = messages[10].timestamp
    path = tmp_path / "back.blf"
    _write(path, messages, max_container_size=900)
    assert len(list(iter_blf_fast(path, chunk_bytes=500))) > 5
    with pytest.raises(InputFileError, match=r"back\.blf \(frame 2500\): time goes backwards"):
        decode_can_log_report(path, None, ["WheelBasedVehicleSpeed"], chunk_bytes=500)


def test_oversized_object_mid_file_reads_like_python_can(tmp_path: Path) -> None:
    """An object whose size field runs past its block: python-can stops reading there; the
    streamed reader must do the same at any block size, not crash."""
    path = tmp_path / "plain.blf"
    writer = can.BLFWriter(path, compression_level=0)
    for i in range(20000):
        writer.on_message_received(can.Message(timestamp=1.0 + i * 1e-3, arbitration_id=0x100,
                                               data=bytes(8), is_extended_id=False))
    writer.stop()
    raw = bytearray(path.read_bytes())
    lobj = [i for i in range(len(raw) - 4) if raw[i:i + 4] == b"LOBJ"]
    k = lobj[len(lobj) // 2]
    raw[k + 8:k + 12] = (0x7FFFFFFF).to_bytes(4, "little")
    bad = tmp_path / "bad.blf"
    bad.write_bytes(bytes(raw))
    ref = _reference(bad)
    for chunk in (4096, 100_000):
        assert read_blf_fast(bad, chunk_bytes=chunk).same_as(ref)


def test_unreadable_text_log_is_an_input_error(tmp_path: Path) -> None:
    folder = tmp_path / "d.asc"
    folder.mkdir()
    (folder / "x").write_text("x")  # a non-empty folder named like a log
    with pytest.raises(InputFileError, match=r"d\.asc"):
        list(iter_can_file(folder))
