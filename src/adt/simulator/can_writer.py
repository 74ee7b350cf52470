"""Write sensor streams as a J1939 CAN log: cantools encodes, python-can writes.

The writer is chosen by suffix (``.blf .asc .log .trc .csv``). Output is deterministic for a
seed: every writer's header time comes from ``start_time`` (python-can's ASC writer stamps
the wall clock, so a subclass formats the recording start instead).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can
import numpy as np
from cantools.database.can import Database, Message
from numpy.typing import NDArray

from adt.errors import ConfigError
from adt.pipeline import load_dbc, with_source_address
from adt.simulator.can_background import background_frames
from adt.simulator.can_streams import MessageSamples, SensorStreamLike, stream_to_messages

SIM_START_TIME = 1767225600.0
"""2026-01-01T00:00:00Z [s since the epoch], the start of simulated recordings."""
MAX_BUS_LOAD = 4000.0
"""Frames per second a 500 kbit/s bus carries at full load with 8-byte 29-bit frames."""


class _FixedDateASCWriter(can.ASCWriter):
    """python-can's ASC writer with the header dates of the recording, in UTC."""

    def __init__(self, file: str | Path, start_time: float, **kwargs: Any) -> None:
        self._fixed_start = datetime.fromtimestamp(start_time, tz=UTC)
        super().__init__(file, **kwargs)

    def _format_header_datetime(self, dt: datetime) -> str:
        return super()._format_header_datetime(self._fixed_start)


def _writer(path: Path, start_time: float) -> can.io.generic.MessageWriter:
    suffix = path.suffix.lower()
    if suffix == ".blf":
        return can.BLFWriter(path)
    if suffix == ".asc":
        return _FixedDateASCWriter(path, start_time)
    if suffix == ".log":
        return can.CanutilsLogWriter(path)
    if suffix == ".trc":
        return can.TRCWriter(path)
    if suffix == ".csv":
        return can.CSVWriter(path)
    raise ConfigError(f"{path}: CAN log suffix must be .blf, .asc, .log, .trc or .csv")


def _encode(msg: Message, samples: MessageSamples) -> list[bytes]:
    """Encode every sample of one message with cantools (values clamped to the DBC range)."""
    columns: dict[str, NDArray[np.float64]] = {}
    for sig in msg.signals:
        if sig.name not in samples.signals:
            raise ConfigError(f"message {msg.name}: no values for signal {sig.name}")
        lo = -np.inf if sig.minimum is None else float(sig.minimum)
        hi = np.inf if sig.maximum is None else float(sig.maximum)
        columns[sig.name] = np.clip(samples.signals[sig.name], lo, hi)
    names = list(columns)
    rows = np.column_stack([columns[n] for n in names]).tolist() if names else []
    encode = msg.encode
    return [
        bytes(encode(dict(zip(names, row, strict=True)), scaling=True, padding=True))
        for row in rows
    ]


def _sensor_frames(
    db: Database, streams: Sequence[SensorStreamLike], source_addresses: Mapping[str, int]
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.uint32]], list[bytes]]:
    times: list[NDArray[np.float64]] = []
    ids: list[NDArray[np.uint32]] = []
    payloads: list[bytes] = []
    for stream in streams:
        samples = stream_to_messages(stream)
        if samples is None:
            continue
        msg = db.get_message_by_name(samples.message)
        can_id = msg.frame_id
        if samples.message in source_addresses:
            can_id = with_source_address(can_id, int(source_addresses[samples.message]))
        times.append(samples.t)
        ids.append(np.full(samples.t.shape[0], can_id, dtype=np.uint32))
        payloads.extend(_encode(msg, samples))
    return times, ids, payloads


def write_can_log(
    path: str | Path,
    streams: Sequence[SensorStreamLike],
    *,
    dbc_path: str | Path | None = None,
    bus_load: float = 0.0,
    seed: int = 0,
    start_time: float = SIM_START_TIME,
    source_addresses: Mapping[str, int] | None = None,
) -> int:
    """Write ``streams`` as J1939 frames to ``path``; return the number of frames written.

    Parameters
    ----------
    path : the log file; its suffix picks python-can's writer.
    streams : sensor streams (topics and SI fields as in docs/interfaces.md); topics the
        bus does not carry (``/truth/...``) are skipped.
    dbc_path : DBC to encode with (default: the shipped ``adt_j1939.dbc``).
    bus_load : total frames/s wanted [1/s]; seeded background traffic (``background.py``)
        fills the difference to the sensor frames. 0 adds none.
    seed : seeds the background traffic.
    start_time : timestamp [s since the epoch] of t = 0 (default 2026-01-01T00:00:00Z).
    source_addresses : message name -> source address to send the sensor messages from,
        instead of the DBC's.

    Frames are extended (29-bit), on channel 0, sorted by time (stable), values clamped to
    their DBC range before encoding (cantools rounds to the nearest step).
    """
    if not 0.0 <= bus_load <= MAX_BUS_LOAD:
        raise ConfigError(f"{path}: a bus load of {bus_load:g} frames/s is beyond what a CAN "
                          f"bus carries (0-{MAX_BUS_LOAD:g} frames/s: 500 kbit/s, all 29-bit "
                          "8-byte frames)")
    if seed < 0:
        raise ConfigError(f"{path}: the background traffic's seed must be >= 0, got {seed}")
    out = Path(path)
    db = load_dbc(dbc_path)
    times, ids, payloads = _sensor_frames(db, streams, source_addresses or {})
    sensor_count = sum(t.shape[0] for t in times)
    duration = max((float(t[-1]) for t in times if t.shape[0]), default=0.0)
    if bus_load > 0:
        rate = bus_load - (sensor_count / duration if duration > 0 else 0.0)
        bt, bi, bp = background_frames(db, duration, rate, np.random.default_rng(seed))
        times.append(bt)
        ids.append(bi)
        payloads.extend(bp)
    t_all = np.concatenate(times) if times else np.zeros(0)
    id_all = np.concatenate(ids) if ids else np.zeros(0, np.uint32)
    order = np.argsort(t_all, kind="stable")
    stamps = (start_time + t_all[order]).tolist()
    id_list = id_all[order].tolist()
    message = can.Message
    # written beside the target under a temporary name with the same suffix (python-can picks
    # the format by suffix), then renamed: a crash never leaves a half-written log
    out.parent.mkdir(parents=True, exist_ok=True)
    # a fixed name: TRC headers carry the file name, and the output must be reproducible
    tmp = out.with_name(f".{out.stem}.partial{out.suffix}")
    try:
        writer = _writer(tmp, start_time)
        try:
            for k, i in enumerate(order.tolist()):
                writer.on_message_received(
                    message(
                        timestamp=stamps[k],
                        arbitration_id=id_list[k],
                        is_extended_id=True,
                        data=payloads[i],
                        channel=0,
                    )
                )
        finally:
            writer.stop()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return int(order.shape[0])
