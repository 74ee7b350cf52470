"""The record stream of an MCAP file, read in order, that resynchronises after damage.

mcap's :class:`~mcap.stream_reader.StreamReader` stops at the first record it cannot parse;
a file damaged in the middle would then lose everything after the damage. This module walks
the records itself (opcode, length, body), parses each body with mcap's public record
classes (``Chunk.read`` and the others on a :class:`~mcap.data_stream.ReadDataStream` of
the body alone, so a bad inner length cannot read past its record), skips message indexes
unparsed, and on damage (an opcode that is none, a length past the file's end, a body that
does not parse) scans forward for the next place where a record starts and is followed by
another one (or by the end): the bytes in between are skipped and reported (``warn``, with
the byte offsets). A cut file (nothing readable after the damage) raises EOFError at the
cut, as mcap's reader does, so the caller keeps what came before. A chunk whose content is
damaged (CRC, compression) is the caller's to skip: :class:`DamagedChunkError`, at
:attr:`McapRecords.offset`.

Work is bounded per byte: every step consumes at least one record header or, while
resynchronising, is a numpy scan of a window plus at most :data:`MAX_CANDIDATES` candidate
checks (:data:`MAX_PARSED_WHILE_SCANNING` bytes parsed) per damage.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from io import BytesIO
from typing import Any, BinaryIO

import mcap
import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from adt.errors import InputFileError

KNOWN_VERSIONS = ((1, 1), (1, 2), (1, 3), (1, 4), (1, 5), (1, 6))
"""mcap minor versions whose record classes parse as used here (``X.read(stream)``,
``Message.read(stream, length)``); ``pyproject.toml`` bounds mcap to them."""

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_MESSAGE, OP_MESSAGE_INDEX = 0x01, 0x02, 0x05, 0x07
_PARSERS: dict[int, Any] = {
    0x01: Header, 0x02: Footer, 0x03: Schema, 0x04: Channel, 0x06: Chunk,
    0x08: ChunkIndex, 0x09: Attachment, 0x0A: AttachmentIndex, 0x0B: Statistics,
    0x0C: Metadata, 0x0D: MetadataIndex, 0x0E: SummaryOffset, 0x0F: DataEnd,
}
_RESYNC_OPS = np.zeros(256, dtype=np.bool_)
_RESYNC_OPS[[0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0B, 0x0C, 0x0D, 0x0E,
             0x0F]] = True
MAX_CANDIDATES = 4096
"""Most candidate record starts checked while resynchronising after one damage."""
MAX_PARSED_WHILE_SCANNING = 64 << 20
"""Most candidate record bytes parsed while resynchronising after one damage [bytes]."""
SCAN_WINDOW = 1 << 20
"""Bytes scanned for candidates at a time [bytes]."""
_PARSE_ERRORS: tuple[type[BaseException], ...] = (
    McapError, EOFError, ValueError, IndexError, KeyError, OverflowError, MemoryError,
    UnicodeDecodeError, TypeError,
)


class DamagedChunkError(InputFileError):
    """A chunk whose content cannot be used (CRC mismatch, does not decompress, a record
    overruns it): the reader skips it and keeps the records around it."""


def mcap_version() -> tuple[int, int]:
    """The installed mcap's (major, minor)."""
    major, minor = (int(p) for p in mcap.__version__.split(".")[:2])
    return major, minor


def _known(op: int) -> bool:
    return op in _PARSERS or op in (OP_MESSAGE, OP_MESSAGE_INDEX) or op >= 0x80


def _parse(op: int, body: bytes) -> Any:
    stream = ReadDataStream(BytesIO(body))
    if op == OP_MESSAGE:
        return Message.read(stream, len(body))
    return _PARSERS[op].read(stream)


