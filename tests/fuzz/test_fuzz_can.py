"""BLF objects and ASC / candump / TRC / CSV lines, mutated: the CAN readers (and the decoder
behind them) give frames or an AdtError."""

from __future__ import annotations

import struct
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from adt.errors import AdtError
from adt.pipeline.can import decode_can_log_report, read_can_file
from adt.pipeline.site import load_site

FUZZ = settings.get_profile("adt-fuzz")
WANTED = {q: sm.can.source for q, sm in load_site().signals.items() if sm.can is not None}


def _blf_offsets(raw: bytes) -> list[int]:
    """Size and type fields of the file's objects, and of the objects inside uncompressed
    containers (where a hostile size or count does most harm)."""
    out = [8, 24, 32]  # header size, file size, uncompressed size
    pos = struct.unpack_from("<I", raw, 4)[0]
    while pos + 16 <= len(raw):
        size, kind = struct.unpack_from("<II", raw, pos + 8)
        out.extend([pos + 8, pos + 12])
        if kind == 10 and pos + size <= len(raw):  # LOG_CONTAINER
            method = struct.unpack_from("<H", raw, pos + 16)[0]
            inner = pos + 32
            while method == 0 and inner + 16 <= pos + size:
                isize = struct.unpack_from("<I", raw, inner + 8)[0]
                out.extend([inner + 4, inner + 6, inner + 8, inner + 12, inner + 16,
                            inner + 32 + 3, inner + 40 + 3])
                if isize < 16:
                    break
                inner += isize
        if size < 16:
            break
        pos += size + size % 4
    return [o for o in out if o < len(raw)]


def _read(path: Any, decode: bool) -> None:
    try:
        read_can_file(path, warnings=[])
        if decode:
            decode_can_log_report(path, None, WANTED)
    except AdtError:
        pass


@FUZZ
@given(data=st.data(), which=st.sampled_from(["blf", "blf_plain"]), decode=st.booleans())
def test_mutated_blf_reads_or_is_refused(seeds: Any, mutate: Any, data: Any, which: str,
                                         decode: bool) -> None:
    base = getattr(seeds, which)
    raw = data.draw(mutate.bytes(base, _blf_offsets(base)))
    path = seeds.scratch / "f.blf"
    path.write_bytes(raw)
    _read(path, decode)


@FUZZ
@given(data=st.data(), suffix=st.sampled_from([".asc", ".log", ".trc", ".csv"]),
       decode=st.booleans())
def test_mutated_text_log_reads_or_is_refused(seeds: Any, mutate: Any, data: Any, suffix: str,
                                              decode: bool) -> None:
    base = seeds.text[suffix]
    raw = data.draw(st.one_of(mutate.lines(base, mutate.tokens), mutate.bytes(base)))
    path = seeds.scratch / f"f{suffix}"
    path.write_bytes(raw)
    _read(path, decode)


# -- what the fuzzers found, kept as regression tests --
def test_found_blf_with_no_can_object_in_a_block_reads_or_is_refused(seeds: Any) -> None:
    """16 zero bytes inserted into the first container: a block without one CAN object
    (empty arrays once made every kind look selected, and broadcasting failed)."""
    path = seeds.scratch / "found.blf"
    path.write_bytes(seeds.blf_plain[:180] + bytes(16) + seeds.blf_plain[180:])
    _read(path, decode=False)
