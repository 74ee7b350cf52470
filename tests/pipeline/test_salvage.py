"""Damage in the middle is salvaged like a cut: what decodes before and
after a damaged MCAP chunk or record, BLF container or object, or ASC line is kept, with a
warning naming the byte offset (or line) and what was skipped, and the dataset's quality
records it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.records import Chunk

from adt.pipeline.ingestion import ingest
from adt.pipeline.mcap.reader import read_mcap
from adt.pipeline.mcap.stream import mcap_records
from adt.pipeline.site import load_site
from adt.simulator.recording import Recording

from .conftest import recording_channels, write_json_mcap

SITE = load_site()


def _chunks(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as fh:
        recs = mcap_records(fh)
        return [(recs.offset, recs.length) for r in recs if isinstance(r, Chunk)]


@pytest.fixture(scope="module")
def chunked(tmp_path_factory: pytest.TempPathFactory, haul_recording: Recording) -> Path:
    """The haul drive's first 60 s as JSON MCAP in chunks of 16 KiB (zstd, CRCs)."""
    ch = {k: [r for r in v if r[0] <= 60.0] for k, v in recording_channels(haul_recording).items()}
    return write_json_mcap(tmp_path_factory.mktemp("salvage") / "good.mcap", ch,
                           chunk_size=16 * 1024)


def _n(src: Any) -> int:
    return len(src.signals["yaw_rate"])


def _damage(good: Path, out: Path, at: int, data: bytes) -> Path:
    raw = bytearray(good.read_bytes())
    raw[at:at + len(data)] = data
    out.write_bytes(bytes(raw))
    return out


