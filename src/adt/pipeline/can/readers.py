"""Read CAN logs (BLF, ASC, candump .log, TRC, CSV, and their .gz) into :class:`CanFrames`.

Text formats go through python-can's readers, fed through a line counter so that a parse
error names its line; BLF goes through the vectorised reader (:mod:`blf_fast`) unless the
caller asks for python-can's. Files are opened read-only. Every failure is an
:class:`adt.errors.InputFileError` naming the file and the line, frame or object. A cut file
(a last line without its line end, an ASC log without ``End TriggerBlock``, a BLF shorter
than its header says, a ``.gz`` ending early) yields the frames before the cut and one line
in the caller's ``warnings`` list.
"""

from __future__ import annotations

import binascii
import gzip
import re
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, BinaryIO, cast

import can
import numpy as np
from can.io.blf import BLFParseError

from adt.errors import AdtError, InputFileError, first_line
from adt.pipeline.can.blf_fast import DEFAULT_CHUNK_BYTES, iter_blf_fast
from adt.pipeline.can.frames import CanFrames, concat_frames, frames_from_messages
from adt.pipeline.can.quality import CanFileCounts

SUFFIXES = (".blf", ".asc", ".log", ".trc", ".csv")
"""Log formats read, each optionally gzip-compressed (``.asc.gz``)."""

_TEXT_READERS: dict[str, Callable[..., Iterable[can.Message]]] = {
    ".asc": can.ASCReader,
    ".log": can.CanutilsLogReader,
    ".trc": can.TRCReader,
    ".csv": can.CSVReader,
}
# What python-can's readers raise on malformed input (never a bare Exception).
_PARSE_ERRORS = (
    ValueError,
    IndexError,
    KeyError,
    TypeError,
    struct.error,
    zlib.error,
    binascii.Error,
    EOFError,
    UnicodeDecodeError,
    BLFParseError,
    NotImplementedError,
    gzip.BadGzipFile,
    OverflowError,
    AttributeError,
    can.CanError,
)
_ASC_KEYWORDS = re.compile(
    r"^(date\b|base\b|internal events logged|no internal events logged|"
    r"begin\s+triggerblock|end\s+triggerblock|//|;)",
    re.IGNORECASE,
)
_NUMBER = re.compile(r"^[+-]?\d+(\.\d*)?\b")


def _check_asc_line(line: str) -> str | None:
    """Reason an ASC line is garbage, or None: every ASC line is a header keyword, a
    comment or an event that starts with its timestamp."""
    text = line.strip()
    if not text or _ASC_KEYWORDS.match(text):
        return None
    if _NUMBER.match(text):
        return _check_asc_frame(text)
    shown = text if len(text) <= 40 else text[:37] + "..."
    return f"unrecognised ASC line {shown!r}"


_HEX_ID = re.compile(r"^[0-9A-Fa-f]{1,8}x?$")
_HEX_BYTE = re.compile(r"^[0-9A-Fa-f]{1,2}$")


def _check_asc_frame(text: str) -> str | None:
    """Reason a line that starts like a classic CAN frame (time, channel, id) is not one
    (a cut line, one run into the next, bytes missing), or None. Other events (error
    frames, statistics, CAN FD, J1939 TP) pass to python-can, which skips what it does not
    read."""
    toks = text.split()
    if len(toks) < 3 or not toks[1].isdigit() or not _HEX_ID.match(toks[2]):
        return None
    if len(toks) < 5 or toks[3].lower() not in ("rx", "tx") or toks[4].lower() not in ("d", "r"):
        return "a CAN frame line cut or run into the next"
    if toks[4].lower() == "r":
        return None
    try:
        dlc = int(toks[5], 16) if len(toks) > 5 else -1
    except ValueError:
        dlc = -1
    data = toks[6:6 + min(max(dlc, 0), 8)]
    if dlc < 0 or len(data) < min(dlc, 8) or not all(_HEX_BYTE.match(b) for b in data):
        return "a CAN frame line with its data bytes cut or malformed"
    return None


_ASC_END = re.compile(r"^\s*end\s+triggerblock", re.IGNORECASE)


MAX_SKIPPED_LINES = 10_000
"""Most unparsable lines an ASC log may have skipped before it is refused."""
_ASC_CONTEXT = re.compile(r"^\s*(date\b|base\b|begin\s+triggerblock|"
                          r"(no\s+)?internal events logged)", re.IGNORECASE)


