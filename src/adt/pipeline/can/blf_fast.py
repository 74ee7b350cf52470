"""A vectorised reader for Vector BLF files.

The file is a header followed by ``LOBJ`` objects; CAN traffic sits in ``LOG_CONTAINER``
objects whose payload (usually zlib-compressed) is itself a stream of ``LOBJ`` objects.
This reader streams the file one container at a time, joins the decompressed payloads into
blocks of about ``chunk_bytes`` (objects may span containers and blocks), finds the objects
of each block with numpy and parses the common object types (``CAN_MESSAGE``,
``CAN_MESSAGE2``, ``CAN_FD_MESSAGE``, ``CAN_ERROR_EXT``) all at once through structured
views; ``CAN_FD_MESSAGE_64`` objects are parsed one by one. Memory is bounded by the block,
not the file (:func:`iter_blf_fast`). The result is the same frames, flags and timestamps
as python-can's :class:`can.BLFReader` (tested), which stays the reference; it follows
that reader's rules where the format leaves room (object search within 4 bytes after the
previous object, time units from the object flags). Like python-can, a cut file yields the
frames before the cut; unlike it, the cut is reported (the ``warnings`` list of
:func:`iter_blf_fast`).
"""

from __future__ import annotations

import contextlib
import gzip
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO, cast

import numpy as np
from can.io import blf as _blf
from can.util import dlc2len
from numpy.typing import NDArray

from adt.errors import InputFileError
from adt.pipeline.can.frames import (
    CLASSIC_WIDTH,
    FD_WIDTH,
    CanFrames,
    concat_frames,
    frames_from_columns,
)

_SIGNATURE = np.frombuffer(b"LOBJ", dtype=np.uint8)
_BASE = _blf.OBJ_HEADER_BASE_STRUCT.size  # 16 bytes: signature, sizes, type
_SEARCH = 4  # python-can looks for the next "LOBJ" within 4 bytes after an object
_DLC2LEN = np.array([dlc2len(d) for d in range(256)], dtype=np.uint8)


DEFAULT_CHUNK_BYTES = 8 << 20
"""Decompressed container bytes parsed at a time (about 175k classic CAN objects)."""


def read_blf_fast(
    path: str | Path, *, chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    warnings: list[str] | None = None,
) -> CanFrames:
    """Read every CAN frame of a BLF file (or ``.blf.gz``) into :class:`CanFrames`.

    Raises :class:`adt.errors.InputFileError` naming the object or byte offset when the file
    is not a BLF file or its object stream is broken; a cut file's frames before the cut
    are returned and the cut is appended to ``warnings``.
    """
    return concat_frames(list(iter_blf_fast(path, chunk_bytes=chunk_bytes, warnings=warnings)))


