"""Vectorised decoding of CAN frames into signal time series.

Frames are matched to DBC messages by PGN (:mod:`adt.pipeline.can.matcher`), grouped by
message, and each wanted signal is decoded for all frames of its message at once
(:mod:`adt.pipeline.can.signals`). No Python loop runs over frames.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from cantools.database.can import Database, Message, Signal
from numpy.typing import NDArray

from adt.errors import ConfigError
from adt.pipeline.can.dbc import load_dbc
from adt.pipeline.can.frames import CanFrames
from adt.pipeline.can.matcher import NOT_DATA, UNKNOWN, MessageMatcher
from adt.pipeline.can.quality import CanQuality
from adt.pipeline.can.signals import SignalLayout, physical_values

_TOP_UNKNOWN = 10


@dataclass(frozen=True, eq=False)
class SignalSeries:
    """One decoded signal.

    Attributes
    ----------
    t : ndarray (n,) float64 [s]
        Frame timestamps, as the reader gives them (seconds since the epoch for BLF).
    values : ndarray (n,) float64 [unit]
        Physical values in the DBC's unit (``km/h``, ``deg``, ...; convert to SI downstream).
    unit : str
        The DBC unit string.
    message, signal : str
        DBC message and signal names.
    frame_index : ndarray (n,) int64
        Index of each sample's frame in the decoded block (file order).
    """

    t: NDArray[np.float64]
    values: NDArray[np.float64]
    unit: str
    message: str
    signal: str
    frame_index: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class CanDecodeResult:
    """Decoded signals (keyed as requested) and the quality counts."""

    signals: dict[str, SignalSeries]
    quality: CanQuality


SignalRequest = Sequence[str] | Mapping[str, str]
"""Signal names (``"YawRate"`` or ``"VDC2.YawRate"``), or a mapping key -> such a name."""


def _requests(wanted: SignalRequest) -> dict[str, str]:
    if isinstance(wanted, Mapping):
        return {str(k): str(v) for k, v in wanted.items()}
    if isinstance(wanted, str):
        raise ConfigError("wanted signals must be a list of names, not one string")
    return {str(name): str(name) for name in wanted}


def resolve_signal(db: Database, name: str) -> tuple[int, Message, Signal]:
    """Find ``name`` (``"Signal"`` or ``"Message.Signal"``) in ``db``.

    Returns (message index in ``db.messages``, message, signal). Raises ``ConfigError`` for
    unknown, ambiguous or multiplexed signals.
    """
    msg_name, _, sig_name = name.rpartition(".")
    hits = [
        (k, m, s)
        for k, m in enumerate(db.messages)
        if not msg_name or m.name == msg_name
        for s in m.signals
        if s.name == sig_name
    ]
    if not hits:
        raise ConfigError(f"signal '{name}' is not in the DBC")
    if len(hits) > 1:
        where = ", ".join(f"{m.name}.{s.name}" for _, m, s in hits)
        raise ConfigError(f"signal '{name}' is ambiguous in the DBC ({where}); name the message")
    k, msg, sig = hits[0]
    if sig.multiplexer_ids or sig.is_multiplexer:
        raise ConfigError(f"signal '{msg.name}.{sig.name}' is multiplexed (not supported)")
    return k, msg, sig


def _rate(t: NDArray[np.float64]) -> float:
    if t.shape[0] < 2:
        return 0.0
    span = float(t[-1] - t[0])
    return float((t.shape[0] - 1) / span) if span > 0 else 0.0


def decode_frames_report(
    frames: CanFrames,
    dbc: Database | str | Path | None,
    wanted_signals: SignalRequest,
) -> CanDecodeResult:
    """Decode the wanted signals from ``frames`` and count what was (not) decodable.

    Frames are matched by PGN whatever their source address. A matched frame with fewer
    data bytes than its DBC message is malformed: counted, never decoded. Signals whose
    message has no frames come back as empty series (the caller decides if that is fatal).
    """
    db = load_dbc(dbc)
    requests = _requests(wanted_signals)
    resolved = {key: resolve_signal(db, name) for key, name in requests.items()}
    matcher = MessageMatcher(db)
    index = matcher.match(frames)
    n = len(frames)

    data_frame = index != NOT_DATA
    unknown = index == UNKNOWN
    matched = index >= 0
    malformed = matched & (frames.length.astype(np.int32) < matcher.message_length(index))
    good = matched & ~malformed
    malformed_at = np.flatnonzero(malformed)

    counts = np.bincount(index[good], minlength=len(matcher.messages))
    unknown_ids, unknown_counts = np.unique(frames.arbitration_id[unknown], return_counts=True)
    top = np.argsort(-unknown_counts, kind="stable")[:_TOP_UNKNOWN]

    signals: dict[str, SignalSeries] = {}
    rows_cache: dict[int, NDArray[np.int64]] = {}
    non_finite: dict[str, int] = {}
    first_bad: dict[str, int] = {}
    for key, (k, msg, sig) in resolved.items():
        if k not in rows_cache:
            rows_cache[k] = np.flatnonzero(good & (index == k)).astype(np.int64)
        rows = rows_cache[k]
        layout = SignalLayout.from_signal(sig)
        if layout.bytes_needed > frames.data.shape[1] and rows.shape[0]:
            raise ConfigError(f"signal '{msg.name}.{sig.name}' lies beyond the frame payload")
        values = physical_values(frames.data[rows], layout) if rows.shape[0] else np.zeros(0)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.shape[0]:
            non_finite[key] = int(bad.shape[0])
            first_bad[key] = int(rows[bad[0]])
        signals[key] = SignalSeries(
            t=frames.timestamp[rows],
            values=values,
            unit=sig.unit or "",
            message=msg.name,
            signal=sig.name,
            frame_index=rows,
        )

    duration = float(frames.timestamp[-1] - frames.timestamp[0]) if n > 1 else 0.0
    quality = CanQuality(
        frames_read=n,
        frames_decoded=int(good.sum()),
        frames_unknown=int(unknown.sum()),
        frames_malformed=int(malformed_at.shape[0]),
        first_malformed_frame=int(malformed_at[0]) if malformed_at.shape[0] else None,
        error_frames=int(frames.is_error.sum()),
        remote_frames=int((~data_frame & ~frames.is_error).sum()),
        unknown_ids={f"0x{int(unknown_ids[i]):X}": int(unknown_counts[i]) for i in top.tolist()},
        messages={m.name: int(c) for m, c in zip(matcher.messages, counts, strict=True) if c},
        signal_samples={key: len(s) for key, s in signals.items()},
        signal_rates_hz={key: _rate(s.t) for key, s in signals.items()},
        non_finite=non_finite,
        first_non_finite_frame=first_bad,
        duration_s=max(duration, 0.0),
    )
    return CanDecodeResult(signals=signals, quality=quality)


def decode_frames(
    frames: CanFrames,
    dbc: Database | str | Path | None,
    wanted_signals: SignalRequest,
) -> dict[str, SignalSeries]:
    """Decode the wanted signals from ``frames``; see :func:`decode_frames_report`."""
    return decode_frames_report(frames, dbc, wanted_signals).signals


def decode_all_signals(frames: CanFrames, dbc: Database | str | Path | None) -> CanDecodeResult:
    """Decode every non-multiplexed signal of every DBC message (keys ``Message.Signal``)."""
    db = load_dbc(dbc)
    names = [f"{m.name}.{s.name}" for m in db.messages if not m.is_multiplexed() for s in m.signals]
    return decode_frames_report(frames, db, names)