class _LineCounter:
    """A text file wrapper that counts the lines python-can's reader has taken, and ends
    the file early (noting why in ``cut``) at a cut last line or a cut ``.gz`` stream.

    With a ``check`` (ASC), garbage lines are skipped (each noted in ``skipped`` with its
    line number) instead of reaching the reader, and the header lines that set the reader's
    state (date, base, trigger block) are kept so a new reader can be started after a line
    python-can cannot parse (:meth:`restart`)."""

    def __init__(self, file: IO[str], check: Callable[[str], str | None] | None) -> None:
        self._file = file
        self._check = check
        self.line = 0
        self.problem: str | None = None
        self.cut: str | None = None
        self.asc_end = False
        self.skipped: list[tuple[int, str]] = []
        self._context: list[str] = []
        self._replay: list[str] = []

    def __iter__(self) -> _LineCounter:
        return self

    def __next__(self) -> str:
        if self._replay:
            return self._replay.pop(0)
        while True:
            try:
                text = next(self._file)
            except EOFError:  # gzip: "Compressed file ended before the end-of-stream marker"
                self.cut = f"compressed stream ends early after line {self.line}: file truncated"
                raise StopIteration from None
            self.line += 1
            if not text.endswith("\n") and _is_data_line(text):
                self.cut = (f"line {self.line} has no line end (file truncated?); "
                            "that line is dropped")
                raise StopIteration
            if _ASC_END.match(text):
                self.asc_end = True
            if self._check is None:
                return text
            problem = self._check(text)
            if problem is None:
                if _ASC_CONTEXT.match(text):
                    self._context.append(text)
                return text
            self.skip(problem)

    def skip(self, why: str) -> None:
        """Note the current line as skipped; refuse the file past :data:`MAX_SKIPPED_LINES`."""
        self.skipped.append((self.line, why))
        if len(self.skipped) > MAX_SKIPPED_LINES:
            self.problem = f"more than {MAX_SKIPPED_LINES} unparsable lines ({why})"
            raise _GarbageLineError(self.problem)

    def restart(self) -> None:
        """Replay the header lines, so that a new reader continues after the current line."""
        self._replay = list(self._context)

    def readline(self) -> str:
        try:
            return self.__next__()
        except StopIteration:
            return ""

    def __getattr__(self, name: str) -> Any:
        return getattr(self._file, name)


def _is_data_line(text: str) -> bool:
    """Whether a line may hold a frame (not blank, a comment or an ASC keyword line)."""
    t = text.strip()
    return bool(t) and not _ASC_KEYWORDS.match(t)


class _GarbageLineError(Exception):
    """Raised inside the line counter to stop python-can's reader on too many bad lines."""


def _salvaged_asc(counter: _LineCounter) -> Iterator[can.Message]:
    """python-can's ASC messages; a line it cannot parse is skipped (noted in the counter)
    and a new reader carries on after it with the header's state replayed."""
    while True:
        try:
            yield from can.ASCReader(counter)
            return
        except _PARSE_ERRORS as exc:
            counter.skip(f"cannot parse ({first_line(exc, 80)})")
            counter.restart()


def _skipped_note(skipped: list[tuple[int, str]]) -> str:
    """One warning line for the skipped lines of a log."""
    shown = "; ".join(f"line {k}: {why}" for k, why in skipped[:3])
    more = f"; and {len(skipped) - 3} more" if len(skipped) > 3 else ""
    return (f"{len(skipped)} unparsable line(s) skipped ({shown}{more}); frames before and "
            "after kept")


def _format_of(path: Path) -> tuple[str, bool]:
    suffixes = [s.lower() for s in path.suffixes]
    compressed = bool(suffixes) and suffixes[-1] == ".gz"
    if compressed:
        suffixes = suffixes[:-1]
    fmt = suffixes[-1] if suffixes else ""
    if fmt not in SUFFIXES:
        raise InputFileError(
            str(path), "", f"unsupported CAN log type '{''.join(path.suffixes) or path.name}'"
        )
    return fmt, compressed


def _open_text(path: Path, compressed: bool) -> IO[str]:
    if compressed:
        return gzip.open(path, "rt", encoding="utf-8", errors="strict", newline=None)
    return path.open("r", encoding="utf-8", errors="strict", newline=None)


def _read_text(
    path: Path, fmt: str, compressed: bool, warnings: list[str] | None = None
) -> CanFrames:
    name = str(path)
    with _open_text(path, compressed) as raw:
        counter = _LineCounter(raw, _check_asc_line if fmt == ".asc" else None)
        try:
            messages = (_salvaged_asc(counter) if fmt == ".asc"
                        else _TEXT_READERS[fmt](counter))
            frames = frames_from_messages(messages)
        except _GarbageLineError as exc:
            raise InputFileError(name, f"line {counter.line}", str(exc)) from exc
        except _PARSE_ERRORS as exc:
            where = f"line {counter.line}" if counter.line else ""
            raise InputFileError(name, where, f"cannot parse ({first_line(exc)})") from exc
    cut = counter.cut
    if cut is None and fmt == ".asc" and len(frames) and not counter.asc_end:
        cut = "no 'End TriggerBlock' line: file truncated?"
    if counter.skipped and warnings is not None:
        warnings.append(_skipped_note(counter.skipped))
    if cut is not None and warnings is not None:
        warnings.append(cut)
    return frames


def _read_blf_python_can(path: Path, compressed: bool) -> CanFrames:
    name = str(path)
    count = 0

    def counted(messages: Iterable[can.Message]) -> Iterator[can.Message]:
        nonlocal count
        for msg in messages:
            yield msg
            count += 1

    with gzip.open(path, "rb") if compressed else path.open("rb") as fh:
        try:
            return frames_from_messages(counted(can.BLFReader(cast(BinaryIO, fh))))
        except _PARSE_ERRORS as exc:
            reason = str(exc) or type(exc).__name__
            raise InputFileError(name, f"frame {count}", f"cannot parse BLF ({reason})") from exc