def iter_blf_fast(
    path: str | Path, *, chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    warnings: list[str] | None = None,
) -> Iterator[CanFrames]:
    """Yield the CAN frames of a BLF file block by block, in file order.

    The file is read one container at a time; decompressed data is parsed once about
    ``chunk_bytes`` have gathered (an object cut by the block end waits for the next one), so
    memory stays bounded by the block, not the file. Concatenated, the blocks are exactly
    what python-can's reader gives. Blocks may be empty. A cut file (shorter than its header
    says, an object or the compressed stream ending early) is one line in ``warnings``.
    """
    name = str(path)
    p = Path(path)
    limit = max(int(chunk_bytes), _HEADER.itemsize)
    notes: list[str] = []

    def warn(text: str) -> None:
        if not notes:  # the first sign of a cut says it all
            notes.append(text)
            if warnings is not None:
                warnings.append(text)

    damaged: list[str] = []

    def damage(text: str) -> None:  # each skip of a damaged part: its own line
        damaged.append(text)
        if warnings is not None and len(warnings) < 50:
            warnings.append(text)

    with _open(p) as fh:
        start_timestamp, first_object, file_size = _file_header(name, fh)
        parts: list[bytes] = []
        pending = 0
        carry = 0  # bytes at the head of ``parts`` that an earlier parse left over
        done = 0  # objects parsed so far (for error messages)
        first = True
        after_gap = False  # the data starts inside an object (a damaged container before)
        for data in _containers(name, fh, first_object, file_size, warn, damage):
            if data is None:  # a gap: what came before is a stream of its own
                stream = _from_first_object(b"".join(parts), after_gap)
                offsets, _ = _object_offsets(name, stream, final=True, first=first, done=done,
                                             tolerant=True)
                yield _parse_objects(stream, offsets, start_timestamp)
                done += int(offsets.shape[0])
                parts, pending, carry, first, after_gap = [], 0, 0, True, True
                continue
            parts.append(data)
            pending += len(data)
            if pending < limit or pending < 2 * carry:
                continue
            stream = _from_first_object(b"".join(parts), after_gap)
            after_gap = False
            offsets, consumed = _object_offsets(name, stream, final=False, first=first, done=done)
            yield _parse_objects(stream, offsets, start_timestamp)
            first = False
            done += int(offsets.shape[0])
            rest = stream[consumed:]
            del stream
            parts, pending, carry = [rest], len(rest), len(rest)
        stream = _from_first_object(b"".join(parts), after_gap)
        del parts
        offsets, _ = _object_offsets(name, stream, final=True, first=first, done=done)
        if _cut_tail(stream, offsets):
            warn(f"the last object (object {done + int(offsets.shape[0])} of the log "
                 "containers) is cut: file truncated; frames before it kept")
        if damaged and done + int(offsets.shape[0]) == 0:  # nothing but damage: say so
            raise InputFileError(name, "", damaged[0])
        yield _parse_objects(stream, offsets, start_timestamp)


def _from_first_object(stream: bytes, after_gap: bool) -> bytes:
    """``stream`` from its first whole object on when it follows a skipped container (it
    starts inside an object whose head was lost): the first ``LOBJ`` whose size leads to
    another ``LOBJ`` within python-can's search distance, or to the end; else empty."""
    if not after_gap or not stream:
        return stream
    n = len(stream)
    k = stream.find(b"LOBJ")
    checked = 0
    while k >= 0 and k + _BASE <= n and checked < 65536:
        checked += 1
        size = int.from_bytes(stream[k + 8:k + 12], "little")
        end = k + size
        if size >= _BASE and (end >= n or stream.find(b"LOBJ", end, end + _SEARCH + 4) >= 0):
            return stream[k:]
        k = stream.find(b"LOBJ", k + 1)
    return b""


def _cut_tail(stream: bytes, offsets: NDArray[np.intp]) -> bool:
    """Whether more than padding follows the last object found at ``offsets`` (a cut
    object python-can and this reader both drop)."""
    end = 0
    if offsets.shape[0]:
        last = int(offsets[-1])
        end = last + int.from_bytes(stream[last + 8:last + 12], "little")
    return len(stream) - end > _SEARCH + 3


def _open(path: Path) -> BinaryIO:
    if path.suffix.lower() == ".gz":
        return cast(BinaryIO, gzip.open(path, "rb"))
    return path.open("rb")


def _file_header(name: str, fh: BinaryIO) -> tuple[float, int, int]:
    """Read the file header (``fh`` is left at the first object).

    Returns (start time [s], byte offset of the first object, file size the header gives
    (0 when the writer did not say)).
    """
    size = _blf.FILE_HEADER_STRUCT.size
    try:
        raw = fh.read(size)
    except EOFError as exc:  # a .gz cut inside the header
        raise InputFileError(name, "byte 0", "file truncated inside the BLF header") from exc
    if len(raw) < size:
        raise InputFileError(name, "byte 0", f"too short for a BLF header ({len(raw)} bytes)")
    header = _blf.FILE_HEADER_STRUCT.unpack_from(raw, 0)
    if header[0] != b"LOGG":
        raise InputFileError(name, "byte 0", "not a BLF file (no LOGG signature)")
    start = _blf.systemtime_to_timestamp(header[14:22])
    skip = int(header[1]) - size
    if skip > 0:
        _read(fh, skip, [False, isinstance(fh, gzip.GzipFile)])
    return float(start), size + max(skip, 0), int(header[10])


