"""The adapter for mcap's record hook: the installed mcap is one it knows, and the stream it
gives equals mcap's own reader without the message indexes."""

from __future__ import annotations

import io
import json

import mcap
from mcap.records import MessageIndex
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from adt.pipeline.mcap.stream import KNOWN_VERSIONS, mcap_records, mcap_version


def test_installed_mcap_is_a_known_version() -> None:
    assert mcap_version() in KNOWN_VERSIONS, (
        f"mcap {mcap.__version__} is not tested with adt.pipeline.mcap.stream: check "
        "StreamReader._read_record, then extend KNOWN_VERSIONS and pyproject's bound")


def _file() -> bytes:
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=200)
    w.start()
    sid = w.register_schema("s", "jsonschema", b"{}")
    cid = w.register_channel("/a", "json", sid)
    for i in range(50):
        w.add_message(cid, log_time=i, publish_time=i, data=json.dumps({"v": i}).encode())
    w.finish()
    return buf.getvalue()


def test_records_equal_mcaps_reader_without_message_indexes() -> None:
    data = _file()
    ours = list(mcap_records(io.BytesIO(data)))
    theirs = list(StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=False).records)
    kept = [r for r in theirs if not isinstance(r, MessageIndex)]
    assert len(theirs) - len(kept) > 1  # the file has chunks, hence message indexes to skip
    assert ours == kept
