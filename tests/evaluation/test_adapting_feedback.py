"""The closed loop with --adapt: EKF labels teach the gray-box model, deterministically."""

from __future__ import annotations

import numpy as np
import pytest

from adt.errors import ConfigError
from adt.evaluation.comparison import evaluate
from adt.evaluation.ekf_feedback import EkfFeedback
from adt.evaluation.settings import ClosedLoopSettings
from adt.gp_training import GpSettings, SideslipGP
from adt.gp_training.synthetic import synthetic_dataset
from adt.sideslip import SideslipRuntime
from adt.sideslip.adapt import AdaptiveSideslip, AdaptSettings
from adt.tracks.track import Track
from adt.vehicle.params import VehicleParams


@pytest.fixture(scope="module")
def runtime() -> SideslipRuntime:
    settings = GpSettings(max_points=150)
    return SideslipGP(settings).fit(synthetic_dataset(1500, seed=3)).export().runtime()


def test_adapting_closed_loop_learns_and_repeats(runtime: SideslipRuntime,
                                                 s_track: Track) -> None:
    params = VehicleParams()

    def run() -> tuple[np.ndarray, AdaptiveSideslip, float]:
        res = evaluate(s_track, ["graybox"], sideslip_model=runtime, plant_params=params,
                       feedback=lambda: EkfFeedback(params),
                       closed_loop=ClosedLoopSettings(duration=18.0),
                       adapt=AdaptSettings(budget=50))
        stats = res.adaptation["graybox"]
        assert stats.labels_seen > 20 and 0 < stats.support_points <= 50
        return (np.asarray(res.logs["graybox"].lateral_error), res.adapted["graybox"],
                stats.learn_s)

    e1, m1, learn_s = run()
    e2, m2, _ = run()
    np.testing.assert_array_equal(e1, e2)  # exact: the same closed loop twice
    assert m1.n == m2.n and learn_s > 0.0
    assert np.all(np.isfinite(e1))


def test_adaptation_needs_a_runtime(s_track: Track) -> None:
    from tests.mpc_fixtures import AnalyticSideslip

    with pytest.raises(ConfigError):
        evaluate(s_track, ["graybox"], sideslip_model=AnalyticSideslip(),
                 closed_loop=ClosedLoopSettings(duration=1.0), adapt=AdaptSettings())


def test_ekf_feedback_labels_from_its_fixed_lag_smoother(runtime: SideslipRuntime) -> None:
    """--feedback ekf learns from the smoothed recent past; truth feedback from the truth."""
    from adt.evaluation.adapting_feedback import AdaptingFeedback
    from adt.evaluation.closed_loop import TruthFeedback
    from adt.vehicle.truck import DynamicTruck

    params = VehicleParams()
    ekf = EkfFeedback(params)
    truck = DynamicTruck(params, dt=0.01)
    truck.reset(0.0, 0.0, 0.0, 0.0, 5.0)
    ekf.reset(truck)
    for _ in range(300):
        truck.step(5.0, 0.1)
        ekf.update(truck)
    t, xs, alpha = ekf.smoothed()
    assert t[-1] == pytest.approx(3.0) and t[-1] - t[0] == pytest.approx(2.0)
    x_now, a_now = ekf.estimate()
    np.testing.assert_array_equal(xs[-1], x_now)  # exact: the newest row is the estimate
    assert alpha[-1] == a_now and xs.shape == (t.shape[0], 6)
    model = AdaptiveSideslip(runtime)
    assert AdaptingFeedback(ekf, model)._smoother is ekf
    assert AdaptingFeedback(TruthFeedback(), model)._smoother is None


def test_evaluate_reports_the_time_outside_the_domain(runtime: SideslipRuntime,
                                                       s_track: Track) -> None:
    res = evaluate(s_track, ["graybox", "kinematic"], sideslip_model=runtime,
                   closed_loop=ClosedLoopSettings(duration=8.0))
    z = np.asarray(res.logs["graybox"].state)[:, 3:6]
    share = res.metrics["graybox"].out_of_domain_share
    assert share == pytest.approx(float(np.mean(runtime.outside(z))))
    narrow = SideslipRuntime({**_arrays_of(runtime), "box_max": runtime.box[0] + 1e-3 * (
        runtime.box[1] - runtime.box[0])}, runtime.metadata)
    res2 = evaluate(s_track, ["graybox"], sideslip_model=narrow,
                    closed_loop=ClosedLoopSettings(duration=8.0))
    assert res2.metrics["graybox"].out_of_domain_share > 0.9  # a box nobody drives in
    assert res.metrics["kinematic"].out_of_domain_share is None


def _arrays_of(rt: SideslipRuntime) -> dict[str, np.ndarray]:
    return {"support": rt.support, "weights": rt._w, "mean": np.asarray(rt.prior_mean),
            "length_scales": rt.length_scales, "signal_variance": np.asarray(rt.signal_variance),
            "noise_variance": np.asarray(rt.noise_variance), "input_offset": rt._offset,
            "input_scale": rt.input_scale, "var_neg": rt._var_neg, "var_pos": rt._var_pos,
            "box_min": rt.box[0], "box_max": rt.box[1]}


def test_a_reset_run_labels_again_and_the_window_must_reach_the_labels(
        runtime: SideslipRuntime) -> None:
    """After reset (time restarts at 0) the labeller starts afresh; labels older than the
    smoother's window are refused at construction, not silently skipped."""
    from adt.evaluation.adapting_feedback import AdaptingFeedback
    from adt.vehicle.truck import DynamicTruck

    params = VehicleParams()
    model = AdaptiveSideslip(runtime, AdaptSettings(discrepancy_rms=0.0))
    learner = AdaptingFeedback(EkfFeedback(params), model, warmup_s=1.0)
    seen = []
    for _ in range(2):
        truck = DynamicTruck(params, dt=0.01)
        truck.reset(0.0, 0.0, 0.0, 0.0, 5.0)
        learner.reset(truck)
        before = model.labels_seen
        for k in range(800):
            truck.step(5.0, 0.1 if k < 400 else -0.1)
            learner.update(truck)
        seen.append(model.labels_seen - before)
    assert seen[0] > 10 and seen[1] == seen[0]
    with pytest.raises(ConfigError, match="smoothed past"):
        AdaptingFeedback(EkfFeedback(params, smoother_window_s=1.5), model)
