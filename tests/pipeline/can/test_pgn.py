"""PGN from 29-bit IDs: PDU1 drops the destination address, PDU2 keeps the group extension."""

from __future__ import annotations

import numpy as np

from adt.pipeline.can import pgn_of, pgns_of
from adt.pipeline.can.pgn import with_source_address


def test_pdu2_keeps_ps() -> None:
    assert pgn_of(0x18FEF100) == 0xFEF1
    assert pgn_of(0x18FEF117) == 0xFEF1
    assert pgn_of(0x0CF00400) == 0xF004


def test_pdu1_drops_destination() -> None:
    assert pgn_of(0x0C000003) == 0x0000
    assert pgn_of(0x0C000F03) == 0x0000
    assert pgn_of(0x18EAFF00) == 0xEA00


def test_data_page_bits() -> None:
    assert pgn_of(0x19FEF100) == 0x1FEF1
    assert pgn_of(0x1BFEF100) == 0x3FEF1


def test_vectorised_matches_scalar() -> None:
    ids = np.random.default_rng(1).integers(0, 1 << 29, 5000, dtype=np.uint32)
    assert pgns_of(ids).tolist() == [pgn_of(int(i)) for i in ids]


def test_with_source_address() -> None:
    assert with_source_address(0x18FEF100, 0x17) == 0x18FEF117
