"""CAN frames held as numpy arrays (one row per frame), the common output of every reader."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import can
import numpy as np
from numpy.typing import NDArray

CLASSIC_WIDTH = 8
"""Data columns when every frame carries at most 8 bytes (classic CAN)."""
FD_WIDTH = 64
"""Data columns when any frame carries more than 8 bytes (CAN FD)."""


@dataclass(frozen=True, eq=False)
class CanFrames:
    """A block of CAN frames in arrival order, column-wise.

    Attributes
    ----------
    timestamp : ndarray (n,) float64 [s]
        As python-can's ``Message.timestamp`` (seconds since the Unix epoch for BLF, TRC
        and absolute ASC; whatever the file holds otherwise).
    arbitration_id : ndarray (n,) uint32
        11- or 29-bit identifier, flags removed.
    is_extended, is_remote, is_error, is_fd, is_rx, bitrate_switch, error_state_indicator :
        ndarray (n,) bool, the python-can flags.
    channel : ndarray (n,) int16
        Zero-based channel number, -1 where the file gives none or a name (``can0``).
    dlc : ndarray (n,) uint8
        python-can's ``Message.dlc`` (the data length in bytes for CAN FD).
    length : ndarray (n,) uint8
        Number of data bytes present in ``data`` for each frame.
    data : ndarray (n, 8) or (n, 64) uint8
        Payload, zero-padded after ``length`` bytes; 64 columns only if a frame needs them.
    """

    timestamp: NDArray[np.float64]
    arbitration_id: NDArray[np.uint32]
    is_extended: NDArray[np.bool_]
    is_remote: NDArray[np.bool_]
    is_error: NDArray[np.bool_]
    is_fd: NDArray[np.bool_]
    is_rx: NDArray[np.bool_]
    bitrate_switch: NDArray[np.bool_]
    error_state_indicator: NDArray[np.bool_]
    channel: NDArray[np.int16]
    dlc: NDArray[np.uint8]
    length: NDArray[np.uint8]
    data: NDArray[np.uint8]

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])

    @classmethod
    def empty(cls) -> CanFrames:
        """Return a block of zero frames."""
        return frames_from_columns({}, 0)

    def take(self, index: NDArray[np.intp] | NDArray[np.bool_]) -> CanFrames:
        """Return the frames selected by an index or boolean mask (data width kept)."""
        return CanFrames(**{name: getattr(self, name)[index] for name in _COLUMNS})

    def same_as(self, other: CanFrames) -> bool:
        """True when both blocks hold the same frames (payload compared up to ``length``)."""
        if len(self) != len(other):
            return False
        for name in _COLUMNS[:-1]:
            if not np.array_equal(getattr(self, name), getattr(other, name)):
                return False
        width = max(self.data.shape[1], other.data.shape[1])
        return np.array_equal(_pad(self.data, width), _pad(other.data, width))


_COLUMNS = (
    "timestamp",
    "arbitration_id",
    "is_extended",
    "is_remote",
    "is_error",
    "is_fd",
    "is_rx",
    "bitrate_switch",
    "error_state_indicator",
    "channel",
    "dlc",
    "length",
    "data",
)
_DTYPES: dict[str, type[np.generic]] = {
    "timestamp": np.float64,
    "arbitration_id": np.uint32,
    "channel": np.int16,
    "dlc": np.uint8,
    "length": np.uint8,
}


def _pad(data: NDArray[np.uint8], width: int) -> NDArray[np.uint8]:
    if data.shape[1] == width:
        return data
    out = np.zeros((data.shape[0], width), dtype=np.uint8)
    out[:, : data.shape[1]] = data
    return out


def frames_from_columns(columns: dict[str, NDArray[np.generic]], n: int) -> CanFrames:
    """Build :class:`CanFrames` from named columns; missing flag columns default to False
    (``is_rx`` to True, ``channel`` to -1); ``data`` is trimmed to 8 columns if it can be."""
    out: dict[str, NDArray[np.generic]] = {}
    for name in _COLUMNS[:-1]:
        dtype = _DTYPES.get(name, np.bool_)
        if name in columns:
            out[name] = np.ascontiguousarray(columns[name], dtype=dtype)
        elif name == "is_rx":
            out[name] = np.ones(n, dtype=np.bool_)
        elif name == "channel":
            out[name] = np.full(n, -1, dtype=np.int16)
        else:
            out[name] = np.zeros(n, dtype=dtype)
    data = np.asarray(columns.get("data", np.zeros((n, CLASSIC_WIDTH), np.uint8)), np.uint8)
    length = out["length"]
    if data.shape[1] > CLASSIC_WIDTH and (n == 0 or int(length.max()) <= CLASSIC_WIDTH):
        data = data[:, :CLASSIC_WIDTH]
    out["data"] = np.ascontiguousarray(data)
    return CanFrames(**out)  # type: ignore[arg-type]


def _channel_number(channel: object) -> int:
    """The channel as a number (-1 for none, a name or one past the int16 range)."""
    number = -1
    if isinstance(channel, int) and not isinstance(channel, bool):
        number = channel
    elif isinstance(channel, str) and channel.isascii() and channel.isdigit():
        number = int(channel) if len(channel) <= 6 else -1
    return number if -1 <= number <= 0x7FFF else -1


def _frame_problem(msg: can.Message) -> str | None:
    """Why ``msg`` cannot be a row of :class:`CanFrames`, or None."""
    if not math.isfinite(msg.timestamp):
        return f"timestamp {msg.timestamp} is not finite"
    if not 0 <= msg.arbitration_id <= 0x1FFFFFFF:
        return f"arbitration id 0x{msg.arbitration_id:X} is not an 11- or 29-bit identifier"
    if not 0 <= msg.dlc <= 255:
        return f"DLC {msg.dlc} out of range"
    if len(msg.data) > FD_WIDTH:
        return f"{len(msg.data)} data bytes (at most {FD_WIDTH})"
    return None


def frames_from_messages(messages: Iterable[can.Message]) -> CanFrames:
    """Collect python-can messages into :class:`CanFrames` (one pass, then numpy).

    Raises ValueError at the first message that fits no row (time not finite, identifier
    over 29 bits, more than 64 data bytes), while the reader is still at that message.
    """
    ts: list[float] = []
    ids: list[int] = []
    flags: list[tuple[bool, bool, bool, bool, bool, bool, bool]] = []
    channel: list[int] = []
    dlc: list[int] = []
    length: list[int] = []
    payload: list[bytes] = []
    for msg in messages:
        problem = _frame_problem(msg)
        if problem is not None:
            raise ValueError(problem)
        ts.append(msg.timestamp)
        ids.append(msg.arbitration_id)
        flags.append(
            (
                msg.is_extended_id,
                msg.is_remote_frame,
                msg.is_error_frame,
                msg.is_fd,
                msg.is_rx,
                msg.bitrate_switch,
                msg.error_state_indicator,
            )
        )
        channel.append(_channel_number(msg.channel))
        dlc.append(msg.dlc)
        payload.append(bytes(msg.data))
        length.append(len(payload[-1]))
    n = len(ts)
    width = FD_WIDTH if length and max(length) > CLASSIC_WIDTH else CLASSIC_WIDTH
    data = np.zeros((n, width), dtype=np.uint8)
    for i, chunk in enumerate(payload):
        if chunk:
            data[i, : len(chunk)] = np.frombuffer(chunk, dtype=np.uint8)
    flag_arr = np.array(flags, dtype=np.bool_).reshape(n, 7)
    cols: dict[str, NDArray[np.generic]] = {
        "timestamp": np.array(ts, dtype=np.float64),
        "arbitration_id": np.array(ids, dtype=np.uint32),
        "channel": np.array(channel, dtype=np.int16),
        "dlc": np.array(dlc, dtype=np.uint8),
        "length": np.array(length, dtype=np.uint8),
        "data": data,
    }
    for k, name in enumerate(
        (
            "is_extended",
            "is_remote",
            "is_error",
            "is_fd",
            "is_rx",
            "bitrate_switch",
            "error_state_indicator",
        )
    ):
        cols[name] = flag_arr[:, k]
    return frames_from_columns(cols, n)


def concat_frames(blocks: Iterable[CanFrames]) -> CanFrames:
    """Concatenate blocks of frames in order (data widened to the widest block)."""
    parts = list(blocks)
    if not parts:
        return CanFrames.empty()
    width = max(p.data.shape[1] for p in parts)
    cols: dict[str, NDArray[np.generic]] = {
        name: np.concatenate([getattr(p, name) for p in parts]) for name in _COLUMNS[:-1]
    }
    cols["data"] = np.concatenate([_pad(p.data, width) for p in parts])
    return frames_from_columns(cols, int(cols["timestamp"].shape[0]))
