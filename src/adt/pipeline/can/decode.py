"""Vectorised decoding of CAN frames into signal time series.

Frames are matched to DBC messages by PGN (:mod:`adt.pipeline.can.matcher`), grouped by
message, and each wanted signal is decoded for all frames of its message at once
(:mod:`adt.pipeline.can.signals`). No Python loop runs over frames.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def resolve_signal(db: Database, name: str, where: str = "the DBC"
                   ) -> tuple[int, Message, Signal]:
    """Find ``name`` (``"Signal"`` or ``"Message.Signal"``) in ``db`` (``where`` names it in
    errors, e.g. its path).

    Returns (message index in ``db.messages``, message, signal). Raises ``ConfigError`` for
    unknown (naming close matches), ambiguous or multiplexed signals.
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
        known = [f"{m.name}.{sig.name}" for m in db.messages for sig in m.signals]
        close = difflib.get_close_matches(name, known, n=3, cutoff=0.5)
        if not close:  # compare the signal names alone
            by_signal = {k.rpartition(".")[2]: k for k in known}
            close = [by_signal[c] for c in
                     difflib.get_close_matches(sig_name, list(by_signal), n=3, cutoff=0.6)]
        hint = f"; close matches: {', '.join(close)}" if close else ""
        raise ConfigError(f"signal '{name}' is not in {where}{hint}")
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


class SignalDecoder:
    """Decode the wanted signals from blocks of frames fed in file order (``dbc_name``
    names an already loaded DBC in errors).

    Only the decoded signal arrays and the counts are kept between blocks, so a log can be
    decoded block by block (:func:`adt.pipeline.can.readers.iter_can_file`) in bounded
    memory; the result equals decoding the concatenated blocks at once (frame indices and
    counts over the whole log).
    """

    def __init__(self, dbc: Database | str | Path | None, wanted_signals: SignalRequest,
                 dbc_name: str | None = None) -> None:
        db = load_dbc(dbc)
        where = f"the DBC {dbc_name}" if dbc_name else "the shipped DBC" if dbc is None else (
            f"the DBC {dbc}" if isinstance(dbc, str | Path) else "the DBC")
        self._resolved = {
            key: resolve_signal(db, name, where)
            for key, name in _requests(wanted_signals).items()
        }
        self._layouts = {
            key: SignalLayout.from_signal(sig) for key, (_, _, sig) in self._resolved.items()
        }
        self._matcher = MessageMatcher(db)
        self._counts = np.zeros(len(self._matcher.messages), dtype=np.int64)
        self._unknown: dict[int, int] = {}
        self._t: dict[str, list[NDArray[np.float64]]] = {k: [] for k in self._resolved}
        self._values: dict[str, list[NDArray[np.float64]]] = {k: [] for k in self._resolved}
        self._rows: dict[str, list[NDArray[np.int64]]] = {k: [] for k in self._resolved}
        self._non_finite: dict[str, int] = {}
        self._first_bad: dict[str, int] = {}
        self._n = 0
        self._decoded = 0
        self._n_unknown = 0
        self._malformed = 0
        self._first_malformed: int | None = None
        self._errors = 0
        self._remote = 0
        self._t_first = 0.0
        self._t_last = 0.0

    @property
    def frames_fed(self) -> int:
        """Frames fed so far."""
        return self._n

    def feed(self, frames: CanFrames) -> None:
        """Decode one block (the next frames of the log)."""
        n = len(frames)
        if n == 0:
            return
        base = self._n
        matcher = self._matcher
        index = matcher.match(frames)
        unknown = index == UNKNOWN
        matched = index >= 0
        malformed = matched & (frames.length.astype(np.int32) < matcher.message_length(index))
        good = matched & ~malformed
        malformed_at = np.flatnonzero(malformed)
        if malformed_at.shape[0] and self._first_malformed is None:
            self._first_malformed = base + int(malformed_at[0])
        good_index = index[good]
        self._counts += np.bincount(good_index, minlength=len(matcher.messages))
        self._decoded += int(good_index.shape[0])
        self._malformed += int(malformed_at.shape[0])
        unknown_ids, unknown_counts = np.unique(frames.arbitration_id[unknown], return_counts=True)
        self._n_unknown += int(unknown_counts.sum())
        for i, c in zip(unknown_ids.tolist(), unknown_counts.tolist(), strict=True):
            self._unknown[i] = self._unknown.get(i, 0) + c
        errors = int(frames.is_error.sum())
        self._errors += errors
        self._remote += int((index == NOT_DATA).sum()) - errors
        if base == 0:
            self._t_first = float(frames.timestamp[0])
        self._t_last = float(frames.timestamp[-1])

        rows_cache: dict[int, NDArray[np.int64]] = {}
        for key, (k, msg, sig) in self._resolved.items():
            if k not in rows_cache:
                rows_cache[k] = np.flatnonzero(good & (index == k)).astype(np.int64)
            rows = rows_cache[k]
            if rows.shape[0] == 0:
                continue
            layout = self._layouts[key]
            if layout.bytes_needed > frames.data.shape[1]:
                raise ConfigError(f"signal '{msg.name}.{sig.name}' lies beyond the frame payload")
            values = physical_values(frames.data[rows], layout)
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.shape[0]:
                self._non_finite[key] = self._non_finite.get(key, 0) + int(bad.shape[0])
                self._first_bad.setdefault(key, base + int(rows[bad[0]]))
            self._t[key].append(frames.timestamp[rows])
            self._values[key].append(values)
            self._rows[key].append(rows + base)
        self._n = base + n

    def result(self) -> CanDecodeResult:
        """The decoded signals (keyed as requested) and the counts over every block fed."""
        signals: dict[str, SignalSeries] = {}
        for key, (_, msg, sig) in self._resolved.items():
            signals[key] = SignalSeries(
                t=_joined(self._t[key], np.float64),
                values=_joined(self._values[key], np.float64),
                unit=sig.unit or "",
                message=msg.name,
                signal=sig.name,
                frame_index=_joined(self._rows[key], np.int64),
            )
        ids = sorted(self._unknown)
        counts = np.array([self._unknown[i] for i in ids], dtype=np.int64)
        top = np.argsort(-counts, kind="stable")[:_TOP_UNKNOWN]
        duration = self._t_last - self._t_first if self._n > 1 else 0.0
        quality = CanQuality(
            frames_read=self._n,
            frames_decoded=self._decoded,
            frames_unknown=self._n_unknown,
            frames_malformed=self._malformed,
            first_malformed_frame=self._first_malformed,
            error_frames=self._errors,
            remote_frames=self._remote,
            unknown_ids={f"0x{ids[i]:X}": int(counts[i]) for i in top.tolist()},
            messages={
                m.name: int(c)
                for m, c in zip(self._matcher.messages, self._counts, strict=True)
                if c
            },
            signal_samples={key: len(s) for key, s in signals.items()},
            signal_rates_hz={key: _rate(s.t) for key, s in signals.items()},
            non_finite=dict(self._non_finite),
            first_non_finite_frame=dict(self._first_bad),
            duration_s=max(duration, 0.0),
        )
        return CanDecodeResult(signals=signals, quality=quality)


def _joined(parts: list[NDArray[Any]], dtype: type[np.generic]) -> NDArray[Any]:
    if not parts:
        return np.zeros(0, dtype=dtype)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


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
    decoder = SignalDecoder(dbc, wanted_signals)
    decoder.feed(frames)
    return decoder.result()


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