def _read(fh: BinaryIO, n: int, cut: list[bool]) -> bytes:
    """Up to ``n`` bytes; a compressed stream that ends early reads as the file's end
    (``cut[0]`` set), keeping the bytes before the cut."""
    if not cut[1]:
        return fh.read(n)
    parts: list[bytes] = []
    got = 0
    while got < n:
        try:
            part = cast(gzip.GzipFile, fh).read1(n - got)
        except EOFError:  # "Compressed file ended before the end-of-stream marker"
            cut[0] = True
            break
        if not part:
            break
        parts.append(part)
        got += len(part)
    return parts[0] if len(parts) == 1 else b"".join(parts)


MAX_RESYNC_BYTES = 64 << 20
"""Most bytes searched for the next container after a damaged one [bytes]."""
_CONTAINER_MIN = _BASE + _blf.LOG_CONTAINER_STRUCT.size  # the headers of an empty container


def _containers(
    name: str, fh: BinaryIO, pos: int, file_size: int, warn: Callable[[str], None],
    damage: Callable[[str], None] | None = None,
) -> Iterator[bytes | None]:
    """The decompressed payloads of the file's LOG_CONTAINER objects, one at a time
    (``fh`` is at byte ``pos``, the first object); a cut is reported to ``warn``.

    A damaged container (no ``LOBJ`` signature, an impossible size, zlib data that does not
    decompress or check) is skipped: ``None`` is yielded in its place (the object stream has
    a gap there), the reading resumes at the next ``LOBJ`` container header, and the skip is
    reported to ``damage`` (with its byte offset). Without ``damage`` it raises, as before."""
    count = 0
    unpack_base = _blf.OBJ_HEADER_BASE_STRUCT.unpack_from
    unpack_container = _blf.LOG_CONTAINER_STRUCT.unpack_from
    gz_cut = [False, isinstance(fh, gzip.GzipFile)]  # [cut seen, gzip stream]
    back = bytearray()  # bytes read ahead while resynchronising, served first
    real_size: int | None = None  # the file's size on disk (not known for a .gz)
    if not gz_cut[1]:
        with contextlib.suppress(OSError, AttributeError, ValueError):
            real_size = os.fstat(fh.fileno()).st_size

    def take(n: int) -> bytes:
        if not back:
            return _read(fh, n, gz_cut)
        head = bytes(back[:n])
        del back[:n]
        return head + (_read(fh, n - len(head), gz_cut) if len(head) < n else b"")

    def resync(at: int, why: str, cut_if_none: bool = False) -> int | None:
        """Skip to the next container header after byte ``at``; its offset, or None
        (``cut_if_none``: then the bytes read are put back, for the cut file's path)."""
        if damage is None:
            if cut_if_none:
                return None
            raise InputFileError(name, f"object {count}", f"{why} at byte {at}")
        data = bytearray()  # the bytes from ``at + 1`` on
        while len(data) < MAX_RESYNC_BYTES:
            more = take(1 << 16)
            if not more:
                break
            seen = len(data)
            data += more
            k = data.find(b"LOBJ", max(seen - _BASE, 0))  # a header the window had cut
            while k >= 0 and k + _BASE <= len(data):
                _, _, _, size, kind = unpack_base(bytes(data[k:k + _BASE]), 0)
                if kind == _blf.LOG_CONTAINER and size >= _CONTAINER_MIN:
                    back[:0] = data[k:]
                    damage(f"damaged object {count} at byte {at} ({why}): {k + 1} bytes "
                           f"skipped to the next container at byte {at + 1 + k}; frames "
                           "before and after kept")
                    return at + 1 + k
                k = data.find(b"LOBJ", k + 1)
        if cut_if_none:
            back[:0] = data
            return None
        damage(f"damaged object {count} at byte {at} ({why}): nothing readable after it; "
               "frames before it kept")
        return None

    while True:
        base = take(_BASE)
        if len(base) < _BASE:
            # trailing bytes too short for an object header (python-can stops too)
            if gz_cut[0]:
                warn(f"compressed stream ends early (object {count}): file truncated; "
                     "frames before the cut kept")
            elif base:
                warn(f"file ends inside the header of object {count} (byte {pos}): "
                     "file truncated; frames before it kept")
            elif file_size > pos:
                warn(f"file ends at byte {pos}, its header says {file_size}: file truncated")
            break
        signature, _, _, obj_size, obj_type = unpack_base(base, 0)
        why = ("no LOBJ signature" if signature != b"LOBJ" else
               f"object size {obj_size} < {_BASE}" if obj_size < _BASE else None)
        past_end = real_size is not None and pos + obj_size > real_size
        if why is None and past_end:  # damage, or a cut file: damage if a container follows
            back[:0] = base[1:]
            nxt = resync(pos, f"object size {obj_size} runs past the file's end",
                         cut_if_none=True)
            if nxt is None:
                del back[:_BASE - 1]  # (put back by resync) the header was read already
            else:
                yield None
                pos = nxt
                count += 1
                continue
        if why is not None:
            back[:0] = base[1:]  # search from the byte after the bad header's start
            nxt = resync(pos, why)
            yield None
            if nxt is None:
                break
            pos = nxt
            count += 1
            continue
        body = take(obj_size - _BASE)
        if len(body) < obj_size - _BASE:
            warn(f"object {count} (byte {pos}) is cut after {_BASE + len(body)} of {obj_size} "
                 "bytes: file truncated; frames before the cut kept")
        pad = take(obj_size % 4) if obj_size % 4 else b""
        at = pos
        pos += _BASE + len(body) + len(pad)
        if obj_type == _blf.LOG_CONTAINER:
            try:
                method, _ = unpack_container(body)
            except struct.error as exc:
                if len(body) < obj_size - _BASE:
                    break  # the file's end cut the container header (warned above)
                raise InputFileError(name, f"object {count}", "truncated container") from exc
            payload = body[_blf.LOG_CONTAINER_STRUCT.size :]
            del body
            if method == _blf.ZLIB_DEFLATE:
                inflate = zlib.decompressobj()
                data = b""
                try:
                    data = inflate.decompress(payload)
                    broken = None if inflate.eof and not inflate.unused_data else (
                        "zlib data ends early" if not inflate.eof else "bytes after zlib data")
                except zlib.error as exc:
                    broken = f"corrupt zlib container: {exc}"
                if broken is not None and len(payload) == obj_size - _CONTAINER_MIN:
                    if damage is None:
                        raise InputFileError(name, f"object {count}", broken)
                    damage(f"damaged container (object {count}, byte {at}, {obj_size} bytes): "
                           f"{broken}; skipped, frames before and after kept")
                    yield None
                elif broken is None or data:
                    yield data
            elif method == _blf.NO_COMPRESSION:
                yield payload
        count += 1


