"""MCAP records and JSON payloads, mutated: the reader gives signals or an AdtError."""

from __future__ import annotations

import contextlib
import json
import struct
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from adt.errors import AdtError
from adt.pipeline.mcap.reader import read_mcap
from adt.pipeline.site import load_site

FUZZ = settings.get_profile("adt-fuzz")
SITE = load_site()


def _record_offsets(raw: bytes) -> list[int]:
    """Offsets of the top-level records' length fields (and of the records they hold in
    uncompressed chunks), where a hostile length does most harm."""
    out: list[int] = []
    pos = 8
    while pos + 9 <= len(raw):
        op = raw[pos]
        (n,) = struct.unpack_from("<Q", raw, pos + 1)
        out.append(pos + 1)
        if op == 0x06 and pos + 9 + n <= len(raw):  # chunk: times, sizes, crc, compression
            body = pos + 9
            (clen,) = struct.unpack_from("<I", raw, body + 8 + 8 + 8 + 4)
            records = body + 8 + 8 + 8 + 4 + 4 + clen + 8
            out.extend([body + 16, body + 28, records - 8])
            inner = records
            end = pos + 9 + n
            while inner + 9 <= end:
                (m,) = struct.unpack_from("<Q", raw, inner + 1)
                out.extend([inner + 1, inner + 9, inner + 9 + 2])
                inner += 9 + m
        pos += 9 + n
    return [o for o in out if o < len(raw)]


def _check(path: Any) -> None:
    with contextlib.suppress(AdtError):
        read_mcap(path, SITE)


@FUZZ
@given(data=st.data(), which=st.sampled_from(["mcap", "mcap_plain", "mcap_unchunked"]))
def test_mutated_mcap_reads_or_is_refused(seeds: Any, mutate: Any, data: Any,
                                          which: str) -> None:
    base = getattr(seeds, which)
    hot = _record_offsets(base) if which != "mcap" else []
    raw = data.draw(mutate.bytes(base, hot))
    path = seeds.scratch / "m.mcap"
    path.write_bytes(raw)
    _check(path)


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=4),
    max_leaves=12,
)


@st.composite
def _payload(draw: Any, good: bytes) -> bytes:
    """A hostile payload for a wanted channel: valid JSON of any shape, the real message
    with a field replaced, deep nesting, huge numbers, or bytes."""
    kind = draw(st.sampled_from(["json", "field", "deep", "big", "bytes", "text"]))
    if kind == "json":
        return json.dumps(draw(_JSON)).encode()
    if kind == "field":
        msg = json.loads(good)
        key = draw(st.sampled_from(sorted(msg)))
        msg[key] = draw(_JSON)
        text = json.dumps(msg)
        if draw(st.booleans()):  # a literal json.dumps cannot write
            lit = draw(st.sampled_from(["1" + "0" * 400, "1e400", "-1e999", "NaN", "Infinity",
                                        "9" * 5000, "0." + "0" * 400 + "1", "1" + "0" * 299]))
            text = text.replace(json.dumps(msg[key]), lit, 1)
        return text.encode()
    if kind == "deep":
        depth = draw(st.sampled_from([63, 64, 65, 1000, 100_000]))
        opener = draw(st.sampled_from(["[", '{"a":']))
        closer = "]" if opener == "[" else "}"
        return (opener * depth + "1" + closer * depth).encode()
    if kind == "big":
        digits = draw(st.integers(290, 5000))
        return json.dumps({"angle": 0}).replace("0", "1" + "0" * digits).encode()
    if kind == "bytes":
        return draw(st.binary(max_size=64))
    return draw(st.text(max_size=64)).encode("utf-8", "surrogatepass")


@FUZZ
@given(data=st.data(), chunked=st.booleans())
def test_hostile_payloads_on_a_wanted_channel(seeds: Any, mutate: Any, data: Any,
                                              chunked: bool) -> None:
    msgs = list(seeds.messages)
    wanted = [i for i, (topic, _, _) in enumerate(msgs) if topic == "/articulation"]
    picks = data.draw(st.lists(st.sampled_from(wanted), min_size=1, max_size=3, unique=True))
    for i in picks:
        topic, ns, good = msgs[i]
        msgs[i] = (topic, ns, data.draw(_payload(good)))
    path = mutate.write_mcap(seeds.scratch / "p.mcap", msgs, chunked=chunked)
    _check(path)


def test_a_log_time_past_2262_in_an_unchunked_message_is_damage_not_a_crash(
        seeds: Any) -> None:
    """Found by `make fuzz` (2000 examples): a flipped top bit of an unchunked message's
    log time (uint64 >= 2**63) raised OverflowError; it reads as the chunks read it."""
    raw = bytearray(seeds.mcap_unchunked)
    pos, flipped = 8, 0
    while pos + 9 <= len(raw) and flipped < 3:
        op = raw[pos]
        (n,) = struct.unpack_from("<Q", raw, pos + 1)
        if op == 0x05:  # Message: channel id (2), sequence (4), log time (8), ...
            raw[pos + 9 + 2 + 4 + 7] |= 0x80
            flipped += 1
        pos += 9 + n
    assert flipped == 3
    path = seeds.scratch / "late.mcap"
    path.write_bytes(bytes(raw))
    _check(path)
