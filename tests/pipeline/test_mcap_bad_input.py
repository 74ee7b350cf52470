"""Every MCAP bad-input case gets a one-line reason naming the file and the place."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from mcap.writer import CompressionType

from adt.errors import InputFileError, SignalMissingError
from adt.pipeline.mcap.reader import read_mcap
from adt.pipeline.site import load_site

SITE = load_site()


def test_empty_file(tmp_path: Path) -> None:
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    with pytest.raises(InputFileError, match=r"empty\.mcap \(byte 0\): empty file"):
        read_mcap(p, SITE)


def test_not_an_mcap(tmp_path: Path) -> None:
    p = tmp_path / "notes.mcap"
    p.write_text("date,speed\n1,2\n")
    with pytest.raises(InputFileError, match=r"notes\.mcap \(byte 0\): not an MCAP file"):
        read_mcap(p, SITE)


def test_truncated_file_yields_what_it_holds(mcap_builder: Any, tmp_path: Path) -> None:
    good = mcap_builder("good.mcap", chunk_size=64 * 1024)
    raw = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: int(len(raw) * 0.6)])
    full = read_mcap(good, SITE)
    part = read_mcap(cut, SITE)
    assert not full.counts.warnings
    assert any("truncated" in w for w in part.counts.warnings)
    n_full = len(full.signals["yaw_rate"])
    n_part = len(part.signals["yaw_rate"])
    assert 0.3 * n_full < n_part < 0.7 * n_full


def _flip_in_chunk(path: Path, out: Path) -> None:
    raw = bytearray(path.read_bytes())
    # first chunk record (opcode 0x06) after the header; flip a byte well inside its data
    k = raw.index(b"\x06", 8 + 9)
    raw[k + 200] ^= 0xFF
    out.write_bytes(bytes(raw))


def test_corrupt_chunk_crc(mcap_builder: Any, tmp_path: Path) -> None:
    good = mcap_builder("plain.mcap", compression=CompressionType.NONE)
    bad = tmp_path / "crc.mcap"
    _flip_in_chunk(good, bad)
    with pytest.raises(InputFileError, match=r"crc\.mcap \(record \d+ \(chunk\)\): .*CRC"):
        read_mcap(bad, SITE)


def test_corrupt_chunk_zstd(mcap_builder: Any, tmp_path: Path) -> None:
    good = mcap_builder("z.mcap", compression=CompressionType.ZSTD)
    bad = tmp_path / "zstd.mcap"
    _flip_in_chunk(good, bad)
    with pytest.raises(InputFileError, match=r"zstd\.mcap \(record \d+ \(chunk\)\): chunk"):
        read_mcap(bad, SITE)


def test_unknown_message_encoding(mcap_builder: Any) -> None:
    p = mcap_builder("proto.mcap", encoding="protobuf")  # protobuf, with a JSON schema
    with pytest.raises(InputFileError, match=r"protobuf channel without a protobuf schema"):
        read_mcap(p, SITE)
    p = mcap_builder("flatbuffer.mcap", encoding="flatbuffer")
    with pytest.raises(InputFileError, match=r"unknown message encoding 'flatbuffer'"):
        read_mcap(p, SITE)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_values(mcap_builder: Any, bad: float) -> None:
    def edit(ch: dict[str, Any]) -> None:
        ch["/articulation"][37][1]["angle"] = bad

    p = mcap_builder("nan.mcap", edit=edit)
    with pytest.raises(InputFileError, match=r"nan\.mcap \('/articulation\.angle' message 37\)"
                       r": 1 value\(s\) NaN"):
        read_mcap(p, SITE)


def test_time_goes_backwards(mcap_builder: Any) -> None:
    def edit(ch: dict[str, Any]) -> None:
        rows = ch["/wheel_speed"]
        rows[100], rows[101] = rows[101], rows[100]

    p = mcap_builder("back.mcap", edit=edit, sort=False)
    with pytest.raises(InputFileError, match=r"'/wheel_speed\.speed' message 101\): time goes "
                       "backwards"):
        read_mcap(p, SITE)


def test_required_topic_missing(mcap_builder: Any) -> None:
    p = mcap_builder("nowheel.mcap", edit=lambda ch: ch.pop("/wheel_speed"))
    with pytest.raises(SignalMissingError) as err:
        read_mcap(p, SITE)
    assert str(err.value).startswith(
        f"{p}: 1 of the site's signals cannot be read: '/wheel_speed.speed' (wheel_speed): no "
        "topic '/wheel_speed' in the file; the file's 5 topics: /gnss/fix (any), ")


def test_required_field_missing(mcap_builder: Any) -> None:
    def edit(ch: dict[str, Any]) -> None:
        for _, fields in ch["/imu/yaw_rate"]:
            fields["rate"] = fields.pop("yaw_rate")

    p = mcap_builder("renamed.mcap", edit=edit)  # the path matches nothing: topic, path, fields
    with pytest.raises(SignalMissingError, match=r"field 'yaw_rate' of topic '/imu/yaw_rate' "
                       r"matches nothing.*the message has: timestamp, rate"):
        read_mcap(p, SITE)


def test_undecodable_message_is_counted(mcap_builder: Any, tmp_path: Path) -> None:
    p = mcap_builder("ok.mcap", compression=CompressionType.NONE, enable_crcs=False)
    raw = p.read_bytes()
    k = raw.index(b'"speed"')
    bad = tmp_path / "garbled.mcap"
    bad.write_bytes(raw[:k] + b"#" + raw[k + 1:])  # same length, no longer JSON
    src = read_mcap(bad, SITE)
    assert src.counts.malformed == 1
    assert any("/wheel_speed" in w and "not decodable" in w for w in src.counts.warnings)
    assert len(src.signals["wheel_speed"]) == len(read_mcap(p, SITE).signals["wheel_speed"]) - 1


def test_ros2_cdr_channel(tmp_path: Path) -> None:
    from mcap_ros2.writer import Writer as Ros2Writer

    from adt.pipeline.site import SignalMap

    p = tmp_path / "ros2.mcap"
    with open(p, "wb") as fh:
        w = Ros2Writer(fh)
        schema = w.register_msgdef("adt_msgs/Articulation", "float64 angle\nfloat64 rate\n")
        for k in range(20):
            w.write_message("/articulation", schema, {"angle": 0.01 * k, "rate": 0.0},
                            log_time=10**18 + k * 20_000_000)
        w.finish()
    only = {q: SignalMap(mcap=sm.mcap, required=(q == "articulation"))
            for q, sm in SITE.signals.items()}
    site = SITE.model_copy(update={"signals": only})
    src = read_mcap(p, site)
    art = src.signals["articulation"]
    assert len(art) == 20
    assert art.values[5] == pytest.approx(0.05)
    assert art.t[1] - art.t[0] == pytest.approx(0.02)


def test_unchunked_file_reads_the_same(mcap_builder: Any) -> None:
    chunked = read_mcap(mcap_builder("c.mcap"), SITE)
    flat = read_mcap(mcap_builder("u.mcap", use_chunking=False), SITE)
    for q, s in chunked.signals.items():
        assert (s.values == flat.signals[q].values).all()
    assert flat.counts.read == chunked.counts.read
    assert flat.origin is None and flat.lever_arm is None  # no adt.recording record


def test_recording_metadata_is_read(sim_files: dict[str, Path]) -> None:
    src = read_mcap(sim_files["haul.mcap"], SITE)
    assert src.origin == pytest.approx((-23.36, 119.73, 520.0))
    assert src.lever_arm == pytest.approx((-0.8, 0.4))
    assert src.truth is not None and "alpha" in src.truth