_HEADER = np.dtype(
    [
        ("signature", "S4"),
        ("header_size", "<u2"),
        ("header_version", "<u2"),
        ("object_size", "<u4"),
        ("object_type", "<u4"),
        ("time_flags", "<u4"),  # v1 and v2 both keep the flags here ...
        ("_mid", "V4"),
        ("time", "<u8"),  # ... and the timestamp here
    ]
)
_BASE_WORDS = np.dtype(  # the base header with the signature as a word (fast to compare)
    [("signature", "<u4"), ("_sizes", "V4"), ("object_size", "<u4"), ("object_type", "<u4")]
)
_LOBJ_WORD = np.uint32(int.from_bytes(b"LOBJ", "little"))
_CAN_MSG = np.dtype(
    [("channel", "<u2"), ("flags", "u1"), ("dlc", "u1"), ("id", "<u4"), ("data", "u1", (8,))]
)
_CAN_FD_MSG = np.dtype(
    [
        ("channel", "<u2"),
        ("flags", "u1"),
        ("dlc", "u1"),
        ("id", "<u4"),
        ("frame_length", "<u4"),
        ("bit_count", "u1"),
        ("fd_flags", "u1"),
        ("valid_bytes", "u1"),
        ("_pad", "V5"),
        ("data", "u1", (64,)),
    ]
)
_CAN_ERROR_EXT = np.dtype(
    [
        ("channel", "<u2"),
        ("length", "<u2"),
        ("flags", "<u4"),
        ("ecc", "u1"),
        ("position", "u1"),
        ("dlc", "u1"),
        ("_pad", "V1"),
        ("frame_length", "<u4"),
        ("id", "<u4"),
        ("flags_ext", "<u2"),
        ("_pad2", "V2"),
        ("data", "u1", (8,)),
    ]
)