class McapRecords:
    """The records of an MCAP stream in file order (chunks whole, CRCs checked by the
    caller), message indexes and unknown records left out; damage in the middle skipped and
    reported to ``warn``. ``offset``/``length``: byte offset and size of the record last
    given."""

    def __init__(self, stream: BinaryIO, warn: Callable[[str], None] | None = None) -> None:
        self._fh = stream
        self._warn = warn
        self.offset = 0
        self.length = 0
        self.skipped_bytes = 0
        """Bytes skipped by resynchronisation so far."""
        here = stream.tell()
        stream.seek(0, 2)
        self._size = stream.tell()
        stream.seek(here)

    def __iter__(self) -> Iterator[Any]:
        fh, size = self._fh, self._size
        if fh.read(len(MAGIC)) != MAGIC:
            raise McapError("not an MCAP file (bad magic)")
        pos = len(MAGIC)
        while True:
            head = fh.read(9)
            if len(head) < 9:
                raise EOFError(f"file ends at byte {pos + len(head)} without a footer")
            op = head[0]
            n = int.from_bytes(head[1:], "little")
            end = pos + 9 + n
            why = None
            if not _known(op):
                why = f"no record (opcode 0x{op:02x})"
            elif end > size:
                why = f"a record of {n} bytes runs past the file's end ({size} bytes)"
            if why is None and (op == OP_MESSAGE_INDEX or (op not in _PARSERS
                                and op != OP_MESSAGE)):
                fh.seek(end)
                pos = end
                continue
            rec = None
            if why is None:
                body = fh.read(n)
                try:
                    rec = _parse(op, body)
                except _PARSE_ERRORS as exc:
                    why = f"a record that does not parse ({type(exc).__name__})"
                    if self._plausible(end, size):  # its length holds: skip just it
                        self._report(pos, end, why)
                        fh.seek(end)
                        pos = end
                        continue
            if why is not None:
                nxt = self._resync(pos + 1)
                if nxt is None:  # nothing readable after it: a cut file
                    raise EOFError(f"byte {pos}: {why}; nothing readable after it")
                self._report(pos, nxt, why)
                fh.seek(nxt)
                pos = nxt
                continue
            self.offset, self.length = pos, 9 + n
            yield rec
            pos = end
            if op == OP_FOOTER:
                return

    def _report(self, start: int, stop: int, why: str) -> None:
        self.skipped_bytes += stop - start
        if self._warn is not None:
            self._warn(f"damaged data at byte {start} ({why}): {stop - start} bytes skipped "
                       f"to the next record at byte {stop}; records before and after kept")

    def _header(self, at: int) -> tuple[int, int] | None:
        self._fh.seek(at)
        head = self._fh.read(9)
        if len(head) < 9:
            return None
        return head[0], int.from_bytes(head[1:], "little")

    def _plausible(self, at: int, size: int) -> bool:
        """Whether a record (or the end magic after a footer) can start at byte ``at``."""
        if at + 9 > size:
            return False
        got = self._header(at)
        if got is None:
            return False
        op, n = got
        return bool(_RESYNC_OPS[op]) and at + 9 + n <= size

    def _candidate_ok(self, at: int, size: int, budget: list[int]) -> bool:
        got = self._header(at)
        if got is None:
            return False
        op, n = got
        end = at + 9 + n
        if op == OP_FOOTER:
            return end + len(MAGIC) == size
        if not self._plausible(end, size) and end != size - len(MAGIC):
            return False
        if op == OP_MESSAGE_INDEX:
            return True
        budget[0] -= n
        if budget[0] < 0:  # bounded work: one damage never costs more than this to parse
            return False
        self._fh.seek(at + 9)
        try:
            _parse(op, self._fh.read(n))
        except _PARSE_ERRORS:
            return False
        return True

    def _resync(self, start: int) -> int | None:
        """Byte offset of the next record start at or after ``start`` (a known opcode, a
        length inside the file, a body that parses, and a record or the end after it)."""
        size = self._size
        checked = 0
        budget = [MAX_PARSED_WHILE_SCANNING]
        at = start
        while at + 9 <= size and checked < MAX_CANDIDATES:
            self._fh.seek(at)
            window = self._fh.read(SCAN_WINDOW + 8)
            buf = np.frombuffer(window, dtype=np.uint8)
            if buf.shape[0] < 9:
                return None
            count = min(buf.shape[0] - 8, size - 9 - at + 1)  # a header fits after each
            lengths: np.ndarray = np.ndarray(shape=(count,), dtype="<u8", buffer=window,
                                             offset=1, strides=(1,))
            room = (size - 9 - at - np.arange(count, dtype=np.int64)).astype(np.uint64)
            cand = np.flatnonzero(_RESYNC_OPS[buf[:count]] & (lengths <= room))
            for k in cand.tolist():
                checked += 1
                if self._candidate_ok(at + k, size, budget):
                    return at + k
                if checked >= MAX_CANDIDATES:
                    return None
            at += count
        return None


def mcap_records(stream: BinaryIO, warn: Callable[[str], None] | None = None) -> McapRecords:
    """The records of an MCAP stream in file order (see :class:`McapRecords`)."""
    return McapRecords(stream, warn)
