"""Accuracy against /truth/state on simulated drives (default sensor noise), both sides.

Targets: alpha RMSE <= 0.5 deg after smoothing, phi <= 0.2 deg, vx <= 0.05 m/s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from adt.pipeline.ingestion import read_source
from adt.pipeline.site import load_site
from adt.pipeline.state_estimation import estimate
from adt.simulator.recording import Recording
from adt.vehicle.params import KinematicParams

SITE = load_site()


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return math.sqrt(float(np.mean((a - b) ** 2)))


@pytest.mark.parametrize("name", ["haul", "test"])
@pytest.mark.parametrize("side", ["mcap", "blf"])
def test_accuracy_targets(
    name: str, side: str, sim_files: dict[str, Path], haul_recording: Recording,
    test_recording: Recording,
) -> None:
    rec = haul_recording if name == "haul" else test_recording
    src = read_source(str(sim_files[f"{name}.{side}"]), SITE, None)
    cols, rep = estimate(src, SITE, KinematicParams())
    assert rep.segments == 1
    truth = rec.truth
    t_rel = cols["t"] - 1_767_225_600.0  # simulated recordings start at this epoch
    assert t_rel[0] >= 0
    tt = truth.t

    def true(name_: str) -> np.ndarray:
        return np.interp(t_rel, tt, truth.fields[name_])

    assert _rmse(cols["alpha"], true("alpha")) <= math.radians(0.5)
    assert _rmse(cols["phi"], true("phi")) <= math.radians(0.2)
    assert _rmse(cols["vx"], true("vx")) <= 0.05
    if side == "mcap":  # truth columns come from the file's /truth/state
        np.testing.assert_allclose(cols["truth_alpha"], true("alpha"), atol=1e-6)
        np.testing.assert_allclose(cols["truth_vy"], true("vy"), atol=1e-6)
    # the reported standard deviation is of the right size
    err = np.abs(cols["alpha"] - true("alpha"))
    assert 0.3 < float(np.mean(err)) / float(np.mean(cols["alpha_std"])) < 3.0