def check_time_order(
    path: str | Path, frames: CanFrames, *, before: float | None = None, base: int = 0
) -> None:
    """Raise InputFileError at the first frame whose time is before its predecessor's.

    ``before`` is the time of the frame just before the block, ``base`` the block's first
    frame index in the file (for blocks of a file read in parts).
    """
    ts = frames.timestamp
    if ts.shape[0] == 0:
        return
    if before is not None and ts[0] < before:
        raise InputFileError(
            str(path), f"frame {base}", f"time goes backwards ({ts[0]:.6f} s after {before:.6f} s)"
        )
    back = np.flatnonzero(ts[1:] < ts[:-1])
    if back.shape[0]:
        i = int(back[0]) + 1
        raise InputFileError(
            str(path),
            f"frame {base + i}",
            f"time goes backwards ({ts[i]:.6f} s after {ts[i - 1]:.6f} s)",
        )


def _lazily(read: Callable[..., CanFrames], *args: Any) -> Iterator[CanFrames]:
    """One block, read only when asked for (so read errors surface where they are caught)."""
    yield read(*args)


def iter_can_file(
    path: str | Path, *, reader: str = "fast", chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    warnings: list[str] | None = None,
) -> Iterator[CanFrames]:
    """Read one CAN log block by block (file order; never an empty block).

    BLF through the fast reader comes in blocks of about ``chunk_bytes`` decompressed bytes
    (bounded memory); other formats and ``reader="python-can"`` come as one block.
    Refuses, like :func:`read_can_file`, empty files, files without frames, unparsable
    lines and time going backwards (naming the frame index in the file). A cut file is
    read up to the cut, and the cut appended to ``warnings`` (one line).
    """
    p = Path(path)
    fmt, compressed = _format_of(p)
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise InputFileError(str(p), "", f"cannot open ({exc.strerror or exc})") from exc
    if size == 0:
        raise InputFileError(str(p), "", "file is empty")
    blocks: Iterator[CanFrames]
    if fmt == ".blf" and reader == "fast":
        blocks = iter_blf_fast(p, chunk_bytes=chunk_bytes, warnings=warnings)
    elif fmt == ".blf":
        blocks = _lazily(_read_blf_python_can, p, compressed)
    else:
        blocks = _lazily(_read_text, p, fmt, compressed, warnings)
    n = 0
    last: float | None = None
    while True:
        try:
            frames = next(blocks, None)
        except OSError as exc:
            raise InputFileError(str(p), "", f"cannot read ({exc})") from exc
        if frames is None:
            break
        if len(frames) == 0:
            continue
        check_time_order(p, frames, before=last, base=n)
        n += len(frames)
        last = float(frames.timestamp[-1])
        yield frames
    if n == 0:
        raise InputFileError(str(p), "", "no CAN frames in the file")


def read_can_file(
    path: str | Path, *, reader: str = "fast", warnings: list[str] | None = None
) -> CanFrames:
    """Read one CAN log into :class:`CanFrames`.

    ``reader="fast"`` uses the vectorised BLF reader for BLF files, ``"python-can"`` uses
    python-can's BLFReader (text formats always go through python-can). Refuses empty
    files, files without frames, unparsable lines and time going backwards; a cut file's
    frames before the cut are returned, the cut appended to ``warnings``.
    """
    return concat_frames(list(iter_can_file(path, reader=reader, warnings=warnings)))


def frame_counts(frames: CanFrames) -> CanFileCounts:
    """Counts of frame kinds in ``frames``."""
    n = len(frames)
    return CanFileCounts(
        frames=n,
        data_frames=int((~frames.is_error & ~frames.is_remote).sum()),
        error_frames=int(frames.is_error.sum()),
        remote_frames=int(frames.is_remote.sum()),
        fd_frames=int(frames.is_fd.sum()),
        extended_frames=int(frames.is_extended.sum()),
        duration_s=float(frames.timestamp[-1] - frames.timestamp[0]) if n > 1 else 0.0,
    )


@dataclass(frozen=True, eq=False)
class CanFileResult:
    """One CAN log that was read: its frames and their counts."""

    path: str
    frames: CanFrames
    counts: CanFileCounts


def read_can_files(
    paths: Sequence[str | Path], *, reader: str = "fast"
) -> tuple[list[CanFileResult], dict[str, str]]:
    """Read many CAN logs; a file that cannot be read is listed, not fatal.

    Returns (results in input order, rejected: path -> one-line reason).
    """
    results: list[CanFileResult] = []
    rejected: dict[str, str] = {}
    for path in paths:
        try:
            frames = read_can_file(path, reader=reader)
        except AdtError as exc:
            rejected[str(path)] = str(exc)
            continue
        results.append(CanFileResult(str(path), frames, frame_counts(frames)))
    return results, rejected
