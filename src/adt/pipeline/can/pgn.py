"""J1939 parameter group numbers (PGN) from 29-bit identifiers.

A 29-bit J1939 identifier is ``priority (3) | EDP (1) | DP (1) | PF (8) | PS (8) | SA (8)``.
The PGN is the 18 bits ``EDP DP PF PS`` when PF >= 240 (PDU2, PS is a group extension) and
``EDP DP PF 00`` when PF < 240 (PDU1, PS is the destination address, not part of the PGN).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

PDU2_THRESHOLD = 240
"""PDU format (PF) values at or above this are PDU2 (broadcast, PS = group extension)."""


def pgn_of(can_id: int) -> int:
    """Return the PGN of one 29-bit identifier (priority and source address removed)."""
    pgn = (can_id >> 8) & 0x3FFFF
    if ((pgn >> 8) & 0xFF) < PDU2_THRESHOLD:
        pgn &= 0x3FF00
    return pgn


def pgns_of(can_ids: ArrayLike) -> NDArray[np.uint32]:
    """Vectorised :func:`pgn_of`: ``can_ids`` (n,) uint32 29-bit IDs -> PGNs (n,) uint32."""
    ids = np.asarray(can_ids, dtype=np.uint32)
    pgn = (ids >> np.uint32(8)) & np.uint32(0x3FFFF)
    pdu1 = ((pgn >> np.uint32(8)) & np.uint32(0xFF)) < PDU2_THRESHOLD
    return np.where(pdu1, pgn & np.uint32(0x3FF00), pgn).astype(np.uint32)


def source_address(can_id: int) -> int:
    """Return the source address (low 8 bits) of a 29-bit identifier."""
    return can_id & 0xFF


def with_source_address(can_id: int, sa: int) -> int:
    """Return ``can_id`` with its source address replaced by ``sa`` (0..255)."""
    if not 0 <= sa <= 0xFF:
        raise ValueError(f"source address must be 0..255, got {sa}")
    return (can_id & ~0xFF) | sa
