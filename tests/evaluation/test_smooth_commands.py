"""The gray-box MPC's articulation-rate command is smooth and its closed loop does not amplify
rounding (docs/decisions/0013-active-set-qp.md).

With Table I's rate weight on omega_d (R = 1) the exact plans flipped omega_d's sign from one
call to the next (rms change 0.18 rad/s per call against the kinematic MPC's 0.04), and a
change of 1e-7 in a 1e-6 weight moved a lap's max error by 11 %; ``MpcSettings``'s default
(10) removes both. A model trained on 300 s of simulated haul-road, 90 s of its closed loop.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from adt.controller.settings import MpcSettings
from adt.evaluation.comparison import evaluate
from adt.evaluation.settings import ClosedLoopSettings
from adt.gp_training.settings import GpSettings
from adt.gp_training.train import train_model
from adt.pipeline.dataset import load_dataset
from adt.pipeline.ingestion import ingest
from adt.pipeline.site import load_site
from adt.sideslip import SideslipRuntime
from adt.simulator.mcap_writer import write_recording_mcap
from adt.simulator.recording import simulate_drive
from adt.tracks.files import load_track
from adt.vehicle.params import VehicleParams

SECONDS = 90.0


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> SideslipRuntime:
    root = tmp_path_factory.mktemp("smooth")
    path = root / "haul-road.mcap"
    write_recording_mcap(simulate_drive(load_track("haul-road", seed=0, length=1750.0), 300.0,
                                        seed=0), path)
    res = ingest([str(path)], load_site("default"), datasets_root=root / "datasets")
    assert res.dataset is not None
    return train_model([load_dataset(Path(res.dataset))], GpSettings()).kernel.runtime()


def _run(model: SideslipRuntime | None, controller: str,
         settings: MpcSettings) -> tuple[np.ndarray, float, float]:
    res = evaluate(load_track("haul-road"), [controller], sideslip_model=model,
                   settings=settings, plant_params=VehicleParams(),
                   closed_loop=ClosedLoopSettings(duration=SECONDS))
    m = res.metrics[controller]
    assert m.completed and m.infeasible_steps == 0
    return np.asarray(res.logs[controller].u)[:, 1], m.lat_err_max_m, m.lat_err_mean_m


def _rms_change(omega_d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.diff(omega_d) ** 2)))


def test_the_gray_box_steers_as_smoothly_as_the_kinematic_mpc(model: SideslipRuntime
                                                             ) -> None:
    gray = _rms_change(_run(model, "graybox", MpcSettings())[0])
    kin = _rms_change(_run(None, "kinematic", MpcSettings())[0])
    assert gray <= 2.0 * kin, f"omega_d rms change per call {gray:.3f} against {kin:.3f} rad/s"


def test_a_rounding_sized_change_stays_rounding_sized(model: SideslipRuntime) -> None:
    base = MpcSettings()
    nudged = MpcSettings(state_regularisation=base.state_regularisation * (1 + 1e-7))
    u0, max0, mean0 = _run(model, "graybox", base)
    u1, max1, mean1 = _run(model, "graybox", nudged)
    assert abs(max1 - max0) <= 1e-6 * max0 and abs(mean1 - mean0) <= 1e-6 * mean0
    assert np.abs(u1 - u0).max() <= 1e-6
