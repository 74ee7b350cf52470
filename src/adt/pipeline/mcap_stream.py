"""Adapter for a private hook of mcap: a non-seeking record stream that skips message
indexes unparsed.

mcap's :class:`~mcap.stream_reader.StreamReader` parses every record; a reader that never
seeks has no use for the message-index records, and parsing their entries in Python costs as
much as the messages. The only public way to skip them would be to re-implement the record
loop, so this module overrides the private ``StreamReader._read_record`` (and reads the
private ``_stream``) in one place, checks they exist, and names the mcap versions it is
known to work with (``pyproject.toml`` bounds mcap to them; a test fails on any other).
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable
from typing import Any, BinaryIO

import mcap
from mcap.stream_reader import StreamReader

KNOWN_VERSIONS = ((1, 1), (1, 2), (1, 3), (1, 4), (1, 5), (1, 6))
"""mcap minor versions whose StreamReader has the hook used here."""

OP_MESSAGE_INDEX = 0x07


def mcap_version() -> tuple[int, int]:
    """The installed mcap's (major, minor)."""
    major, minor = (int(p) for p in mcap.__version__.split(".")[:2])
    return major, minor


def _check_hook() -> None:
    hook = getattr(StreamReader, "_read_record", None)
    params = list(inspect.signature(hook).parameters) if callable(hook) else []
    if params != ["self", "opcode", "length"]:
        raise RuntimeError(
            f"mcap {mcap.__version__}: StreamReader._read_record is not (opcode, length); adt's "
            "MCAP reader is known to work with mcap "
            + ", ".join(f"{a}.{b}" for a, b in KNOWN_VERSIONS))


class _SkippingReader(StreamReader):
    """StreamReader that returns None for message-index records, unparsed."""

    def _read_record(self, opcode: int, length: int) -> Any:
        if opcode == OP_MESSAGE_INDEX:
            self._stream.read(length)
            return None
        return super()._read_record(opcode, length)


def mcap_records(stream: BinaryIO) -> Iterable[Any]:
    """The records of an MCAP stream in file order (chunks whole, CRCs not checked here),
    message indexes left out."""
    _check_hook()
    return _SkippingReader(stream, emit_chunks=True, validate_crcs=False).records
