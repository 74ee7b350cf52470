"""Every bad-input case gets a one-line reason that names the file and the place."""

from __future__ import annotations

from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from adt.errors import InputFileError, SignalMissingError
from adt.pipeline.can import decode_can_log, read_can_file
from adt.simulator.can_writer import write_can_log

ASC_HEAD = (
    "date Thu Jan 01 00:00:00.000 2026\nbase hex  timestamps absolute\n"
    "internal events logged\nBegin Triggerblock Thu Jan 01 00:00:00.000 2026\n"
    "   0.000000 Start of measurement\n"
)
ASC_LINE = "   {t:.6f} 1  18FEF100x       Rx   d 8 {data}\n"
GOOD = "FF 00 05 FF FF FF FF FF"


def _asc(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "bad.asc"
    path.write_text(ASC_HEAD + body + "End TriggerBlock\n")
    return path


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc", ".csv"])
def test_empty_file(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(InputFileError, match=r"empty\.\w+: file is empty"):
        read_can_file(path)


def test_header_only_has_no_frames(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="no CAN frames"):
        read_can_file(_asc(tmp_path, ""))


def test_asc_garbage_line_is_skipped_with_a_warning(tmp_path: Path) -> None:
    body = (ASC_LINE.format(t=0.1, data=GOOD) + "this is not an ASC line\n"
            + ASC_LINE.format(t=0.2, data=GOOD))
    warnings: list[str] = []
    frames = read_can_file(_asc(tmp_path, body), warnings=warnings)
    assert frames.timestamp.tolist() == [0.1, 0.2]
    assert warnings == ["1 unparsable line(s) skipped (line 7: unrecognised ASC line "
                        "'this is not an ASC line'); frames before and after kept"]


def test_asc_bad_hex_is_skipped_with_a_warning(tmp_path: Path) -> None:
    body = (ASC_LINE.format(t=0.1, data=GOOD)
            + ASC_LINE.format(t=0.2, data="FF 00 ZZ FF FF FF FF FF")
            + ASC_LINE.format(t=0.3, data=GOOD))
    warnings: list[str] = []
    frames = read_can_file(_asc(tmp_path, body), warnings=warnings)
    assert frames.timestamp.tolist() == [0.1, 0.3]
    assert warnings == ["1 unparsable line(s) skipped (line 7: a CAN frame line with its data "
                        "bytes cut or malformed); frames before and after kept"]


def test_candump_line_that_does_not_parse(tmp_path: Path) -> None:
    path = tmp_path / "bad.log"
    path.write_text("(0.000000) can0 18FEF100#FF0005FFFFFFFFFF\n(0.010000) can0 garbage\n")
    with pytest.raises(InputFileError, match=r"bad\.log \(line 2\): cannot parse"):
        read_can_file(path)


def test_candump_bad_hex(tmp_path: Path) -> None:
    path = tmp_path / "hex.log"
    path.write_text("(0.000000) can0 18FEF100#FF0005FFFFFFFFFF\n(0.01) can0 18FEF100#FF00QQ\n")
    with pytest.raises(InputFileError, match=r"\(line 2\)"):
        read_can_file(path)


def test_unsupported_suffix(tmp_path: Path) -> None:
    path = tmp_path / "x.mf4"
    path.write_bytes(b"1")
    with pytest.raises(InputFileError, match="unsupported CAN log type"):
        read_can_file(path)


def test_time_goes_backwards(tmp_path: Path) -> None:
    path = tmp_path / "back.log"
    path.write_text(
        "(1.000000) can0 18FEF100#FF0005FFFFFFFFFF\n(1.010000) can0 18FEF100#FF0005FFFFFFFFFF\n"
        "(1.005000) can0 18FEF100#FF0005FFFFFFFFFF\n"
    )
    with pytest.raises(InputFileError, match=r"back\.log \(frame 2\): time goes backwards"):
        read_can_file(path)


def test_short_dlc_counted_with_first_index(tmp_path: Path) -> None:
    body = "".join(ASC_LINE.format(t=0.01 * k, data=GOOD) for k in range(1, 4))
    body += "   0.040000 1  18FEF100x       Rx   d 2 FF 00\n"
    body += ASC_LINE.format(t=0.05, data=GOOD)
    from adt.pipeline.can import decode_can_log_report

    report = decode_can_log_report(_asc(tmp_path, body), None, ["WheelBasedVehicleSpeed"])
    assert report.quality.frames_malformed == 1
    assert report.quality.first_malformed_frame == 3
    assert len(report.signals["WheelBasedVehicleSpeed"]) == 4


def test_unknown_ids_are_counted_not_fatal(tmp_path: Path) -> None:
    body = ASC_LINE.format(t=0.01, data=GOOD) + "   0.020000 1  18FF7777x       Rx   d 1 00\n"
    from adt.pipeline.can import decode_can_log_report

    report = decode_can_log_report(_asc(tmp_path, body), None, ["WheelBasedVehicleSpeed"])
    assert report.quality.frames_unknown == 1
    assert report.quality.unknown_ids == {"0x18FF7777": 1}


def test_required_signal_missing(tmp_path: Path) -> None:
    path = _asc(tmp_path, ASC_LINE.format(t=0.01, data=GOOD))
    with pytest.raises(
        SignalMissingError, match=r"bad\.asc: 1 of the site's signals cannot be read: "
        r"'VDC2.YawRate' \(yaw_rate\): no frame of VDC2 \(PGN 0x0F009\) in the file$"
    ):
        decode_can_log(path, None, {"speed": "WheelBasedVehicleSpeed", "yaw_rate": "YawRate"})


def test_nan_after_decoding(tmp_path: Path) -> None:
    db = cantools.database.load_string(
        'VERSION ""\nBU_: N\nBO_ 2566844672 F: 8 N\n SG_ V : 0|32@1- (1,0) [0|0] "" N\n'
        "SIG_VALTYPE_ 2566844672 V : 1;\n",
        database_format="dbc",
        strict=False,
    )
    path = tmp_path / "nan.log"
    nan = np.array([np.nan], np.float32).tobytes().hex().upper()
    one = np.array([1.0], np.float32).tobytes().hex().upper()
    path.write_text(
        f"(0.0) can0 18FEF100#{one}00000000\n(0.1) can0 18FEF100#{one}00000000\n"
        f"(0.2) can0 18FEF100#{nan}00000000\n"
    )
    with pytest.raises(InputFileError, match=r"nan\.log \(frame 2\): signal V decodes to NaN"):
        decode_can_log(path, db, ["V"])


def test_inputs_are_not_changed(tmp_path: Path) -> None:
    path = tmp_path / "ro.asc"
    writer = can.ASCWriter(path)
    writer.on_message_received(can.Message(timestamp=1.0, arbitration_id=0x18FEF100, data=bytes(8)))
    writer.stop()
    path.chmod(0o444)
    before = path.read_bytes()
    read_can_file(path)
    assert path.read_bytes() == before


def test_writer_then_truncated_text_line(tmp_path: Path) -> None:
    from dataclasses import dataclass

    @dataclass
    class S:
        topic: str
        t: np.ndarray
        fields: dict

    t = np.arange(0, 0.1, 0.02)
    path = tmp_path / "cut.csv"
    write_can_log(path, [S("/wheel_speed", t, {"speed": np.ones_like(t)})])
    text = path.read_text().splitlines()
    path.write_text("\n".join([*text[:-1], text[-1][:12]]) + "\n")
    with pytest.raises(InputFileError, match=rf"cut\.csv \(line {len(text)}\): cannot parse"):
        read_can_file(path)
