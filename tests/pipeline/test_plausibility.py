"""The plausibility checks pass real drives and name the likely cause of each mapping or DBC
mistake a site can make (sign, factor, unit, axis)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from adt.pipeline.mcap.reader import read_mcap
from adt.pipeline.plausibility import check_recording, failures
from adt.pipeline.site import load_site
from adt.pipeline.source_signals import Series, SourceSignals

SITE = load_site("default")
PARAMS = SITE.vehicle_params()


def _check(src: SourceSignals) -> list[str]:
    w = src.signals["wheel_speed"].t
    return failures(check_recording(src, [(w[0], w[-1])], PARAMS.kinematic(), PARAMS.phi_max,
                                    src.lever_arm or (0.0, 0.0), src.origin))


def _with(src: SourceSignals, **change: Callable[[np.ndarray], np.ndarray]) -> SourceSignals:
    sig = dict(src.signals)
    for q, f in change.items():
        sig[q] = Series(sig[q].t, f(sig[q].values))
    return dataclasses.replace(src, signals=sig)


@pytest.fixture(scope="module", params=["haul.mcap", "test.mcap"])
def source(request: pytest.FixtureRequest, sim_files: dict[str, Path]) -> SourceSignals:
    return read_mcap(sim_files[request.param], SITE)


def test_real_drives_pass(source: SourceSignals) -> None:
    assert _check(source) == []


@pytest.mark.parametrize(("change", "expect"), [
    ({"wheel_speed": lambda v: 10 * v}, "wheel speed is 10x the GNSS speed"),
    ({"wheel_speed": lambda v: 1.15 * v}, "wheel speed is 1.15x"),
    ({"wheel_speed": lambda v: -v}, "wheel speed runs backwards"),
    ({"yaw_rate": lambda v: -v}, "disagree in sign"),
    ({"yaw_rate": np.degrees}, "check the gyro's unit"),
    ({"articulation": lambda v: -v}, "check the articulation's sign convention"),
    ({"articulation": lambda v: 0.5 * v}, "check the articulation's factor and unit"),
    ({"heading": lambda v: np.sin(v / 2)}, "yaw angle"),
    ({"heading": lambda v: np.pi / 2 - v}, "compass vs ENU"),
    ({"vel_north": lambda v: -v}, "GNSS velocity north is -1x"),
    ({"latitude": lambda v: v + 180.0}, "latitude reaches"),
])
def test_mistakes_are_flagged_with_their_cause(
    sim_files: dict[str, Path], change: dict[str, Callable[[np.ndarray], np.ndarray]],
    expect: str,
) -> None:
    src = read_mcap(sim_files["haul.mcap"], SITE)
    found = _check(_with(src, **change))
    assert any(expect in line for line in found), found


def test_swapped_velocity_axes_are_flagged(sim_files: dict[str, Path]) -> None:
    src = read_mcap(sim_files["haul.mcap"], SITE)
    sig = dict(src.signals)
    sig["vel_east"], sig["vel_north"] = src.signals["vel_north"], src.signals["vel_east"]
    found = _check(dataclasses.replace(src, signals=sig))
    assert any("axes are swapped" in line for line in found), found


@pytest.mark.parametrize(("origin", "lever"), [((95.0, 500.0, 0.0), (0.0, 0.0)),
                                               (None, (1e12, 0.0)), (None, (float("nan"), 0.0))])
def test_bad_origin_or_lever_arm_is_flagged(
    sim_files: dict[str, Path], origin: tuple[float, float, float] | None,
    lever: tuple[float, float],
) -> None:
    src = read_mcap(sim_files["haul.mcap"], SITE)
    checks = check_recording(src, [], PARAMS.kinematic(), PARAMS.phi_max, lever, origin)
    assert len(failures(checks)) == 1
