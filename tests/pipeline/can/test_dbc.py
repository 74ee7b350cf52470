"""The shipped DBC matches the contract in docs/interfaces.md and round-trips."""

from __future__ import annotations

import numpy as np
import pytest

from adt.pipeline.can import default_dbc_path, load_dbc

# message, id, [(signal, start, length, signed, scale, offset)]
CONTRACT = [
    ("CCVS1", 0x18FEF100, [("WheelBasedVehicleSpeed", 8, 16, False, 1 / 256, 0)]),
    ("VDC2", 0x18F0090B, [("YawRate", 24, 16, False, 1 / 8192, -3.92)]),
    (
        "VP",
        0x18FEF31C,
        [("Latitude", 0, 32, False, 1e-7, -210), ("Longitude", 32, 32, False, 1e-7, -210)],
    ),
    (
        "ADT_ARTIC",
        0x18FF1027,
        [("ArticulationAngle", 0, 16, True, 0.01, 0), ("ArticulationRate", 16, 16, True, 0.01, 0)],
    ),
    ("ADT_GNSS_HDG", 0x18FF111C, [("Heading", 0, 16, False, 0.01, 0)]),
    (
        "ADT_GNSS_VEL",
        0x18FF121C,
        [("VelEast", 0, 16, True, 0.001, 0), ("VelNorth", 16, 16, True, 0.001, 0)],
    ),
]
BACKGROUND = {
    "EEC1": 0x0CF00400,
    "ETC2": 0x18F00503,
    "ET1": 0x18FEEE00,
    "LFE1": 0x18FEF200,
    "AMB": 0x18FEF500,
    "EBC1": 0x18F0010B,
}


def test_shipped_dbc_exists() -> None:
    assert default_dbc_path().is_file()


@pytest.mark.parametrize(("name", "frame_id", "signals"), CONTRACT)
def test_contract_messages(name: str, frame_id: int, signals: list[tuple]) -> None:
    msg = load_dbc().get_message_by_name(name)
    assert msg.frame_id == frame_id
    assert msg.is_extended_frame
    assert msg.length == 8
    assert [s.name for s in msg.signals] == [s[0] for s in signals]
    for sig_name, start, length, signed, scale, offset in signals:
        sig = msg.get_signal_by_name(sig_name)
        assert (sig.start, sig.length, sig.is_signed) == (start, length, signed)
        assert sig.byte_order == "little_endian"
        # exact: the DBC's decimal text and the literal here (or 1 / 2^k) round to one double
        assert sig.scale == scale
        assert sig.offset == offset


def test_background_messages() -> None:
    db = load_dbc()
    for name, frame_id in BACKGROUND.items():
        assert db.get_message_by_name(name).frame_id == frame_id


def test_every_message_round_trips() -> None:
    db = load_dbc()
    rng = np.random.default_rng(0)
    for msg in db.messages:
        for _ in range(20):
            values = {}
            for sig in msg.signals:
                lo, hi = sig.minimum, sig.maximum
                raw = int(rng.integers(0, 1 << sig.length)) - (
                    1 << (sig.length - 1) if sig.is_signed else 0
                )
                values[sig.name] = min(max(raw * sig.scale + sig.offset, lo), hi)
            data = msg.encode(values, padding=True)
            back = msg.decode(data, decode_choices=False)
            for key, value in values.items():
                assert back[key] == pytest.approx(value, abs=msg.get_signal_by_name(key).scale)