def _records(stream: bytes, dtype: np.dtype, at: NDArray[np.intp]) -> NDArray[np.void]:
    """Records of ``dtype`` starting at byte offsets ``at``.

    Evenly spaced offsets (a log of one object type) give a zero-copy strided view of the
    stream; otherwise a byte-strided view is gathered at ``at``.
    """
    if at.shape[0] == 0:
        return np.zeros(0, dtype=dtype)
    if at.shape[0] > 1:
        step = int(at[1] - at[0])
        last = int(at[-1]) + dtype.itemsize
        if step >= dtype.itemsize and last <= len(stream) and _evenly_spaced(at, step):
            return np.ndarray(
                shape=at.shape, dtype=dtype, buffer=stream, offset=int(at[0]), strides=(step,)
            )
    count = len(stream) - dtype.itemsize + 1
    view: NDArray[np.void] = np.ndarray(
        shape=(count,), dtype=dtype, buffer=stream, offset=0, strides=(1,)
    )
    return view[at]


def _evenly_spaced(at: NDArray[np.intp], step: int) -> bool:
    return bool(int(at[-1]) - int(at[0]) == step * (at.shape[0] - 1)) and bool(
        np.all(np.diff(at) == step)
    )


def _regular_offsets(stream: bytes, final: bool) -> NDArray[np.intp] | None:
    """Offsets when the stream is one object size back to back (python-can's own logs).

    In a block that is not the last (``final`` False) a cut last object is left out.
    """
    n = len(stream)
    if n < _BASE:
        return None
    size = int.from_bytes(stream[8:12], "little")
    if stream[:4] != b"LOBJ" or size < _BASE or (final and n % size):
        return None
    count = n // size
    if count == 0:  # one object bigger than the block: the general path carries it over
        return None
    rec = np.ndarray(shape=(count,), dtype=_BASE_WORDS, buffer=stream, offset=0, strides=(size,))
    if bool(np.all(rec["signature"] == _LOBJ_WORD)) and bool(np.all(rec["object_size"] == size)):
        return np.arange(count, dtype=np.intp) * size
    return None


_U32 = np.dtype("<u4")


