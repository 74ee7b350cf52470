"""Damage in the middle is salvaged like a cut (issue 24, item 4): what decodes before and
after a damaged MCAP chunk or record, BLF container or object, or ASC line is kept, with a
warning naming the byte offset (or line) and what was skipped, and the dataset's quality
records it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.records import Chunk

from adt.pipeline.ingest import ingest
from adt.pipeline.mcap_reader import read_mcap
from adt.pipeline.mcap_stream import mcap_records
from adt.pipeline.site import load_site
from adt.vehicle.recording import Recording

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
