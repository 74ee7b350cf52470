"""Vectorised signal extraction equals cantools for every layout (endianness, sign, float)."""

from __future__ import annotations

import cantools
import numpy as np
import pytest

from adt.pipeline.can.signals import SignalLayout, physical_values

DBC = """VERSION ""
NS_ :
BS_:
BU_: N
BO_ 2147483905 LAYOUTS: 8 N
 SG_ LeU3 : 5|3@1+ (1,0) [0|7] "" N
 SG_ LeS13 : 11|13@1- (0.5,-3) [-2051|2044.5] "" N
 SG_ BeU12 : 31|12@0+ (0.25,1) [1|1024.75] "" N
 SG_ BeS9 : 34|9@0- (1,0) [-256|255] "" N
 SG_ LeU20 : 44|20@1+ (0.001,0) [0|1048.575] "" N
BO_ 2147483906 WIDE: 8 N
 SG_ LeU64 : 0|64@1+ (1,0) [0|1.8446744073709552e+19] "" N
BO_ 2147483907 BIGWIDE: 8 N
 SG_ BeS64 : 7|64@0- (1,0) [-9.2e18|9.2e18] "" N
BO_ 2147483908 FLOATS: 8 N
 SG_ F32 : 0|32@1- (1,0) [0|0] "" N
 SG_ F32BE : 39|32@0- (2,1) [0|0] "" N
BO_ 2147483909 FD: 64 N
 SG_ Unaligned60 : 3|60@1+ (1,0) [0|1.2e18] "" N
 SG_ BeUnaligned : 77|58@0+ (1,0) [0|2.9e17] "" N
 SG_ Tail : 500|12@1- (1,0) [-2048|2047] "" N
SIG_VALTYPE_ 2147483908 F32 : 1;
SIG_VALTYPE_ 2147483908 F32BE : 1;
"""


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_string(DBC, database_format="dbc", strict=False)


@pytest.mark.numerics
@pytest.mark.parametrize("name", ["LAYOUTS", "WIDE", "BIGWIDE", "FLOATS", "FD"])
def test_layouts_equal_cantools(db: cantools.database.can.Database, name: str) -> None:
    msg = db.get_message_by_name(name)
    rng = np.random.default_rng(5)
    data = rng.integers(0, 256, (400, msg.length), dtype=np.uint8)
    if name == "FLOATS":  # keep the floats finite: clear the exponent's top bit
        data[:, 3] &= 0x3F
        data[:, 4] &= 0xBF
    for sig in msg.signals:
        ours = physical_values(data, SignalLayout.from_signal(sig))
        ref = np.array(
            [msg.decode(bytes(row), decode_choices=False)[sig.name] for row in data], float
        )
        # exact: raw -> float64 (or the float's bits), times scale, plus offset, the same
        # IEEE operations as cantools'
        np.testing.assert_array_equal(ours, ref, err_msg=sig.name)


def test_bytes_needed() -> None:
    db = cantools.database.load_string(DBC, database_format="dbc", strict=False)
    layout = SignalLayout.from_signal(db.get_message_by_name("LAYOUTS").get_signal_by_name("BeU12"))
    assert (layout.first_byte, layout.bytes_needed) == (3, 5)
