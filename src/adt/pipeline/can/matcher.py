"""Match frames to DBC messages: by PGN for 29-bit (J1939) IDs, exactly for 11-bit IDs.

cantools looks messages up by their exact frame ID, source address included; a J1939 bus
carries the same parameter group from other source addresses (and, for PDU1 groups, to
other destinations), so 29-bit IDs are matched on the PGN instead. Two DBC messages with
the same PGN (different source addresses) fall back to exact-ID matching for that PGN.
"""

from __future__ import annotations

import cantools.database
import numpy as np
from cantools.database.can import Message
from numpy.typing import NDArray

from adt.pipeline.can.frames import CanFrames
from adt.pipeline.can.pgn import pgn_of, pgns_of

UNKNOWN = -1
"""Message index of a data frame the DBC lacks."""
NOT_DATA = -2
"""Message index of an error or remote frame (never decoded)."""
_AMBIGUOUS = -3
_PGN_SPACE = 1 << 18
_STD_SPACE = 1 << 11


class MessageMatcher:
    """Index of a DBC's messages by PGN (29-bit) and by ID (11-bit)."""

    def __init__(self, db: cantools.database.can.Database) -> None:
        self.messages: list[Message] = list(db.messages)
        self._pgn_lut = np.full(_PGN_SPACE, UNKNOWN, dtype=np.int32)
        self._std_lut = np.full(_STD_SPACE, UNKNOWN, dtype=np.int32)
        self._exact: dict[int, int] = {}
        for k, msg in enumerate(self.messages):
            if msg.is_extended_frame:
                self._exact[msg.frame_id] = k
                pgn = pgn_of(msg.frame_id)
                self._pgn_lut[pgn] = k if self._pgn_lut[pgn] == UNKNOWN else _AMBIGUOUS
            elif msg.frame_id < _STD_SPACE:
                self._std_lut[msg.frame_id] = k
        self._lengths = np.array([m.length for m in self.messages] + [0], dtype=np.int32)

    def message_length(self, index: NDArray[np.int32]) -> NDArray[np.int32]:
        """Bytes each matched message needs (0 for negative indices)."""
        return self._lengths[np.where(index >= 0, index, len(self.messages))]

    def match(self, frames: CanFrames) -> NDArray[np.int32]:
        """Message index (n,) int32 per frame; :data:`UNKNOWN` or :data:`NOT_DATA` otherwise."""
        ids = frames.arbitration_id
        out = np.full(len(frames), UNKNOWN, dtype=np.int32)
        ext = frames.is_extended
        out[ext] = self._pgn_lut[pgns_of(ids[ext])]
        std = ~ext
        out[std] = self._std_lut[ids[std] & np.uint32(_STD_SPACE - 1)]
        out[std & (ids >= _STD_SPACE)] = UNKNOWN
        ambiguous = np.flatnonzero(out == _AMBIGUOUS)
        if ambiguous.shape[0]:
            uniq, inverse = np.unique(ids[ambiguous], return_inverse=True)
            resolved = np.array([self._exact.get(int(i), UNKNOWN) for i in uniq], np.int32)
            out[ambiguous] = resolved[inverse]
        out[frames.is_error | frames.is_remote] = NOT_DATA
        return out

    def reference_frame_id(self, can_id: int, is_extended: bool) -> int | None:
        """The DBC frame ID one frame decodes as (per-frame, for reference decoding)."""
        if not is_extended:
            k = int(self._std_lut[can_id]) if can_id < _STD_SPACE else UNKNOWN
        else:
            k = int(self._pgn_lut[pgn_of(can_id)])
            if k == _AMBIGUOUS:
                k = self._exact.get(can_id, UNKNOWN)
        return None if k < 0 else int(self.messages[k].frame_id)
