"""Vectorised decoding equals cantools decode_message per frame, matched by PGN."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from adt.errors import ConfigError
from adt.pipeline.can import (
    MessageMatcher,
    decode_all_signals,
    decode_frames,
    decode_frames_report,
    load_dbc,
    read_can_file,
)
from adt.pipeline.can.frames import frames_from_messages


@pytest.mark.numerics
def test_every_frame_equals_cantools(mixed_blf: Path) -> None:
    db = load_dbc()
    frames = read_can_file(mixed_blf)
    result = decode_all_signals(frames, db)
    matcher = MessageMatcher(db)
    expected: dict[str, list[float]] = {}
    positions: dict[str, list[int]] = {}
    source_addresses = set()
    for i in range(len(frames)):
        can_id = int(frames.arbitration_id[i])
        frame_id = matcher.reference_frame_id(can_id, bool(frames.is_extended[i]))
        if frame_id is None:
            continue
        source_addresses.add(can_id & 0xFF)
        payload = bytes(frames.data[i, : frames.length[i]])
        msg = db.get_message_by_frame_id(frame_id)
        for name, value in db.decode_message(frame_id, payload, decode_choices=False).items():
            expected.setdefault(f"{msg.name}.{name}", []).append(float(value))
            positions.setdefault(f"{msg.name}.{name}", []).append(i)
    assert len(source_addresses) >= 6
    assert set(expected) == set(result.signals)
    assert len(result.quality.messages) == len(db.messages)
    for key, series in result.signals.items():
        # exact: raw -> float64, times scale, plus offset, the same IEEE operations as cantools'
        np.testing.assert_array_equal(series.values, expected[key], err_msg=key)
        assert series.frame_index.tolist() == positions[key]
        np.testing.assert_array_equal(series.t, frames.timestamp[positions[key]])
    q = result.quality
    assert q.frames_unknown > 0 and q.frames_malformed == 0
    assert q.frames_read == q.frames_decoded + q.frames_unknown + q.error_frames + q.remote_frames
    assert q.signal_rates_hz["CCVS1.WheelBasedVehicleSpeed"] == pytest.approx(50.0, rel=1e-3)
    assert q.signal_rates_hz["VDC2.YawRate"] == pytest.approx(100.0, rel=1e-3)


def _frames(rows: list[tuple[int, bytes]]) -> object:
    import can

    return frames_from_messages(
        can.Message(timestamp=float(k), arbitration_id=i, data=d) for k, (i, d) in enumerate(rows)
    )


def test_pgn_match_any_source_and_destination() -> None:
    frames = _frames(
        [
            (
                0x18FEF117,
                bytes([0xFF, 0x00, 0x05, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]),
            ),  # CCVS1 from 0x17
            (0x14FEF1A0, bytes([0xFF, 0x00, 0x06, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])),  # priority 5
            (0x0C000F05, bytes([0xFC, 0x40, 0x1F, 0x7D, 0xFF, 0xFF, 0xFF, 0xFF])),  # TSC1 to 0x0F
        ]
    )
    got = decode_frames(frames, None, ["WheelBasedVehicleSpeed", "TSC1.EngineRequestedSpeed"])
    assert got["WheelBasedVehicleSpeed"].values.tolist() == [5.0, 6.0]
    assert got["TSC1.EngineRequestedSpeed"].values.tolist() == [0x1F40 * 0.125]


def test_short_frames_are_malformed_and_unknown_counted() -> None:
    full = bytes([0xFF, 0x00, 0x05, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])
    frames = _frames(
        [(0x18FEF100, full), (0x18FF9999, full), (0x18FEF100, full[:3]), (0x18FEF100, full)]
    )
    report = decode_frames_report(frames, None, ["WheelBasedVehicleSpeed"])
    q = report.quality
    assert (q.frames_decoded, q.frames_unknown, q.frames_malformed) == (2, 1, 1)
    assert q.first_malformed_frame == 2
    assert q.unknown_ids == {"0x18FF9999": 1}
    assert report.signals["WheelBasedVehicleSpeed"].frame_index.tolist() == [0, 3]


def test_unknown_or_ambiguous_names_refused() -> None:
    frames = _frames([])
    with pytest.raises(ConfigError, match="not in the shipped DBC"):
        decode_frames(frames, None, ["NoSuchSignal"])
    db = cantools.database.load_string(
        'VERSION ""\nBU_: N\nBO_ 2566844672 A: 8 N\n SG_ X : 0|8@1+ (1,0) [0|255] "" N\n'
        'BO_ 2566844673 B: 8 N\n SG_ X : 0|8@1+ (1,0) [0|255] "" N\n',
        database_format="dbc",
    )
    with pytest.raises(ConfigError, match="ambiguous"):
        decode_frames(frames, db, ["X"])


def test_same_pgn_two_sources_in_dbc_matches_exactly() -> None:
    db = cantools.database.load_string(
        'VERSION ""\nBU_: N\nBO_ 2566844672 A: 8 N\n SG_ X : 0|8@1+ (1,0) [0|255] "" N\n'
        'BO_ 2566844673 B: 8 N\n SG_ Y : 0|8@1+ (2,0) [0|510] "" N\n',
        database_format="dbc",
    )
    frames = _frames(
        [(0x18FEF100, bytes(8)), (0x18FEF101, bytes([3] + [0] * 7)), (0x18FEF102, bytes(8))]
    )
    report = decode_frames_report(frames, db, ["X", "Y"])
    assert report.signals["Y"].values.tolist() == [6.0]
    assert report.quality.frames_unknown == 1


def test_multiplexed_signal_refused() -> None:
    db = cantools.database.load_string(
        'VERSION ""\nBU_: N\nBO_ 2566844672 M: 8 N\n SG_ Mux M : 0|8@1+ (1,0) [0|255] "" N\n'
        ' SG_ A m0 : 8|8@1+ (1,0) [0|255] "" N\n',
        database_format="dbc",
    )
    with pytest.raises(ConfigError, match="multiplexed"):
        decode_frames(_frames([]), db, ["A"])
