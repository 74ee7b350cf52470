"""Short closed loops on the dynamic truck with each model, and the fault counts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from adt.controller.mpc import LtvMpc, make_model
from adt.controller.settings import MpcSettings
from adt.errors import ConfigError
from adt.evaluation.closed_loop import TruthFeedback, run_closed_loop
from adt.evaluation.comparison import evaluate
from adt.evaluation.metrics import compute_metrics
from adt.evaluation.report import write_report
from adt.evaluation.settings import ClosedLoopSettings
from adt.tracks.track import Track
from adt.vehicle.params import VehicleParams
from adt.vehicle.truck import DynamicTruck

VP = VehicleParams()


def test_each_model_completes_a_short_route(s_track: Track, analytic_sideslip: object,
                                            tmp_path: Path) -> None:
    result = evaluate(s_track, sideslip_model=analytic_sideslip)  # type: ignore[arg-type]
    assert list(result.metrics) == ["kinematic", "kinematic-slip", "graybox"]
    for name, m in result.metrics.items():
        assert m.completed, name
        assert m.distance_m > 0.95 * s_track.length
        assert m.lat_err_max_m < 1.5, name
        assert m.fallback_steps == 0, name
        assert m.constraint_violations == 0, name
        assert m.solve_ms_median > 0
    out = write_report(result, tmp_path / "report", s_track)
    for f in ("metrics.json", "timeseries.json", "summary.md", "lateral_error.png",
              "lateral_error_box.png", "paths.png"):
        assert (out / f).is_file(), f
    data = json.loads((out / "metrics.json").read_text())
    assert set(data["controllers"]["graybox"]) >= {
        "lat_err_max_m", "lat_err_mean_m", "lat_err_rms_m", "solve_ms_median",
        "solve_ms_p99", "infeasible_steps"}


def test_graybox_needs_a_model_and_names_are_checked(s_track: Track) -> None:
    with pytest.raises(ConfigError):
        evaluate(s_track, controllers=["graybox"])
    with pytest.raises(ConfigError):
        evaluate(s_track, controllers=["pid"])


class _FlakyFeedback(TruthFeedback):
    """The truth, but NaN at every 7th MPC call."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def estimate(self) -> tuple[np.ndarray, float]:
        self.calls += 1
        x, a = super().estimate()
        if self.calls % 7 == 0:
            x = x.copy()
            x[2] = np.nan
        return x, a


def test_faults_are_counted_and_never_end_the_run(straight_track: Track,
                                                  narrow_sideslip: object) -> None:
    # OSQP stopped after 10 iterations (the cold start's too) cannot report 'solved', and no
    # iterate meets the tolerances themselves (factor 1): every call at the cap uses the
    # shifted plan
    st = MpcSettings(osqp_max_iter=10, cold_iteration_cap=10, cap_residual_factor=1.0)
    mpc = LtvMpc(VP.kinematic(), make_model("graybox", st, narrow_sideslip), st)  # type: ignore[arg-type]
    cl = ClosedLoopSettings(duration=9.0)
    fb = _FlakyFeedback()
    log = run_closed_loop(straight_track, mpc, DynamicTruck(VP), cl, fb)
    m = compute_metrics(log, st)
    assert m.mpc_steps == 30
    assert m.nan_state_steps == 30 // 7
    assert m.capped_steps == m.capped_shifted_plan_steps == 30 - 30 // 7
    assert m.capped_last_iterate_steps == 0 and m.infeasible_steps == 0
    assert m.qp_iterations_max == 10
    assert m.fallback_steps == 30
    assert m.out_of_domain_steps == 30 - 30 // 7  # every query is outside the tiny box
    assert m.completed
    # the safe command ramps the speed down and holds the articulation
    u = np.asarray(log.u)
    nan_calls = np.flatnonzero(log.nan_state)
    assert np.all(u[nan_calls, 1] == 0.0)


def test_kinematic_slip_fix_beats_the_literal_constant_hold(reverse_track: Track) -> None:
    """Holding the measured alpha constant over the horizon oscillates at 5 m/s; the
    decaying hold (the default) does not (see adt.controller.models)."""
    cl = ClosedLoopSettings()
    res = {}
    for hold in ("constant", "decay"):
        st = MpcSettings(slip_hold=hold)
        mpc = LtvMpc(VP.kinematic(), make_model("kinematic-slip", st), st)
        res[hold] = compute_metrics(run_closed_loop(reverse_track, mpc, DynamicTruck(VP), cl), st)
    assert res["decay"].completed
    assert res["decay"].lat_err_max_m < 0.6 * res["constant"].lat_err_max_m
    assert res["decay"].lat_err_mean_m < 0.6 * res["constant"].lat_err_mean_m