def _object_offsets(
    name: str, stream: bytes, *, final: bool = True, first: bool = True, done: int = 0,
    tolerant: bool = False,
) -> tuple[NDArray[np.intp], int]:
    """Offsets of the objects in (a block of) the joined container stream, as python-can
    walks them, and the byte where the next block must start.

    A block that is not the last (``final`` False) leaves its last object (cut, or whose
    successor may lie past the block) to the next block, which then starts at that object;
    ``first`` says the block starts the stream; ``done`` objects came before (messages).
    """
    regular = _regular_offsets(stream, final)
    if regular is not None:
        return regular, int(regular[-1]) + int.from_bytes(stream[8:12], "little")
    empty = np.zeros(0, dtype=np.intp)
    buf = np.frombuffer(stream, dtype=np.uint8)
    n = buf.shape[0]
    if n < 8 or (tolerant and n < _BASE):
        return empty, n if final else 0
    cand = np.flatnonzero(buf[: n - 3] == _SIGNATURE[0])
    for k in (1, 2, 3):
        cand = cand[buf[cand + k] == _SIGNATURE[k]]
    cand = cand[cand + _BASE <= n]
    if cand.shape[0] == 0 or cand[0] > _SEARCH:
        if tolerant:
            return empty, n
        if not first:
            raise InputFileError(
                name, f"object {done}", "could not find the next object in a container"
            )
        if cand.shape[0] == 0:
            raise InputFileError(name, "object 0", "no LOBJ object in the log containers")
        raise InputFileError(name, "object 0", "container data does not start with an object")
    sizes = _records(stream, _U32, cand + 8).astype(np.intp)
    ends = cand + sizes
    nxt = np.searchsorted(cand, ends)
    has_next = nxt < cand.shape[0]
    gap = np.where(has_next, cand[np.minimum(nxt, cand.shape[0] - 1)] - ends, -1)
    linked = has_next & (gap >= 0) & (gap <= _SEARCH) & (sizes >= _BASE)
    in_order = linked[:-1] & (nxt[:-1] == np.arange(1, cand.shape[0]))
    keep = np.ones(cand.shape[0], dtype=np.bool_) if bool(np.all(in_order)) else _walk(nxt, linked)
    # python-can stops at the first object that runs past the end of the data
    inside = ends <= n
    cut = keep & ~inside
    if bool(np.any(cut)):
        at = int(np.flatnonzero(cut)[0])
        keep[at:] = False
        if not final:  # the cut object continues in the next container
            return cand[keep], int(cand[at])
    # after the last object, either the stream ends (< 8 bytes left) or it is broken
    kept = np.flatnonzero(keep)
    if kept.shape[0] == 0:
        return empty, n
    last = int(kept[-1])
    if not linked[last]:
        # in a block that is not the last, the successor may lie past the block's end
        broken = ends[last] + 8 <= n if final else ends[last] + _SEARCH + _BASE <= n
        if inside[last] and broken and not tolerant:  # (tolerant: a gap follows)
            raise InputFileError(
                name,
                f"object {done + kept.shape[0]}",
                "could not find the next object in a container",
            )
        if not final:
            keep[last] = False
            return cand[keep], int(cand[last])
    return cand[keep], n


