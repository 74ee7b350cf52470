"""File-level decoding: read a CAN log and decode the signals a site needs."""

from __future__ import annotations

from pathlib import Path

from cantools.database.can import Database

from adt.errors import InputFileError, SignalsMissingError
from adt.pipeline.can.blf_fast import DEFAULT_CHUNK_BYTES
from adt.pipeline.can.dbc import load_dbc
from adt.pipeline.can.decode import (
    CanDecodeResult,
    SignalDecoder,
    SignalRequest,
    SignalSeries,
)
from adt.pipeline.can.frames import CanFrames
from adt.pipeline.can.pgn import pgn_of
from adt.pipeline.can.readers import iter_can_file


def decode_can_log_report(
    path: str | Path,
    dbc: Database | str | Path | None,
    signals: SignalRequest,
    *,
    reader: str = "fast",
    chunk_bytes: int = DEFAULT_CHUNK_BYTES,
) -> CanDecodeResult:
    """Read ``path`` and decode ``signals`` (names, or key -> name); every one is required.

    The log is read and decoded block by block (about ``chunk_bytes`` of decompressed BLF
    data at a time): only the decoded signals and the counts are kept, never the frames of
    the whole file.

    A cut file is decoded up to the cut; the cut is in ``quality.warnings``.

    Raises :class:`SignalsMissingError` naming every signal with no frame in the file (each
    by its request key), :class:`InputFileError` for unreadable files and for NaN or
    infinite decoded values (naming the frame).
    """
    db = load_dbc(dbc)
    decoder = SignalDecoder(db, signals, dbc_name=_dbc_name(dbc))
    warnings: list[str] = []
    for frames in iter_can_file(path, reader=reader, chunk_bytes=chunk_bytes,
                                warnings=warnings):
        decoder.feed(frames)
        del frames
    result = decoder.result()
    if warnings:
        result = CanDecodeResult(
            result.signals, result.quality.model_copy(update={"warnings": warnings}))
    return checked_result(result, db, signals, str(path))


def decode_frames_checked(
    frames: CanFrames, dbc: Database | str | Path | None, signals: SignalRequest, path: str
) -> CanDecodeResult:
    """Decode ``signals`` from ``frames`` (CAN frames read from ``path``, e.g. a ROS 2 bag's
    can_msgs channels) with the vectorised decoder; every signal is required, as in
    :func:`decode_can_log_report`."""
    db = load_dbc(dbc)
    decoder = SignalDecoder(db, signals, dbc_name=_dbc_name(dbc))
    decoder.feed(frames)
    return checked_result(decoder.result(), db, signals, path)


def checked_result(
    result: CanDecodeResult, db: Database, signals: SignalRequest, path: str
) -> CanDecodeResult:
    """``result`` unchanged, or :class:`SignalsMissingError` naming every signal with no
    frame, and
    :class:`InputFileError` for NaN or infinite decoded values (naming the frame)."""
    missing = []
    for key, series in result.signals.items():
        if len(series) == 0:
            msg = db.get_message_by_name(series.message)
            missing.append((key, f"{series.message}.{series.signal}",
                            f"no frame of {series.message} (PGN 0x{pgn_of(msg.frame_id):05X}) "
                            "in the file"))
    if missing:
        raise SignalsMissingError(path, missing)
    for key, first in result.quality.first_non_finite_frame.items():
        count = result.quality.non_finite[key]
        raise InputFileError(
            path, f"frame {first}", f"signal {key} decodes to NaN/inf ({count} values)"
        )
    return result


def decode_can_log(
    path: str | Path,
    dbc: Database | str | Path | None,
    signals: SignalRequest,
    *,
    reader: str = "fast",
) -> dict[str, SignalSeries]:
    """Read ``path`` and decode ``signals``; see :func:`decode_can_log_report`."""
    return decode_can_log_report(path, dbc, signals, reader=reader).signals


def _dbc_name(dbc: Database | str | Path | None) -> str | None:
    """How errors name the DBC: its path, or None for the shipped one or a loaded database."""
    return str(dbc) if isinstance(dbc, str | Path) else None