def test_a_damaged_chunk_in_the_middle_is_skipped(chunked: Path, tmp_path: Path) -> None:
    chunks = _chunks(chunked)
    assert len(chunks) > 20
    at, length = chunks[len(chunks) // 2]
    bad = _damage(chunked, tmp_path / "chunk.mcap", at + length // 2, b"\xff" * 32)
    full, part = read_mcap(chunked, SITE), read_mcap(bad, SITE)
    assert not full.counts.warnings
    share = 1 / len(chunks)  # about what one chunk holds
    assert (1 - 3 * share) * _n(full) < _n(part) < _n(full)
    warned = [w for w in part.counts.warnings if w.startswith(f"damaged chunk at byte {at} ")]
    assert warned and ("CRC" in warned[0] or "decompress" in warned[0]), part.counts.warnings
    # messages from after the damage are there: the last sample is the undamaged file's
    assert part.signals["yaw_rate"].t[-1] == full.signals["yaw_rate"].t[-1]


@pytest.mark.parametrize("what", ["opcode", "length", "both"])
def test_a_damaged_record_header_is_resynchronised(chunked: Path, tmp_path: Path,
                                                   what: str) -> None:
    chunks = _chunks(chunked)
    at, _ = chunks[len(chunks) // 2]
    junk = {"opcode": b"\x3e", "length": b"\x06" + b"\xff" * 8,
            "both": b"\x00" + (12345).to_bytes(8, "little")}[what]
    bad = _damage(chunked, tmp_path / f"{what}.mcap", at, junk)
    full, part = read_mcap(chunked, SITE), read_mcap(bad, SITE)
    share = 1 / len(chunks)
    assert (1 - 3 * share) * _n(full) < _n(part) < _n(full)
    assert part.signals["yaw_rate"].t[-1] == full.signals["yaw_rate"].t[-1]
    warned = [w for w in part.counts.warnings if w.startswith(f"damaged data at byte {at} ")]
    assert warned, part.counts.warnings
    assert "bytes skipped to the next record at byte" in warned[0]


def test_random_bytes_over_the_middle(chunked: Path, tmp_path: Path) -> None:
    raw = chunked.read_bytes()
    rng = np.random.default_rng(7)
    mid = len(raw) // 2
    bad = _damage(chunked, tmp_path / "noise.mcap", mid, rng.bytes(4096))
    full, part = read_mcap(chunked, SITE), read_mcap(bad, SITE)
    share = 1 / len(_chunks(chunked))
    assert (1 - 4 * share) * _n(full) < _n(part) < _n(full)
    assert part.signals["yaw_rate"].t[-1] == full.signals["yaw_rate"].t[-1]
    assert any(w.startswith("damaged ") for w in part.counts.warnings)


def test_ingest_keeps_both_sides_and_quality_records_the_damage(
    sim_files: dict[str, Path], tmp_path: Path
) -> None:
    good = sim_files["haul.mcap"]
    chunks = _chunks(good)
    assert len(chunks) >= 3
    at, length = chunks[len(chunks) // 2]
    bad = _damage(good, tmp_path / "haul_damaged.mcap", at + length // 3, b"\x00" * 16)
    a = ingest([str(good)], SITE, out=tmp_path / "a")
    b = ingest([str(bad)], SITE, out=tmp_path / "b")
    assert a.rows and b.rows and not b.rejected
    assert (1 - 2 / len(chunks)) * a.rows < b.rows < a.rows
    assert b.metadata is not None
    (quality,) = b.metadata.quality.files
    assert any(w.startswith(f"damaged chunk at byte {at} ") for w in quality.warnings)
    assert any(f"damaged chunk at byte {at} " in w for w in b.warnings)


# -- BLF -------------------------------------------------------------------------------------
def _containers(path: Path) -> list[tuple[int, int]]:
    """(byte offset, size) of a BLF file's top-level objects."""
    raw = path.read_bytes()
    pos = int.from_bytes(raw[4:8], "little")  # the file header's size
    out = []
    while pos + 16 <= len(raw):
        assert raw[pos:pos + 4] == b"LOBJ"
        size = int.from_bytes(raw[pos + 8:pos + 12], "little")
        out.append((pos, size))
        pos += size + size % 4
    return out


@pytest.fixture(scope="module")
def blf_read(sim_files: dict[str, Path]) -> tuple[Path, Any]:
    from adt.pipeline.can import read_can_file

    path = sim_files["haul.blf"]
    return path, read_can_file(path)


@pytest.mark.parametrize("where", ["zlib data", "signature", "size", "huge size"])
def test_a_damaged_blf_container_in_the_middle(blf_read: tuple[Path, Any], tmp_path: Path,
                                               where: str) -> None:
    from adt.pipeline.can import read_can_file

    good, full = blf_read
    conts = _containers(good)
    assert len(conts) >= 5
    at, size = conts[len(conts) // 2]
    junk = {"zlib data": (at + 32 + size // 2, b"\x00" * 24),
            "signature": (at, b"XOBJ"), "size": (at + 8, b"\x03\x00\x00\x00"),
            "huge size": (at + 8, b"\xff\xff\xff\x00")}[where]
    bad = _damage(good, tmp_path / "bad.blf", *junk)
    warnings: list[str] = []
    part = read_can_file(bad, warnings=warnings)
    share = 1 / len(conts)
    assert (1 - 2 * share) * len(full) < len(part) < len(full)
    assert part.timestamp[-1] == full.timestamp[-1] and part.timestamp[0] == full.timestamp[0]
    assert len(warnings) == 1 and f"byte {at}" in warnings[0], warnings
    assert warnings[0].startswith("damaged ") and "frames before and after kept" in warnings[0]


def test_ingest_of_a_damaged_blf_keeps_both_sides(sim_files: dict[str, Path],
                                                  tmp_path: Path) -> None:
    good = sim_files["haul.blf"]
    conts = _containers(good)
    at, size = conts[len(conts) // 2]
    bad = _damage(good, tmp_path / "haul_damaged.blf", at + 32 + size // 2, b"\xff" * 8)
    a = ingest([str(good)], SITE, out=tmp_path / "a")
    b = ingest([str(bad)], SITE, out=tmp_path / "b")
    assert not b.rejected and (1 - 2 / len(conts)) * a.rows < b.rows < a.rows
    assert b.metadata is not None
    (quality,) = b.metadata.quality.files
    assert any(w.startswith("damaged container") and f"byte {at}" in w
               for w in quality.warnings), quality.warnings


# -- ASC -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def asc_log(tmp_path_factory: pytest.TempPathFactory, haul_recording: Recording) -> Path:
    from adt.simulator.can_writer import write_can_log

    path = tmp_path_factory.mktemp("asc") / "haul.asc"
    write_can_log(path, haul_recording.streams, seed=1)
    return path


@pytest.mark.parametrize("damage", ["garbage line", "cut mid-line", "bad hex"])
def test_an_asc_damaged_in_the_middle(asc_log: Path, tmp_path: Path, damage: str) -> None:
    from adt.pipeline.can import read_can_file

    lines = asc_log.read_text().splitlines(keepends=True)
    k = len(lines) // 2
    assert lines[k].strip()[0].isdigit()  # an event line
    if damage == "garbage line":
        lines.insert(k, "\x00\x00 garbage from a bad sector \x7f\n")
    elif damage == "cut mid-line":
        lines[k] = lines[k][: len(lines[k]) // 3] + lines[k + 1]  # cut, the next one runs on
        del lines[k + 1]
    else:
        lines[k] = lines[k].replace(" d 8 ", " d 8 ZZ ")
    bad = tmp_path / "bad.asc"
    bad.write_text("".join(lines))
    full = read_can_file(asc_log)
    warnings: list[str] = []
    part = read_can_file(bad, warnings=warnings)
    assert len(full) - 2 <= len(part) < len(full) + (damage == "garbage line")
    # the frames after the damage keep their times (the reader's state carried over)
    assert np.array_equal(part.timestamp[-100:], full.timestamp[-100:])
    assert len(warnings) == 1 and warnings[0].startswith("1 unparsable line(s) skipped "
                                                             f"(line {k + 1}: "), warnings


def test_ingest_of_a_damaged_asc_records_the_line(asc_log: Path, tmp_path: Path) -> None:
    lines = asc_log.read_text().splitlines(keepends=True)
    k = len(lines) // 2
    lines.insert(k, "#### not a line of any log\n")
    bad = tmp_path / "haul_bad.asc"
    bad.write_text("".join(lines))
    a = ingest([str(asc_log)], SITE, out=tmp_path / "a")
    b = ingest([str(bad)], SITE, out=tmp_path / "b")
    assert not b.rejected and b.rows == a.rows
    assert b.metadata is not None
    (quality,) = b.metadata.quality.files
    assert any(f"(line {k + 1}: unrecognised ASC line" in w for w in quality.warnings)
