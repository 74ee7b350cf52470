"""The fixed-lag smoother: the generic RTS over the same steps, bounded memory, and a
smoothed sideslip closer to the truth than the filter's on the closed loop's sensors."""

from __future__ import annotations

import numpy as np
import pytest

from adt.errors import ConfigError
from adt.estimation.fixed_lag import FixedLagEkf
from adt.estimation.models import ALPHA, transition
from adt.estimation.online import OnlineEkf
from adt.estimation.settings import EkfSettings
from adt.estimation.smoother import rts_backward
from adt.simulator.sensors import SensorSampler, SensorSettings
from adt.vehicle.params import VehicleParams
from adt.vehicle.truck import DynamicTruck
from numerics import assert_within, gamma, rts_bound


def _drive(steps: int, window_s: float) -> tuple[FixedLagEkf, list[tuple], DynamicTruck,
                                                 list[tuple[float, float]]]:
    """A turning truck, its sensors fused by a FixedLagEkf and (in parallel) a plain
    OnlineEkf whose priors and posteriors are stored for the generic smoother."""
    params = VehicleParams()
    kp = params.kinematic()
    truck = DynamicTruck(params, dt=0.01)
    truck.reset(0.0, 0.0, 0.0, 0.0, 5.0)
    sensors = SensorSettings()
    lever = (sensors.lever_arm_x, sensors.lever_arm_y)
    x0 = np.append(truck.kinematic_state(), 0.0)
    fl = FixedLagEkf(kp, EkfSettings(), lever, x0, window_s=window_s,
                     max_steps=int(window_s / 0.01) + 2)
    ref = OnlineEkf(kp, EkfSettings(), lever, x0)
    sampler = SensorSampler(sensors, seed=1)
    steps_log: list[tuple] = []
    truth: list[tuple[float, float]] = []
    t = 0.0
    for k in range(steps):
        truck.step(5.0, 0.12 if (k // 300) % 2 == 0 else -0.12)
        t += 0.01
        x_post_prev = ref.x.copy()
        fl.predict(0.01)
        ref.predict(0.01)
        x_prior, P_prior = ref.x.copy(), ref.P.copy()
        samples = sampler.sample(t, truck.kinematic_state(), truck.vy1, truck.yaw_rate)
        fl.fuse_all(samples)
        ref.fuse_all(samples)
        steps_log.append((t, x_post_prev, x_prior, P_prior, ref.x.copy(), ref.P.copy()))
        truth.append((t, truck.alpha))
    return fl, steps_log, truck, truth


@pytest.mark.numerics
def test_smoothed_window_equals_the_generic_rts() -> None:
    fl, log, _, _ = _drive(600, window_s=1.0)
    t, xs = fl.smoothed()
    n = t.shape[0]  # 1 s at 100 Hz, both ends included
    assert n == 101 and xs.shape == (n, 7)
    rows = log[-n:]
    # exact: FixedLagEkf is an OnlineEkf, so the same additions of dt and the same filter
    # arithmetic on the same samples as the plain one's
    np.testing.assert_array_equal(t, [r[0] for r in rows])
    x_prior = np.array([r[2] for r in rows])
    P_prior = np.array([r[3] for r in rows])
    x_post = np.array([r[4] for r in rows])
    P_post = np.array([r[5] for r in rows])
    np.testing.assert_array_equal(x_post[-1], fl.x)
    params = fl.params

    def transitions(lo: int, hi: int) -> np.ndarray:
        return transition(params, x_post[lo:hi], np.full(hi - lo, 0.01))

    xs_ref, _ = rts_backward(x_prior, P_prior, x_post, P_post, transitions)
    # the compiled RTS means against the generic smoother: numerics.rts_bound, with the
    # compiled F's own rounding (rows 0-2 of eq. (2)'s Jacobian times dt, <= 16 roundings
    # over the row's terms)
    F = transitions(0, n - 1)
    vx, om = np.abs(x_post[:-1, 5]), np.abs(x_post[:-1, 4])
    den = params.l2 + params.l1 * np.cos(x_post[:-1, 3])
    row = np.zeros((n - 1, 7))
    row[:, :2] = (vx + 1.0)[:, None]
    row[:, 2] = (vx * (1 + params.l1 / den) + params.l2 * om * params.l1 / den + params.l2
                 + 1.0) / den
    dF = gamma(16) * 0.01 * row[:, :, None] * (np.eye(7) != F)
    bx, _ = rts_bound(x_prior, P_prior, x_post, P_post, F, dF)
    assert_within(xs, xs_ref, bx, "smoothed means")
    np.testing.assert_array_equal(xs[-1], fl.x)  # exact: the newest row is the filter's


def test_smoothed_alpha_beats_the_filtered_one() -> None:
    """At 1.5 s of lag the smoothed sideslip is closer to the truck's than the
    filter's estimate was at the time."""
    params = VehicleParams()
    truck = DynamicTruck(params, dt=0.01)
    truck.reset(0.0, 0.0, 0.0, 0.0, 5.0)
    sensors = SensorSettings()
    fl = FixedLagEkf(params.kinematic(), EkfSettings(),
                     (sensors.lever_arm_x, sensors.lever_arm_y),
                     np.append(truck.kinematic_state(), 0.0), window_s=2.0, max_steps=202)
    sampler = SensorSampler(sensors, seed=2)
    filtered, smoothed, true = [], [], []
    alpha_true, alpha_filt = [], []
    for k in range(6000):
        truck.step(5.0, 0.15 * np.sin(2 * np.pi * k / 1500))
        fl.predict(0.01)
        fl.fuse_all(sampler.sample(fl.time, truck.kinematic_state(), truck.vy1,
                                   truck.yaw_rate))
        alpha_true.append(truck.alpha)
        alpha_filt.append(fl.x[ALPHA])
        if k >= 1000 and k % 30 == 0:
            t, xs = fl.smoothed()
            assert t[-1] - t[0] <= 2.0 + 1e-9  # the window's cut has 1e-9 s of slack
            i = int(np.argmin(np.abs(t - (t[-1] - 1.5))))
            j = k - (t.shape[0] - 1 - i)
            smoothed.append(xs[i, ALPHA])
            filtered.append(alpha_filt[j])
            true.append(alpha_true[j])
    e_filt = np.degrees(np.abs(np.array(filtered) - true)).mean()
    e_smooth = np.degrees(np.abs(np.array(smoothed) - true)).mean()
    assert e_smooth < 0.8 * e_filt  # measured: 0.15 against 0.23 deg


def test_memory_is_bounded_and_bad_windows_are_refused() -> None:
    fl, _, _, _ = _drive(400, window_s=0.5)
    assert fl._x_post.shape[0] == 2 * 52  # two windows of steps at most
    t, _ = fl.smoothed()
    assert t.shape[0] == 51 and t[-1] == pytest.approx(4.0)
    empty = FixedLagEkf(VehicleParams().kinematic(), EkfSettings(), (0.0, 0.0), np.zeros(7))
    assert empty.smoothed()[0].shape == (0,)
    with pytest.raises(ConfigError):
        FixedLagEkf(VehicleParams().kinematic(), EkfSettings(), (0.0, 0.0), np.zeros(7),
                    window_s=0.0)