def _walk(nxt: NDArray[np.intp], linked: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Follow the object chain one by one (only when a payload contains ``LOBJ`` bytes)."""
    keep = np.zeros(nxt.shape[0], dtype=np.bool_)
    nxt_l = nxt.tolist()
    linked_l = linked.tolist()
    i = 0
    while True:
        keep[i] = True
        if not linked_l[i]:
            break
        i = nxt_l[i]
    return keep


_KINDS = np.array(
    sorted(
        [
            _blf.CAN_MESSAGE,
            _blf.CAN_ERROR_EXT,
            _blf.CAN_MESSAGE2,
            _blf.CAN_FD_MESSAGE,
            _blf.CAN_FD_MESSAGE_64,
        ]
    )
)
_RECORD_SIZE = np.array(
    [
        {
            _blf.CAN_MESSAGE: _CAN_MSG.itemsize,
            _blf.CAN_MESSAGE2: _CAN_MSG.itemsize,
            _blf.CAN_ERROR_EXT: _CAN_ERROR_EXT.itemsize,
            _blf.CAN_FD_MESSAGE: _CAN_FD_MSG.itemsize,
            _blf.CAN_FD_MESSAGE_64: _blf.CAN_FD_MSG_64_STRUCT.size,
        }[int(k)]
        for k in _KINDS
    ]
)


def _padded(stream: bytes, reach: int) -> bytes:
    """``stream`` zero-extended to ``reach`` bytes if it is shorter (copies only then)."""
    return stream if reach <= len(stream) else stream + bytes(reach - len(stream))


def _select(mask: NDArray[np.bool_]) -> NDArray[np.intp] | slice | None:
    """Rows where ``mask`` holds: all rows as a slice (no gather), an index, or None (none,
    an empty ``mask`` included)."""
    if mask.shape[0] and bool(np.all(mask)):
        return slice(None)
    rows = np.flatnonzero(mask)
    return rows if rows.shape[0] else None


def _parse_objects(stream: bytes, offsets: NDArray[np.intp], start_timestamp: float) -> CanFrames:
    """The CAN frames among the objects at byte ``offsets`` of ``stream``."""
    if offsets.shape[0] == 0:
        return CanFrames.empty()
    stream = _padded(stream, int(offsets[-1]) + _HEADER.itemsize)
    head = _records(stream, _HEADER, offsets)
    version = head["header_version"]
    obj_type = head["object_type"]
    payload_at = offsets + np.where(version == 2, 40, 32)
    known = (version == 1) | (version == 2)
    kind = np.where(known, obj_type, 0)
    wanted = np.isin(
        kind,
        [
            _blf.CAN_MESSAGE,
            _blf.CAN_MESSAGE2,
            _blf.CAN_FD_MESSAGE,
            _blf.CAN_ERROR_EXT,
            _blf.CAN_FD_MESSAGE_64,
        ],
    )
    if bool(np.all(wanted)):
        idx = np.arange(offsets.shape[0], dtype=np.intp)
    else:
        idx = np.flatnonzero(wanted)
        kind, payload_at, head = kind[idx], payload_at[idx], head[idx]
    m = idx.shape[0]
    at = payload_at
    if m:  # fixed-size records of a short last object stay inside the buffer
        stream = _padded(stream, int(np.max(at + _RECORD_SIZE[np.searchsorted(_KINDS, kind)])))
    # exact: raw / 1e5 or raw / 1e9 is the correctly rounded quotient, as python-can's
    # float(Decimal(raw) * Decimal("1e-9")) for raw < 2**53
    factor = np.where(head["time_flags"] == _blf.TIME_TEN_MICS, 1e5, 1e9)
    timestamp = head["time"].astype(np.float64) / factor + start_timestamp

    is_fd_obj = (kind == _blf.CAN_FD_MESSAGE) | (kind == _blf.CAN_FD_MESSAGE_64)
    width = FD_WIDTH if bool(np.any(is_fd_obj)) else CLASSIC_WIDTH
    channel = np.zeros(m, dtype=np.int32)
    ids = np.zeros(m, dtype=np.uint32)
    dlc = np.zeros(m, dtype=np.uint8)
    length = np.zeros(m, dtype=np.uint8)
    remote = np.zeros(m, dtype=np.bool_)
    is_rx = np.ones(m, dtype=np.bool_)
    is_fd = np.zeros(m, dtype=np.bool_)
    brs = np.zeros(m, dtype=np.bool_)
    esi = np.zeros(m, dtype=np.bool_)
    data = np.zeros((m, width), dtype=np.uint8)

    sel = _select((kind == _blf.CAN_MESSAGE) | (kind == _blf.CAN_MESSAGE2))
    if sel is not None:
        rec = _records(stream, _CAN_MSG, at[sel])
        channel[sel] = rec["channel"]
        ids[sel] = rec["id"]
        dlc[sel] = rec["dlc"]
        length[sel] = np.minimum(rec["dlc"], 8)
        remote[sel] = (rec["flags"] & _blf.REMOTE_FLAG) != 0
        is_rx[sel] = (rec["flags"] & _blf.DIR) == 0
        data[sel, :8] = rec["data"]
    sel = _select(kind == _blf.CAN_ERROR_EXT)
    if sel is not None:
        rec = _records(stream, _CAN_ERROR_EXT, at[sel])
        channel[sel] = rec["channel"]
        ids[sel] = rec["id"]
        dlc[sel] = rec["dlc"]
        length[sel] = np.minimum(rec["dlc"], 8)
        data[sel, :8] = rec["data"]
    sel = _select(kind == _blf.CAN_FD_MESSAGE)
    if sel is not None:
        rec = _records(stream, _CAN_FD_MSG, at[sel])
        channel[sel] = rec["channel"]
        ids[sel] = rec["id"]
        dlc[sel] = _DLC2LEN[rec["dlc"]]
        length[sel] = np.minimum(rec["valid_bytes"], 64)
        remote[sel] = (rec["flags"] & _blf.REMOTE_FLAG) != 0
        is_rx[sel] = (rec["flags"] & _blf.DIR) == 0
        is_fd[sel] = (rec["fd_flags"] & _blf.EDL) != 0
        brs[sel] = (rec["fd_flags"] & _blf.BRS) != 0
        esi[sel] = (rec["fd_flags"] & _blf.ESI) != 0
        data[sel] = rec["data"]
    for k in np.flatnonzero(kind == _blf.CAN_FD_MESSAGE_64).tolist():
        fields = _parse_fd64(
            stream, int(payload_at[k]), int(head["object_size"][k]), int(head["header_size"][k])
        )
        (
            channel[k],
            dlc[k],
            length[k],
            ids[k],
            remote[k],
            is_fd[k],
            is_rx[k],
            brs[k],
            esi[k],
            payload,
        ) = fields
        data[k, : len(payload)] = np.frombuffer(payload, dtype=np.uint8)

    # bytes past the length are zero; python-can's Message drops the payload of remote frames
    length[remote] = 0
    short = np.flatnonzero(length < width)
    if short.shape[0]:
        block = data[short]
        block[np.arange(width)[None, :] >= length[short, None]] = 0
        data[short] = block
    return frames_from_columns(
        {
            "timestamp": timestamp,
            "arbitration_id": ids & np.uint32(0x1FFFFFFF),
            "is_extended": (ids & np.uint32(_blf.CAN_MSG_EXT)) != 0,
            "is_remote": remote,
            "is_error": kind == _blf.CAN_ERROR_EXT,
            "is_fd": is_fd,
            "is_rx": is_rx,
            "bitrate_switch": brs,
            "error_state_indicator": esi,
            "channel": channel - 1,
            "dlc": dlc,
            "length": length,
            "data": data,
        },
        m,
    )


def _parse_fd64(
    stream: bytes, pos: int, obj_size: int, header_size: int
) -> tuple[int, int, int, int, bool, bool, bool, bool, bool, bytes]:
    """One CAN_FD_MESSAGE_64 object, as python-can parses it (its issue 1905 padding included).

    The payload is cut at 64 bytes (python-can would keep up to 255 padded bytes).
    """
    (
        channel,
        dlc,
        valid_bytes,
        _,
        can_id,
        _,
        fd_flags,
        _,
        _,
        _,
        _,
        _,
        direction,
        ext_data_offset,
        _,
    ) = _blf.CAN_FD_MSG_64_STRUCT.unpack_from(stream, pos)
    size = _blf.CAN_FD_MSG_64_STRUCT.size
    field_length = min(valid_bytes, (ext_data_offset or obj_size) - header_size - size)
    data_at = pos + size
    payload = stream[data_at : data_at + max(field_length, 0)].ljust(valid_bytes, b"\x00")
    payload = payload[:FD_WIDTH]
    return (
        channel,
        dlc2len(dlc),
        len(payload),
        can_id,
        bool(fd_flags & 0x0010),
        bool(fd_flags & 0x1000),
        not direction,
        bool(fd_flags & 0x2000),
        bool(fd_flags & 0x4000),
        payload,
    )
