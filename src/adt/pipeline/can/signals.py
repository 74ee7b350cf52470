"""Vectorised extraction of one DBC signal from many payloads at once.

The layout comes from cantools' signal definition (start bit, length, byte order, sign,
IEEE float, scale, offset); values are computed for all rows with numpy, the same
arithmetic as cantools' ``decode`` (raw * scale + offset in float64).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cantools.database.can import Signal
from numpy.typing import NDArray


@dataclass(frozen=True)
class SignalLayout:
    """Where a signal's bits sit in the payload.

    Attributes
    ----------
    first_byte : int
        Index of the first payload byte the signal touches.
    span : int
        Number of bytes it touches (1..9).
    shift : int
        Right shift of the assembled word (little endian: bits below the LSB in the
        first byte; big endian: bits below the LSB in the last byte).
    length : int
        Bits (1..64).
    big_endian, signed, is_float : bool
    scale, offset : float
        physical = raw * scale + offset, in the signal's DBC unit.
    """

    first_byte: int
    span: int
    shift: int
    length: int
    big_endian: bool
    signed: bool
    is_float: bool
    scale: float
    offset: float

    @property
    def bytes_needed(self) -> int:
        """Smallest payload length [bytes] that holds the signal."""
        return self.first_byte + self.span

    @classmethod
    def from_signal(cls, signal: Signal) -> SignalLayout:
        """Build the layout of a cantools signal."""
        length = int(signal.length)
        if not 1 <= length <= 64:
            raise ValueError(f"signal {signal.name}: length {length} not in 1..64")
        if signal.byte_order == "little_endian":
            first, bit = divmod(int(signal.start), 8)
            span = (bit + length + 7) // 8
            shift = bit
            big = False
        else:
            msb = (int(signal.start) // 8) * 8 + (7 - int(signal.start) % 8)
            first, bit = divmod(msb, 8)
            span = (bit + length + 7) // 8
            shift = 8 * span - bit - length
            big = True
        return cls(
            first_byte=first,
            span=span,
            shift=shift,
            length=length,
            big_endian=big,
            signed=bool(signal.is_signed),
            is_float=bool(signal.is_float),
            scale=float(signal.scale),
            offset=float(signal.offset),
        )


def raw_values(data: NDArray[np.uint8], layout: SignalLayout) -> NDArray[np.uint64]:
    """Unsigned raw bit fields (n,) uint64 from payloads ``data`` (n, w) uint8.

    ``w`` must be at least ``layout.bytes_needed``.
    """
    n = data.shape[0]
    word = np.zeros(n, dtype=np.uint64)
    head = min(layout.span, 8)
    for k in range(head):
        col = data[:, layout.first_byte + k].astype(np.uint64)
        pos = 8 * (head - 1 - k) if layout.big_endian else 8 * k
        word |= col << np.uint64(pos)
    if layout.span <= 8:
        raw = word >> np.uint64(layout.shift)
    else:  # 9 bytes: only for long unaligned signals
        last = data[:, layout.first_byte + 8].astype(np.uint64)
        if layout.big_endian:
            raw = (word << np.uint64(8 - layout.shift)) | (last >> np.uint64(layout.shift))
        else:
            raw = (word >> np.uint64(layout.shift)) | (last << np.uint64(64 - layout.shift))
    if layout.length < 64:
        raw &= np.uint64((1 << layout.length) - 1)
    return raw


def physical_values(data: NDArray[np.uint8], layout: SignalLayout) -> NDArray[np.float64]:
    """Scaled values (n,) float64 [signal unit] of one signal in every row of ``data``."""
    raw = raw_values(data, layout)
    if layout.is_float:
        if layout.length == 32:
            value = raw.astype(np.uint32).view(np.float32).astype(np.float64)
        elif layout.length == 64:
            value = raw.view(np.float64).copy()
        else:
            raise ValueError(f"float signal of {layout.length} bits")
    elif layout.signed:
        if layout.length == 64:
            value = raw.view(np.int64).astype(np.float64)
        else:
            as_int = raw.astype(np.int64)
            half = np.int64(1 << (layout.length - 1))
            value = np.where(as_int >= half, as_int - 2 * half, as_int).astype(np.float64)
    else:
        value = raw.astype(np.float64)
    return value * layout.scale + layout.offset
