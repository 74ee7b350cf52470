"""The closed-loop evaluation workflow behind ``adt evaluate``: it writes the report (and the
MCAP) of its run, and leaves no half run when a file cannot be written."""

from __future__ import annotations

from pathlib import Path

import pytest

from adt.controller.settings import MpcSettings
from adt.errors import ConfigError
from adt.evaluation.settings import ClosedLoopSettings
from adt.tracks.files import load_track
from adt.vehicle.params import VehicleParams
from adt.workflows.evaluation_run import EvaluationRequest, run_evaluation


def _request(tmp_path: Path, mcap: Path | None = None) -> EvaluationRequest:
    return EvaluationRequest(
        track=load_track("haul-road"), controllers=("kinematic",),
        plant_params=VehicleParams(), feedback="truth", mpc=MpcSettings(),
        closed_loop=ClosedLoopSettings(duration=3.0), report_dir=tmp_path / "report",
        site="default", mcap=mcap)


def test_a_run_writes_its_report_and_mcap(tmp_path: Path) -> None:
    lines: list[str] = []
    outcome = run_evaluation(_request(tmp_path, tmp_path / "run.mcap"), progress=lines.append)
    assert outcome.report == tmp_path / "report" and (outcome.report / "metrics.json").is_file()
    assert (tmp_path / "run.mcap").stat().st_size > 0
    assert list(outcome.result.metrics) == ["kinematic"] and lines
    assert outcome.wall_s > 0.0 and outcome.registration is None
    assert outcome.adaptation() == {}


def test_an_mcap_that_cannot_be_written_removes_the_report(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="cannot write the MCAP"):
        run_evaluation(_request(tmp_path, blocker / "run.mcap"))
    assert not (tmp_path / "report").exists()
