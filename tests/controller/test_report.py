"""The report folder: atomic, valid JSON, and never deletes what it did not write."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from adt.controller.evaluate import evaluate
from adt.controller.report import write_report
from adt.controller.settings import ClosedLoopSettings
from adt.errors import ConfigError
from adt.vehicle.tracks import load_track


@pytest.fixture(scope="module")
def result():  # type: ignore[no-untyped-def]
    return evaluate(load_track("haul-road"), ["kinematic"],
                    closed_loop=ClosedLoopSettings(duration=6.0))


def test_report_is_valid_json_and_replaces_an_old_report(result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "report"
    write_report(result, out)
    data = json.loads((out / "metrics.json").read_text())  # strict JSON: no NaN
    assert "kinematic" in data["controllers"]
    (out / "lateral_error.png").unlink()
    write_report(result, out)  # an older adt report is replaced whole
    assert (out / "lateral_error.png").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no leftovers


def test_report_refuses_a_folder_with_other_files(result, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not empty"):
        write_report(result, out)
    assert (out / "notes.txt").read_text() == "keep me"
